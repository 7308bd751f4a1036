"""Running a :class:`~.loop.RealtimeLoop` as a command does: signals, status, record, summary.

SIGINT and SIGTERM request the loop's safe stop (a second one stops at once); status lines go
to stderr; the record is returned for the caller to print (one JSON object, or text).
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
from collections.abc import Callable, Iterator
from typing import Any

from nao_imitation_env.control.weight_shift import LiftPreview
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human.addresses import resolve_ipv4
from nao_imitation_env.human.source import MAX_SPEED, MIN_SPEED
from nao_imitation_env.realtime.live_source import LiveSource, TakeReplay
from nao_imitation_env.realtime.loop import FAULTS, LoopConfig, RealtimeLoop
from nao_imitation_env.realtime.recording import SessionRecorder
from nao_imitation_env.realtime.residual import LivePolicy
from nao_imitation_env.robot.model import NaoModel


def parse_listen_address(text: str, what: str) -> tuple[str, int]:
    """``"[ADDR:]PORT"`` or ``"udp://[ADDR]:PORT"`` -> (IPv4 address, port); the address
    defaults to 127.0.0.1 (loopback: only this machine may drive the robot)."""
    body = text[len("udp://") :] if text.startswith("udp://") else text
    host, sep, port_text = body.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise NaoImitationError(
            f"{what} {text!r}: expected [ADDR:]PORT, e.g. 9763 or 0.0.0.0:9763"
        ) from None
    return resolve_ipv4(host, port, what, min_port=0)


@contextlib.contextmanager
def stop_on_signals(loop: RealtimeLoop) -> Iterator[None]:
    """SIGINT / SIGTERM call ``loop.request_stop("interrupted")`` while inside."""

    def handler(signum, frame) -> None:
        loop.request_stop("interrupted")

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def run_session(loop: RealtimeLoop) -> dict[str, Any]:
    """Run ``loop`` with the stop signals installed; the session record."""
    with stop_on_signals(loop):
        return loop.run()


def exit_status(record: dict[str, Any]) -> int:
    """0 for a clean stop; 1 for a fall, a disconnect, a robot fault or a lost stream."""
    return 1 if record["stop_reason"] in FAULTS + ("stream_lost",) else 0


def stop_message(record: dict[str, Any]) -> str | None:
    """One line saying why a session did not stop cleanly, or None."""
    reason = record["stop_reason"]
    detail = f": {record['error']}" if record.get("error") else ""
    if reason == "robot_fell":
        return f"the robot fell at {record['fall_time_s']:.2f} s{detail}"
    if reason == "robot_disconnected":
        return f"the robot disconnected{detail}"
    if reason == "robot_fault":
        return f"the robot reported a fault{detail}"
    if reason == "stream_lost":
        return "the MVN stream was lost (no pose for the stream timeout); the robot stood"
    return None


def format_session(record: dict[str, Any]) -> str:
    """The session record as text for a person."""

    def ms(key: str) -> str:
        return "-" if record[key] is None else f"{record[key]:.2f} ms"

    hand = "-" if record["hand_error_mm"] is None else f"{record['hand_error_mm']:.1f} mm"
    lines = [
        f"stopped: {record['stop_reason']} after {record['duration_s']:.1f} s, "
        f"{record['ticks']} ticks at {record['control_rate_hz']:g} Hz"
        + (" (dry run: no command sent)" if record["dry_run"] else ""),
        f"  deadline misses    {record['deadline_misses']}",
        f"  tick               median {ms('tick_ms_median')}, p99 {ms('tick_ms_p99')}",
        f"  latency            median {ms('latency_ms_median')}, p99 {ms('latency_ms_p99')}",
        f"  stream stale ticks {record['stream_stale_ticks']}, datagrams rejected "
        f"{record['datagrams_rejected']}",
        f"  hand error         {hand} (measured joints)",
        f"  limit violations   {record['limit_violations']}",
        f"  fell               {record['fell']}",
        f"  policy             {record['policy']}",
    ]
    if record.get("transport_close"):
        lines.append(f"  robot              {record['transport_close']}")
    return "\n".join(lines)


def print_status(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def build_and_run(
    make_transport: Callable[[NaoModel], Any],
    *,
    listen: str | None = None,
    take_path: str | None = None,
    speed: float = 1.0,
    rate_hz: float = 50.0,
    seconds: float | None = None,
    record_dir: str | None = None,
    allow_senders: list[str] | None = None,
    as_json: bool = False,
    dry_run: bool = False,
    stream_timeout_s: float = 10.0,
    on_tick: Callable[[RealtimeLoop], None] | None = None,
    policy_path: str | None = None,
) -> dict[str, Any]:
    """Build model, controller, source (``listen`` address or ``take_path``), recorder and
    transport (``make_transport(nao)``, connected if it has ``connect``) and the residual policy
    (``policy_path``, loaded before anything else is touched), run the loop with the stop
    signals, print the record (JSON on stdout with ``as_json``, else text) and a line on stderr
    for a stop that was not clean; return the record."""
    from nao_imitation_env.control.controller import Controller, ControllerConfig

    if seconds is not None and not (math.isfinite(seconds) and seconds > 0.0):
        raise NaoImitationError(f"--seconds {seconds}: must be a positive number")
    controller_config = ControllerConfig(control_rate_hz=rate_hz)
    runner = None
    if policy_path is not None:
        from nao_imitation_env.policy.runner import load_runner

        bound_m = controller_config.balance.residual_bound_m
        runner = load_runner(policy_path, 1.0 / rate_hz, bound_m)
        print_status(f"policy {runner.name}")
    nao = NaoModel.load()
    recorder = None
    if record_dir is not None:
        recorder = SessionRecorder(record_dir, rate_hz)
    on_pose = None if recorder is None else recorder.add_pose
    source = transport = record = None
    try:
        if take_path is not None:
            from nao_imitation_env.human.mvnx import read_mvnx

            if not MIN_SPEED <= speed <= MAX_SPEED:
                raise NaoImitationError(f"--speed {speed}: must be in {MIN_SPEED}..{MAX_SPEED}")
            take = read_mvnx(take_path)
            lifts = LiftPreview.of_take(take, controller_config.retarget)
            source = TakeReplay(take, speed, period_s=1.0 / rate_hz, on_pose=on_pose, lifts=lifts)
            policy = None if runner is None else LivePolicy(runner, speed, take)
        else:
            what = "--source" if listen.startswith("udp://") else "--listen"
            host, port = parse_listen_address(listen, what)
            source = LiveSource(host, port, senders=allow_senders, on_pose=on_pose)
            policy = None if runner is None else LivePolicy(runner)
            print_status(f"listening for the MVN stream on UDP {host}:{source.address[1]}")
        transport = make_transport(nao)
        if hasattr(transport, "connect"):
            print_status(f"connecting to {getattr(transport, 'url', 'the robot')}")
            transport.connect()
        controller = Controller(nao, controller_config)
        config = LoopConfig(duration_s=seconds, dry_run=dry_run, lost_after_s=stream_timeout_s)
        loop = RealtimeLoop(
            transport,
            controller,
            source,
            config,
            recorder=recorder,
            status=print_status,
            on_tick=on_tick,
            policy=policy,
        )
        transport = None  # the loop closes it
        record = run_session(loop)
    finally:
        if source is not None:
            source.close()
        if transport is not None:
            transport.close()
        if recorder is not None:
            recorder.close(record)
    print(json.dumps(record) if as_json else format_session(record), flush=True)
    message = stop_message(record)
    if message is not None:
        print(f"error: {message}", file=sys.stderr, flush=True)
    return record
