"""``nao-imitate listen``: receive the MVN network stream and print what arrives.

With ``--json``: one line per pose sample, a JSON object with ``sample``, ``time_ms``,
``positions`` (23 x 3, m), ``orientations`` (23 x 4, w x y z), and the newest ``joint_angles``
(22 x 3, rad, ZXY) and ``com`` (3, m) received so far (null before any). A sample's line is
written as soon as its own joint angles and CoM have arrived, or when the next pose arrives
(whichever is first), so it carries the freshest parts. Without ``--json``: a status line per
second (rate, loss, rejects) on stdout.

Exit status: 0 after ``--frames`` samples (or at ``--timeout`` if some arrived and no count was
asked for); 1 with a message if the timeout passes with no sample, or with fewer than asked.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

HELP = "receive the MVN UDP stream (MXTP) and print poses (--json) or a live summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bind", default="127.0.0.1", metavar="ADDR", help="address to listen on (127.0.0.1)"
    )
    parser.add_argument(
        "--port", type=int, default=9763, help="UDP port (default 9763; 0 picks a free one)"
    )
    parser.add_argument("--frames", type=int, metavar="N", help="stop after N pose samples")
    parser.add_argument("--timeout", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--json", action="store_true", help="one JSON line per pose sample")
    parser.add_argument("--character", type=int, default=0, help="character id to follow (0)")
    parser.add_argument(
        "--sender", metavar="HOST[:PORT]", help="accept datagrams only from this sender"
    )
    parser.add_argument(
        "--unit", choices=("m", "cm"), default="m", help="position unit on the wire (default m)"
    )


def _float32_list(values) -> list:
    """Nested lists of the values at float32 precision (what the wire carries), written with the
    shortest decimals that give back the same float32."""
    import numpy as np

    flat = [float(str(v)) for v in np.asarray(values, dtype=np.float32).reshape(-1)]
    width = values.shape[-1]
    if values.ndim == 1:
        return flat
    return [flat[i : i + width] for i in range(0, len(flat), width)]


def _json_line(sample) -> str:
    frame = sample.frame
    joints, com = frame.joint_angles_rad, frame.com_world_m
    return json.dumps(
        {
            "sample": frame.sample,
            "time_ms": int(round(frame.time_s * 1000.0)),
            "positions": _float32_list(frame.positions_world_m),
            "orientations": _float32_list(frame.orientations_wxyz),
            "joint_angles": None if joints is None else _float32_list(joints),
            "com": None if com is None else _float32_list(com),
        },
        separators=(",", ":"),
    )


class _PoseLines:
    """Counts pose samples; with ``out`` writes each once, when complete or superseded."""

    def __init__(self, limit: int | None, out=None):
        self.limit = limit
        self.out = out
        self.count = 0
        self.done = threading.Event()
        self._pending = None
        self._lock = threading.Lock()

    def on_sample(self, sample) -> None:
        with self._lock:
            pending = self._pending
            if pending is not None and (
                sample.frame.sample != pending.frame.sample or sample.stream != pending.stream
            ):
                self._emit(pending)
            self._pending = sample
            if sample.complete:
                self._emit(sample)

    def flush(self) -> None:
        with self._lock:
            if self._pending is not None:
                self._emit(self._pending)

    def _emit(self, sample) -> None:
        self._pending = None
        if self.done.is_set():
            return
        self.count += 1
        if self.out is not None:
            self.out.write(_json_line(sample) + "\n")
            self.out.flush()
        if self.limit is not None and self.count >= self.limit:
            self.done.set()


def _summary(stats, frames: int, elapsed_s: float, rate_hz: float, prefix: str = "") -> str:
    return (
        f"{prefix}{elapsed_s:6.1f} s  frames {frames}  {rate_hz:5.1f} Hz  lost {stats.lost}  "
        f"duplicate {stats.duplicates}  stale {stats.stale}  rejected {stats.rejected}  "
        f"restarts {stats.restarts}"
    )


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.human.listener import MvnListener

    if args.frames is not None and args.frames < 1:
        raise NaoImitationError(f"--frames {args.frames}: must be at least 1")
    if args.timeout is not None and not args.timeout > 0:
        raise NaoImitationError(f"--timeout {args.timeout}: must be positive")
    lines = _PoseLines(args.frames, sys.stdout if args.json else None)
    listener = MvnListener(
        args.bind,
        args.port,
        character_id=args.character,
        sender=args.sender,
        position_unit=args.unit,
        on_sample=lines.on_sample,
    )
    host, port = listener.address
    start = time.monotonic()
    deadline = None if args.timeout is None else start + args.timeout
    with listener:
        print(f"listening on {host}:{port}", file=sys.stderr, flush=True)
        last_report, last_count = start, 0
        while not lines.done.is_set():
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            wait = 1.0 if deadline is None else min(1.0, deadline - now)
            if lines.done.wait(wait) or args.json:
                continue
            now = time.monotonic()
            count = lines.count + (lines._pending is not None)
            rate = (count - last_count) / max(now - last_report, 1e-9)
            print(_summary(listener.stats(), count, now - start, rate), flush=True)
            last_report, last_count = now, count
    lines.flush()
    stats = listener.stats()
    elapsed = time.monotonic() - start
    if not args.json:
        rate = lines.count / max(elapsed, 1e-9)
        print(_summary(stats, lines.count, elapsed, rate, prefix="total "), flush=True)
    where = f"{host}:{port}"
    if lines.count == 0:
        detail = f"{stats.datagrams} datagrams arrived, {stats.rejected} rejected"
        if stats.last_error:
            detail += f"; last problem: {stats.last_error}"
        raise NaoImitationError(
            f"no MVN pose sample received on UDP {where} within {args.timeout:g} s ({detail})"
        )
    if args.frames is not None and lines.count < args.frames:
        raise NaoImitationError(
            f"received only {lines.count} of {args.frames} pose samples on UDP {where} "
            f"within {args.timeout:g} s"
        )
    return 0
