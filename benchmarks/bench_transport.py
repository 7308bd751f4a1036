"""Speed of the simulated robot: MujocoTransport control ticks against bare MuJoCo stepping.

Run from the project root::

    python benchmarks/bench_transport.py [--samples N] [--rate HZ]

One control tick is ``send`` + ``wait_next_tick`` (``substeps`` mj_step calls) + ``read_state``;
with ``--truth`` the ground-truth read for metrics is timed as well. The baseline, measured in
the same run on the same model and pose, is the physics alone: ``mj_step(m, d, nstep=substeps)``
with ``ctrl`` written directly. The ratio is the transport's overhead (sensor copies, the extra
``mj_forward`` that makes readings agree with the state, building the RobotState). Prints the
median and 99th percentile per tick, ticks per second and the real-time factor.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.transport.mujoco_sim import MujocoTransport


def time_ticks(tick, samples: int, batch: int) -> np.ndarray:
    """Seconds per tick, one value per batch of ``batch`` ticks."""
    out = np.empty(samples)
    for i in range(samples):
        t0 = time.perf_counter()
        for _ in range(batch):
            tick()
        out[i] = (time.perf_counter() - t0) / batch
    return out


def line(name: str, t: np.ndarray, period_s: float, base: np.ndarray | None = None) -> str:
    med, p99 = float(np.median(t)), float(np.percentile(t, 99))
    text = (
        f"{name:<46} median {med * 1e3:7.3f} ms  p99 {p99 * 1e3:7.3f} ms  "
        f"{1 / med:8,.0f} ticks/s  RTF {period_s / med:6.1f}"
    )
    if base is not None:
        text += f"  x{med / float(np.median(base)):.2f} bare mj_step"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200, help="batches per measurement")
    parser.add_argument("--batch", type=int, default=10, help="ticks per batch")
    parser.add_argument("--rate", type=float, default=50.0, help="control rate, Hz")
    args = parser.parse_args()

    nao = NaoModel.load()
    sim = MujocoTransport(nao, control_rate_hz=args.rate)
    stand = nao.stand_joints_rad()
    command = JointCommand(0.0, stand)
    for _ in range(50):  # settle into steady contact
        sim.send(command)
        sim.wait_next_tick()

    # Bare physics on an identical copy of the settled state.
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = sim.data.qpos, sim.data.qvel, sim.data.ctrl
    mujoco.mj_forward(m, d)
    ctrl = nao.ctrl_from_joints(stand)
    n = sim.substeps

    def bare() -> None:
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, nstep=n)

    def tick() -> None:
        sim.send(command)
        sim.wait_next_tick()
        sim.read_state()

    def tick_truth() -> None:
        tick()
        sim.ground_truth()

    base = time_ticks(bare, args.samples, args.batch)
    t = time_ticks(tick, args.samples, args.batch)
    t_truth = time_ticks(tick_truth, args.samples, args.batch)
    assert sim.ground_truth().torso_height_m > 0.3, "NAO fell during the benchmark"
    period = sim.control_period_s
    print(f"control period {period * 1e3:g} ms = {n} physics steps of {m.opt.timestep * 1e3:g} ms")
    print(line(f"bare mj_step x{n} (baseline)", base, period))
    print(line("MujocoTransport tick (send, wait, read_state)", t, period, base))
    print(line("  + ground_truth() (metrics)", t_truth, period, base))


if __name__ == "__main__":
    main()
