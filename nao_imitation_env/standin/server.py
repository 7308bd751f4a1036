"""Serve the stand-in NAO: ALMotion, ALMemory and StandIn on a standalone libqi session.

:class:`StandinServer` starts the device loop thread and registers the services; a client
connects to :attr:`StandinServer.url` exactly as it would to ``tcp://<nao-ip>:9559``.
"""

from __future__ import annotations

import os
import threading

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.standin.body import SimulatedNao


class StandinError(NaoImitationError):
    """The stand-in cannot serve (libqi missing, address in use, bad bind address)."""


def import_qi():
    """The ``qi`` module, quiet; StandinError saying how to install it when it is missing."""
    os.environ.setdefault("QI_LOG_LEVEL", "silent")
    try:
        import qi
    except ImportError as exc:
        raise StandinError(
            "the stand-in NAO needs libqi's Python package `qi`: pip install 'nao-imitation[robot]'"
            " (CPython 3.10 to 3.12)"
        ) from exc
    qi.logging.setLevel(qi.logging.SILENT)
    return qi


class StandinServer:
    """The stand-in NAO listening on ``tcp://<bind>:<port>`` (port 0: a free one).

    Args:
        bind: address to listen on (127.0.0.1: this machine only).
        port: TCP port; NAOqi's classic one is 9559.
        viewer: open MuJoCo's passive viewer on the simulation (needs a display).
    """

    def __init__(self, bind: str = "127.0.0.1", port: int = 9559, viewer: bool = False) -> None:
        qi = import_qi()
        from nao_imitation_env.standin.services import ALMemory, ALMotion, StandIn

        self.body = SimulatedNao()
        self._stop = threading.Event()
        self._viewer = None
        if viewer:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.body.model, self.body.data)
        self.session = qi.Session()
        try:
            self.session.listenStandalone(f"tcp://{bind}:{int(port)}")
        except RuntimeError as exc:
            raise StandinError(f"cannot listen on tcp://{bind}:{port}: {exc}") from exc
        tcp = [e for e in self.session.endpoints() if e.startswith("tcp://")]
        #: The address clients connect to.
        self.url: str = tcp[0] if tcp else f"tcp://{bind}:{port}"
        self._services = [
            self.session.registerService(name, cls(self.body))
            for name, cls in (("ALMotion", ALMotion), ("ALMemory", ALMemory), ("StandIn", StandIn))
        ]
        self._thread = threading.Thread(
            target=self.body.run,
            args=(self._stop, self._sync_viewer if self._viewer else None),
            name="standin-device-loop",
            daemon=True,
        )
        self._thread.start()

    def _sync_viewer(self) -> None:
        viewer = self._viewer
        if viewer is not None and viewer.is_running():
            with self.body.lock:
                viewer.sync()

    def close(self) -> None:
        """Stop serving and stop the device loop (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self.session.close()
        self._thread.join(timeout=2.0)
        if self._viewer is not None:
            self._viewer.close()
