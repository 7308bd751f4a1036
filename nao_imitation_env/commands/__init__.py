"""Subcommands of the ``nao-imitate`` command line, one module each.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``main(args) -> int``.
"""

#: Subcommand name -> module name in this package, in the order ``--help`` lists them.
COMMANDS: dict[str, str] = {
    "model": "model",
    "stand": "stand",
    "run": "run",
    "evaluate": "evaluate",
    "stream": "stream",
    "listen": "listen",
    "deploy": "deploy",
    "standin": "standin",
    "info": "info",
    "synth": "synth",
    "retarget": "retarget",
}
