"""The Metrics table of a model card: a policy against the analytic controller, per speed.

Both reports come from ``nao-imitate evaluate`` on the same takes, speeds and seeds (one with
``--policy none``, one with ``--policy PATH``)::

    python train/compare_reports.py BASELINE/report.json POLICY/report.json \\
        [--label "real takes"] [--save-summaries policies/<name>/eval/real]

Prints a Markdown table: per speed, episodes, falls and ``fall_rate`` (falls / episodes), the
per-speed means of ``hand_error_mm`` and ``com_error_mm`` and the per-speed minimum of
``zmp_margin_min_mm`` of both; then the ``limit_violations`` totals and which episodes fell
with one and not the other (take, speed, seed). ``--save-summaries PREFIX`` writes the two
reports' ``summary`` objects to ``PREFIX_baseline.json`` and ``PREFIX_policy.json`` (small, for
the policy folder).
Exits 1 if the two reports do not cover the same episodes (take, speed, seed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nao_imitation_env.evaluation.report import load_report


def episode_key(episode: dict) -> tuple:
    """(take, speed, seed): which episode a report row is."""
    return episode["take"], float(episode["speed"]), int(episode["seed"])


def episode_keys(report: dict) -> set[tuple]:
    return {episode_key(e) for e in report["episodes"]}


def fallen(report: dict) -> set[tuple]:
    """The keys of the episodes that fell."""
    return {episode_key(e) for e in report["episodes"] if e["fell"]}


def listing(episodes: set[tuple]) -> str:
    if not episodes:
        return "none"
    return ", ".join(f"{take} {speed:g}x seed {seed}" for take, speed, seed in sorted(episodes))


def fmt(value, digits: int = 1) -> str:
    if value is None:
        return "–"
    return f"{round(value, digits) + 0.0:.{digits}f}"  # + 0.0: no "-0.0"


def table(baseline: dict, policy: dict, label: str) -> str:
    base_by = {g["speed"]: g for g in baseline["summary"]["by_speed"]}
    rows = [
        f"**{label}** ({baseline['summary']['episodes']} episodes each: "
        f"{len(baseline['summary']['takes'])} takes)",
        "",
        "| speed | falls (analytic) | falls (policy) | fall rate analytic / policy "
        "| hand mm analytic / policy | CoM mm analytic / policy "
        "| ZMP margin min mm analytic / policy |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for g in policy["summary"]["by_speed"]:
        b = base_by[g["speed"]]
        rows.append(
            f"| {g['speed']:g}x | {b['falls']}/{b['episodes']} | {g['falls']}/{g['episodes']} "
            f"| {fmt(b['fall_rate'], 2)} / {fmt(g['fall_rate'], 2)} "
            f"| {fmt(b['hand_error_mm'])} / {fmt(g['hand_error_mm'])} "
            f"| {fmt(b['com_error_mm'])} / {fmt(g['com_error_mm'])} "
            f"| {fmt(b['zmp_margin_min_mm'])} / {fmt(g['zmp_margin_min_mm'])} |"
        )
    base_falls, policy_falls = fallen(baseline), fallen(policy)
    rows += [
        "",
        f"Limit violations: analytic {baseline['summary']['limit_violations']}, "
        f"policy {policy['summary']['limit_violations']}. Falls in total: analytic "
        f"{baseline['summary']['falls']}, policy {policy['summary']['falls']}.",
        "",
        f"Kept up by the policy ({len(base_falls - policy_falls)}): "
        f"{listing(base_falls - policy_falls)}.",
        "",
        f"New falls with the policy ({len(policy_falls - base_falls)}): "
        f"{listing(policy_falls - base_falls)}.",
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
