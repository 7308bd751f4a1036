"""Options of a simulated episode, shared by ``run`` and ``evaluate`` (one definition, one help)."""

from __future__ import annotations

import argparse
import math

from nao_imitation_env.errors import NaoImitationError


def add_episode_options(parser: argparse.ArgumentParser) -> None:
    """``--rate``, ``--world``, ``--policy`` and ``--settle``, as :class:`EpisodeConfig` and
    :func:`run_episode` take them."""
    parser.add_argument(
        "--rate", type=float, default=50.0, choices=(50.0, 100.0), metavar="HZ",
        help="control rate: 50 (as ALMotion, default) or 100 (as the DCM)",
    )  # fmt: skip
    parser.add_argument(
        "--world", default="nominal", choices=("nominal", "robot"),
        help="nominal: the model exactly; robot: latency, servo, motor, sole, mass, friction and "
        "sensor errors drawn per seed (see transport/robot_world.py)",
    )  # fmt: skip
    parser.add_argument(
        "--policy", default="none", help="'none', a policy.npz (or its folder) or an SB3 model.zip"
    )
    parser.add_argument(
        "--settle", type=float, default=1.5, metavar="S",
        help="seconds the robot holds a take's last frame after it; a fall then counts (1.5)",
    )  # fmt: skip


def check_settle(settle_s: float) -> None:
    """Raise a user error unless ``--settle`` is a finite number of seconds >= 0."""
    if not math.isfinite(settle_s) or settle_s < 0.0:
        raise NaoImitationError(f"--settle {settle_s}: must be a number of seconds >= 0")
