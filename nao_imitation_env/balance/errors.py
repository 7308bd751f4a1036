"""Errors raised by the balance package for inputs a caller (ultimately a user) can get wrong."""

from __future__ import annotations

from nao_imitation_env.errors import NaoImitationError


class BalanceInputError(NaoImitationError, ValueError):
    """A foot pose, polygon, time step or other balance input is malformed (shape, NaN, sign)."""
