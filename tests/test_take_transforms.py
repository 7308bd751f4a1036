"""Mirrored copies of takes for held-out evaluation: written as MVNX, read back the same, and
mirroring twice gives the take back."""

from __future__ import annotations

import importlib.util

import numpy as np
from conftest import PROJECT_ROOT

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.transforms import mirrored

KICK = PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx"


def test_mirror_script_writes_the_mirrored_take(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "mirror_takes", PROJECT_ROOT / "train" / "mirror_takes.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main([str(KICK), "--out", str(tmp_path)]) == 0
    take = read_mvnx(KICK)
    copy = read_mvnx(tmp_path / "kick_mirrored.mvnx")
    expected = mirrored(take)
    np.testing.assert_allclose(copy.positions, expected.positions, atol=1e-6)
    np.testing.assert_allclose(copy.orientations, expected.orientations, atol=1e-6)
    # The kicking foot changes side: the right foot's contacts are now the left foot's.
    np.testing.assert_array_equal(copy.foot_contacts[:, [2, 3, 0, 1]], take.foot_contacts)
    twice = mirrored(mirrored(take))
    np.testing.assert_array_equal(twice.positions, take.positions)
    np.testing.assert_array_equal(twice.orientations, take.orientations)
    assert script.main([str(tmp_path / "absent.mvnx"), "--out", str(tmp_path)]) == 1
