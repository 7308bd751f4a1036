"""``nao-imitate stream FILE --to HOST:PORT``: send an MVNX take as a live MVN network stream."""

from __future__ import annotations

import argparse
import math
import sys

HELP = "send an MVNX take over UDP as MVN Analyze's network streamer does (types 02, 20, 24)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="MVNX recording to send")
    parser.add_argument(
        "--to", required=True, metavar="HOST:PORT", help="receiver address, e.g. 127.0.0.1:9763"
    )
    parser.add_argument(
        "--speed", type=float, default=1.0, help="playback speed, times real time (default 1)"
    )
    parser.add_argument(
        "--rate", type=float, default=None, metavar="HZ",
        help="resample the take to HZ frames per second (an MVN Link suit streams at 240 Hz, "
        "Awinda at 60 Hz; default: the take's own rate)",
    )  # fmt: skip
    parser.add_argument("--loop", action="store_true", help="start again after the last frame")
    parser.add_argument(
        "--hold", type=float, default=0.0, metavar="S",
        help="first send the take's first frame for S seconds, as a person standing in the "
        "start pose (a live session calibrates on its first second)",
    )  # fmt: skip
    parser.add_argument("--character", type=int, default=0, help="character id (default 0)")
    parser.add_argument(
        "--unit",
        choices=("m", "cm"),
        default="m",
        help="position unit on the wire (default m, as MVN sends; cm as the MXTP spec says)",
    )


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.human.addresses import parse_host_port
    from nao_imitation_env.human.mvnx import read_mvnx
    from nao_imitation_env.human.replayer import MvnReplayer, held_then_played, resampled

    if not (math.isfinite(args.speed) and args.speed > 0.0):
        raise NaoImitationError(f"--speed {args.speed}: must be a positive number")
    host, port = parse_host_port(args.to)
    if not 0 <= args.character <= 255:
        raise NaoImitationError(f"--character {args.character}: must be 0..255")
    if not (math.isfinite(args.hold) and args.hold >= 0.0):
        raise NaoImitationError(f"--hold {args.hold}: must be a number >= 0")
    if args.rate is not None and not (math.isfinite(args.rate) and 0.0 < args.rate <= 1000.0):
        raise NaoImitationError(f"--rate {args.rate}: must be a frame rate in (0, 1000] Hz")
    take = read_mvnx(args.file)
    note = ""
    if args.rate is not None:
        note = f" (resampled from {take.frame_rate:g} Hz)"
        take = resampled(take, args.rate)
    frames = held_then_played(take, args.hold) if args.hold > 0.0 else take
    loop = " in a loop (Ctrl-C stops)" if args.loop else ""
    print(
        f"streaming {args.file}: {take.num_frames} frames at {take.frame_rate:g} Hz{note} x "
        f"{args.speed:g} to {host}:{port}{loop}",
        file=sys.stderr,
        flush=True,
    )
    with MvnReplayer(host, port, character_id=args.character, position_unit=args.unit) as replayer:
        stats = replayer.play(frames, speed=args.speed, loop=args.loop)
    print(
        f"sent {stats.samples} samples ({stats.datagrams} datagrams, {stats.bytes} bytes) "
        f"in {stats.duration_s:.2f} s; {stats.late} frames sent late",
        file=sys.stderr,
    )
    return 0
