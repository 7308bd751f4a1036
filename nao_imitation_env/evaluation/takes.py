"""Where takes come from: the bundled synthetic demo takes and the files a user names."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human.mvnx import is_take_file, take_name
from nao_imitation_env.robot.constants import MODELS_DIR

#: The project's own synthetic takes (``mocap/demo``, next to ``models/``).
DEMO_TAKES_DIR = MODELS_DIR.parent / "mocap" / "demo"
#: The take ``nao-imitate run`` plays when none is named.
DEFAULT_TAKE = DEMO_TAKES_DIR / "both_arms_raise.mvnx"


class TakeNotFoundError(NaoImitationError):
    """A named take file or folder does not exist or holds no MVNX file."""


class TakeNameError(NaoImitationError):
    """Two different take files have the same take name."""


def bundled_takes() -> list[Path]:
    """The synthetic demo takes, sorted by name."""
    return sorted(DEMO_TAKES_DIR.glob("*.mvnx"))


def resolve_takes(names: Iterable[str | os.PathLike]) -> list[Path]:
    """MVNX files from file and folder names (a folder stands for its ``*.mvnx`` and
    ``*.mvnx.gz``), in order, each file once however it is named.

    Raises :class:`TakeNotFoundError` naming the first bad entry, and :class:`TakeNameError`
    for two different files of one take name (``kick.mvnx`` in two folders, or beside
    ``kick.mvnx.gz``): reports, plots and journals name an episode by its take."""
    out: list[Path] = []
    by_name: dict[str, Path] = {}
    for name in names:
        path = Path(name)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.is_file() and is_take_file(p))
            if not found:
                raise TakeNotFoundError(f"{path}: folder has no .mvnx takes")
        elif path.is_file():
            found = [path]
        else:
            raise TakeNotFoundError(f"{path}: no such take file or folder")
        for take in found:
            first = by_name.setdefault(take_name(take), take)
            if first is take:
                out.append(take)
            elif not os.path.samefile(first, take):
                raise TakeNameError(
                    f"{take}: another take is also named {take_name(take)!r} ({first}); "
                    "episodes are named by their take, so rename one"
                )
    return out
