"""Strict hierarchy step time against one weighted QP over the same tasks, in the same run.

The stack is the imitation hierarchy of DESIGN.md (six levels: hard limits, coupling and support
feet; balance; feet and base; hands and head; joint tracking; regularisation) on NAO
(``models/nao_v5.xml``, nv = 30) or, with ``--robot sample``, on pinocchio's sample humanoid
(nv = 34). Targets come from :class:`~nao_imitation_env.control.scenario.ScriptedMotion`: stepping
in place with the hands looping, the head turning and the joint targets swaying, at 50 Hz.

Every tick both solvers see the same configuration and targets: the strict hierarchy
(:class:`HierarchicalQP`, whose answer drives the motion) and the baseline
(:class:`WeightedQP`: all soft levels in one objective with weights 10^-(k-1), the hard level as
constraints, one piqp solve). Each time is the whole step: kinematics, task evaluation, solve,
integration.

Run: ``python benchmarks/bench_hqp.py [--robot nao|sample] [--ticks N]``. Prints median and
p99 (microseconds), the ratio hierarchy / weighted, and how the levels were solved (closed
form, active-set method, piqp).
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from nao_imitation_env.control.scenario import ScriptedMotion, nao_setup, sample_humanoid_setup
from nao_imitation_env.hqp import HierarchicalQP
from nao_imitation_env.hqp.weighted import WeightedQP

DT_S = 0.02
WARMUP_TICKS = 50


def stats_us(values_s: list[float]) -> tuple[float, float]:
    us = np.asarray(values_s) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=["nao", "sample"], default="nao")
    parser.add_argument("--ticks", type=int, default=3000, help="control ticks (default 3000)")
    args = parser.parse_args()

    setup = nao_setup() if args.robot == "nao" else sample_humanoid_setup()
    levels = setup.stack.levels
    strict = HierarchicalQP(setup.model, levels, DT_S)
    weighted = WeightedQP(setup.model, levels, DT_S)
    motion = ScriptedMotion(setup, stepping=True)
    q = setup.q0.copy()
    t_strict, t_weighted = [], []
    per_level = collections.defaultdict(list)
    methods = collections.Counter()
    degraded = weighted_failed = 0
    for i in range(args.ticks + WARMUP_TICKS):
        motion.apply(i * DT_S)
        t0 = time.perf_counter()
        result = strict.solve(q)
        t1 = time.perf_counter()
        baseline = weighted.solve(q)
        t2 = time.perf_counter()
        q = result.q_next
        if i < WARMUP_TICKS:
            continue
        t_strict.append(t1 - t0)
        t_weighted.append(t2 - t1)
        degraded += result.degraded
        weighted_failed += baseline.fallback
        for diag in result.levels:
            per_level[diag.name].append(diag.solve_time_s)
            methods[(diag.name, diag.method)] += 1

    s_med, s_p99 = stats_us(t_strict)
    w_med, w_p99 = stats_us(t_weighted)
    print(
        f"HQP benchmark: {args.robot} (nq={setup.model.nq}, nv={setup.model.nv}), "
        f"{len(levels)} levels, {args.ticks} ticks at {1 / DT_S:.0f} Hz, stepping in place"
    )
    print(f"  {'':<40s} {'median us':>10s} {'p99 us':>10s}")
    print(f"  {'strict hierarchy (HierarchicalQP)':<40s} {s_med:10.1f} {s_p99:10.1f}")
    print(f"  {'one weighted QP (WeightedQP, baseline)':<40s} {w_med:10.1f} {w_p99:10.1f}")
    print(f"  ratio strict / weighted: median {s_med / w_med:.2f}x, p99 {s_p99 / w_p99:.2f}x")
    print(f"  steps with a degraded level: {degraded}; weighted QP failures: {weighted_failed}")
    print("  per level (median us; share of ticks in closed form / active set / piqp):")
    for level in levels:
        times = per_level[level.name]
        closed = methods[(level.name, "closed_form")] / len(times)
        active = methods[(level.name, "active_set")] / len(times)
        qp = methods[(level.name, "qp")] / len(times)
        med = np.median(times) * 1e6
        print(
            f"    {level.name:<16s} {med:8.1f}   closed form {closed:6.1%}"
            f"   active set {active:6.1%}   piqp {qp:6.1%}"
        )


if __name__ == "__main__":
    main()
