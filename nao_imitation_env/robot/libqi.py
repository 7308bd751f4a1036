"""libqi's Python bindings (``qi``, the ``robot`` extra), imported on demand and kept quiet."""

from __future__ import annotations

import os
from types import ModuleType

from nao_imitation_env.errors import NaoImitationError


class LibqiMissingError(NaoImitationError):
    """The ``qi`` package is not installed."""


def import_qi(needed_for: str) -> ModuleType:
    """The ``qi`` module with its logging silenced (libqi logs to stdout by default).

    Raises LibqiMissingError saying what needs it (``needed_for``) and how to install it.
    """
    os.environ.setdefault("QI_LOG_LEVEL", "silent")
    try:
        import qi
    except ImportError as exc:
        raise LibqiMissingError(
            f"{needed_for} needs libqi's Python package `qi`: pip install 'nao-imitation[robot]'"
            " (wheels for CPython 3.10 to 3.12)"
        ) from exc
    qi.logging.setLevel(qi.logging.SILENT)
    return qi
