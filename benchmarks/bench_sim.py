"""Speed of the NAO model: MuJoCo stepping while standing, pinocchio kinematics + Jacobians.

Run from the project root::

    python benchmarks/bench_sim.py [--samples N]

Prints, per measurement, the median and 99th percentile of the time per call and the ratio to a
baseline measured in the same run on the same machine:

- ``mj_step`` of NAO standing in ``stand`` (a 10 ms control period is 5 steps of 2 ms, a 20 ms
  one 10), its steps per second and real-time factor; baseline: ``mj_step`` of a single free
  box resting on a plane (the fixed cost of a MuJoCo step).
- pinocchio forward kinematics + frame placements + the four effector Jacobians (both hands,
  both soles, LOCAL_WORLD_ALIGNED) at random configurations; baseline: forward kinematics alone.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
import pinocchio as pin

from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as c

BOX_ON_PLANE = """
<mujoco>
  <option timestep="0.002" integrator="implicitfast"/>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body pos="0 0 0.05"><freejoint/><geom type="box" size="0.05 0.05 0.05" mass="1"/></body>
  </worldbody>
</mujoco>
"""


def time_calls(fn, samples: int, batch: int) -> np.ndarray:
    """Seconds per call of ``fn()``, one value per batch of ``batch`` calls."""
    out = np.empty(samples)
    for i in range(samples):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        out[i] = (time.perf_counter() - t0) / batch
    return out


def report(name: str, t: np.ndarray, base: np.ndarray | None = None, base_name: str = "") -> None:
    med, p99 = np.median(t), np.percentile(t, 99)
    line = f"{name:<44} median {med * 1e6:8.2f} us   p99 {p99 * 1e6:8.2f} us"
    if base is not None:
        line += f"   x{med / np.median(base):5.1f} {base_name}"
    print(line)


def bench_mujoco(nao: NaoModel, samples: int) -> None:
    m = nao.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(c.STAND_KEYFRAME).id)
    d.ctrl[:] = nao.ctrl_from_joints(nao.stand_joints_rad())
    for _ in range(500):  # settle into steady contact first
        mujoco.mj_step(m, d)
    box = mujoco.MjModel.from_xml_string(BOX_ON_PLANE)
    bd = mujoco.MjData(box)
    for _ in range(500):
        mujoco.mj_step(box, bd)
    base = time_calls(lambda: mujoco.mj_step(box, bd), samples, 20)
    t = time_calls(lambda: mujoco.mj_step(m, d), samples, 20)
    assert d.xpos[nao.mj_body_id("torso")][2] > 0.3, "NAO fell during the benchmark"
    report("mj_step, box on a plane (baseline)", base)
    report(f"mj_step, NAO standing ({d.ncon} contacts)", t, base, "box")
    dt = m.opt.timestep
    print(
        f"  NAO: {1 / np.median(t):,.0f} steps/s, real-time factor {dt / np.median(t):.0f} "
        f"(p99 {dt / np.percentile(t, 99):.0f}) at timestep {dt * 1e3:g} ms; "
        f"a 20 ms control period = {round(0.02 / dt)} steps = "
        f"{np.median(t) * round(0.02 / dt) * 1e3:.2f} ms"
    )


def bench_pinocchio(nao: NaoModel, samples: int) -> None:
    pm = nao.pin_model
    pd = pm.createData()
    rng = np.random.default_rng(0)
    configs = []
    for _ in range(64):
        qpos = nao.stand_qpos()
        qpos[nao.mj_qpos_idx] = rng.uniform(c.Q_MIN_RAD, c.Q_MAX_RAD)
        configs.append(nao.q_from_qpos(qpos))
    frames = [nao.pin_frame_id(s) for s in (*c.HAND_SITES.values(), *c.SOLE_SITES.values())]
    jacobians = [np.zeros((6, pm.nv)) for _ in frames]
    state = {"i": 0}

    def next_q() -> np.ndarray:
        state["i"] = (state["i"] + 1) % len(configs)
        return configs[state["i"]]

    def fk_only() -> None:
        pin.forwardKinematics(pm, pd, next_q())

    def fk_and_jacobians() -> None:
        pin.computeJointJacobians(pm, pd, next_q())  # includes forward kinematics
        pin.updateFramePlacements(pm, pd)
        for frame, jac in zip(frames, jacobians, strict=True):
            jac[:] = pin.getFrameJacobian(pm, pd, frame, pin.LOCAL_WORLD_ALIGNED)

    base = time_calls(fk_only, samples, 50)
    t = time_calls(fk_and_jacobians, samples, 50)
    report("pinocchio forwardKinematics (baseline)", base)
    report("pinocchio FK + frames + 4 Jacobians", t, base, "FK")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000, help="timed batches per measurement")
    args = parser.parse_args(argv)
    nao = NaoModel.load()
    print(f"mujoco {mujoco.__version__}, pinocchio {pin.__version__}; {args.samples} batches each")
    bench_mujoco(nao, args.samples)
    bench_pinocchio(nao, args.samples)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
