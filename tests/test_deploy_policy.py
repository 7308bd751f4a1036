"""A trained residual policy (``policy.npz``) in the real-time path: ``run --listen --policy``
against a replayer, ``deploy --policy`` against the stand-in (a test policy, and every policy
shipped in ``policies/``), and a bad policy file refused.

The test policy outputs a constant action (1, -1): the CoM reference moves by the residual
bound, 2 cm forward and 2 cm to the right, which the robot's measured CoM must show beside a
run without a policy. The process that runs it must not import torch.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from conftest import PROJECT_ROOT
from test_deploy import Command, assert_rate_limits_hold

from nao_imitation_env.policy.mlp import MlpPolicy
from nao_imitation_env.realtime.recording import read_robot_log
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel

TAKE = "left_arm_up.mvnx"
ACTION = np.array([1.0, -1.0])
BOUND_M = 0.02
#: Runs the CLI, then says on stderr whether torch was imported.
NO_TORCH = (
    "-c",
    "import sys; from nao_imitation_env.cli import main; code = main(sys.argv[1:]); "
    "print('torch imported: ' + str('torch' in sys.modules), file=sys.stderr); sys.exit(code)",
)


@pytest.fixture(scope="module")
def policy_npz(tmp_path_factory):
    """A policy.npz that outputs ACTION whatever it observes."""
    return MlpPolicy.constant(ACTION, BOUND_M).save(tmp_path_factory.mktemp("policy"))


def run_listen(take_path, record, *extra: str) -> tuple[dict, Command]:
    run = Command(
        "run", "--listen", "0", "--seconds", "5", "--json", "--record", str(record), *extra,
        launcher=NO_TORCH,
    )  # fmt: skip
    stream = None
    try:
        port = run.wait_for_line("listening for the MVN stream on UDP").rsplit(":", 1)[1]
        stream = Command("stream", str(take_path), "--to", f"127.0.0.1:{port}", "--hold", "2.5")
        code, out = run.finish()
    finally:
        run.kill()
        if stream is not None:
            stream.kill()
    assert code == 0, run.stderr()
    assert "torch imported: False" in run.stderr()
    return json.loads(out), run


def deploy_take(robot_url, take_path, policy, tmp_path, *extra: str) -> tuple[dict, dict]:
    """``deploy --source TAKE --policy POLICY`` in a process that must not import torch: its
    JSON result and its robot log."""
    record = tmp_path / "deploy"
    deploy = Command(
        "deploy", "--robot", robot_url, "--source", str(take_path), "--json",
        "--record", str(record), "--policy", str(policy), *extra,
        launcher=NO_TORCH,
    )  # fmt: skip
    code, out = deploy.finish()
    assert code == 0, deploy.stderr()
    assert "torch imported: False" in deploy.stderr()
    return json.loads(out), read_robot_log(record)


def measured_com_mid_feet(log: dict) -> np.ndarray:
    """(ticks, 2) CoM of the measured joints relative to the midpoint of the soles, in the left
    sole's frame (x forward, y left), m."""
    model = NaoModel.load()
    pin_model = model.pin_model
    data = pin_model.createData()
    q = model.stand_q()
    soles = [model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
    out = []
    for q_meas in log["q_meas_rad"]:
        q[model.pin_q_idx] = q_meas
        com = pin.centerOfMass(pin_model, data, q)
        pin.framesForwardKinematics(pin_model, data, q)
        left, right = data.oMf[soles[0]], data.oMf[soles[1]]
        mid = 0.5 * (left.translation + right.translation)
        out.append((left.rotation.T @ (com - mid))[:2])
    return np.array(out)


def test_run_listen_with_a_policy_npz_applies_its_residual_without_torch(
    real_takes_dir, policy_npz, tmp_path
):
    take_path = real_takes_dir / TAKE
    with_policy, _ = run_listen(take_path, tmp_path / "policy", "--policy", str(policy_npz))
    without, _ = run_listen(take_path, tmp_path / "none")
    for result in (with_policy, without):
        assert result["stop_reason"] == "duration"
        assert not result["fell"] and result["limit_violations"] == 0
    assert with_policy["policy"] == str(policy_npz) and without["policy"] == "none"
    session = json.loads((tmp_path / "policy" / "session.json").read_text())
    assert session["record"]["policy"] == str(policy_npz)

    logs = [read_robot_log(tmp_path / name) for name in ("policy", "none")]
    imitating = logs[0]["mode"] == 1
    assert imitating.sum() > 50
    np.testing.assert_allclose(
        logs[0]["residual_com_m"][imitating], np.tile(ACTION * BOUND_M, (imitating.sum(), 1))
    )
    assert np.all(np.isnan(logs[0]["residual_com_m"][~imitating]))
    assert np.all(np.isnan(logs[1]["residual_com_m"]))
    # The last second of imitation: the measured CoM has moved by the residual.
    shift = [measured_com_mid_feet(log)[log["mode"] == 1][-50:].mean(axis=0) for log in logs]
    np.testing.assert_allclose(shift[0] - shift[1], ACTION * BOUND_M, atol=0.005)


def test_deploy_with_a_policy_drives_the_standin_from_a_take(
    standin, real_takes_dir, policy_npz, tmp_path
):
    result, log = deploy_take(
        standin.url,
        real_takes_dir / TAKE,
        policy_npz.parent,
        tmp_path,
        "--seconds",
        "4",
        "--dry-run",
    )
    assert result["policy"] == str(policy_npz) and result["stop_reason"] == "duration"
    imitating = log["mode"] == 1
    assert imitating.sum() > 20
    np.testing.assert_allclose(log["residual_com_m"][imitating][-1], ACTION * BOUND_M)


@pytest.fixture()
def own_standin():
    """A stand-in NAO of this test alone: a session that drives it puts it to rest, after which
    it tips over."""
    from standin_process import StandinProcess

    with StandinProcess() as process:
        yield process


@pytest.mark.parametrize(
    "folder",
    sorted(p.parent for p in (PROJECT_ROOT / "policies").glob("*/policy.npz")),
    ids=lambda p: p.name,
)
def test_a_shipped_policy_drives_the_standin_within_its_bound_and_the_limits(
    own_standin, real_takes_dir, folder, tmp_path
):
    result, log = deploy_take(
        own_standin.url, real_takes_dir / TAKE, folder, tmp_path, "--seconds", "6"
    )
    assert not result["fell"] and result["limit_violations"] == 0
    assert_rate_limits_hold(log["q_cmd_rad"])
    residual = log["residual_com_m"][log["mode"] == 1]
    bound = MlpPolicy.load(folder).action_scale
    assert len(residual) > 50 and np.all(np.isfinite(residual))
    assert np.all(np.abs(residual) <= bound + 1e-12)
    assert np.ptp(residual, axis=0).max() > 1e-4  # it responds to what it observes


@pytest.mark.parametrize("command", ["deploy", "run"])
def test_a_bad_policy_file_is_refused_in_one_line_before_anything_is_touched(command, tmp_path):
    bad = tmp_path / "policy.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    where = ["--robot", "tcp://127.0.0.1:9", "--source", "udp://127.0.0.1:0"]
    args = where if command == "deploy" else ["--listen", "0"]
    proc = Command(command, *args, "--policy", str(bad))
    code, out = proc.finish()
    lines = [line for _, line in proc.lines]
    assert code == 1 and out == ""
    assert len(lines) == 1, lines  # nothing listened, nothing connected
    assert lines[0].startswith(f"nao-imitate {command}: error: {bad}: not a policy.npz"), lines
