"""The live MVN stream: receive MXTP datagrams over UDP and keep the newest complete human frame.

Two layers:

* :class:`StreamAssembler` is the protocol state machine, without sockets or threads: feed it
  datagrams in arrival order and it reassembles samples split over several datagrams, drops
  duplicates and stale samples by sample counter, detects a restarted sender, and merges each
  complete type 02 pose with the newest type 20 joint angles and type 24 centre of mass into a
  :class:`~nao_imitation_env.human.frame.HumanFrame`.
* :class:`MvnListener` owns a UDP socket and a background thread that feeds an assembler, and
  publishes the newest frame in a single latest-wins slot: a slow consumer skips frames instead
  of queueing them, so latency never grows. It is a
  :class:`~nao_imitation_env.human.source.HumanSource`.

Sample counters are uint32 and compared with serial-number arithmetic (RFC 1982): ``a`` is newer
than ``b`` when ``(a - b) mod 2^32`` is in ``1 .. 2^31 - 1``, so wrap-around from 2^32 - 1 to 0 is
just the next sample.
"""

from __future__ import annotations

import dataclasses
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import mxtp
from nao_imitation_env.human.addresses import resolve_ipv4, split_host_port
from nao_imitation_env.human.frame import HumanFrame

_HALF_RANGE = 1 << 31
_TRACKED_TYPES = (mxtp.POSE_QUATERNION, mxtp.JOINT_ANGLES, mxtp.CENTER_OF_MASS)
#: Largest UDP payload; recvfrom with this size never truncates a datagram.
MAX_DATAGRAM_BYTES = 65535
MIN_RECEIVE_BUFFER_BYTES = 64 * 1024


def serial_diff(a: int, b: int) -> int:
    """Signed distance ``a - b`` between two uint32 counters, in ``-2^31 .. 2^31 - 1``."""
    d = (a - b) % mxtp.UINT32_MOD
    return d - mxtp.UINT32_MOD if d >= _HALF_RANGE else d


@dataclass
class ListenerStats:
    """Counters since the listener started (datagrams unless said otherwise).

    Attributes:
        datagrams: datagrams received (all of them, before any filtering).
        bytes: bytes received.
        samples: complete pose samples published as frames.
        lost: pose samples never seen: gaps in the pose sample counter (a sample that arrives
            late, after a newer one, counts here and as ``stale``). A forward jump of more than
            ``max_skip_samples`` is a sender restart, not a loss.
        duplicates: datagrams of a sample already received.
        stale: datagrams of a sample older than the newest one of its type.
        incomplete: samples dropped before all their datagrams arrived, or complete samples
            that lack a body segment or one of the 22 joints.
        rejected_malformed: datagrams that are not valid MXTP.
        rejected_sender: datagrams from an address other than the configured sender.
        rejected_character: datagrams of another character id.
        ignored: valid datagrams of types this listener does not use (01, 21, 22, 25, ...).
        restarts: times the sender restarted (a new stream was accepted).
        accepted: datagrams of complete samples that were used (a pose published, joint angles
            or a CoM taken in).
        discarded: datagrams of samples dropped before they were complete, or complete but
            unusable (the samples count in ``incomplete``), or whose parts disagree.
        pending: datagrams waiting now for the rest of their sample (a level, not a count).
        last_error: the message of the last malformed datagram or sample.

    Every datagram received is in exactly one of ``accepted``, ``discarded``, ``pending``,
    ``duplicates``, ``stale``, ``rejected_*`` and ``ignored`` (:attr:`accounted`).
    """

    datagrams: int = 0
    bytes: int = 0
    samples: int = 0
    lost: int = 0
    duplicates: int = 0
    stale: int = 0
    incomplete: int = 0
    rejected_malformed: int = 0
    rejected_sender: int = 0
    rejected_character: int = 0
    ignored: int = 0
    restarts: int = 0
    accepted: int = 0
    discarded: int = 0
    pending: int = 0
    last_error: str | None = None

    @property
    def rejected(self) -> int:
        """Datagrams rejected: malformed, wrong sender or wrong character."""
        return self.rejected_malformed + self.rejected_sender + self.rejected_character

    @property
    def accounted(self) -> int:
        """The sum of the exclusive datagram counters; equals :attr:`datagrams`."""
        return (
            self.accepted + self.discarded + self.pending + self.duplicates + self.stale
            + self.rejected + self.ignored
        )  # fmt: skip


@dataclass(frozen=True)
class StreamSample:
    """The newest frame and where its parts came from.

    Attributes:
        frame: the merged human frame; ``frame.sample`` is the pose's sample counter and
            ``frame.time_s`` its time code / 1000.
        joint_angles_sample: sample counter of the joint angles merged in (None if none yet).
        com_sample: sample counter of the centre of mass merged in (None if none yet).
        stream: how many sender restarts preceded this frame (0 for the first stream).
        available_s: clock time (``time.perf_counter`` by default) at which it became available.
    """

    frame: HumanFrame
    joint_angles_sample: int | None
    com_sample: int | None
    stream: int
    available_s: float

    @property
    def complete(self) -> bool:
        """True if the joint angles and the CoM are those of the pose's own sample."""
        sample = self.frame.sample
        return self.joint_angles_sample == sample and self.com_sample == sample


@dataclass
class _Partial:
    """Datagrams received so far of one sample of one type."""

    parts: dict[int, mxtp.Datagram] = field(default_factory=dict)
    last_index: int | None = None

    def complete(self) -> bool:
        return self.last_index is not None and len(self.parts) == self.last_index + 1


@dataclass
class _Track:
    """Sequencing state of one message type."""

    last: int | None = None
    last_time_code_ms: int = 0
    last_accept_s: float = -np.inf
    pending: dict[int, _Partial] = field(default_factory=dict)


def _same_sample(a: mxtp.Header, b: mxtp.Header) -> bool:
    """Two datagrams' headers agree on what is common to all parts of one sample."""
    return (
        a.time_code_ms == b.time_code_ms
        and a.body_segment_count == b.body_segment_count
        and a.prop_count == b.prop_count
        and a.finger_segment_count == b.finger_segment_count
        and a.legacy == b.legacy
    )


def _frozen(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class StreamAssembler:
    """Turns MXTP datagrams of one character into human frames (no I/O, not thread-safe).

    Restart detection: a datagram whose sample counter is older than the newest of its type is
    stale, unless it looks like a new stream: more than ``restart_jump_samples`` back, or a
    counter below ``restart_jump_samples`` with a time code that went back and is below
    ``restart_time_code_ms``. Such datagrams are held (bounded) until ``restart_guard_samples``
    distinct sample counters of the new stream have arrived and the old stream has been silent
    for ``restart_quiet_s``; then the state is reset and the held datagrams are replayed. A few
    delayed or repeated old datagrams therefore never reset the stream. A counter more than
    ``max_skip_samples`` ahead of the newest is held the same way: one corrupted or forged
    datagram cannot move the stream ahead (which would make every real datagram stale), and a
    sender that really jumped ahead is a new stream (a restart, not that many lost samples).

    Args:
        character_id: the character (avatar) to follow; datagrams of others are rejected.
        position_unit: unit the sender uses for type 02/24 positions ("m" default, or "cm").
        max_pending_samples: split samples kept waiting per type before the oldest is dropped.
        max_skip_samples: the largest forward step of the sample counter taken at once.
        clock: monotonic clock in seconds.
    """

    def __init__(
        self,
        *,
        character_id: int = 0,
        position_unit: mxtp.PositionUnit = "m",
        restart_jump_samples: int = 1000,
        restart_time_code_ms: int = 1000,
        restart_guard_samples: int = 3,
        restart_quiet_s: float = 0.1,
        max_pending_samples: int = 4,
        max_held_datagrams: int = 64,
        max_skip_samples: int = 100,
        clock: Callable[[], float] = time.perf_counter,
    ):
        mxtp._metres_per(position_unit)  # validate now, not on the first datagram
        self.character_id = character_id
        self.position_unit = position_unit
        self.restart_jump_samples = restart_jump_samples
        self.restart_time_code_ms = restart_time_code_ms
        self.restart_guard_samples = restart_guard_samples
        self.restart_quiet_s = restart_quiet_s
        self.max_pending_samples = max_pending_samples
        self.max_held_datagrams = max_held_datagrams
        self.max_skip_samples = max_skip_samples
        self.clock = clock
        self.stats = ListenerStats()
        self.latest: StreamSample | None = None
        self._stream = 0
        self._reset_stream()

    def _reset_stream(self) -> None:
        for track in getattr(self, "_tracks", {}).values():
            for partial in track.pending.values():
                self._discard(partial)
        self._tracks = {kind: _Track() for kind in _TRACKED_TYPES}
        self._joint_angles: tuple[int, np.ndarray] | None = None
        self._com: tuple[int, np.ndarray] | None = None
        self._held: list[mxtp.Datagram] = []

    # ------------------------------------------------------------------ input
    def feed(self, data: bytes) -> StreamSample | None:
        """Process one datagram; returns the new :attr:`latest` if this datagram changed it."""
        self.stats.datagrams += 1
        self.stats.bytes += len(data)
        try:
            datagram = mxtp.decode(data, position_unit=self.position_unit)
        except mxtp.MxtpError as exc:
            self.stats.rejected_malformed += 1
            self.stats.last_error = str(exc)
            return None
        header = datagram.header
        if header.character_id != self.character_id:
            self.stats.rejected_character += 1
            return None
        if header.message_type not in _TRACKED_TYPES:
            self.stats.ignored += 1
            return None
        return self._sequence(datagram)

    def _sequence(self, datagram: mxtp.Datagram) -> StreamSample | None:
        header = datagram.header
        track = self._tracks[header.message_type]
        counter = header.sample_counter
        if track.last is not None:
            ahead = serial_diff(counter, track.last)
            if ahead <= 0 or ahead > self.max_skip_samples:
                if ahead > 0 or self._looks_like_restart(header, -ahead, track):
                    return self._hold(datagram)
                if ahead == 0:
                    self.stats.duplicates += 1
                else:
                    self.stats.stale += 1
                return None
            self._held.clear()  # the current stream is alive: what was held was no restart
        return self._add_part(track, datagram)

    # ------------------------------------------------------------------ restarts
    def _looks_like_restart(self, header: mxtp.Header, behind: int, track: _Track) -> bool:
        if behind >= self.restart_jump_samples:
            return True
        return (
            behind > 0
            and header.sample_counter < self.restart_jump_samples
            and header.time_code_ms < track.last_time_code_ms
            and header.time_code_ms < self.restart_time_code_ms
        )

    def _hold(self, datagram: mxtp.Datagram) -> StreamSample | None:
        held = self._held
        counter = datagram.header.sample_counter
        if held and abs(serial_diff(counter, held[-1].header.sample_counter)) > (
            self.restart_jump_samples
        ):
            held.clear()  # not the same new stream as the datagrams held so far
        held.append(datagram)
        if len(held) > self.max_held_datagrams:
            del held[0]
        distinct = {d.header.sample_counter for d in held}
        newest_old = max(t.last_accept_s for t in self._tracks.values())
        if (
            len(distinct) < self.restart_guard_samples
            or self.clock() - newest_old < self.restart_quiet_s
        ):
            self.stats.stale += 1  # for now; replayed if the restart is confirmed
            return None
        replay = list(held)
        self._reset_stream()
        self._stream += 1
        self.stats.restarts += 1
        self.stats.stale -= len(replay) - 1
        result = None
        for old in replay:
            result = self._sequence(old) or result
        return result

    # ------------------------------------------------------------------ reassembly
    def _add_part(self, track: _Track, datagram: mxtp.Datagram) -> StreamSample | None:
        header = datagram.header
        counter = header.sample_counter
        partial = track.pending.get(counter)
        if partial is None:
            partial = track.pending[counter] = _Partial()
            if len(track.pending) > self.max_pending_samples:
                oldest = min(track.pending, key=lambda c: serial_diff(c, counter))
                self._discard(track.pending.pop(oldest))
                self.stats.incomplete += 1
                if oldest == counter:
                    self.stats.discarded += 1
                    return None
        if header.datagram_index in partial.parts:
            self.stats.duplicates += 1
            return None
        problem = None
        if partial.parts and not _same_sample(next(iter(partial.parts.values())).header, header):
            # A part whose header disagrees with the others (another sample's part under this
            # counter): the parts cannot be told apart, so none of them is used.
            problem = "has datagrams with different time codes or counts"
        elif header.is_last:
            if partial.last_index is not None or max(partial.parts, default=-1) > (
                header.datagram_index
            ):
                problem = "has inconsistent datagram indices"
        elif partial.last_index is not None and header.datagram_index > partial.last_index:
            problem = "has a datagram after its last one"
        if problem is not None:
            self._discard(track.pending.pop(counter))
            self._malformed(f"sample {counter} {problem}")
            return None
        if header.is_last:
            partial.last_index = header.datagram_index
        partial.parts[header.datagram_index] = datagram
        self.stats.pending += 1
        if not partial.complete():
            return None
        del track.pending[counter]
        self.stats.pending -= len(partial.parts)
        for older in [c for c in track.pending if serial_diff(c, counter) < 0]:
            self._discard(track.pending.pop(older))
            self.stats.incomplete += 1
        previous = track.last
        track.last = counter
        track.last_time_code_ms = partial.parts[0].header.time_code_ms
        track.last_accept_s = self.clock()
        parts = [partial.parts[i].message for i in range(len(partial.parts))]
        try:
            message = mxtp.concatenate(parts)
            result = self._complete(header.message_type, counter, partial, message, previous)
        except mxtp.MxtpError as exc:
            self.stats.incomplete += 1
            self.stats.discarded += len(parts)
            self.stats.last_error = f"sample {counter}: {exc}"
            return None
        self.stats.accepted += len(parts)
        return result

    def _discard(self, partial: _Partial) -> None:
        """Drop a partial sample's datagrams (they leave ``pending`` for ``discarded``)."""
        self.stats.pending -= len(partial.parts)
        self.stats.discarded += len(partial.parts)

    def _malformed(self, message: str) -> None:
        self.stats.rejected_malformed += 1
        self.stats.last_error = message

    def _complete(
        self, kind: int, counter: int, partial: _Partial, message, previous: int | None
    ) -> StreamSample | None:
        now = self.clock()
        current = (
            self.latest if self.latest is not None and self.latest.stream == self._stream else None
        )
        if kind == mxtp.JOINT_ANGLES:
            self._joint_angles = (counter, _frozen(mxtp.body_joint_angles_rad(message)))
            if current is None or current.frame.sample != counter:
                return None
            frame = dataclasses.replace(current.frame, joint_angles_rad=self._joint_angles[1])
            self.latest = dataclasses.replace(
                current, frame=frame, joint_angles_sample=counter, available_s=now
            )
            return self.latest
        if kind == mxtp.CENTER_OF_MASS:
            self._com = (counter, _frozen(np.array(message.position_m, dtype=float)))
            if current is None or current.frame.sample != counter:
                return None
            frame = dataclasses.replace(current.frame, com_world_m=self._com[1])
            self.latest = dataclasses.replace(
                current, frame=frame, com_sample=counter, available_s=now
            )
            return self.latest
        positions, orientations = mxtp.body_pose(message)
        if previous is not None:
            self.stats.lost += max(serial_diff(counter, previous) - 1, 0)
        self.stats.samples += 1
        ja, com = self._joint_angles, self._com
        frame = HumanFrame(
            time_s=partial.parts[0].header.time_code_ms / 1000.0,
            positions_world_m=_frozen(positions),
            orientations_wxyz=_frozen(orientations),
            joint_angles_rad=None if ja is None else ja[1],
            com_world_m=None if com is None else com[1],
            sample=counter,
        )
        self.latest = StreamSample(
            frame,
            None if ja is None else ja[0],
            None if com is None else com[0],
            self._stream,
            now,
        )
        return self.latest


class MvnListener:
    """Receives the MVN stream on UDP in a background thread; newest complete frame wins.

    Args:
        bind: local address to listen on (default loopback only; "0.0.0.0" for all interfaces).
        port: UDP port (MVN's default 9763; 0 picks a free port, see :attr:`port`).
        character_id: the character to follow (default 0).
        sender: accept datagrams only from this host ("HOST") or address ("HOST:PORT" or a
            (host, port) tuple), or from any of several (a list, set or tuple of those strings);
            None accepts any sender.
        position_unit: unit of type 02/24 positions on the wire ("m" default, "cm" possible).
        receive_buffer_bytes: requested socket receive buffer (at least 64 KB is ensured).
        on_sample: called from the receiving thread with every new :class:`StreamSample`
            (each new pose, and each joint-angle / CoM update of the newest pose); it must be
            quick; its exceptions are counted in ``last_error`` and never stop the thread.
        assembler_options: passed to :class:`StreamAssembler` (restart detection tuning).

    Raises:
        NaoImitationError: the address cannot be resolved or bound (in use, not local...).
    """

    def __init__(
        self,
        bind: str = "127.0.0.1",
        port: int = mxtp.DEFAULT_PORT,
        *,
        character_id: int = 0,
        sender: str | tuple[str, int] | Iterable[str] | None = None,
        position_unit: mxtp.PositionUnit = "m",
        receive_buffer_bytes: int = 1 << 20,
        on_sample: Callable[[StreamSample], None] | None = None,
        **assembler_options,
    ):
        self._assembler = StreamAssembler(
            character_id=character_id, position_unit=position_unit, **assembler_options
        )
        self._sender = self._parse_sender(sender)
        self._on_sample = on_sample
        self._lock = threading.Condition()
        self._receiving = threading.Lock()  # held while datagrams are read and taken in
        address = resolve_ipv4(bind, port, "listen address", min_port=0)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(
                socket.SOL_SOCKET,
                socket.SO_RCVBUF,
                max(receive_buffer_bytes, MIN_RECEIVE_BUFFER_BYTES),
            )
            sock.bind(address)
        except OSError as exc:
            sock.close()
            raise NaoImitationError(
                f"cannot listen on UDP {bind}:{port}: {exc.strerror or exc}"
            ) from None
        sock.setblocking(False)
        self._sock = sock
        self.address: tuple[str, int] = sock.getsockname()
        self.receive_buffer_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._wake_r, self._wake_w = socket.socketpair()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mvn-listener", daemon=True)
        self._thread.start()

    @staticmethod
    def _parse_sender(sender) -> list[tuple[str, int | None]] | None:
        """The accepted (ip, port or None) pairs; None accepts any sender."""
        if sender is None:
            return None
        if isinstance(sender, tuple) and len(sender) == 2 and isinstance(sender[1], int):
            entries = [sender]
        elif isinstance(sender, str):
            entries = [sender]
        else:
            entries = list(sender)
            if not entries:
                raise NaoImitationError("sender: an empty list of allowed senders")
        accepted = []
        for entry in entries:
            if isinstance(entry, tuple):
                host, port = entry
            else:
                host, port = split_host_port(entry, "sender", port_required=False)
            ip, _ = resolve_ipv4(host, 1 if port is None else port, "sender")
            accepted.append((ip, port))
        return accepted

    def _accepts(self, source: tuple[str, int]) -> bool:
        return self._sender is None or any(
            source[0] == ip and (port is None or source[1] == port) for ip, port in self._sender
        )

    @property
    def port(self) -> int:
        """The bound UDP port (useful with ``port=0``)."""
        return self.address[1]

    # ------------------------------------------------------------------ thread
    def _run(self) -> None:
        sock, wake = self._sock, self._wake_r
        while True:
            try:
                ready, _, _ = select.select([sock, wake], [], [])
            except (OSError, ValueError):
                return  # closed under us
            if wake in ready:
                return
            self._drain()

    def receive_until(self, done: Callable[[], bool], until_s: float) -> None:
        """Take in the datagrams in the calling thread until ``done()`` is true or the
        monotonic clock reaches ``until_s``: a consumer waiting for the next pose has it as soon
        as its own thread runs, with no hand-over from the background thread, which takes in
        none meanwhile (so the datagrams keep their order). ``done`` is called first. Returns
        by ``until_s`` even while the background thread is taking in a burst."""
        sock = self._sock
        left = until_s - time.monotonic()
        if left <= 0.0 or not self._receiving.acquire(timeout=left):
            return
        try:
            while not done():
                left = until_s - time.monotonic()
                if left <= 0.0 or self._closed:
                    return
                try:
                    ready, _, _ = select.select([sock], [], [], left)
                except (OSError, ValueError):
                    return  # closed under us
                if ready:
                    self._take_in()
        finally:
            self._receiving.release()

    def _drain(self) -> None:
        with self._receiving:
            self._take_in()

    def _take_in(self) -> None:
        """Every datagram waiting on the socket, in order (the caller holds ``_receiving``)."""
        sock = self._sock
        while True:
            try:
                data, source = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ICMP errors surfacing on some platforms
                if self._closed:
                    break
                with self._lock:
                    self._assembler.stats.last_error = f"socket error: {exc}"
                break
            self._handle(data, source)

    def _handle(self, data: bytes, source: tuple[str, int]) -> None:
        sample = None
        with self._lock:
            assembler = self._assembler
            if not self._accepts(source):
                assembler.stats.datagrams += 1
                assembler.stats.bytes += len(data)
                assembler.stats.rejected_sender += 1
                return
            try:
                sample = assembler.feed(data)
            except Exception as exc:  # a bug must not stop the live stream; it is counted
                assembler.stats.rejected_malformed += 1
                assembler.stats.last_error = f"internal error on a datagram: {exc!r}"
            if sample is not None:
                self._lock.notify_all()
        if sample is not None and self._on_sample is not None:
            try:
                self._on_sample(sample)
            except Exception as exc:
                with self._lock:
                    assembler.stats.last_error = f"on_sample callback failed: {exc!r}"

    # ------------------------------------------------------------------ consumer side
    def latest(self, now_s: float | None = None) -> HumanFrame | None:
        """The newest complete pose (HumanSource protocol; ``now_s`` is unused for a live
        stream: the newest frame is always the one to show)."""
        with self._lock:
            sample = self._assembler.latest
        return None if sample is None else sample.frame

    def latest_sample(self) -> StreamSample | None:
        """The newest frame with the sample counters of its parts."""
        with self._lock:
            return self._assembler.latest

    def wait_for_sample(
        self, after_sample: int | None = None, timeout_s: float = 1.0, *, complete: bool = False
    ) -> StreamSample | None:
        """Block until a pose newer than ``after_sample`` (or of a restarted stream) is available,
        and if ``complete`` until its own joint angles and CoM have arrived too.

        Returns the newest such :class:`StreamSample`, or None after ``timeout_s`` seconds.
        """
        with self._lock:
            stream = self._assembler._stream

            def ready() -> bool:
                s = self._assembler.latest
                if s is None or (complete and not s.complete):
                    return False
                return (
                    after_sample is None
                    or s.stream != stream
                    or serial_diff(s.frame.sample, after_sample) > 0
                )

            if not self._lock.wait_for(ready, timeout=timeout_s):
                return None
            return self._assembler.latest

    def wait_for_frame(
        self, after_sample: int | None = None, timeout_s: float = 1.0
    ) -> HumanFrame | None:
        """Like :meth:`wait_for_sample`, returning just the frame."""
        sample = self.wait_for_sample(after_sample, timeout_s)
        return None if sample is None else sample.frame

    def stats(self) -> ListenerStats:
        """A snapshot of the counters."""
        with self._lock:
            return dataclasses.replace(self._assembler.stats)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Stop the thread and close the socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        self._thread.join()
        for s in (self._sock, self._wake_r, self._wake_w):
            s.close()

    def __enter__(self) -> MvnListener:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
