"""Keep a real-time session on disk as it runs: ``human.mvnx``, ``robot.npz``, ``session.json``.

* ``human.mvnx``: every pose the source delivered, as it arrived, an MVNX take
  (:class:`~nao_imitation_env.human.mvnx_writer.MvnxAppender`): frame times are arrival times
  since the session start (ms), so ``nao-imitate run DIR/human.mvnx`` replays the session at
  its pace. Complete (closing tags included) after every flush.
* ``robot.npz``: per tick (arrays of length ``ticks``): ``time_s`` (since the start),
  ``lateness_s``, ``mode`` (0 standby, 1 imitating), ``q_meas_rad`` (ticks, 24),
  ``torso_quat_wxyz`` (ticks, 4), ``gyro_rad_s``, ``accel_m_s2`` (ticks, 3), ``fsr_left_n``,
  ``fsr_right_n`` (ticks, 4), ``q_cmd_rad`` (ticks, 24), ``stiffness``, ``stream_age_s`` (inf
  before any pose), ``latency_s`` (NaN when no new pose was used), ``human_sample`` (-1: none),
  ``support_phase`` (-1 standby), ``residual_com_m`` (ticks, 2: the policy's residual CoM
  offset, support frame, m; NaN without one or in standby), ``tick_s`` and per-stage times
  ``stage_<name>_s``.
* ``session.json``: ``{"status": "running" | "finished" | "failed", "record": {...}}``; the
  final record of the session once it has stopped; ``"failed"`` with ``error`` when a write
  failed.

Robustness: every ``flush_period_s`` (1 s) the ticks since the last flush are written as one
chunk file ``robot.chunks/NNNNNN.npz`` (each written atomically), the new poses are appended to
``human.mvnx`` and ``session.json`` is rewritten atomically. At the stop the chunks are joined
into ``robot.npz`` (atomically) and removed. A process that dies keeps everything up to its last
flush: :func:`read_robot_log` reads ``robot.npz`` or, failing that, the chunks. Formatting
poses as MVNX text is done in the loop's spare time (:meth:`SessionRecorder.work`), never
delaying a command. A write that fails during the session (a full disk, a removed drive) stops
the recording, never the robot: :attr:`SessionRecorder.error` says what failed, the files keep
what was flushed before it, and nothing more is kept in memory.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.files import write_npz_atomically, write_text_atomically
from nao_imitation_env.human.mvnx_writer import MvnxAppender
from nao_imitation_env.human.take import TakeMetadata

#: Arrays of robot.npz per tick, in order.
_FIELDS = (
    "time_s",
    "lateness_s",
    "mode",
    "q_meas_rad",
    "torso_quat_wxyz",
    "gyro_rad_s",
    "accel_m_s2",
    "fsr_left_n",
    "fsr_right_n",
    "q_cmd_rad",
    "stiffness",
    "stream_age_s",
    "latency_s",
    "human_sample",
    "support_phase",
    "residual_com_m",
    "tick_s",
)


class RecordingError(NaoImitationError):
    """The recording folder cannot be created or written."""


def _row(record) -> dict[str, Any]:
    s, c = record.state, record.command
    row = {
        "time_s": record.time_s,
        "lateness_s": record.lateness_s,
        "mode": int(record.mode),
        "q_meas_rad": s.q_rad,
        "torso_quat_wxyz": s.torso_quat_wxyz,
        "gyro_rad_s": s.gyro_torso_rad_s,
        "accel_m_s2": s.accel_torso_m_s2,
        "fsr_left_n": s.fsr_left_n,
        "fsr_right_n": s.fsr_right_n,
        "q_cmd_rad": c.q_cmd_rad,
        "stiffness": c.stiffness,
        "stream_age_s": record.stream_age_s,
        "latency_s": np.nan if record.latency_s is None else record.latency_s,
        "human_sample": -1 if record.pose is None else int(record.pose.frame.sample),
        "support_phase": record.support_phase,
        "residual_com_m": np.full(2, np.nan)
        if record.residual_com_m is None
        else record.residual_com_m,
        "tick_s": record.tick_s,
    }
    for name, value in record.stages_s.items():
        row[f"stage_{name}_s"] = value
    return row


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def read_robot_log(directory: str | os.PathLike) -> dict[str, np.ndarray]:
    """The per-tick arrays of a session: ``robot.npz``, or its chunks if the session died."""
    directory = Path(directory)
    final = directory / "robot.npz"
    if final.exists():
        with np.load(final) as data:
            return {k: data[k] for k in data.files}
    chunks = sorted((directory / "robot.chunks").glob("*.npz"))
    parts: dict[str, list[np.ndarray]] = {}
    for chunk in chunks:
        with np.load(chunk) as data:
            for k in data.files:
                parts.setdefault(k, []).append(data[k])
    return {k: np.concatenate(v) for k, v in parts.items()}


class SessionRecorder:
    """Writes a session into ``directory`` as it runs (see the module docstring).

    Args:
        directory: created if missing; its ``human.mvnx``, ``robot.npz`` and ``session.json``
            are replaced.
        control_rate_hz: for ``session.json``.
        frame_rate_hz: the MVNX ``frameRate`` attribute (the frames carry their own times).
        flush_period_s: seconds between flushes.
        clock: monotonic seconds.

    Raises :class:`RecordingError` if the folder cannot be made or written. Afterwards a failed
    write sets :attr:`error` ("PATH: reason") and ends the recording; no method raises for it.
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        control_rate_hz: float,
        frame_rate_hz: float = 60.0,
        flush_period_s: float = 1.0,
        clock=time.monotonic,
    ) -> None:
        self.directory = Path(directory)
        self.clock = clock
        self.flush_period_s = flush_period_s
        self.control_rate_hz = control_rate_hz
        self.error: str | None = None
        self._chunks = self.directory / "robot.chunks"
        self._session_path = self.directory / "session.json"
        self._lock = threading.Lock()
        self._poses: list = []
        self._rows: list[dict[str, Any]] = []
        self._chunk_index = 0
        self._start_s = clock()
        self._last_time_ms = -np.inf
        self._fields: tuple[str, ...] | None = None
        self._next_flush_s = self._start_s + flush_period_s
        self._closed = False
        try:
            self._chunks.mkdir(parents=True, exist_ok=True)
            for old in self._chunks.glob("*.npz"):
                old.unlink()
            (self.directory / "robot.npz").unlink(missing_ok=True)
            self._mvnx = MvnxAppender(
                self.directory / "human.mvnx",
                frame_rate_hz,
                TakeMetadata(comment="nao-imitation real-time session: poses as they arrived"),
            )
            self._write_session("running", None)
        except OSError as exc:
            raise RecordingError(f"cannot record to {self.directory}: {_reason(exc)}") from exc

    # -- input -------------------------------------------------------------------------------
    def add_pose(self, pose) -> None:
        """A pose as it arrived (thread-safe; from the listener's thread)."""
        with self._lock:
            if self.error is None:
                self._poses.append(pose)

    def add_tick(self, record) -> None:
        """One tick of the loop (:class:`~.loop.TickRecord`)."""
        if self.error is None:
            self._rows.append(_row(record))

    # -- output ------------------------------------------------------------------------------
    def work(self, deadline_s: float) -> None:
        """Format poses until ``deadline_s`` (clock); flush when a flush is due."""
        if self.error is not None:
            return
        while self.clock() < deadline_s:
            with self._lock:
                if not self._poses:
                    break
                pose = self._poses.pop(0)
            self._format(pose)
        if self.clock() >= self._next_flush_s:
            self.flush()

    def _format(self, pose) -> None:
        f = pose.frame
        arrays = {"orientation": f.orientations_wxyz, "position": f.positions_world_m}
        if self._fields is None:
            self._fields = tuple(
                k
                for k, v in (("jointAngle", f.joint_angles_rad), ("centerOfMass", f.com_world_m))
                if v is not None
            )
            self._held = {}
        if "jointAngle" in self._fields and f.joint_angles_rad is not None:
            self._held["jointAngle"] = np.rad2deg(f.joint_angles_rad)
        if "centerOfMass" in self._fields and f.com_world_m is not None:
            self._held["centerOfMass"] = f.com_world_m
        for k in self._fields:  # a frame without a part carries the last one received
            arrays[k] = self._held[k]
        # Strictly increasing times at the file's millisecond resolution (3 decimals).
        time_ms = max(round((pose.arrival_s - self._start_s) * 1e3, 3), self._last_time_ms + 1e-3)
        self._last_time_ms = time_ms
        self._mvnx.add(time_ms / 1e3, arrays)

    def flush(self) -> None:
        """Write the ticks and the formatted poses so far, and the running record."""
        self._next_flush_s = self.clock() + self.flush_period_s
        if self.error is not None:
            return
        target = self._chunks / f"{self._chunk_index:06d}.npz"
        try:
            if self._rows:
                arrays = {k: np.array([r[k] for r in self._rows]) for k in self._rows[0]}
                write_npz_atomically(target, arrays)
                self._rows = []
                self._chunk_index += 1
            target = self._mvnx.path
            if self._mvnx.frames:
                self._mvnx.flush()
            target = self._session_path
            self._write_session("running", None)
        except OSError as exc:
            self._fail(target, exc)

    def close(self, record: dict[str, Any] | None) -> None:
        """Format every pose left, flush, join the chunks into ``robot.npz``, write the final
        ``session.json`` (``record`` None: the session ended by an error before it had one).
        After a failed write only ``session.json`` is attempted, as ``"failed"``."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            poses, self._poses = self._poses, []
        if self.error is None:
            for pose in poses:
                self._format(pose)
            self.flush()
        if self.error is None:
            target = self._mvnx.path
            try:
                self._mvnx.close()
                target = self.directory / "robot.npz"
                write_npz_atomically(target, read_robot_log(self.directory))
                target = self._chunks
                for chunk in self._chunks.glob("*.npz"):
                    chunk.unlink()
                self._chunks.rmdir()
                target = self._session_path
                self._write_session("finished", record)
                return
            except OSError as exc:
                self._fail(target, exc)
        try:
            self._write_session("failed", record)
        except OSError:
            pass  # the folder is gone or full: what it holds is what was flushed

    def _fail(self, path: Path, exc: OSError) -> None:
        """End the recording after a failed write of ``path`` (the session goes on)."""
        self.error = f"{path}: {_reason(exc)}"
        self._rows = []
        with self._lock:
            self._poses = []
        self._mvnx.abort()

    def _write_session(self, status: str, record: dict[str, Any] | None) -> None:
        body = {
            "status": status,
            "control_rate_hz": self.control_rate_hz,
            "human_frames": self._mvnx.frames,
            "record": record,
        }
        if self.error is not None:
            body["error"] = self.error
        write_text_atomically(self._session_path, json.dumps(body, indent=2) + "\n")
