"""Serve the stand-in NAO: ALMotion, ALMemory and StandIn on a standalone libqi session.

:class:`StandinServer` starts the device loop thread and registers the services; a client
connects to :attr:`StandinServer.url` exactly as it would to ``tcp://<nao-ip>:9559``.
"""

from __future__ import annotations

import os
import re
import socket
import sys
import threading

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot.libqi import import_qi
from nao_imitation_env.standin.body import SimulatedNao


class StandinError(NaoImitationError):
    """The stand-in cannot serve (address in use or not of this machine, no display)."""


def _os_reason(libqi_error: str) -> str:
    """The system error inside libqi's multi-line listen error, else its last line."""
    match = re.search(r"system:(\d+)", libqi_error)
    if match:
        return os.strerror(int(match.group(1)))
    lines = [line.strip() for line in libqi_error.splitlines() if line.strip()]
    return lines[-1] if lines else "unknown error"


def _check_bindable(bind: str, port: int, url: str) -> None:
    """Refuse an address in use or not of this machine before libqi tries it (libqi's own
    errors are long, and it can crash while destroying a session that failed to listen)."""
    try:
        infos = socket.getaddrinfo(bind, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise StandinError(f"cannot listen on {url}: {exc.strerror}") from exc
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as libqi's acceptor
        try:
            probe.bind(address)
        except OSError as exc:
            raise StandinError(f"cannot listen on {url}: {exc.strerror}") from exc


def _open_viewer(body: SimulatedNao):
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise StandinError("--viewer needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set)")
    import mujoco.viewer

    try:
        return mujoco.viewer.launch_passive(body.model, body.data)
    except Exception as exc:  # GLFW/OpenGL failures come as several exception types
        raise StandinError(f"--viewer: cannot open MuJoCo's viewer: {exc}") from exc


class StandinServer:
    """The stand-in NAO listening on ``tcp://<bind>:<port>`` (port 0: a free one).

    Args:
        bind: address to listen on (127.0.0.1: this machine only).
        port: TCP port; NAOqi's classic one is 9559.
        viewer: open MuJoCo's passive viewer on the simulation (needs a display).
    """

    def __init__(self, bind: str = "127.0.0.1", port: int = 9559, viewer: bool = False) -> None:
        qi = import_qi("the stand-in NAO")
        from nao_imitation_env.standin.services import ALMemory, ALMotion, StandIn

        url = f"tcp://{bind}:{int(port)}"
        _check_bindable(bind, int(port), url)
        self.body = SimulatedNao()
        self._stop = threading.Event()
        self._viewer = _open_viewer(self.body) if viewer else None
        self._cycles = 0
        self.session = qi.Session()
        try:
            self.session.listenStandalone(url)
        except RuntimeError as exc:
            raise StandinError(f"cannot listen on {url}: {_os_reason(str(exc))}") from exc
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
        # Every third device cycle (~33 Hz): a sync copies the scene and holds the lock.
        self._cycles += 1
        viewer = self._viewer
        if self._cycles % 3 == 0 and viewer is not None and viewer.is_running():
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
