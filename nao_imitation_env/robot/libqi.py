"""libqi's Python bindings (``qi``, the ``robot`` extra), imported on demand and kept quiet.

libqi must be loaded before pinocchio: when pinocchio's wheel has loaded its libraries first, a
libqi connection that fails (refused, unknown host) never completes and the process hangs on
exit (the two wheels bundle clashing dependencies). The package's ``__init__`` therefore calls
:func:`load_before_pinocchio`; a program that imports pinocchio itself must import
``nao_imitation_env`` (or ``qi``) first.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType

from nao_imitation_env.errors import NaoImitationError


class LibqiMissingError(NaoImitationError):
    """The ``qi`` package is not installed."""


def load_before_pinocchio() -> None:
    """Import ``qi`` now if it is installed and pinocchio is not loaded yet (else do nothing)."""
    if "qi" in sys.modules or "pinocchio" in sys.modules:
        return
    try:
        import_qi()
    except LibqiMissingError:
        pass


def import_qi(needed_for: str = "driving a NAO") -> ModuleType:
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
