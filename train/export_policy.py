"""Export a trained SB3 residual policy to ``policy.npz`` + ``policy.json`` (numpy forward pass).

Run from the project root, with the ``train`` extra installed::

    python train/export_policy.py runs/<name>/model.zip [--out FOLDER] [--residual-bound-m 0.02]

Writes ``policy.npz`` and ``policy.json`` into ``--out`` (default: the model's folder); the
card summary takes ``training.json``'s algorithm, takes, speeds, seed and steps when the folder
has one. ``nao-imitate run/evaluate --policy FOLDER/policy.npz`` then need neither torch nor SB3.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", type=Path, help="the SB3 model.zip")
    parser.add_argument("--out", type=Path, default=None, help="folder (default: the model's)")
    parser.add_argument("--residual-bound-m", type=float, default=0.02, help="m per unit action")
    args = parser.parse_args(argv)
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.policy.export import CARD_KEYS, export_sb3

    out = args.out or args.model.parent
    card = {"exported_from": args.model.name}
    record = args.model.parent / "training.json"
    if record.is_file():
        training = json.loads(record.read_text())
        card |= {k: training[k] for k in CARD_KEYS if k in training}
    try:
        path = export_sb3(args.model, out, args.residual_bound_m, card)
    except NaoImitationError as exc:
        print(f"export_policy: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path} and {path.with_name('policy.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
