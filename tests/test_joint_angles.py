"""The MVN joint-angle rule, checked against every frame of the real recordings."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.human import rotations
from nao_imitation_env.human.joint_angles import (
    child_rotation,
    joint_angles_from_orientations,
)
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.segments import JOINTS, segment_index


def test_rule_reproduces_every_joint_angle_of_the_real_takes(real_takes):
    for path in real_takes:
        take = read_mvnx(path)
        computed = joint_angles_from_orientations(take.orientations)
        error_deg = np.rad2deg(np.abs(rotations.wrap_angle(computed - take.joint_angles)))
        # The file's quaternions have 6 decimals; 0.01 degree is far below any real disagreement
        # (a wrong axis order or sign gives errors of degrees to tens of degrees).
        assert error_deg.max() < 0.01, (path.name, error_deg.max())


def test_clinical_signs_on_the_bending_take(real_takes):
    """bending_down: hip flexion up to about 36 degrees (SOURCES.md), positive in MVN."""
    bending = [p for p in real_takes if p.name == "bending_down.mvnx"]
    if not bending:
        return
    take = read_mvnx(bending[0])
    hips = [j for j, (name, _, _) in enumerate(JOINTS) if name in ("jLeftHip", "jRightHip")]
    flexion_deg = np.rad2deg(take.joint_angles[:, hips, 2])
    assert 25.0 < flexion_deg.max() < 60.0
    head_drop = (
        take.positions[0, segment_index("Head"), 2]
        - take.positions[:, segment_index("Head"), 2].min()
    )
    assert head_drop > 0.3


angles = st.floats(-1.4, 1.4, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, len(JOINTS) - 1),
    st.tuples(angles, angles, angles),
    st.tuples(angles, angles, angles),
)
def test_child_rotation_inverts_the_rule(joint, parent_euler, joint_angles):
    """Build a child from parent + angles, then read the angles back from the two frames."""
    _, parent, child = JOINTS[joint]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (23, 1))
    r_parent = rotations.euler_zxy_to_matrix(np.array(parent_euler))
    r_child = child_rotation(r_parent, joint, np.array(joint_angles))
    q[parent] = rotations.from_matrix(r_parent)
    q[child] = rotations.from_matrix(r_child)
    back = joint_angles_from_orientations(q)[joint]
    np.testing.assert_allclose(back, joint_angles, atol=1e-9)
