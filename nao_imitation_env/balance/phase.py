"""The three support phases, with the integer codes used in every output file (``support``)."""

from __future__ import annotations

from enum import IntEnum


class SupportPhase(IntEnum):
    """Which feet carry the body.

    ``DOUBLE`` (0): both feet on the floor. ``LEFT`` (1): the left foot supports, the right swings.
    ``RIGHT`` (2): the right foot supports, the left swings. The codes are the ``support`` column
    of ``nao-imitate retarget`` output.
    """

    DOUBLE = 0
    LEFT = 1
    RIGHT = 2
