"""``nao-imitate synth``: regenerate the project's synthetic MVNX takes (``mocap/demo``)."""

from __future__ import annotations

import argparse

HELP = "write the synthetic demo takes (MVNX v4) of nao_imitation_env.human.synth"

DEFAULT_OUT = "mocap/demo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default {DEFAULT_OUT})"
    )
    parser.add_argument(
        "--only", nargs="+", metavar="NAME", help="only these motions (default: all; see --list)"
    )
    parser.add_argument(
        "--rate", type=float, default=60.0, metavar="HZ", help="frame rate (default 60)"
    )
    parser.add_argument("--list", action="store_true", help="list the motions and exit")


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.human import synth

    if args.list:
        for motion in synth.MOTIONS.values():
            print(f"{motion.name:24s} {motion.duration_s:4.1f} s  {motion.description}")
        return 0
    names = args.only or list(synth.MOTIONS)
    for name in names:
        if name not in synth.MOTIONS:
            raise synth.UnknownMotionError(
                f"unknown motion {name!r}; known: {', '.join(synth.MOTIONS)}"
            )
    try:
        written = synth.write_demo_takes(args.out, names, args.rate)
    except OSError as exc:
        raise NaoImitationError(f"cannot write the takes to {args.out}: {exc.strerror}") from exc
    for path in written:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0
