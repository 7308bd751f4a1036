"""Run the stand-in NAO (``nao-imitate standin``) as a real subprocess (tests, benchmarks).

Usage::

    from nao_imitation_env.standin.process import StandinProcess

    with StandinProcess() as robot:          # a free port on 127.0.0.1
        transport = NaoqiTransport(robot.url)
        ...
        robot.kill()                         # SIGKILL mid-run (a robot that vanishes)

or the pytest fixture ``standin`` (one process per test module) of ``tests/conftest.py``.
The process prints ``standin: serving NAO on tcp://127.0.0.1:PORT``; :meth:`start` waits for
that line (at most ``startup_timeout_s``) and :meth:`stop` sends SIGTERM, then SIGKILL. On
Linux the child also gets SIGTERM when the thread that started it ends (``PR_SET_PDEATHSIG``):
start it from a thread that outlives it (the main thread).
"""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

#: The checkout this package is imported from (put on the child's PYTHONPATH).
PROJECT_ROOT = Path(__file__).resolve().parents[2]
_PREFIX = "standin: serving NAO on "


def _term_with_parent() -> None:
    """In the child: SIGTERM when the parent dies, so a crashed test leaves no robot running."""
    import ctypes

    pr_set_pdeathsig = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


class StandinProcess:
    """``python -m nao_imitation_env.cli standin --port 0`` in a child process."""

    def __init__(self, bind: str = "127.0.0.1", startup_timeout_s: float = 30.0) -> None:
        self.bind = bind
        self.startup_timeout_s = startup_timeout_s
        self.proc: subprocess.Popen | None = None
        self.url: str = ""
        self.stdout = self.stderr = ""

    def start(self) -> StandinProcess:
        env = dict(os.environ, QI_LOG_LEVEL="silent", PYTHONUNBUFFERED="1")
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(PROJECT_ROOT), env.get("PYTHONPATH", "")) if p
        )
        cmd = [sys.executable, "-m", "nao_imitation_env.cli", "standin"]
        cmd += ["--bind", self.bind, "--port", "0"]
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            text=True,
            preexec_fn=_term_with_parent if sys.platform.startswith("linux") else None,
        )
        deadline = time.monotonic() + self.startup_timeout_s
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            while time.monotonic() < deadline:
                if not sel.select(timeout=max(0.0, deadline - time.monotonic())):
                    break
                line = self.proc.stdout.readline()
                if not line:  # the process ended
                    break
                if line.startswith(_PREFIX):
                    self.url = line[len(_PREFIX) :].strip()
                    return self
        err = self._stop_and_collect()
        raise RuntimeError(f"the stand-in did not start within {self.startup_timeout_s} s: {err}")

    def kill(self) -> None:
        """SIGKILL: the robot vanishes without closing its connections."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def stop(self) -> int | None:
        """SIGTERM (a clean stop), SIGKILL after 10 s; returns the exit status.

        What the process wrote afterwards is in :attr:`stdout` and :attr:`stderr`."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate(timeout=10)
        self.stdout, self.stderr = out or "", err or ""
        return self.proc.returncode

    def _stop_and_collect(self) -> str:
        if self.proc is None:
            return ""
        if self.proc.poll() is None:
            self.proc.kill()
        _, err = self.proc.communicate(timeout=10)
        return (err or "").strip()[-2000:]

    def __enter__(self) -> StandinProcess:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
