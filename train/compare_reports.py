"""The Metrics table of a model card: a policy against the analytic controller, per speed.

Both reports come from ``nao-imitate evaluate`` on the same takes, speeds and seeds (one with
``--policy none``, one with ``--policy PATH``)::

    python train/compare_reports.py BASELINE/report.json POLICY/report.json \\
        [--label "real takes"] [--save-summaries policies/<name>/eval/real]

Prints a Markdown table: per speed, episodes, falls and ``fall_rate`` (falls / episodes), and
the per-speed means of ``hand_error_mm`` and ``com_error_mm`` of both, then the
``limit_violations`` totals. ``--save-summaries PREFIX`` writes the two reports' ``summary``
objects to ``PREFIX_baseline.json`` and ``PREFIX_policy.json`` (small, for the policy folder).
Exits 1 if the two reports do not cover the same episodes (take, speed, seed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nao_imitation_env.evaluation.report import load_report

COLUMNS = ("fall_rate", "hand_error_mm", "com_error_mm")


def episode_keys(report: dict) -> set[tuple]:
    return {(e["take"], float(e["speed"]), int(e["seed"])) for e in report["episodes"]}


def fmt(value, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def table(baseline: dict, policy: dict, label: str) -> str:
    base_by = {g["speed"]: g for g in baseline["summary"]["by_speed"]}
    rows = [
        f"**{label}** ({baseline['summary']['episodes']} episodes each: "
        f"{len(baseline['summary']['takes'])} takes)",
        "",
        "| speed | falls (analytic) | falls (policy) | fall rate analytic / policy "
        "| hand mm analytic / policy | CoM mm analytic / policy |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for g in policy["summary"]["by_speed"]:
        b = base_by[g["speed"]]
        rows.append(
            f"| {g['speed']:g}x | {b['falls']}/{b['episodes']} | {g['falls']}/{g['episodes']} "
            f"| {fmt(b['fall_rate'], 2)} / {fmt(g['fall_rate'], 2)} "
            f"| {fmt(b['hand_error_mm'])} / {fmt(g['hand_error_mm'])} "
            f"| {fmt(b['com_error_mm'])} / {fmt(g['com_error_mm'])} |"
        )
    rows += [
        "",
        f"Limit violations: analytic {baseline['summary']['limit_violations']}, "
        f"policy {policy['summary']['limit_violations']}. Falls in total: analytic "
        f"{baseline['summary']['falls']}, policy {policy['summary']['falls']}.",
    ]
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("baseline", type=Path, help="report.json of --policy none")
    parser.add_argument("policy", type=Path, help="report.json of --policy PATH")
    parser.add_argument("--label", default="evaluation")
    parser.add_argument("--save-summaries", default=None, help="prefix of the summary files")
    args = parser.parse_args(argv)
    baseline, policy = load_report(args.baseline), load_report(args.policy)
    if episode_keys(baseline) != episode_keys(policy):
        print("compare_reports: the reports cover different episodes", file=sys.stderr)
        return 1
    print(table(baseline, policy, args.label))
    if args.save_summaries:
        prefix = Path(args.save_summaries)
        prefix.parent.mkdir(parents=True, exist_ok=True)
        for suffix, report in (("baseline", baseline), ("policy", policy)):
            out = prefix.parent / f"{prefix.name}_{suffix}.json"
            out.write_text(json.dumps(report["summary"], indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
