"""The NAO V5 robot: constants (joints, limits, feet) and the one model in MuJoCo and pinocchio.

``from nao_imitation_env.robot import NaoModel`` imports MuJoCo and pinocchio on first use only,
so importing the constants stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from nao_imitation_env.robot.model import ModelLoadError, NaoModel

__all__ = ["ModelLoadError", "NaoModel"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from nao_imitation_env.robot import model

        return getattr(model, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
