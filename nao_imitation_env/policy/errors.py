"""The error of a policy that cannot be used."""

from __future__ import annotations

from nao_imitation_env.errors import NaoImitationError


class PolicyError(NaoImitationError):
    """A policy cannot be loaded or is not one for this observation layout (what and where)."""
