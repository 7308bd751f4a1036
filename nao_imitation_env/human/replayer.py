"""Send a take over UDP as MVN Analyze's network streamer does, so any MVN receiver can play it.

Per frame: one type 02 datagram (the 23 body segments), one type 20 (the 22 joints, in degrees,
ZXY as in MVNX) and one type 24 (the CoM, 12 bytes); types 20 and 24 only if the frame has joint
angles / CoM. Every datagram carries the MVN 2019+ header: sample counter from 0 (+1 per frame,
still increasing across loops, modulo 2^32), datagram counter 0x80 (one datagram per sample),
time code = the frame's time in ms, character 0, 23 body segments, no props or fingers.

Joint point ids are ``256 * segment id + 0`` for the parent and the child segment: MVN's own
local point ids of the joint points are not published and receivers use ``point_id // 256``.

Pacing: frame ``i`` of loop ``k`` is due at ``t0 + (k * period + t_i - t_0) / speed`` on the
monotonic clock, computed from the start each time, so sleeping errors never accumulate. A frame
that is late is sent at once (nothing is skipped).
"""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import mxtp
from nao_imitation_env.human.addresses import parse_host_port, resolve_ipv4
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import NUM_SEGMENTS
from nao_imitation_env.human.take import Take

_BODY_IDS = np.arange(1, NUM_SEGMENTS + 1)


@dataclass
class ReplayStats:
    """What a :meth:`MvnReplayer.play` sent.

    Attributes:
        samples: samples (frames) sent; datagrams, bytes: likewise.
        loops: complete passes over the frames.
        late: frames sent more than one frame period after they were due.
        duration_s: wall time from the first to the last datagram.
    """

    samples: int = 0
    datagrams: int = 0
    bytes: int = 0
    loops: int = 0
    late: int = 0
    duration_s: float = 0.0


def _frame_times(frames) -> tuple[np.ndarray, float]:
    """(frame times in s, frame period in s) of a Take or a sequence of HumanFrames."""
    if hasattr(frames, "times") and hasattr(frames, "frame_rate"):
        times = np.asarray(frames.times, dtype=float)
        dt = 1.0 / float(frames.frame_rate)
    else:
        times = np.array([f.time_s for f in frames], dtype=float)
        steps = np.diff(times)
        dt = float(np.median(steps)) if steps.size else 1.0 / 60.0
    if times.size == 0:
        raise NaoImitationError("nothing to stream: no frames")
    if not np.isfinite(times).all() or (np.diff(times) < 0).any():
        raise NaoImitationError("frame times must be finite and non-decreasing")
    return times, dt


class MvnReplayer:
    """Streams human frames to ``host:port`` as MVN datagrams.

    Args:
        host, port: where to send (IPv4 host name or address, UDP port).
        character_id: character id in the headers (0 for one performer).
        position_unit: unit for positions on the wire ("m", as MVN sends; or "cm").
        legacy_header: write pre-2019 headers (bytes 17-23 zero) instead of MVN 2019+ ones.

    Raises:
        NaoImitationError: the host does not resolve or the port is out of range.
    """

    def __init__(
        self,
        host: str,
        port: int = mxtp.DEFAULT_PORT,
        *,
        character_id: int = 0,
        position_unit: mxtp.PositionUnit = "m",
        legacy_header: bool = False,
    ):
        self.target = resolve_ipv4(host, port, "target")
        self.character_id = character_id
        self.position_unit = position_unit
        self.legacy_header = legacy_header
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()

    @classmethod
    def to(cls, target: str, **options) -> MvnReplayer:
        """A replayer for ``"HOST:PORT"``."""
        host, port = parse_host_port(target)
        return cls(host, port, **options)

    def datagrams(self, frame: HumanFrame, sample_counter: int, time_code_ms: int) -> list[bytes]:
        """The datagrams of one frame: 02, then 20 and 24 if the frame has them."""
        if not 0 <= time_code_ms < mxtp.UINT32_MOD:
            raise NaoImitationError(
                f"frame time {time_code_ms} ms does not fit the uint32 MXTP time code"
            )
        common = {
            "sample_counter": sample_counter % mxtp.UINT32_MOD,
            "time_code_ms": time_code_ms,
            "character_id": self.character_id,
            "legacy_header": self.legacy_header,
            "position_unit": self.position_unit,
        }
        pose = mxtp.PoseQuaternion(_BODY_IDS, frame.positions_world_m, frame.orientations_wxyz)
        out = [mxtp.encode(pose, **common)]
        if frame.joint_angles_rad is not None:
            out.append(mxtp.encode(mxtp.JointAngles.from_body(frame.joint_angles_rad), **common))
        if frame.com_world_m is not None:
            out.append(mxtp.encode(mxtp.CenterOfMass(frame.com_world_m), **common))
        return out

    def send_frame(
        self, frame: HumanFrame, sample_counter: int, time_code_ms: int | None = None
    ) -> tuple[int, int]:
        """Send one frame now; returns (datagrams, bytes) sent.

        ``time_code_ms`` defaults to ``round(frame.time_s * 1000)``.
        """
        if time_code_ms is None:
            time_code_ms = int(round(frame.time_s * 1000.0))
        sent = 0
        packets = self.datagrams(frame, sample_counter, time_code_ms)
        for packet in packets:
            try:
                sent += self._sock.sendto(packet, self.target)
            except OSError as exc:
                raise NaoImitationError(
                    f"cannot send to {self.target[0]}:{self.target[1]}: {exc.strerror or exc}"
                ) from None
        return len(packets), sent

    def play(
        self,
        frames: Sequence[HumanFrame],
        *,
        speed: float = 1.0,
        loop: bool = False,
        first_sample: int = 0,
        on_sample: Callable[[int, HumanFrame], None] | None = None,
    ) -> ReplayStats:
        """Send ``frames`` (a :class:`~nao_imitation_env.human.take.Take` or a sequence of
        :class:`HumanFrame`) paced at ``speed`` times real time, until the end, or forever with
        ``loop`` until :meth:`stop`.

        Args:
            on_sample: called after each frame is sent with (sample counter, frame); e.g. to
                wait for an acknowledgement.

        Raises:
            NaoImitationError: a bad speed, bad frame times, or a send error.
        """
        if not (math.isfinite(speed) and speed > 0.0):
            raise NaoImitationError(f"speed must be a positive number, got {speed}")
        times, dt = _frame_times(frames)
        period = float(times[-1] - times[0]) + dt  # one loop, last frame to first: one frame step
        get = frames.frame if hasattr(frames, "frame") else frames.__getitem__
        stats = ReplayStats()
        self._stop.clear()
        start = time.monotonic()
        first_sent = None
        sample = first_sample
        while not self._stop.is_set():
            for i in range(times.size):
                due = start + (stats.loops * period + times[i] - times[0]) / speed
                delay = due - time.monotonic()
                if delay > 0.0 and self._stop.wait(delay):
                    break
                if self._stop.is_set():
                    break
                if -delay > dt / speed:
                    stats.late += 1
                frame = get(i)
                datagrams, sent = self.send_frame(frame, sample)
                first_sent = time.monotonic() if first_sent is None else first_sent
                stats.samples += 1
                stats.datagrams += datagrams
                stats.bytes += sent
                if on_sample is not None:
                    on_sample(sample % mxtp.UINT32_MOD, frame)
                sample += 1
            else:
                stats.loops += 1
                if loop:
                    continue
            break
        if first_sent is not None:
            stats.duration_s = time.monotonic() - first_sent
        return stats

    def stop(self) -> None:
        """Make a running :meth:`play` return after the datagram it is sending (thread-safe)."""
        self._stop.set()

    def close(self) -> None:
        self.stop()
        self._sock.close()

    def __enter__(self) -> MvnReplayer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def held_then_played(take, hold_s: float) -> list[HumanFrame]:
    """The take's frames after ``hold_s`` seconds of its first frame held still (one frame per
    frame period), with times from 0 and sample counters from 0: a person standing in the
    start pose, then the take."""
    dt = 1.0 / float(take.frame_rate)
    n = int(round(hold_s / dt))
    first = take.frame(0)
    frames = [dataclasses.replace(first, time_s=k * dt, sample=k) for k in range(n)]
    t0 = float(take.times[0])
    for i in range(take.num_frames):
        f = take.frame(i)
        frames.append(dataclasses.replace(f, time_s=n * dt + f.time_s - t0, sample=n + i))
    return frames


def resampled(take: Take, rate_hz: float) -> Take:
    """The take at ``rate_hz`` frames per second: frames at ``t_0 + k / rate_hz`` up to the last
    frame's time, each :meth:`Take.frame_at` (positions, CoM and joint angles interpolated
    linearly, orientations by slerp, foot contacts of the frame before); the fields a stream
    does not carry (velocities, accelerations, XZY angles) are dropped. E.g. a 60 Hz take
    streamed as an MVN Link suit does, at 240 Hz."""
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise NaoImitationError(f"frame rate must be a positive number, got {rate_hz}")
    n = int(math.floor(take.duration_s * rate_hz + 1e-9)) + 1
    times = take.start_s + np.arange(n) / rate_hz
    frames = [take.frame_at(float(t)) for t in times]

    def stacked(name: str) -> np.ndarray:
        return np.stack([getattr(f, name) for f in frames])

    return Take(
        frame_rate=float(rate_hz),
        times=times,
        positions=stacked("positions_world_m"),
        orientations=stacked("orientations_wxyz"),
        segment_names=take.segment_names,
        joint_names=take.joint_names,
        joint_angles=None if take.joint_angles is None else stacked("joint_angles_rad"),
        com=None if take.com is None else stacked("com_world_m"),
        foot_contacts=None if take.foot_contacts is None else stacked("foot_contacts"),
        calibration=take.calibration,
        points=take.points,
        metadata=take.metadata,
    )
