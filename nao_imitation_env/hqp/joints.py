"""Name-to-index lookups for the 1-DoF joints of a pinocchio model.

The tasks work on generalized velocities ``v`` (pinocchio tangent space, nv entries) and on
configurations ``q`` (nq entries). For a 1-DoF joint (revolute or prismatic, not continuous)
both hold exactly one entry; with a free-flyer root they sit at ``idx_q = idx_v + 1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import UnknownJointError


def one_dof_joint_names(model: pin.Model) -> list[str]:
    """Names of all joints with one configuration and one velocity coordinate, in model order."""
    return [
        model.names[j]
        for j in range(1, model.njoints)
        if model.joints[j].nq == 1 and model.joints[j].nv == 1
    ]


def joint_indices(model: pin.Model, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(idx_q, idx_v)`` of the named 1-DoF joints, each (len(names),) int arrays.

    Raises:
        UnknownJointError: a name is not a joint of ``model``, is repeated, or is not 1-DoF.
    """
    if len(set(names)) != len(names):
        raise UnknownJointError(f"joint names repeat: {list(names)}")
    idx_q, idx_v = [], []
    for name in names:
        if not model.existJointName(name):
            raise UnknownJointError(f"joint {name!r} is not in model {model.name!r}")
        joint = model.joints[model.getJointId(name)]
        if joint.nq != 1 or joint.nv != 1:
            raise UnknownJointError(
                f"joint {name!r} has nq={joint.nq}, nv={joint.nv}; only 1-DoF joints are supported"
            )
        idx_q.append(joint.idx_q)
        idx_v.append(joint.idx_v)
    return np.array(idx_q, dtype=int), np.array(idx_v, dtype=int)
