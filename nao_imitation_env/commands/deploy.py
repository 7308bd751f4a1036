"""``nao-imitate deploy``: drive a NAO over NAOqi from the live MVN stream (or a take).

The robot is woken and its stiffness ramped up; it moves slowly to ``stand``; once the stream
has shown a person in N-pose for a second, it engages onto the person's pose and imitates (with
``--policy``, the trained residual corrects the CoM reference; a bad file is refused before
the robot is touched). A
stream silent for 0.2 s holds the robot, for 2 s sends it back to ``stand``; Ctrl-C (or SIGTERM)
holds, returns to ``stand``, then puts the robot to rest. See README "Deploy to a NAO".
"""

from __future__ import annotations

import argparse
import math

HELP = (
    "drive a NAO (tcp://HOST:9559) in real time from the live MVN stream or a take; "
    "status lines on stderr, --json record on stdout"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--robot", required=True, metavar="tcp://HOST:PORT",
        help="the robot's NAOqi address, e.g. tcp://192.168.1.12:9559 (no default)",
    )  # fmt: skip
    parser.add_argument(
        "--source", default="udp://127.0.0.1:9763", metavar="udp://[ADDR]:PORT | TAKE.mvnx",
        help="the MVN stream to listen to (default udp://127.0.0.1:9763; 0.0.0.0 for every "
        "interface) or an MVNX take to play",
    )  # fmt: skip
    parser.add_argument("--speed", type=float, default=1.0, help="take playback speed, 0.5 to 3")
    parser.add_argument(
        "--rate", type=float, default=50.0, choices=(50.0, 100.0), metavar="HZ",
        help="control rate: 50 (default) or 100",
    )  # fmt: skip
    parser.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--stream-timeout", type=float, default=10.0, metavar="S",
        help="end the session when no pose arrived for S seconds (default 10)",
    )  # fmt: skip
    parser.add_argument(
        "--dry-run", action="store_true",
        help="connect, read every sensor and compute every command, but send none",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="one JSON record on stdout at the end")
    parser.add_argument(
        "--record", metavar="DIR", help="keep the session: DIR/human.mvnx, robot.npz, session.json"
    )
    parser.add_argument(
        "--policy", metavar="PATH",
        help="residual policy: a policy.npz (or its folder; numpy, no torch) or an SB3 model.zip "
        "(default: none, the analytic controller)",
    )  # fmt: skip
    parser.add_argument(
        "--allow-sender", action="append", metavar="ADDR",
        help="accept the stream only from this host (repeatable; default: any)",
    )  # fmt: skip


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.realtime.session import build_and_run, exit_status
    from nao_imitation_env.transport.naoqi import NaoqiTransport, check_robot_url

    check_robot_url(args.robot)  # before the listener opens its port
    if not (math.isfinite(args.stream_timeout) and args.stream_timeout > 0.0):
        raise NaoImitationError(f"--stream-timeout {args.stream_timeout}: must be positive")
    is_take = args.source.lower().endswith(".mvnx")
    if is_take and args.allow_sender:
        raise NaoImitationError("--allow-sender applies to a udp:// source, not a take")
    if not is_take and args.speed != 1.0:
        raise NaoImitationError("--speed applies to a take, not to a live stream")
    if not is_take and not args.source.startswith("udp://"):
        raise NaoImitationError(
            f"--source {args.source!r}: expected udp://[ADDR]:PORT or an .mvnx file"
        )
    record = build_and_run(
        lambda nao: NaoqiTransport(args.robot, control_rate_hz=args.rate, dry_run=args.dry_run),
        listen=None if is_take else args.source,
        take_path=args.source if is_take else None,
        speed=args.speed,
        rate_hz=args.rate,
        seconds=args.seconds,
        record_dir=args.record,
        allow_senders=args.allow_sender,
        as_json=args.json,
        dry_run=args.dry_run,
        stream_timeout_s=args.stream_timeout,
        policy_path=args.policy,
    )
    return exit_status(record)
