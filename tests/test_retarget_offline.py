"""Offline retargeting end to end (``nao-imitate retarget``): the quality a person would check.

Every real take in ../shared/mocap and the bundled single-leg takes go through the controller at
50 Hz with the kinematic robot; the checks are those of issue 4: feet flat and fixed in double
support, CoM inside the support polygon with margin, no limit violation, hands that follow the
human's, and single-leg stance that shifts the CoM first and keeps the stance foot still.
"""

from __future__ import annotations

import json
import subprocess
import sys
from functools import cache, lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from conftest import PROJECT_ROOT, takes_dir

from nao_imitation_env.control.offline import retarget_offline
from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel

DEMO = PROJECT_ROOT / "mocap" / "demo"
REAL = sorted(p.name for p in takes_dir().glob("*.mvnx"))
SINGLE_LEG = ["single_leg_stance_left.mvnx", "single_leg_stance_right.mvnx", "kick.mvnx"]


@lru_cache(maxsize=1)
def _nao() -> NaoModel:
    return NaoModel.load()


@cache
def _result(path: str, speed: float = 1.0):
    return retarget_offline(read_mvnx(path), speed=speed, nao_model=_nao())


def _sole_placements(result) -> np.ndarray:
    """(T, 2) sole SE3 placements (world) from the saved qpos."""
    nao_model = _nao()
    model, data = nao_model.pin_model, nao_model.pin_model.createData()
    ids = [nao_model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
    out = []
    for qpos in result.qpos:
        pin.framesForwardKinematics(model, data, nao_model.q_from_qpos(qpos))
        out.append([data.oMf[i].copy() for i in ids])
    return out


@pytest.mark.parametrize("name", REAL)
def test_real_take_feet_fixed_com_inside_no_violation(real_takes_dir: Path, name: str):
    result = _result(str(real_takes_dir / name))
    assert result.limit_violations == 0
    assert np.all(result.support == 0), "no real take shows a single stance"
    # Commands re-checked here, independently of the counter.
    for k in range(1, len(result.q_joints)):
        assert command_within_limits(result.q_joints[k], result.q_joints[k - 1], 0.02)
    soles = _sole_placements(result)
    for k in range(2):
        start = soles[0][k]
        drift = max(np.linalg.norm(s[k].translation - start.translation) for s in soles)
        tilt = max(np.linalg.norm(pin.log3(start.rotation.T @ s[k].rotation)) for s in soles)
        lift = max(abs(s[k].translation[2]) for s in soles)
        assert drift < 1e-3, f"{name}: foot {k} moved {drift * 1e3:.2f} mm"
        assert lift < 1e-3, f"{name}: foot {k} left the floor by {lift * 1e3:.2f} mm"
        assert tilt < 0.01, f"{name}: foot {k} tilted {np.degrees(tilt):.2f} deg"
    margin = result.com_margin_m()
    assert margin.min() >= 0.005, f"{name}: CoM margin {margin.min() * 1e3:.1f} mm"


@pytest.mark.parametrize("name", ["both_hands_up.mvnx", "left_arm_up.mvnx"])
def test_raised_arm_hand_height_follows_the_human(real_takes_dir: Path, name: str):
    result = _result(str(real_takes_dir / name))
    sides = (0, 1) if name.startswith("both") else (0,)
    for k in sides:
        target = result.hand_targets[:, k, 2]
        robot = result.hands[:, k, 2]
        assert target.max() - target.min() > 0.1, "the human raises this hand"
        corr = np.corrcoef(target, robot)[0, 1]
        assert corr >= 0.95, f"{name}: hand {k} height correlation {corr:.3f}"
    summary = result.summary()
    assert summary["hand_error_mm"] < 25.0


@pytest.mark.parametrize("name", ["both_hands_up.mvnx", "test_mocap.mvnx"])
def test_motion_starts_in_the_take_start_pose(real_takes_dir: Path, name: str):
    """The robot engages onto the start pose before the take (as in a closed-loop episode):
    from the first row on the hands are where the scaled human's are, not still on their way
    from ``stand``."""
    result = _result(str(real_takes_dir / name))
    first_rows = np.linalg.norm(result.hands[:5] - result.hand_targets[:5], axis=2)
    assert first_rows.max() < 0.015, f"{name}: hands {first_rows.max() * 1e3:.1f} mm off"
    assert result.time[0] == 0.0
    stand = _nao().stand_joints_rad()
    assert np.abs(result.q_joints[0] - stand).max() > 0.05, "the start pose is not stand"


@pytest.mark.parametrize("name", SINGLE_LEG)
def test_single_leg_stance_shifts_com_first_and_keeps_stance_foot(name: str):
    result = _result(str(DEMO / name))
    assert result.limit_violations == 0
    single = result.support != 0
    assert single.any(), f"{name}: the robot never stood on one leg"
    first = int(np.argmax(single))
    phase = int(result.support[first])
    stance = 0 if phase == 1 else 1
    # The CoM was over the stance foot (inside its sole) before the other foot lifted.
    from nao_imitation_env.balance.support_polygon import SupportPolygon

    poly = SupportPolygon(result.polygon_vertices[first])
    assert poly.signed_distance(result.com[first - 1, :2]) > 0.005
    # The stance foot never moves, over the whole take.
    soles = _sole_placements(result)
    start = soles[0][stance]
    drift = max(np.linalg.norm(s[stance].translation - start.translation) for s in soles)
    assert drift < 1e-3, f"{name}: stance foot moved {drift * 1e3:.2f} mm"
    # The CoM stays in the support polygon with margin in every tick.
    assert result.com_margin_m().min() >= 0.005
    # The lifted foot follows the (scaled) human foot, as far as the feasibility guard lets it
    # (swing target bounded at 0.5 m/s, no take future here: the kick's fastest part trails by
    # up to 9 cm; slowed where the kick takes the CoM to the sole's edge).
    swing = np.isfinite(result.swing_foot_target[:, 0])
    err = np.linalg.norm(result.swing_foot[swing] - result.swing_foot_target[swing], axis=1)
    assert err.mean() < 0.01 and err.max() < 0.1
    lifted = result.swing_foot[swing, 2]
    assert lifted.max() > 0.02, "the foot really lifts"


def test_faster_playback_still_within_limits(real_takes_dir: Path):
    result = retarget_offline(
        read_mvnx(real_takes_dir / "both_hands_up.mvnx"), speed=3.0, nao_model=_nao()
    )
    assert result.limit_violations == 0
    assert result.com_margin_m().min() >= 0.005
    assert len(result.time) < len(_result(str(real_takes_dir / "both_hands_up.mvnx")).time) / 2


def test_cli_writes_npz_that_replays_in_mujoco(tmp_path: Path):
    take = DEMO / "left_arm_raise.mvnx"
    out = tmp_path / "motion.npz"
    plot = tmp_path / "motion.png"
    proc = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "retarget", str(take), "--out", str(out),
         "--plot", str(plot), "--json", "--speed", "1.5"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    summary = json.loads(proc.stdout)
    for key in ("frames", "duration_s", "limit_violations", "hand_error_mm", "foot_error_mm",
                "com_margin_min_mm", "step_ms_median", "step_ms_p99"):  # fmt: skip
        assert key in summary
    assert summary["limit_violations"] == 0
    assert plot.stat().st_size > 10_000
    data = np.load(out)
    nao_model = _nao()
    t = data["time"]
    assert data["qpos"].shape == (len(t), nao_model.mj_model.nq)
    assert list(data["joint_names"]) == list(nao.JOINT_NAMES)
    assert data["q_joints"].shape == (len(t), 24)
    assert data["com"].shape == (len(t), 3) and data["zmp_ref"].shape == (len(t), 2)
    assert set(np.unique(data["support"])) <= {0, 1, 2}
    assert summary["frames"] == len(t)
    # Kinematic replay in MuJoCo: the hand site lands on the saved hand positions.
    m = nao_model.mj_model
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "l_hand")
    for k in range(0, len(t), 10):
        d.qpos[:] = data["qpos"][k]
        mujoco.mj_kinematics(m, d)
        assert np.allclose(d.site_xpos[site], data["hands"][k, 0], atol=1e-9)


def test_cli_bad_file_is_one_line_error(tmp_path: Path):
    bad = tmp_path / "cut.mvnx"
    bad.write_text((DEMO / "squat.mvnx").read_text()[:5000])
    proc = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "retarget", str(bad), "--out",
         str(tmp_path / "x.npz")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "cut.mvnx" in proc.stderr


def test_preview_on_a_recording_looks_ahead_and_keeps_the_quality(real_takes_dir: Path):
    take = read_mvnx(real_takes_dir / "bending_down.mvnx")
    reactive = _result(str(real_takes_dir / "bending_down.mvnx"))
    preview = retarget_offline(take, preview_s=0.6, nao_model=_nao())
    assert preview.limit_violations == 0
    assert preview.com_margin_m().min() >= 0.005
    # With the future known, the ZMP reference moves before the reactive one does.
    lead = np.abs(preview.zmp_ref - reactive.zmp_ref).max()
    assert lead > 0.002, f"the preview changed the ZMP reference by only {lead * 1e3:.2f} mm"
    soles = _sole_placements(preview)
    for k in range(2):
        drift = max(np.linalg.norm(s[k].translation - soles[0][k].translation) for s in soles)
        assert drift < 1e-3
