"""NAO's soles in MuJoCo: the box geom under each foot and the corners that touch the floor."""

from __future__ import annotations

import mujoco
import numpy as np

#: Sole box geoms, one per foot (their corners are what touches the floor).
SOLE_GEOMS: dict[str, str] = {"left": "l_sole_box", "right": "r_sole_box"}
#: Signs of the bottom-face corners of a box, counter-clockwise seen from above.
_CORNER_SIGNS = np.array(
    [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [1.0, 1.0, -1.0], [-1.0, 1.0, -1.0]]
)


def sole_corners_xy(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> np.ndarray:
    """(4, 2) bottom corners of the box geom ``geom``, world, projected on the floor.

    ``corner = centre + R (s * half)`` with ``s`` the signs of the bottom face (s_z = -1).
    """
    rot = data.geom_xmat[geom].reshape(3, 3)
    return (data.geom_xpos[geom] + sole_corners_local(model, geom) @ rot.T)[:, 0:2]


def sole_corners_local(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """(4, 3) bottom corners ``s * half`` of the box geom ``geom`` in its own frame."""
    return _CORNER_SIGNS * model.geom_size[geom]
