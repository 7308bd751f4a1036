"""MVNX reader on the real recordings in ../shared/mocap, and on broken copies of them.

Expected values come from the raw XML text, pulled out with regular expressions and ``float()``
(never with the project's parser), and from the table in ../shared/mocap/SOURCES.md.
"""

from __future__ import annotations

import dataclasses
import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import rotations
from nao_imitation_env.human.joint_angles import ISB_OFFSETS_WXYZ
from nao_imitation_env.human.mvnx import MvnxError, read_mvnx
from nao_imitation_env.human.mvnx_writer import write_mvnx
from nao_imitation_env.human.segments import (
    JOINT_NAME_ALIASES,
    JOINT_NAMES,
    JOINTS,
    SEGMENT_NAMES,
    segment_index,
)

#: From SOURCES.md: file -> (MVNX version, MVN version, rate Hz, frames, length s).
SOURCES = {
    "both_hands_up.mvnx": (4, "2018.0.3", 60, 440, 7.3),
    "left_arm_up.mvnx": (4, "2018.0.3", 60, 322, 5.4),
    "bending_down.mvnx": (4, "2018.0.3", 60, 301, 5.0),
    "test_mocap.mvnx": (4, "2019.0.0", 60, 112, 1.9),
    "Meri-020.mvnx": (3, "4.2.4", 240, 4, 0.0125),
}
ARM_SEGMENTS = [
    segment_index(f"{s}{p}") for s in ("Right", "Left") for p in ("UpperArm", "ForeArm", "Hand")
]

_FRAME_RE = re.compile(r"<frame ([^>]*)>(.*?)</frame>", re.S)


def raw_frames(text: str, kind: str = "normal") -> list[tuple[dict[str, str], str]]:
    """(attributes, body) of every <frame> of the given type, by plain regex."""
    out = []
    for attrs, body in _FRAME_RE.findall(text):
        attributes = dict(re.findall(r'(\w+)="([^"]*)"', attrs))
        if attributes.get("type") == kind:
            out.append((attributes, body))
    return out


def raw_values(body: str, element: str) -> np.ndarray:
    match = re.search(rf"<{element}>([^<]*)</{element}>", body)
    assert match, f"no <{element}> in the frame text"
    return np.array([float(token) for token in match.group(1).split()])


def text_of(path: Path) -> str:
    return path.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def takes(real_takes):
    return {path.name: read_mvnx(path) for path in real_takes}


def test_every_real_take_parses(real_takes, takes):
    assert len(real_takes) >= 1
    for path in real_takes:
        take = takes[path.name]
        raw = raw_frames(text_of(path))
        assert take.num_frames == len(raw), path.name
        assert take.segment_names == SEGMENT_NAMES and take.joint_names == JOINT_NAMES
        assert take.positions.shape == (take.num_frames, 23, 3)
        assert take.orientations.shape == (take.num_frames, 23, 4)
        assert np.allclose(np.linalg.norm(take.orientations, axis=2), 1.0, atol=1e-4)
        assert np.all(np.diff(take.times) > 0)
        assert take.metadata.source == str(path)


def test_frame_counts_rates_and_versions_match_sources_md(real_takes, takes):
    checked = 0
    for path in real_takes:
        if path.name not in SOURCES:
            continue
        version, mvn, rate, frames, length_s = SOURCES[path.name]
        take = takes[path.name]
        assert take.metadata.mvnx_version == version
        assert take.metadata.mvn_version == mvn
        assert take.frame_rate == rate
        assert take.num_frames == frames
        # SOURCES.md rounds the length to 0.1 s (and gives frames / rate for the 4-frame file).
        assert abs(frames / rate - length_s) < 0.06 or abs(take.duration_s - length_s) < 0.06
        checked += 1
    assert checked >= 1, "none of the takes listed in SOURCES.md is present"


@pytest.mark.parametrize("which", ["first", "middle", "last"])
def test_values_match_the_raw_xml_text(real_takes, takes, which):
    for path in real_takes:
        take = takes[path.name]
        raw = raw_frames(text_of(path))
        k = {"first": 0, "middle": len(raw) // 2, "last": len(raw) - 1}[which]
        attributes, body = raw[k]
        assert take.times[k] == pytest.approx(float(attributes["time"]) / 1000.0, abs=1e-12)
        if "index" in attributes:
            assert take.frame_indices[k] == int(attributes["index"])
        np.testing.assert_array_equal(take.positions[k].ravel(), raw_values(body, "position"))
        raw_q = raw_values(body, "orientation").reshape(23, 4)
        if take.metadata.mvnx_version >= 4:
            np.testing.assert_array_equal(take.orientations[k], raw_q)
        else:
            # v3 arm segments are converted to MVN 2018 frames: q_file = q_take * offset.
            others = [s for s in range(23) if s not in ARM_SEGMENTS]
            np.testing.assert_array_equal(take.orientations[k, others], raw_q[others])
            back = rotations.multiply(
                take.orientations[k, ARM_SEGMENTS], ISB_OFFSETS_WXYZ[ARM_SEGMENTS]
            )
            np.testing.assert_allclose(back, raw_q[ARM_SEGMENTS], atol=1e-12)
        for element, array in (
            ("velocity", take.velocities),
            ("angularVelocity", take.angular_velocities),
        ):
            if f"<{element}>" in body:
                np.testing.assert_array_equal(array[k].ravel(), raw_values(body, element))
        np.testing.assert_allclose(
            np.rad2deg(take.joint_angles[k].ravel()), raw_values(body, "jointAngle"), atol=1e-9
        )
        raw_com = raw_values(body, "centerOfMass")
        np.testing.assert_array_equal(take.com[k], raw_com[:3])
        if "<footContacts>" in body:
            np.testing.assert_array_equal(
                take.foot_contacts[k], raw_values(body, "footContacts") == 1
            )


def test_header_metadata_and_points_match_the_raw_text(real_takes, takes):
    for path in real_takes:
        text, take = text_of(path), takes[path.name]
        assert take.metadata.mvn_version == re.search(r'<mvn version="([^"]*)"', text).group(1)
        subject = re.search(r"<subject ([^>]*)>", text).group(1)
        assert f'label="{take.metadata.subject}"' in subject
        assert take.frame_rate == float(re.search(r'frameRate="([^"]*)"', subject).group(1))
        # A point offset: the left ankle seen from the left lower leg.
        block = re.search(r'<segment label="LeftLowerLeg".*?</segment>', text, re.S).group(0)
        xyz = re.search(r'<point label="jLeftAnkle">\s*<pos_[sb]>([^<]*)</pos_[sb]>', block)
        expected = np.array([float(v) for v in xyz.group(1).split()])
        np.testing.assert_array_equal(take.points["LeftLowerLeg"]["jLeftAnkle"], expected)
        assert len(take.points) == 23 and all(take.points[name] for name in SEGMENT_NAMES)


def test_v3_and_v4_calibration_frames_and_point_tags(real_takes, takes):
    versions = set()
    for path in real_takes:
        text, take = text_of(path), takes[path.name]
        version = take.metadata.mvnx_version
        versions.add(version)
        expected = {3: ["npose", "tpose"], 4: ["identity", "tpose", "tpose-isb"]}[version]
        assert list(take.calibration) == expected
        assert ("<pos_s>" in text) == (version == 3) and ("<pos_b>" in text) == (version == 4)
        pose = expected[-1]
        ((_, body),) = raw_frames(text, pose)
        np.testing.assert_array_equal(
            take.calibration[pose].positions.ravel(), raw_values(body, "position")
        )
        if version == 4:
            identity = take.calibration["identity"].orientations
            np.testing.assert_allclose(identity, np.tile([1.0, 0, 0, 0], (23, 1)), atol=1e-6)
    present = {SOURCES[p.name][0] for p in real_takes if p.name in SOURCES}
    assert versions >= present


def joint_point_errors(take) -> list[float]:
    """Per joint: max |p_child - (p_parent + R_parent * joint point in the parent frame)|, m."""
    r = rotations.to_matrix(take.orientations)
    old = {v: k for k, v in JOINT_NAME_ALIASES.items()}
    errors = []
    for name, parent, child in JOINTS:
        points = take.points[SEGMENT_NAMES[parent]]
        offset = points[name] if name in points else points[old[name]]
        predicted = take.positions[:, parent] + r[:, parent] @ offset
        errors.append(float(np.linalg.norm(take.positions[:, child] - predicted, axis=1).max()))
    return errors


def test_orientations_and_points_place_every_child_segment(real_takes, takes):
    """Positions, orientations (v3 arms converted) and point offsets agree in every frame."""
    for path in real_takes:
        errors = joint_point_errors(takes[path.name])
        assert max(errors) < 0.005, (path.name, np.round(errors, 4))


def test_v3_shoulder_joint_alias_is_read(real_takes, takes):
    meri = [p for p in real_takes if p.name == "Meri-020.mvnx"]
    if not meri:
        pytest.skip("Meri-020.mvnx (the v3 sample) is not in the takes folder")
    text = text_of(meri[0])
    labels = re.findall(r'<joint label="([^"]*)"', text)
    assert "jRightC7Shoulder" in labels and "jRightT4Shoulder" not in labels
    take = takes["Meri-020.mvnx"]
    (_, body) = raw_frames(text)[2]
    raw = raw_values(body, "jointAngle").reshape(-1, 3)
    j = JOINT_NAMES.index("jRightT4Shoulder")
    np.testing.assert_allclose(
        np.rad2deg(take.joint_angles[2, j]), raw[labels.index("jRightC7Shoulder")], atol=1e-9
    )


def test_upper_body_configuration(real_takes, takes):
    upper = [p for p in real_takes if 'configuration="UpperBody"' in text_of(p)[:5000]]
    if not upper:
        pytest.skip("no UpperBody take in the folder")
    for path in upper:
        take = takes[path.name]
        assert take.metadata.configuration == "UpperBody"
        assert take.foot_contacts is not None and take.foot_contacts.dtype == bool
        pelvis = take.positions[:, segment_index("Pelvis")]
        assert np.abs(pelvis).max() < 0.02, "pelvis pinned at the origin"
        feet_z = take.positions[:, [segment_index("LeftFoot"), segment_index("RightFoot")], 2]
        assert np.all(feet_z < -0.6), "feet far below the pinned pelvis"
        legs = [segment_index(f"{s}{p}") for s in ("Left", "Right") for p in ("LowerLeg", "Foot")]
        assert np.ptp(take.positions[:, legs], axis=0).max() < 0.05, "legs static"
        hands = take.positions[:, segment_index("LeftHand")]
        assert np.ptp(hands, axis=0).max() > 0.05, "the left arm gestures"


def test_full_body_takes_stand_on_the_floor(real_takes, takes):
    for path in real_takes:
        take = takes[path.name]
        if take.metadata.configuration:
            continue
        toes = take.positions[:, [segment_index("LeftToe"), segment_index("RightToe")], 2]
        pelvis = take.positions[:, segment_index("Pelvis"), 2]
        assert np.all(toes < 0.1) and np.all(pelvis > 0.6), path.name


# --- broken files -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_v4(real_takes) -> Path:
    """The smallest real v4 take (a base for corrupted copies)."""
    v4 = [p for p in real_takes if 'version="4"' in text_of(p)[:2000]]
    if not v4:
        pytest.skip("no v4 take")
    return min(v4, key=lambda p: p.stat().st_size)


def corrupt(tmp_path: Path, source: Path, frame: int, element: str, edit) -> Path:
    """Copy ``source`` with normal frame ``frame``'s ``element`` text replaced by edit(text)."""
    text = text_of(source)
    frames = [m for m in _FRAME_RE.finditer(text) if 'type="normal"' in m.group(1)]
    start, end = frames[frame].span()
    block = text[start:end]
    match = re.search(rf"<{element}>([^<]*)</{element}>", block)
    new_block = block[: match.start(1)] + edit(match.group(1)) + block[match.end(1) :]
    out = tmp_path / f"bad_{element}_{frame}.mvnx"
    out.write_text(text[:start] + new_block + text[end:], encoding="utf-8")
    return out


def frame_index(source: Path, k: int) -> int:
    attributes, _ = raw_frames(text_of(source))[k]
    return int(attributes.get("index", k))


def test_truncated_files_raise_mvnx_error_naming_file_and_last_frame(tmp_path, real_takes):
    for path in real_takes:
        data = path.read_bytes()
        for fraction in (0.0, 0.001, 0.05, 0.33, 0.5, 0.77, 0.999):
            cut = int(len(data) * fraction)
            broken = tmp_path / f"cut_{cut}_{path.name}"
            broken.write_bytes(data[:cut])
            with pytest.raises(MvnxError) as info:
                read_mvnx(broken)
            message = str(info.value)
            assert broken.name in message and "truncated or malformed" in message
            complete = raw_frames(data[:cut].decode("utf-8", "replace"))
            if complete:
                assert f"after frame {complete[-1][0].get('index', len(complete) - 1)}" in message


def test_truncated_inside_the_last_tag(tmp_path, small_v4):
    data = small_v4.read_bytes()
    broken = tmp_path / "no_end.mvnx"
    broken.write_bytes(data[: data.rindex(b"</mvnx>") + 4])
    with pytest.raises(MvnxError, match="no_end.mvnx"):
        read_mvnx(broken)


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda t: t.replace(" ", " 0.1x2 ", 1), "not a number: '0.1x2'"),
        (lambda t: t.replace(" ", " nan ", 1).rsplit(" ", 1)[0], "NaN or Inf"),
        (lambda t: t.replace(" ", " -inf ", 1).rsplit(" ", 1)[0], "NaN or Inf"),
        (lambda t: t.rsplit(" ", 1)[0], "has 68 values, expected 69"),
        (lambda t: t + " 0.5", "has 70 values, expected 69"),
        (lambda t: "", "has 0 values, expected 69"),
        (lambda t: "   ", "has 0 values, expected 69"),
    ],
)
def test_bad_numbers_name_the_frame(tmp_path, small_v4, edit, expected):
    k = 7
    bad = corrupt(tmp_path, small_v4, k, "position", edit)
    with pytest.raises(MvnxError) as info:
        read_mvnx(bad)
    message = str(info.value)
    assert bad.name in message and expected in message
    assert f"frame {frame_index(small_v4, k)} " in message and info.value.frame == frame_index(
        small_v4, k
    )
    attributes, _ = raw_frames(text_of(small_v4))[k]
    assert f"time {attributes['time']} ms" in message


def test_wrong_joint_angle_count_and_non_unit_quaternion(tmp_path, small_v4):
    bad = corrupt(tmp_path, small_v4, 3, "jointAngle", lambda t: t.rsplit(" ", 3)[0])
    with pytest.raises(MvnxError, match=r"<jointAngle> has 63 values, expected 66"):
        read_mvnx(bad)
    bad = corrupt(tmp_path, small_v4, 5, "orientation", lambda t: "2.0 " + t.split(" ", 1)[1])
    with pytest.raises(
        MvnxError, match=rf"frame {frame_index(small_v4, 5)} .*not a unit quaternion"
    ):
        read_mvnx(bad)


def test_inconsistent_fields_between_frames(tmp_path, small_v4):
    text = text_of(small_v4)
    frames = [m for m in _FRAME_RE.finditer(text) if 'type="normal"' in m.group(1)]
    start, end = frames[4].span()
    block = re.sub(r"<velocity>[^<]*</velocity>", "", text[start:end])
    missing = tmp_path / "missing_velocity.mvnx"
    missing.write_text(text[:start] + block + text[end:], encoding="utf-8")
    with pytest.raises(MvnxError, match=rf"frame {frame_index(small_v4, 4)} .*<velocity> missing"):
        read_mvnx(missing)
    block = re.sub(r"<position>[^<]*</position>", "", text[start:end])
    no_position = tmp_path / "no_position.mvnx"
    no_position.write_text(text[:start] + block + text[end:], encoding="utf-8")
    with pytest.raises(MvnxError, match=r"<position> is missing"):
        read_mvnx(no_position)


def test_time_going_backwards_and_bad_attributes(tmp_path, small_v4):
    text = text_of(small_v4)
    attributes, _ = raw_frames(text)[6]
    k_time = attributes["time"]
    back = text.replace(f'time="{k_time}" index="6"', 'time="1" index="6"', 1)
    assert back != text
    path = tmp_path / "backwards.mvnx"
    path.write_text(back, encoding="utf-8")
    with pytest.raises(MvnxError, match=r"frame 6 .*not after the previous frame"):
        read_mvnx(path)
    path.write_text(text.replace('frameRate="60"', 'frameRate="fast"', 1), encoding="utf-8")
    with pytest.raises(MvnxError, match=r"frameRate"):
        read_mvnx(path)
    path.write_text(
        text.replace('<segment label="LeftToe"', '<segment label="LeftTwo"', 1), encoding="utf-8"
    )
    with pytest.raises(MvnxError, match=r"segments missing from <segments>: LeftToe"):
        read_mvnx(path)


def test_nine_value_centre_of_mass_round_trips_and_must_not_change_width(tmp_path, small_v4):
    """Newer MVN writes CoM position, velocity and acceleration (9 values) per frame."""
    take = read_mvnx(small_v4)
    velocity = np.gradient(take.com, take.times, axis=0)
    acceleration = np.gradient(velocity, take.times, axis=0)
    nine = dataclasses.replace(take, com_velocity=velocity, com_acceleration=acceleration)
    path = tmp_path / "com9.mvnx"
    write_mvnx(nine, path)
    (_, body) = raw_frames(text_of(path))[3]
    assert raw_values(body, "centerOfMass").size == 9
    back = read_mvnx(path)
    np.testing.assert_allclose(back.com, take.com, atol=5e-7)
    np.testing.assert_allclose(back.com_velocity, velocity, atol=5e-7)
    np.testing.assert_allclose(back.com_acceleration, acceleration, atol=5e-7)
    mixed = corrupt(tmp_path, path, 5, "centerOfMass", lambda t: " ".join(t.split()[:3]))
    with pytest.raises(MvnxError, match=r"<centerOfMass> has 3 values, expected 9"):
        read_mvnx(mixed)


def test_foot_contacts_must_be_flags(tmp_path, real_takes):
    with_contacts = [p for p in real_takes if "<footContacts>" in text_of(p)]
    if not with_contacts:
        pytest.skip("no take with footContacts")
    bad = corrupt(tmp_path, with_contacts[0], 2, "footContacts", lambda t: "1 2 1 1")
    with pytest.raises(MvnxError, match=r"<footContacts> values must be 0 or 1"):
        read_mvnx(bad)


def test_not_mvnx_missing_and_empty_files(tmp_path):
    other = tmp_path / "other.xml"
    other.write_text('<?xml version="1.0"?><html><body/></html>', encoding="utf-8")
    with pytest.raises(MvnxError, match=r"other.xml: not an MVNX file: root element is <html>"):
        read_mvnx(other)
    empty = tmp_path / "empty.mvnx"
    empty.write_bytes(b"")
    with pytest.raises(MvnxError, match=r"empty.mvnx: truncated or malformed XML"):
        read_mvnx(empty)
    with pytest.raises(MvnxError, match=r"cannot open"):
        read_mvnx(tmp_path / "does_not_exist.mvnx")
    with pytest.raises(MvnxError, match=r"cannot open"):
        read_mvnx(tmp_path)
    no_motion = tmp_path / "header_only.mvnx"
    no_motion.write_text('<mvnx xmlns="http://www.xsens.com/mvn/mvnx" version="4"></mvnx>')
    with pytest.raises(MvnxError, match=r'no motion frames \(type="normal"\)'):
        read_mvnx(no_motion)
    assert issubclass(MvnxError, NaoImitationError)


def test_random_corruption_raises_only_mvnx_error(tmp_path, real_takes):
    """Byte flips anywhere in a real file: either it still reads, or MvnxError; nothing else."""
    source = min(real_takes, key=lambda p: p.stat().st_size)
    data = bytearray(source.read_bytes())
    rng = np.random.default_rng(3)
    outcomes = {"read": 0, "error": 0}
    for trial in range(40):
        broken = bytearray(data)
        for position in rng.integers(0, len(data), size=3):
            broken[position] = int(rng.choice(list(b'<>"/ =x0.9-\x00\xff')))
        path = tmp_path / f"flip_{trial}.mvnx"
        path.write_bytes(bytes(broken))
        try:
            read_mvnx(path)
            outcomes["read"] += 1
        except MvnxError as exc:
            assert path.name in str(exc)
            outcomes["error"] += 1
    assert outcomes["error"] > 0


def test_memory_stays_bounded_on_a_long_take(tmp_path, small_v4):
    """A 10x longer copy of a real take: parse peak memory grows with the arrays, not the XML."""
    text = text_of(small_v4)
    frames = [m for m in _FRAME_RE.finditer(text) if 'type="normal"' in m.group(1)]
    head, tail = text[: frames[0].start()], text[frames[-1].end() :]
    blocks = [m.group(0) for m in frames]
    step = float(raw_frames(text)[1][0]["time"])
    out, t = [], 0.0
    for repeat in range(10):
        for i, block in enumerate(blocks):
            n = repeat * len(blocks) + i
            out.append(
                re.sub(r'time="[^"]*" index="[^"]*"', f'time="{t:.0f}" index="{n}"', block, count=1)
            )
            t += step
    long_file = tmp_path / "long.mvnx"
    long_file.write_text(head + "\n".join(out) + tail, encoding="utf-8")
    size = long_file.stat().st_size
    tracemalloc.start()
    take = read_mvnx(long_file)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert take.num_frames == 10 * len(blocks)
    arrays = sum(getattr(take, f).nbytes for f in take.fields())
    # The XML (sensor fields included) is never held: the peak is the output plus one block of
    # parsed rows (a quarter of the frames at most).
    assert peak < 1.5 * arrays + 2_000_000, (peak, arrays, size)
