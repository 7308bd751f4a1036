"""``nao-imitate standin``: serve a stand-in NAO (MuJoCo behind ALMotion/ALMemory over libqi)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from typing import NoReturn

HELP = (
    "serve a stand-in NAO over libqi (ALMotion, ALMemory; MuJoCo in real time behind them) so "
    "that `deploy --robot tcp://HOST:PORT` can drive it as it would a robot"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bind", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    parser.add_argument(
        "--port", type=int, default=9559, help="TCP port (default 9559; 0 picks a free one)"
    )
    parser.add_argument("--viewer", action="store_true", help="show the simulation (a display)")


def main(args: argparse.Namespace) -> NoReturn:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.standin.server import StandinServer

    if not 0 <= args.port <= 65535:
        raise NaoImitationError(f"--port {args.port}: must be in 0..65535")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    server = StandinServer(bind=args.bind, port=args.port, viewer=args.viewer)
    try:
        print(f"standin: serving NAO on {server.url}", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        server.close()
    print("standin: stopped", flush=True)
    sys.stderr.flush()
    # Everything is closed and flushed. Leave without the interpreter's finalisation: libqi's
    # threads, destroyed at exit, can abort the process ("terminate called without an active
    # exception"), which would turn a clean stop into a crash for whoever supervises it.
    os._exit(0)
