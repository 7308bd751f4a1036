"""Nothing is tuned to where or which way a take was recorded: symmetries of the whole pipeline.

A real take turned about the vertical and moved (another room, another heading) must give the
same robot motion; mirrored left to right (the same gesture with the other arm) it must give
the mirrored motion. Checked end to end (retargeting, balance filter, hierarchy) with the
kinematic robot, on a real take whose left arm rises overhead and past NAO's shoulder range.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from nao_imitation_env.control.offline import retarget_offline
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.transforms import mirrored, turned
from nao_imitation_env.robot import constants as nao


def _nao_other_side(name: str) -> str:
    return {"L": "R", "R": "L"}[name[0]] + name[1:] if name[0] in "LR" else name


@cache
def _motion(path: str, transform: str):
    take = read_mvnx(path)
    if transform == "turned":
        take = turned(take, 2.3, np.array([1.3, -2.0, 0.05]))
    elif transform == "mirrored":
        take = mirrored(take)
    return retarget_offline(take, preroll_s=0.5)


def _take(real_takes_dir: Path) -> str:
    return str(real_takes_dir / "left_arm_up.mvnx")


def test_a_turned_and_moved_take_gives_the_same_motion(real_takes_dir: Path):
    plain = _motion(_take(real_takes_dir), "plain")
    turned_ = _motion(_take(real_takes_dir), "turned")
    np.testing.assert_allclose(turned_.q_joints, plain.q_joints, atol=1e-6)
    np.testing.assert_array_equal(turned_.support, plain.support)
    # The robot's world is its own floor frame between the feet: the same numbers.
    np.testing.assert_allclose(turned_.hands, plain.hands, atol=1e-6)


def test_a_mirrored_take_gives_the_mirrored_motion(real_takes_dir: Path):
    plain = _motion(_take(real_takes_dir), "plain")
    mirror = _motion(_take(real_takes_dir), "mirrored")
    names = nao.JOINT_NAMES
    swap = [names.index(_nao_other_side(n)) for n in names]
    # Roll and yaw axes change sign in the mirror; pitch axes (HipYawPitch included) do not.
    sign = np.array([-1.0 if "Roll" in n or n.endswith("Yaw") else 1.0 for n in names])
    np.testing.assert_allclose(mirror.q_joints[:, swap] * sign, plain.q_joints, atol=1e-6)
    hands = mirror.hands[:, ::-1] * np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(hands, plain.hands, atol=1e-6)
    # The raised arm is the right one now, and it is raised as high.
    assert mirror.hands[:, 1, 2].max() > mirror.hands[:, 0, 2].max() + 0.05
