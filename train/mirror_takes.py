"""Write mirrored (left-right) copies of takes, for evaluating a policy on gestures it never saw.

Run from the project root::

    python train/mirror_takes.py TAKES... --out runs/mirrored

Each ``NAME.mvnx`` (files or folders of them) becomes ``OUT/NAME_mirrored.mvnx``: the take
reflected through the world x-z plane with left and right swapped
(:func:`nao_imitation_env.human.transforms.mirrored`). The copies are evaluation data: keep them
out of the project (``runs/`` is not committed) like the shared takes they come from.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("takes", nargs="+", help="MVNX files or folders")
    parser.add_argument("--out", type=Path, required=True, help="folder for the copies")
    args = parser.parse_args(argv)
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.evaluation.takes import resolve_takes
    from nao_imitation_env.human.mvnx import read_mvnx
    from nao_imitation_env.human.mvnx_writer import write_mvnx
    from nao_imitation_env.human.transforms import mirrored

    try:
        paths = resolve_takes(args.takes)
        for path in paths:
            copy = mirrored(read_mvnx(path))
            out = args.out / f"{path.stem}_mirrored.mvnx"
            try:
                write_mvnx(copy, out)
            except OSError as exc:
                # A failed write leaves no partial copy (write_mvnx is atomic); earlier copies stay.
                raise NaoImitationError(f"cannot write {out}: {exc.strerror or exc}") from exc
            print(out)
    except NaoImitationError as exc:
        print(f"mirror_takes: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
