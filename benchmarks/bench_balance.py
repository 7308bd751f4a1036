"""Balance filter step time, reactive and preview, against a baseline measured in the same run.

Every control tick the controller builds the support polygon from the feet, asks the lift-off
gate, steps the balance filter and (at the MVN rate) updates the support-phase detector. This
times each of those per call, at 50 Hz control with a moving CoM reference, and compares with
the floor any per-tick numpy work pays: ``np.clip`` of a 2-vector.

Cases: one polygon object reused across ticks; ``from_feet`` every tick with the feet still
(support feet are fixed during a phase: a cache hit, same object); ``from_feet`` every tick with
the feet moving by a micrometre (cache miss: hull, shrinks, all rebuilt); a reference that stays
inside (the clamp idle) and one that jumps far outside every half second (clamp and DCM guard
at work); reactive and preview (0.6 s window, N = 30).

Run: ``python benchmarks/bench_balance.py [--ticks N]``. Prints median and p99 (microseconds)
and the ratio of medians to the baseline.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nao_imitation_env.balance import (
    BalanceFilter,
    LiftOffGate,
    SupportPhase,
    SupportPhaseDetector,
    SupportPolygon,
    retarget_com,
)
from nao_imitation_env.balance.com_retarget import NAO_FOOT_EXTENT

DT_S = 0.02
LEFT = np.array([0.0, 0.05, 0.0])
RIGHT = np.array([0.0, -0.05, 0.0])


def percentiles(values_s: list[float]) -> tuple[float, float]:
    """(median, p99) in microseconds."""
    us = np.asarray(values_s) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def row(name: str, values_s: list[float], baseline_us: float) -> str:
    median, p99 = percentiles(values_s)
    return f"  {name:<58s} {median:9.2f} {p99:9.2f} {median / baseline_us:9.1f}x"


def references(ticks: int, jumps: bool) -> np.ndarray:
    t = np.arange(ticks + 100) * DT_S
    refs = np.stack([0.03 * np.sin(2.0 * t), 0.05 * np.sin(1.3 * t)], axis=1)
    if jumps:
        refs[(np.arange(refs.shape[0]) // 25) % 2 == 1] = [0.6, -0.4]
    return refs


def time_filter(ticks: int, *, preview: bool, jumps: bool, polygon_case: str) -> list[float]:
    refs = references(ticks, jumps)
    filt = BalanceFilter()
    horizon = round(filt.config.preview_horizon_s / DT_S)
    fixed = SupportPolygon.from_feet(SupportPhase.DOUBLE, LEFT, RIGHT)
    clock = time.perf_counter
    out = []
    for k in range(ticks):
        window = refs[k + 1 : k + 1 + horizon] if preview else None
        left = LEFT + [1e-6 * (k % 1000), 0.0, 0.0] if polygon_case == "moving" else LEFT
        t0 = clock()
        if polygon_case == "reused":
            polygon = fixed
        else:
            polygon = SupportPolygon.from_feet(SupportPhase.DOUBLE, left, RIGHT)
        filt.step(refs[k], polygon, DT_S, preview_m=window)
        out.append(clock() - t0)
    return out


def time_baseline(ticks: int) -> list[float]:
    refs = references(ticks, False)
    clock = time.perf_counter
    out = []
    for k in range(ticks):
        t0 = clock()
        np.clip(refs[k], -0.02, 0.02)
        out.append(clock() - t0)
    return out


def time_polygon(ticks: int) -> list[float]:
    clock = time.perf_counter
    out = []
    for k in range(ticks):
        left = LEFT + [1e-6 * (k % 1000), 0.0, 0.0]
        t0 = clock()
        poly = SupportPolygon.from_feet(SupportPhase.DOUBLE, left, RIGHT)
        poly.shrink(0.012)
        poly.shrink(0.015)
        out.append(clock() - t0)
    return out


def time_detector(ticks: int) -> list[float]:
    rng = np.random.default_rng(0)
    pos = np.zeros((ticks, 23, 3))
    pos[:, :, 2] = 0.1 + rng.normal(0.0, 0.002, (ticks, 23))
    detector = SupportPhaseDetector()
    clock = time.perf_counter
    out = []
    for k in range(ticks):
        t0 = clock()
        detector.update(k / 60.0, pos[k])
        out.append(clock() - t0)
    return out


def time_gate_and_retarget(ticks: int) -> tuple[list[float], list[float]]:
    left = SupportPolygon.from_foot("left", LEFT)
    right = SupportPolygon.from_foot("right", RIGHT)
    gate = LiftOffGate()
    human_extent = NAO_FOOT_EXTENT
    com = np.array([0.01, 0.02])
    clock = time.perf_counter
    gate_s, retarget_s = [], []
    for k in range(ticks):
        requested = SupportPhase.LEFT if (k // 50) % 2 else SupportPhase.DOUBLE
        t0 = clock()
        gate.update(requested, com, left, right, dcm_m=com)
        gate_s.append(clock() - t0)
        t0 = clock()
        retarget_com(com, [0.0, 0.1], [0.0, -0.1], LEFT[:2], RIGHT[:2], human_extent=human_extent)
        retarget_s.append(clock() - t0)
    return gate_s, retarget_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000, help="control ticks per case")
    args = parser.parse_args()
    ticks = args.ticks
    time_filter(500, preview=True, jumps=True, polygon_case="moving")  # warm up
    base_s = time_baseline(ticks)
    base = percentiles(base_s)[0]
    print(f"balance, per call at {1 / DT_S:.0f} Hz control ({ticks} calls each)")
    print(f"  {'':<58s} {'median us':>9s} {'p99 us':>9s} {'vs clip':>10s}")
    print(row("baseline: np.clip of a 2-vector", base_s, base))
    print(
        row("SupportPolygon.from_feet (double, new poses) + 2 shrinks", time_polygon(ticks), base)
    )
    cases = {"reused": "polygon reused", "still": "feet still", "moving": "feet moving"}
    for preview in (False, True):
        mode = "preview N=30" if preview else "reactive"
        for jumps in (False, True):
            for case, label in cases.items():
                what = "ref far out" if jumps else "ref inside"
                values = time_filter(ticks, preview=preview, jumps=jumps, polygon_case=case)
                print(row(f"step {mode}, {what}, {label}", values, base))
    print(row("SupportPhaseDetector.update (heights)", time_detector(ticks), base))
    gate_s, retarget_s = time_gate_and_retarget(ticks)
    print(row("LiftOffGate.update", gate_s, base))
    print(row("retarget_com (one frame)", retarget_s, base))


if __name__ == "__main__":
    main()
