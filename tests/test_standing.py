"""NAO stands still in `stand`, held by its own servos, and the `stand` / `model` commands."""

from __future__ import annotations

import json

import pytest

from nao_imitation_env import cli
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as c
from nao_imitation_env.robot.standing import simulate_stand


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


@pytest.fixture(scope="module")
def ten_seconds(nao):
    return simulate_stand(nao, seconds=10.0)


def test_stands_still_for_ten_seconds(ten_seconds):
    r = ten_seconds
    assert r.seconds == pytest.approx(10.0)
    assert not r.fell, r.fall_reason
    assert r.torso_height_change_max_m <= 0.01
    assert r.tilt_max_deg < 2.0
    assert r.stood_still
    assert r.torso_drift_xy_m < 0.005 and r.com_drift_xy_m < 0.005
    assert 0.30 < r.torso_height_end_m < 0.34


def test_feet_carry_the_weight_evenly_on_all_fsrs(ten_seconds):
    r = ten_seconds
    assert r.weight_n == pytest.approx(c.TOTAL_MASS_KG * 9.81, rel=1e-6)
    total = sum(r.foot_force_end_n.values())
    assert total == pytest.approx(r.weight_n, rel=0.02)
    assert r.foot_force_end_n["left"] == pytest.approx(r.foot_force_end_n["right"], rel=0.05)
    assert all(f > 1.0 for f in r.fsr_force_end_n.values()), r.fsr_force_end_n
    assert sorted(r.fsr_force_end_n) == sorted(n for ns in c.FSR_NAMES.values() for n in ns)


def test_a_hard_shove_is_reported_as_a_fall(nao):
    r = simulate_stand(nao, seconds=3.0, push_world_m_s=(0.0, 1.2))
    assert r.fell and r.fall_time_s is not None and r.fall_time_s < 3.0
    assert r.fall_reason
    assert not r.stood_still


def test_bad_arguments_are_rejected(nao):
    with pytest.raises(ValueError, match="seconds"):
        simulate_stand(nao, seconds=0.0)
    with pytest.raises(ValueError, match="push"):
        simulate_stand(nao, seconds=1.0, push_world_m_s=(float("nan"), 0.0))


def test_stand_command_prints_measurements_and_exit_status(capsys):
    assert cli.main(["stand", "--seconds", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stood_still"] is True and out["fell"] is False
    assert out["seconds"] == pytest.approx(2.0)
    assert cli.main(["stand", "--seconds", "3", "--push", "0", "1.2"]) == 1
    text = capsys.readouterr().out
    assert "FELL" in text
    assert cli.main(["stand", "--seconds", "-1"]) == 1
    assert "--seconds" in capsys.readouterr().err


def test_model_command_summarises_the_model(capsys):
    assert cli.main(["model"]) == 0
    text = capsys.readouterr().out
    for name in c.JOINT_NAMES:
        assert name in text
    assert "5.30535 kg" in text and "297.5 mm" in text and "276.7 mm" in text
    assert cli.main(["model", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["mass_kg"] == pytest.approx(5.30535)
    assert [j["name"] for j in s["joints"]] == list(c.JOINT_NAMES)
    assert s["zero_pose"]["com_above_sole_m"] == pytest.approx(0.29754, abs=5e-5)
    assert s["zero_pose"]["torso_above_sole_m"] == pytest.approx(0.33309, abs=1e-6)
    assert s["actuators"] == 23
