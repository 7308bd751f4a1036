"""``nao-imitate retarget``: offline kinematic retargeting of a take at the control rate."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nao_imitation_env.errors import NaoImitationError

HELP = "retarget a take to NAO offline (kinematic, no physics) and save the motion as .npz"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("take", type=Path, help="MVNX file")
    parser.add_argument("--out", type=Path, required=True, help="output .npz file")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, 0.5 to 3")
    parser.add_argument("--rate", type=float, default=50.0, help="control rate, Hz (default 50)")
    parser.add_argument(
        "--preview",
        type=float,
        default=0.0,
        metavar="S",
        help="let the balance filter look S seconds ahead in the take (default 0: reactive)",
    )
    parser.add_argument("--plot", type=Path, help="also write a PNG of balance and hand tracking")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def main(args: argparse.Namespace) -> int:
    if not 0.5 <= args.speed <= 3.0:
        raise NaoImitationError(f"--speed must be within 0.5 and 3, got {args.speed}")
    if not 10.0 <= args.rate <= 500.0:
        raise NaoImitationError(f"--rate must be within 10 and 500 Hz, got {args.rate}")
    from nao_imitation_env.control.offline import retarget_offline
    from nao_imitation_env.human.mvnx import read_mvnx

    take = read_mvnx(args.take)
    if not 0.0 <= args.preview <= 2.0:
        raise NaoImitationError(f"--preview must be within 0 and 2 s, got {args.preview}")
    result = retarget_offline(take, speed=args.speed, rate_hz=args.rate, preview_s=args.preview)
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        result.save_npz(args.out)
    except OSError as exc:
        raise NaoImitationError(f"cannot write {args.out}: {exc.strerror}") from exc
    if args.plot is not None:
        from nao_imitation_env.evaluation.retarget_plot import plot_retarget

        plot_retarget(result, args.plot, title=f"{args.take.name} at {args.speed:g}x")
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.take.name} at {args.speed:g}x, {args.rate:g} Hz -> {args.out}")
        for key, value in summary.items():
            shown = (
                "n/a" if value is None else (f"{value:.2f}" if isinstance(value, float) else value)
            )
            print(f"  {key:22s} {shown}")
    if summary["limit_violations"]:
        print("error: commands outside the joint limits were produced", file=sys.stderr)
        return 1
    return 0
