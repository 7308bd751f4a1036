"""Time of the retargeter per frame on real takes, whole and by stage.

Run from the project root::

    python benchmarks/bench_retarget.py [TAKE ...] [--repeats N] [--every K]

Each take (default: the bundled ``kick`` and ``single_leg_stance_left`` and, when present, the
shared ``bending_down`` and ``left_arm_up``) is retargeted from its first frame, every ``K``-th
frame (default 2, about the controller's 50 Hz on a 120 Hz take), ``--repeats`` times with a new
:class:`~nao_imitation_env.retarget.Retargeter`. Printed: median and p99 of one
:meth:`Retargeter.step` (wall clock), the CPU time per frame over all frames (steadier on a
loaded machine), and the same for two of its stages on the same frames, the body points
(:func:`human_keypoints`) and the joint mapping (:func:`map_joints`).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.retarget import Retargeter, human_keypoints, map_joints

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "mocap" / "demo"
SHARED = Path(os.environ.get("NAO_IMITATION_TAKES", ROOT.parent / "shared" / "mocap"))
DEFAULT_TAKES = [DEMO / "kick.mvnx", DEMO / "single_leg_stance_left.mvnx"] + [
    p for p in (SHARED / "bending_down.mvnx", SHARED / "left_arm_up.mvnx") if p.is_file()
]


def timed(fn, items) -> tuple[list[float], float]:
    """Wall time of each call of ``fn(item)`` and the CPU time of them all, s."""
    wall = []
    cpu0 = time.process_time()
    for item in items:
        t0 = time.perf_counter()
        fn(item)
        wall.append(time.perf_counter() - t0)
    return wall, time.process_time() - cpu0


def report(label: str, wall: list[float], cpu_s: float) -> None:
    us = np.asarray(wall) * 1e6
    print(
        f"  {label:34s} median {np.median(us):7.1f} us   p99 {np.percentile(us, 99):7.1f} us"
        f"   CPU {cpu_s / len(wall) * 1e6:7.1f} us/frame"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("takes", nargs="*", type=Path, default=DEFAULT_TAKES)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--every", type=int, default=2)
    args = parser.parse_args()
    runs = []
    for path in args.takes:
        take = read_mvnx(path)
        runs.append((take, [take.frame(i) for i in range(0, take.num_frames, args.every)]))
    wall: dict[str, list[float]] = {"step": [], "keypoints": [], "joints": []}
    cpu = dict.fromkeys(wall, 0.0)
    for _ in range(args.repeats):
        for take, frames in runs:
            retargeter = Retargeter.for_take(take)
            calib = retargeter.calibration
            points = [human_keypoints(f, calib) for f in frames]
            for name, fn, items in (
                ("step", retargeter.step, frames),
                ("keypoints", lambda f, c=calib: human_keypoints(f, c), frames),
                ("joints", lambda kp, c=calib: map_joints(kp, c), points),
            ):
                times, cpu_s = timed(fn, items)
                wall[name] += times
                cpu[name] += cpu_s
    names = ", ".join(p.stem for p in args.takes)
    print(f"{names}: {len(wall['step'])} frames ({args.repeats} repeats)")
    report("Retargeter.step (whole)", wall["step"], cpu["step"])
    report("human_keypoints (stage)", wall["keypoints"], cpu["keypoints"])
    report("map_joints (stage)", wall["joints"], cpu["joints"])


if __name__ == "__main__":
    main()
