"""The real-time pipeline end to end on loopback, against the bare setAngles round trip.

Run from the project root::

    python benchmarks/bench_realtime.py [--seconds 60] [--rate 50] [--stream-rate 240]
        [--take TAKE.mvnx] [--no-wait] [--tick-margin-ms MS]

Processes: ``nao-imitate stream TAKE --loop --hold 2.5 [--rate HZ]`` plays MVN Analyze (UDP; at
the take's rate, 60 Hz as Awinda, or resampled, 240 Hz as an MVN Link suit), this process runs
the real-time loop (listener -> controller -> NaoqiTransport), ``nao-imitate standin`` is the
robot (libqi, MuJoCo). ``--no-wait``: the ticks take the newest pose at once instead of waiting
for the next one; ``--tick-margin-ms``: the margin a waiting tick's work keeps before the next
tick (``LoopConfig.tick_margin_s``). Printed: tick time (compute per tick, without its waits),
when the tick's work ended and when its command was handed over, after its due time; latency
(command handed to the transport minus the arrival of the datagram whose pose it used) and its
parts: before the tick was ready for the pose (the pose waiting for a tick and its sensor read),
from the pose to the loop taking it, and the controller (its thread's CPU time and time
preempted); median, p99 and max, and the deadline misses; beside them the blocking
``setAngles`` round trip of 24 joints to the same stand-in, measured in the same run
(``bench_naoqi.measure``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from bench_naoqi import measure  # noqa: E402

from nao_imitation_env.control.controller import Controller, ControllerConfig  # noqa: E402
from nao_imitation_env.realtime.live_source import LiveSource  # noqa: E402
from nao_imitation_env.realtime.loop import LoopConfig, RealtimeLoop  # noqa: E402
from nao_imitation_env.robot.model import NaoModel  # noqa: E402
from nao_imitation_env.standin.process import StandinProcess  # noqa: E402
from nao_imitation_env.transport.naoqi import NaoqiTransport  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=50.0, choices=(50.0, 100.0))
    parser.add_argument(
        "--take", default=str(ROOT / "mocap" / "demo" / "both_arms_raise.mvnx"), help="MVNX take"
    )
    parser.add_argument("--samples", type=int, default=1000, help="baseline round trips")
    parser.add_argument("--stream-rate", type=float, default=None, help="stream --rate HZ")
    parser.add_argument("--no-wait", action="store_true", help="take the newest pose at once")
    parser.add_argument(
        "--tick-margin-ms", type=float, default=None, help="LoopConfig.tick_margin_s, in ms"
    )
    args = parser.parse_args()

    robot = StandinProcess().start()
    source = LiveSource("127.0.0.1", 0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    stream = None
    try:
        baseline = measure(robot.url, args.samples)["set_angles_24"] * 1e3
        nao = NaoModel.load()
        transport = NaoqiTransport(robot.url, control_rate_hz=args.rate)
        transport.connect()
        rate = [] if args.stream_rate is None else ["--rate", f"{args.stream_rate:g}"]
        stream = subprocess.Popen(
            [sys.executable, "-m", "nao_imitation_env.cli", "stream", args.take, "--loop",
             "--hold", "2.5", *rate, "--to", f"127.0.0.1:{source.address[1]}"],
            env=env, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        controller = ThreadTimedController(nao, ControllerConfig(control_rate_hz=args.rate))
        margin = {} if args.tick_margin_ms is None else {"tick_margin_s": args.tick_margin_ms / 1e3}
        config = LoopConfig(duration_s=args.seconds, wait_for_pose=not args.no_wait, **margin)
        counted = []  # the ticks that counted a latency

        def keep(loop: RealtimeLoop) -> None:
            if loop.last.latency_s is not None:
                counted.append(loop.last)

        loop = RealtimeLoop(transport, controller, source, config, on_tick=keep)
        started = time.monotonic()
        r = loop.run()
        stream_period = source.period_s()
    finally:
        if stream is not None:
            stream.terminate()
            stream.wait()
        source.close()
        robot.stop()

    def row(name, median, p99, maximum) -> str:
        return f"{name:<44} median {median:6.3f} ms  p99 {p99:6.3f} ms  max {maximum:7.3f} ms"

    stats = loop.stats
    print(
        f"real-time loop at {args.rate:g} Hz for {time.monotonic() - started:.1f} s "
        f"({r['ticks']} ticks, take {Path(args.take).name} looped, stand-in NAO on loopback), "
        f"stream at {1.0 / stream_period:.1f} Hz, "
        + ("ticks take the newest pose at once" if args.no_wait else "ticks wait for the next pose")
    )
    print(f"deadline misses {r['deadline_misses']}, stop {r['stop_reason']}, fell {r['fell']}")
    tick = np.array(stats.tick_s) * 1e3
    end = np.array(stats.tick_end_s) * 1e3
    latency = np.array(stats.latency_s) * 1e3
    parts = np.array([latency_parts(rec, loop.start_s) for rec in counted]) * 1e3
    for name, v in (
        ("tick (read, controller, send, bookkeeping)", tick),
        ("tick's work ended after its due time", end),
        ("latency (datagram arrival -> command)", latency),
        ("  pose before the tick was ready for it", parts[:, 0]),
        ("  pose ready -> loop has it", parts[:, 1]),
        ("  controller (loop has it -> command)", parts[:, 2]),
        ("    of it on the CPU (the thread's time)", np.array(controller.cpu_s) * 1e3),
        (
            "    of it waiting for a CPU (run queue)",
            np.array(controller.run_queue_s or [np.nan]) * 1e3,
        ),
        ("robot state read -> pose taken", parts[:, 3]),
        ("baseline: setAngles 24 joints, blocking", baseline),
    ):
        print(row(name, np.median(v), np.percentile(v, 99), v.max()))
    handover = np.array([handover_after_due_s(rec) for rec in counted]) * 1e3
    print(
        f"command handed over after its tick's due time: median {np.median(handover):6.3f} ms, "
        f"earliest {handover.min():6.3f} ms, 1st percentile {np.percentile(handover, 1):6.3f} ms"
    )
    fresh = np.mean(parts[:, 0] == 0.0)
    print(
        f"poses used {len(counted)} of {r['ticks']} ticks; {100 * fresh:.1f} % of them arrived "
        f"after their tick had read the robot state (taken fresh)"
    )
    for name, value in r["stage_ms_median"].items():
        print(f"  stage {name:<30} {value:6.3f} ms")
    print(
        f"latency p99 / setAngles median: x{np.percentile(latency, 99) / np.median(baseline):.1f}"
    )


class ThreadTimedController(Controller):
    """A :class:`Controller` that keeps, per step (s), the thread's CPU time and, where Linux
    tells it (``/proc/thread-self/schedstat``), the time the thread was runnable but waiting
    for a CPU (preempted); the rest of the step's wall time it was blocked (the GIL, I/O)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.cpu_s: list[float] = []
        self.run_queue_s: list[float] = []

    def step(self, *args, **kwargs):
        q0, t0 = run_queue_s(), time.thread_time()
        command = super().step(*args, **kwargs)
        self.cpu_s.append(time.thread_time() - t0)
        if q0 is not None:
            self.run_queue_s.append(run_queue_s() - q0)
        return command


def run_queue_s() -> float | None:
    """Seconds this thread has waited on a run queue so far (None where not known)."""
    try:
        with open("/proc/thread-self/schedstat") as f:
            return int(f.read().split()[1]) * 1e-9
    except OSError:
        return None


def latency_parts(record, start_s: float) -> tuple[float, float, float, float]:
    """A counted latency split, s: (the pose before the tick was ready for it, from then to the
    loop having it, the controller), and the age of the robot state when the pose was taken."""
    st = record.stages_s
    arrival = record.pose.arrival_s
    read_end = start_s + record.time_s + st["state"]
    ready = read_end + st["prepare"]
    taken = ready + st["pose_wait"]
    return max(0.0, ready - arrival), taken - max(ready, arrival), st["control"], taken - read_end


def handover_after_due_s(record) -> float:
    """When the tick handed its command to the transport, after its due time, s (negative:
    before it, a tick that read ahead of a pose due early in its window)."""
    st = record.stages_s
    return record.lateness_s + st["state"] + st["prepare"] + st["pose_wait"] + st["control"]


if __name__ == "__main__":
    main()
