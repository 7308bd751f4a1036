"""The ``nao-imitate`` command: a thin dispatcher over :mod:`nao_imitation_env.commands`."""

from __future__ import annotations

import argparse
import importlib
import sys

from nao_imitation_env.commands import COMMANDS
from nao_imitation_env.errors import NaoImitationError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nao-imitate",
        description="Real-time imitation of human motion by the NAO V5 humanoid, with balance.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"nao_imitation_env.commands.{module_name}")
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_main=module.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except NaoImitationError as exc:
        print(f"nao-imitate {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"nao-imitate {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
