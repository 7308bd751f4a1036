"""Transports: where joint commands go and robot state comes from (MuJoCo or NAOqi)."""

from nao_imitation_env.transport.base import Transport

__all__ = ["Transport"]
