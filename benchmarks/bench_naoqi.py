"""Round trips to a NAO over libqi: the bare NAOqi calls and NaoqiTransport's tick.

Run from the project root::

    python benchmarks/bench_naoqi.py [--url tcp://HOST:9559] [--samples N]

Without ``--url`` it starts the stand-in NAO (``nao-imitate standin``) in its own process on a
free loopback port. Measured, each ``--samples`` times:

- ``setAngles`` of the 24 joints, blocking (the call's round trip: the baseline of the real-time
  benchmark);
- ``ALMemory.getListData`` of the keys NaoqiTransport reads per tick;
- a NaoqiTransport tick: ``read_state`` (one getListData, conversion to RobotState) and ``send``
  (one non-blocking setAngles), paced at 50 Hz as the real-time loop runs it (``--ticks``).

Prints median, p99 and max in ms, each median also as a ratio of the setAngles baseline.
:func:`measure` is importable (``bench_realtime.py`` reuses it
for its baseline). The commanded pose is the robot's own, so nothing moves.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_imitation_env.control.state import JointCommand  # noqa: E402
from nao_imitation_env.robot.constants import JOINT_NAMES  # noqa: E402
from nao_imitation_env.robot.libqi import import_qi  # noqa: E402
from nao_imitation_env.standin.process import StandinProcess  # noqa: E402
from nao_imitation_env.transport.naoqi import NaoqiTransport  # noqa: E402


def _timed(call, samples: int) -> np.ndarray:
    out = np.empty(samples)
    for i in range(samples):
        t0 = time.perf_counter()
        call()
        out[i] = time.perf_counter() - t0
    return out


def measure(url: str, samples: int = 1000, ticks: int = 500) -> dict[str, np.ndarray]:
    """Seconds per call: ``set_angles_24`` (blocking) and ``get_list_data`` (the transport's
    keys), ``samples`` values each; ``transport_tick`` (read_state + send at 50 Hz), ``ticks``."""
    qi = import_qi("bench_naoqi")
    transport = NaoqiTransport(url, stiffness_ramp_s=0.1)
    transport.connect()
    session = qi.Session()
    session.connect(url)
    try:
        motion, memory = session.service("ALMotion"), session.service("ALMemory")
        names = list(JOINT_NAMES)
        q = motion.getAngles(names, False)
        keys = list(transport.memory_keys)
        results = {
            "set_angles_24": _timed(lambda: motion.setAngles(names, q, 0.1), samples),
            "get_list_data": _timed(lambda: memory.getListData(keys), samples),
        }
        q_cmd = np.asarray(transport.read_state().q_rad)

        period_s = transport.control_period_s
        ticks_s = np.empty(ticks)
        next_s = time.perf_counter()
        for i in range(ticks):
            next_s += period_s
            t0 = time.perf_counter()
            state = transport.read_state()
            transport.send(JointCommand(state.time_s, q_cmd))
            ticks_s[i] = time.perf_counter() - t0
            time.sleep(max(0.0, next_s - time.perf_counter()))
        results["transport_tick"] = ticks_s
    finally:
        transport.close()
        session.close()
    return results


def summary(name: str, t: np.ndarray, baseline: np.ndarray | None = None) -> str:
    ms = t * 1e3
    text = (
        f"{name:<38} median {np.median(ms):6.3f} ms  p99 {np.percentile(ms, 99):6.3f} ms  "
        f"max {ms.max():6.3f} ms"
    )
    if baseline is not None:
        text += f"  x{np.median(t) / np.median(baseline):.2f} setAngles"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", help="a NAO or stand-in (default: start a stand-in)")
    parser.add_argument("--samples", type=int, default=2000, help="calls per round trip")
    parser.add_argument("--ticks", type=int, default=500, help="transport ticks at 50 Hz")
    args = parser.parse_args()
    standin = None if args.url else StandinProcess().start()
    url = args.url or standin.url
    try:
        results = measure(url, args.samples, args.ticks)
    finally:
        if standin is not None:
            standin.stop()
    where = url if args.url else f"stand-in NAO at {url} (separate process)"
    print(f"NAOqi round trips to {where}: {args.samples} calls, {args.ticks} ticks")
    labels = {
        "set_angles_24": "setAngles 24 joints (blocking)",
        "get_list_data": "getListData (the transport's keys)",
        "transport_tick": "NaoqiTransport read_state + send, 50 Hz",
    }
    base = results["set_angles_24"]
    for key, label in labels.items():
        print(summary(label, results[key], None if key == "set_angles_24" else base))


if __name__ == "__main__":
    main()
