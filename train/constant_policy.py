"""Write a constant-action ``policy.npz`` + ``policy.json``: a fixed residual as a baseline.

Run from the project root (numpy only)::

    python train/constant_policy.py -1 0 --out runs/lean20

The action (x, y) in [-1, 1] is scaled by the residual bound like a trained policy's (-1 along
x: the CoM reference 20 mm back). ``nao-imitate evaluate --policy runs/lean20/policy.npz``
then measures that fixed residual on the same episodes as a trained one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", nargs=2, type=float, metavar=("X", "Y"), help="in [-1, 1]")
    parser.add_argument("--out", type=Path, required=True, help="folder for policy.npz")
    parser.add_argument("--residual-bound-m", type=float, default=0.02, help="m per unit action")
    args = parser.parse_args(argv)
    from nao_imitation_env.policy.errors import PolicyError
    from nao_imitation_env.policy.mlp import MlpPolicy

    try:
        policy = MlpPolicy.constant(args.action, args.residual_bound_m)
    except PolicyError as exc:
        print(f"constant_policy: {exc}", file=sys.stderr)
        return 1
    path = policy.save(args.out, {"baseline": "constant residual, not trained"})
    print(f"wrote {path} ({policy.name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
