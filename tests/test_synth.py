"""Synthetic takes: physically consistent, round-trip through MVNX, and the shipped files are what
``nao-imitate synth`` generates.

Physical checks read the shipped files in ``mocap/demo`` (what users get) and recompute
everything from the file's own positions, orientations and segment points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nao_imitation_env.cli import main as cli
from nao_imitation_env.human import rotations, synth
from nao_imitation_env.human.joint_angles import joint_angles_from_orientations
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.mvnx_writer import write_mvnx
from nao_imitation_env.human.segments import JOINT_NAMES, JOINTS, SEGMENT_NAMES, segment_index

DEMO = Path(__file__).resolve().parents[1] / "mocap" / "demo"
S = segment_index
ELEMENT = {
    "positions": "position",
    "orientations": "orientation",
    "joint_angles": "jointAngle",
    "com": "centerOfMass",
}
J = JOINT_NAMES.index


@pytest.fixture(scope="module")
def shipped():
    """name -> Take read from mocap/demo."""
    return {name: read_mvnx(DEMO / f"{name}.mvnx") for name in synth.MOTIONS}


def sole_points(take, side: str) -> np.ndarray:
    """(T, 2, 3) heel and toe tip of one foot in the world, from the file's points."""
    foot, toe = S(f"{side}Foot"), S(f"{side}Toe")
    r = rotations.to_matrix(take.orientations)
    heel = take.points[f"{side}Foot"][f"p{side}HeelFoot"]
    tip = take.points[f"{side}Toe"][f"p{side}Toe"]
    return np.stack(
        (
            take.positions[:, foot] + r[:, foot] @ heel,
            take.positions[:, toe] + r[:, toe] @ tip,
        ),
        axis=1,
    )


def support_polygon_contains(take, side: str, xy: np.ndarray, margin_m: float) -> np.ndarray:
    """Is xy (T, 2) inside the foot's sole rectangle (heel..toe tip, metatarsal width) - margin?"""
    foot = S(f"{side}Foot")
    pts = take.points[f"{side}Foot"]
    heel_x = pts[f"p{side}HeelFoot"][0]
    tip_x = (
        take.points[f"{side}Foot"][f"j{side}BallFoot"][0]
        + take.points[f"{side}Toe"][f"p{side}Toe"][0]
    )
    half_width = abs(pts[f"p{side}FirstMetatarsal"][1])
    r = rotations.to_matrix(take.orientations[:, foot])
    local = np.einsum("tji,tj->ti", r[:, :2, :2], xy - take.positions[:, foot, :2])
    return (
        (local[:, 0] > heel_x + margin_m)
        & (local[:, 0] < tip_x - margin_m)
        & (np.abs(local[:, 1]) < half_width - margin_m)
    )


def test_every_motion_is_shipped_and_documented():
    readme = (DEMO / "README.md").read_text(encoding="utf-8")
    assert "synthetic" in readme.lower() and "nao-imitate synth" in readme
    for name in synth.MOTIONS:
        path = DEMO / f"{name}.mvnx"
        assert path.exists(), name
        assert path.stat().st_size < 1_000_000
        assert f"`{name}.mvnx`" in readme
    required = {
        "left_arm_raise",
        "right_arm_raise",
        "both_arms_raise",
        "arm_swings_slow",
        "arm_swings_fast",
        "squat",
        "bend_forward",
        "weight_shift_left",
        "weight_shift_right",
        "single_leg_stance_left",
        "single_leg_stance_right",
        "kick",
    }
    assert required <= set(synth.MOTIONS)


def test_shipped_files_are_what_synth_generates(tmp_path, shipped):
    """Regenerate every take and compare with the shipped file, value by value."""
    written = synth.write_demo_takes(tmp_path)
    for path in written:
        new, old = read_mvnx(path), shipped[path.stem]
        assert new.metadata.comment == old.metadata.comment
        np.testing.assert_array_equal(new.times, old.times)
        np.testing.assert_array_equal(new.foot_contacts, old.foot_contacts)
        for field in ("positions", "orientations", "joint_angles", "com"):
            # At most one unit of the last written decimal apart (a different libm may round
            # a value sitting exactly on a half differently).
            step = 10.0 ** -synth.DEMO_DECIMALS[ELEMENT[field]]
            if field == "joint_angles":
                step = np.deg2rad(step)
            diff = np.abs(getattr(new, field) - getattr(old, field)).max()
            assert diff <= 1.01 * step, (path.name, field, diff)


def test_generation_is_deterministic(tmp_path):
    a, b = synth.generate("kick"), synth.generate("kick")
    for field in a.fields():
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    write_mvnx(a, tmp_path / "a.mvnx", synth.DEMO_DECIMALS)
    write_mvnx(b, tmp_path / "b.mvnx", synth.DEMO_DECIMALS)
    assert (tmp_path / "a.mvnx").read_bytes() == (tmp_path / "b.mvnx").read_bytes()


@pytest.mark.parametrize("name", ["squat", "single_leg_stance_right"])
def test_write_read_round_trip(tmp_path, name):
    take = synth.generate(name)
    write_mvnx(take, tmp_path / "full.mvnx")  # default 6 decimals
    back = read_mvnx(tmp_path / "full.mvnx")
    np.testing.assert_array_equal(back.times, take.times)
    np.testing.assert_array_equal(back.foot_contacts, take.foot_contacts)
    for field in ("positions", "orientations", "com"):
        np.testing.assert_allclose(getattr(back, field), getattr(take, field), atol=5.01e-7)
    np.testing.assert_allclose(back.joint_angles, take.joint_angles, atol=np.deg2rad(5.01e-7))
    assert list(back.calibration) == ["identity", "tpose", "tpose-isb"]
    for pose in back.calibration:
        np.testing.assert_allclose(
            back.calibration[pose].positions, take.calibration[pose].positions, atol=5.01e-7
        )
    assert back.points.keys() == take.points.keys()
    for segment, points in take.points.items():
        for label, xyz in points.items():
            np.testing.assert_allclose(back.points[segment][label], xyz, atol=5.01e-7)
    assert back.metadata.subject == take.metadata.subject and back.frame_rate == take.frame_rate


def test_segment_lengths_are_constant(shipped):
    for name, take in shipped.items():
        for joint, parent, child in JOINTS:
            lengths = np.linalg.norm(take.positions[:, child] - take.positions[:, parent], axis=1)
            assert np.ptp(lengths) < 3e-4, (name, joint, np.ptp(lengths))


def test_positions_follow_from_orientations_and_segment_points(shipped):
    """Forward kinematics: each child origin is its joint point, seen from the parent."""
    for name, take in shipped.items():
        r = rotations.to_matrix(take.orientations)
        for joint, parent, child in JOINTS:
            offset = take.points[SEGMENT_NAMES[parent]][joint]
            predicted = take.positions[:, parent] + r[:, parent] @ offset
            error = np.linalg.norm(take.positions[:, child] - predicted, axis=1).max()
            assert error < 3e-4, (name, joint, error)


def test_feet_in_contact_are_flat_on_the_floor_and_all_takes_start_and_end_at_rest(shipped):
    for name, take in shipped.items():
        for side, flags in (("Left", slice(0, 2)), ("Right", slice(2, 4))):
            heights = sole_points(take, side)[..., 2]
            contact = take.foot_contacts[:, flags]
            # Contact means on the floor (within the threshold and the file's 0.1 mm rounding).
            assert np.all(np.abs(heights[contact]) < synth.CONTACT_HEIGHT_M + 2e-4), (name, side)
            assert np.all(heights[~contact] > synth.CONTACT_HEIGHT_M - 2e-4), (name, side)
            assert np.all(heights > -2e-4), f"{name}: {side} foot below the floor"
        assert take.foot_contacts[0].all() and take.foot_contacts[-1].all()
        still = take.times < take.times[0] + 0.95
        assert np.ptp(take.positions[still], axis=0).max() < 2e-4, f"{name}: first second still"
        still_end = take.times > take.times[-1] - 0.95
        assert np.ptp(take.positions[still_end], axis=0).max() < 2e-4, f"{name}: last second still"
        np.testing.assert_allclose(take.positions[0], take.positions[-1], atol=2e-4)


def test_joint_angles_agree_with_the_segment_orientations(shipped):
    for name, take in shipped.items():
        computed = joint_angles_from_orientations(take.orientations)
        error_deg = np.rad2deg(np.abs(rotations.wrap_angle(computed - take.joint_angles)))
        assert error_deg.max() < 0.05, (name, error_deg.max())


def test_com_is_the_mass_weighted_segment_com(shipped):
    body = synth.make_body()
    assert body.mass_kg.sum() == pytest.approx(synth.BODY_MASS_KG)
    for name, take in shipped.items():
        r = rotations.to_matrix(take.orientations)
        segment_com = take.positions + np.einsum("tsij,sj->tsi", r, body.com_local_m)
        com = np.einsum("tsi,s->ti", segment_com, body.mass_kg) / body.mass_kg.sum()
        assert np.abs(com - take.com).max() < 5e-4, name
        # About 56 % of body height when standing (Winter: 0.55 to 0.57 H).
        assert 0.54 < take.com[0, 2] / synth.BODY_HEIGHT_M < 0.58


def test_realistic_standing_dimensions(shipped):
    take = shipped["left_arm_raise"]
    top = take.positions[0, S("Head"), 2] + take.points["Head"]["pTopOfHead"][2]
    assert top == pytest.approx(synth.BODY_HEIGHT_M, abs=0.005)
    lengths = {
        "thigh": (S("LeftUpperLeg"), S("LeftLowerLeg"), 0.40, 0.46),
        "shank": (S("LeftLowerLeg"), S("LeftFoot"), 0.40, 0.46),
        "upper arm": (S("LeftUpperArm"), S("LeftForeArm"), 0.29, 0.35),
        "forearm": (S("LeftForeArm"), S("LeftHand"), 0.23, 0.28),
    }
    for what, (a, b, low, high) in lengths.items():
        length = np.linalg.norm(take.positions[0, b] - take.positions[0, a])
        assert low < length < high, what


@pytest.mark.parametrize(
    ("name", "stance", "swing"),
    [
        ("single_leg_stance_left", "Left", "Right"),
        ("single_leg_stance_right", "Right", "Left"),
        ("kick", "Left", "Right"),
    ],
)
def test_single_stance_com_is_over_the_stance_foot_before_lift_off(shipped, name, stance, swing):
    take = shipped[name]
    swing_flags = slice(0, 2) if swing == "Left" else slice(2, 4)
    airborne = ~take.foot_contacts[:, swing_flags].any(axis=1)
    assert airborne.any()
    lift_off = int(np.argmax(airborne))
    touch_down = int(len(airborne) - np.argmax(airborne[::-1]))
    com_xy = take.com[:, :2]
    inside = support_polygon_contains(take, stance, com_xy, margin_m=0.02)
    # Over the stance foot for the whole single support, and already 0.2 s before lift-off.
    before = take.times >= take.times[lift_off] - 0.2
    assert inside[before & (np.arange(take.num_frames) < touch_down)].all()
    stance_ankle_y = take.positions[lift_off, S(f"{stance}Foot"), 1]
    assert abs(com_xy[lift_off, 1] - stance_ankle_y) < 0.005
    # The stance foot never moves; the swing foot does come up.
    stance_sole = sole_points(take, stance)
    assert np.ptp(stance_sole, axis=0).max() < 2e-4
    rise = take.positions[:, S(f"{swing}Foot"), 2] - take.positions[0, S(f"{swing}Foot"), 2]
    if name == "kick":
        ahead = take.positions[:, S(f"{swing}Foot"), 0] - take.positions[0, S(f"{swing}Foot"), 0]
        assert ahead.max() > 0.4 and rise.max() > 0.25
    else:
        assert rise.max() == pytest.approx(0.10, abs=0.002)


@pytest.mark.parametrize(
    ("name", "side"), [("weight_shift_left", 1.0), ("weight_shift_right", -1.0)]
)
def test_weight_shifts_keep_both_feet_down(shipped, name, side):
    take = shipped[name]
    assert take.foot_contacts.all()
    ankle_y = take.positions[0, S("LeftFoot" if side > 0 else "RightFoot"), 1]
    peak = take.com[:, 1].max() if side > 0 else take.com[:, 1].min()
    assert peak == pytest.approx(0.85 * ankle_y, abs=0.003)


def test_squat_bend_and_arm_motions_do_what_they_say(shipped):
    squat = shipped["squat"]
    drop = squat.positions[0, S("Pelvis"), 2] - squat.positions[:, S("Pelvis"), 2].min()
    assert drop == pytest.approx(0.30, abs=0.02)
    assert np.rad2deg(squat.joint_angles[:, J("jLeftKnee"), 2]).max() > 80.0
    assert squat.foot_contacts.all()
    bend = shipped["bend_forward"]
    assert np.rad2deg(bend.joint_angles[:, J("jRightHip"), 2]).max() > 40.0
    assert bend.positions[:, S("Head"), 0].max() > 0.3  # head moves forward
    assert bend.positions[:, S("Pelvis"), 0].min() < -0.1  # hips move back over the heels
    for name, raised, still in (
        ("left_arm_raise", ["Left"], ["Right"]),
        ("right_arm_raise", ["Right"], ["Left"]),
        ("both_arms_raise", ["Left", "Right"], []),
    ):
        take = shipped[name]
        head_top = take.positions[0, S("Head"), 2] + take.points["Head"]["pTopOfHead"][2]
        for side in raised:
            assert take.positions[:, S(f"{side}Hand"), 2].max() > head_top
        for side in still:
            assert np.ptp(take.positions[:, S(f"{side}Hand"), 2]) < 0.02
    speeds = {}
    for name in ("arm_swings_slow", "arm_swings_fast"):
        take = shipped[name]
        hand = take.positions[:, S("RightHand")]
        speeds[name] = np.linalg.norm(np.diff(hand, axis=0), axis=1).max() * take.frame_rate
    assert speeds["arm_swings_fast"] > 2.0 * speeds["arm_swings_slow"]


def test_synth_command_writes_the_requested_takes(tmp_path, capsys):
    assert cli(["synth", "--out", str(tmp_path), "--only", "kick", "squat", "--rate", "30"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kick.mvnx", "squat.mvnx"]
    kick = read_mvnx(tmp_path / "kick.mvnx")
    assert (
        kick.frame_rate == 30
        and kick.num_frames == round(synth.MOTIONS["kick"].duration_s * 30) + 1
    )
    assert "wrote" in capsys.readouterr().out
    assert cli(["synth", "--out", str(tmp_path / "x"), "--only", "moonwalk"]) == 1
    assert "unknown motion 'moonwalk'" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert cli(["synth", "--out", str(tmp_path / "y"), "--rate", "0"]) == 1
    assert "frame rate" in capsys.readouterr().err
    blocker = tmp_path / "kick.mvnx"  # a file where the folder should be
    assert cli(["synth", "--out", str(blocker / "z"), "--only", "kick"]) == 1
    assert capsys.readouterr().err.splitlines() == [
        f"nao-imitate synth: error: cannot write the takes to {blocker / 'z'}: Not a directory"
    ]
