"""Which deviations of the robot-like world make the analytic controller fall, and how large.

Run from the project root::

    python train/world_sensitivity.py [--speed 3] [--seeds 3] [--takes T1.mvnx ...]

Plays each take at ``--speed`` over ``--seeds`` seeds in the robot-like world with its default
ranges, then with one range at a time made larger (``VARIANTS``), and prints per variant the
falls and the mean hand and CoM errors. The residual policy is trained where the analytic
controller falls: this says which deviations do it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from nao_imitation_env.evaluation.episode import ClosedLoop, EpisodeConfig
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.transport.robot_world import RobotWorldRanges

HERE = Path(__file__).resolve().parent
DEFAULT_TAKES = [
    HERE.parent / "mocap" / "demo" / f"{n}.mvnx"
    for n in (
        "kick_fast",
        "knee_raise_fast",
        "kick",
        "single_leg_stance_left",
        "squat",
        "arm_swings_fast",
        "bend_forward",
    )
]
BASE = RobotWorldRanges()
VARIANTS: dict[str, RobotWorldRanges] = {
    "robot (default ranges)": BASE,
    "latency 60-80 ms": dataclasses.replace(BASE, latency_s=(0.06, 0.08)),
    "servo kp x0.3-0.5": dataclasses.replace(BASE, stiffness_scale=(0.3, 0.5)),
    "friction 0.2-0.3": dataclasses.replace(BASE, friction=(0.2, 0.3)),
    "pushes 10-15 N": dataclasses.replace(BASE, push_force_n=(10.0, 15.0)),
    "FSR dropout 20-40 %": dataclasses.replace(BASE, fsr_dropout=(0.2, 0.4)),
    "backlash 1-2 deg": dataclasses.replace(
        BASE, backlash_rad=(math.radians(1.0), math.radians(2.0))
    ),
    "IMU tilt bias 3 deg": dataclasses.replace(BASE, imu_tilt_bias_rad=math.radians(3.0)),
    "sole edge radius 8-12 mm": dataclasses.replace(BASE, sole_edge_radius_m=(0.008, 0.012)),
    "battery x0.6-0.7": dataclasses.replace(BASE, battery_scale=(0.6, 0.7)),
    "motors start 65-80 C": dataclasses.replace(BASE, motor_start_c=(65.0, 80.0)),
    "shortest sole (Webots)": dataclasses.replace(
        BASE,
        sole_front_m=(0.0935, 0.0935),
        sole_back_m=(0.0535, 0.0535),
        sole_inner_m=(0.0375, 0.0375),
        sole_outer_m=(0.0515, 0.0515),
    ),
    "all of the above at once": dataclasses.replace(
        BASE,
        latency_s=(0.06, 0.08),
        stiffness_scale=(0.3, 0.5),
        friction=(0.2, 0.3),
        push_force_n=(10.0, 15.0),
        fsr_dropout=(0.2, 0.4),
        backlash_rad=(math.radians(1.0), math.radians(2.0)),
        imu_tilt_bias_rad=math.radians(3.0),
        sole_edge_radius_m=(0.008, 0.012),
        battery_scale=(0.6, 0.7),
        motor_start_c=(65.0, 80.0),
    ),
}


def run(take, speed: float, seed: int, ranges: RobotWorldRanges, nao: NaoModel) -> dict:
    loop = ClosedLoop(take, speed, seed, nao=nao, config=EpisodeConfig(world="robot"))
    loop.sim.world_ranges = ranges  # drawn at the reset below
    try:
        loop.reset()
        while not loop.done:
            loop.tick()
        return loop.metrics.result()
    finally:
        loop.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=3.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--takes", nargs="+", type=Path, default=DEFAULT_TAKES)
    parser.add_argument("--only", nargs="+", default=None, help="variant names to run")
    args = parser.parse_args()
    nao = NaoModel.load()
    takes = [(p.stem, read_mvnx(p)) for p in args.takes]
    print(f"{len(takes)} takes at {args.speed:g}x, seeds 0..{args.seeds - 1}")
    for name, ranges in VARIANTS.items():
        if args.only and name not in args.only:
            continue
        results = [
            (stem, run(take, args.speed, seed, ranges, nao))
            for stem, take in takes
            for seed in range(args.seeds)
        ]
        falls = [stem for stem, r in results if r["fell"]]
        hand = np.mean([r["hand_error_mm"] for _, r in results if r["hand_error_mm"] is not None])
        com = np.mean([r["com_error_mm"] for _, r in results if r["com_error_mm"] is not None])
        print(
            f"{name:26s} falls {len(falls):2d}/{len(results)}  hand {hand:5.1f} mm  "
            f"CoM {com:5.1f} mm  {' '.join(sorted(falls))}",
            flush=True,
        )


if __name__ == "__main__":
    main()
