"""The real-time pipeline end to end on loopback, against the bare setAngles round trip.

Run from the project root::

    python benchmarks/bench_realtime.py [--seconds 60] [--rate 50] [--take TAKE.mvnx]

Processes: ``nao-imitate stream TAKE --loop --hold 2.5`` plays MVN Analyze (UDP), this process
runs the real-time loop (listener -> controller -> NaoqiTransport), ``nao-imitate standin``
is the robot (libqi, MuJoCo). Printed: tick time (compute per tick), latency (command handed to
the transport minus the arrival of the datagram whose pose it used; and the processing part of
it, after the tick started), median, p99 and max, and the deadline misses; beside them the
blocking ``setAngles`` round trip of 24 joints to the same stand-in, measured in the same run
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
        stream = subprocess.Popen(
            [sys.executable, "-m", "nao_imitation_env.cli", "stream", args.take, "--loop",
             "--hold", "2.5", "--to", f"127.0.0.1:{source.address[1]}"],
            env=env, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        controller = Controller(nao, ControllerConfig(control_rate_hz=args.rate))
        loop = RealtimeLoop(transport, controller, source, LoopConfig(duration_s=args.seconds))
        started = time.monotonic()
        r = loop.run()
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
        f"({r['ticks']} ticks, take {Path(args.take).name} looped, stand-in NAO on loopback)"
    )
    print(f"deadline misses {r['deadline_misses']}, stop {r['stop_reason']}, fell {r['fell']}")
    tick = np.array(stats.tick_s) * 1e3
    latency = np.array(stats.latency_s) * 1e3
    processing = np.array(stats.processing_s) * 1e3
    for name, v in (
        ("tick (read, controller, send, bookkeeping)", tick),
        ("latency (datagram arrival -> command)", latency),
        ("  of it after the tick started", processing),
        ("baseline: setAngles 24 joints, blocking", baseline),
    ):
        print(row(name, np.median(v), np.percentile(v, 99), v.max()))
    for name, value in r["stage_ms_median"].items():
        print(f"  stage {name:<30} {value:6.3f} ms")
    print(
        f"latency p99 / setAngles median: x{np.percentile(latency, 99) / np.median(baseline):.1f}"
    )


if __name__ == "__main__":
    main()
