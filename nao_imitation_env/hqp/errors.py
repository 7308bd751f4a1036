"""Errors raised while building or feeding the hierarchical QP.

All derive from :class:`~nao_imitation_env.errors.NaoImitationError` (so the command line prints
one line) and from :class:`ValueError` (so library callers can catch the usual type).
"""

from __future__ import annotations

from nao_imitation_env.errors import NaoImitationError


class HqpError(NaoImitationError, ValueError):
    """A task, constraint or solver was given something it cannot use."""


class UnknownFrameError(HqpError):
    """A frame name that the pinocchio model does not contain."""


class UnknownJointError(HqpError):
    """A joint name that the model does not contain, or a joint that is not 1-DoF."""


class InvalidTargetError(HqpError):
    """A target with the wrong shape or with non-finite (NaN, inf) entries."""
