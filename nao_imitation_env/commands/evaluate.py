"""``nao-imitate evaluate``: every take at every speed and seed, in parallel; report and plots.

Exit status: 0 when every episode ran, 1 when one errored or did not run, 130 after Ctrl-C
and 143 after SIGTERM (the report then holds what finished and lists the rest as not run)."""

from __future__ import annotations

import argparse
import math
import os

from nao_imitation_env.commands.episode_options import add_episode_options, check_settle

HELP = (
    "imitate every take at every speed and seed on the simulated NAO (local processes or a Ray "
    "cluster) and write DIR/episodes.jsonl, DIR/report.json, DIR/report.md and plots"
)
#: Errors printed to stderr at the end (all of them are in the report).
MAX_ERRORS_PRINTED = 20
#: Seeds are below this (numpy's 32-bit seeds; a report's JSON numbers stay exact).
SEED_LIMIT = 2**32
#: Most episodes of one sweep (its jobs are made up front).
MAX_EPISODES = 1_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("takes", nargs="+", metavar="TAKES", help="MVNX files or folders of them")
    parser.add_argument(
        "--speeds", default="1.0,1.5,2.0", help="comma-separated playback speeds (0.5 to 3)"
    )
    parser.add_argument(
        "--seeds", default="1", metavar="N|A:B",
        help="seeds 0..N-1 per take and speed, or A..B-1 (robots other sweeps did not draw)",
    )  # fmt: skip
    add_episode_options(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the report")
    parser.add_argument(
        "--jobs", type=int, default=0,
        help="worker processes (default: one per core); with --backend ray and no "
        "--ray-address, the CPUs of the local Ray instance",
    )  # fmt: skip
    parser.add_argument("--no-plots", action="store_true", help="skip the per-episode plots")
    parser.add_argument(
        "--backend", choices=("local", "ray"), default="local",
        help="local: processes on this machine (default); ray: Ray tasks (the cluster extra)",
    )  # fmt: skip
    parser.add_argument(
        "--ray-address", metavar="ADDR", default=None,
        help="Ray cluster to run on (auto, HOST:6379, ray://HOST:10001); default: a local "
        "Ray instance",
    )  # fmt: skip
    parser.add_argument(
        "--resume", action="store_true",
        help="keep the episodes already in DIR/episodes.jsonl and run only the others",
    )  # fmt: skip


def parse_speeds(text: str) -> list[float]:
    from nao_imitation_env.errors import NaoImitationError

    try:
        speeds = [float(s) for s in text.split(",") if s.strip()]
    except ValueError as exc:
        raise NaoImitationError(f"--speeds {text!r}: not a list of numbers like 1.0,1.5") from exc
    bad = [s for s in speeds if not (math.isfinite(s) and 0.5 <= s <= 3.0)]
    if not speeds or bad:
        raise NaoImitationError(f"--speeds {text!r}: each speed must be between 0.5 and 3")
    return sorted(set(speeds))


def parse_seeds(text: str) -> range:
    """``N`` -> seeds 0..N-1; ``A:B`` -> seeds A..B-1 (0 <= A < B)."""
    from nao_imitation_env.errors import NaoImitationError

    first, sep, stop = text.partition(":")
    try:
        start, end = (int(first), int(stop)) if sep else (0, int(first))
    except ValueError:
        raise NaoImitationError(f"--seeds {text!r}: expected N or A:B, whole numbers") from None
    if not sep and end < 1:
        raise NaoImitationError(f"--seeds {text}: must be at least 1")
    if not 0 <= start < end:
        raise NaoImitationError(f"--seeds {text}: A:B needs 0 <= A < B")
    if end > SEED_LIMIT:
        raise NaoImitationError(f"--seeds {text}: seeds must be below 2**32")
    return range(start, end)


def make_backend(args: argparse.Namespace, episodes: int):
    from nao_imitation_env.errors import NaoImitationError

    if args.backend == "ray":
        from nao_imitation_env.evaluation.ray_backend import RayBackend

        return RayBackend(args.ray_address, num_cpus=args.jobs or None)
    if args.ray_address is not None:
        raise NaoImitationError("--ray-address needs --backend ray")
    from nao_imitation_env.evaluation.local_backend import LocalBackend

    return LocalBackend(min(args.jobs or os.cpu_count() or 1, max(episodes, 1)))


def main(args: argparse.Namespace) -> int:
    import sys
    from collections import Counter
    from pathlib import Path

    from tqdm import tqdm

    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.evaluation.episode import EpisodeConfig
    from nao_imitation_env.evaluation.job import EpisodeJob
    from nao_imitation_env.evaluation.journal import Journal
    from nao_imitation_env.evaluation.sweep import run_sweep
    from nao_imitation_env.evaluation.takes import resolve_takes

    speeds = parse_speeds(args.speeds)
    seeds = parse_seeds(args.seeds)
    check_settle(args.settle)
    if args.jobs < 0:
        raise NaoImitationError(f"--jobs {args.jobs}: must be >= 0 (0: one per core)")
    takes = resolve_takes(args.takes)
    episodes = len(takes) * len(speeds) * len(seeds)
    if episodes > MAX_EPISODES:
        raise NaoImitationError(
            f"{len(takes)} takes x {len(speeds)} speeds x {len(seeds)} seeds = {episodes} "
            f"episodes: more than {MAX_EPISODES} in one sweep"
        )
    if args.policy != "none":
        from nao_imitation_env.evaluation.policy import load_policy

        load_policy(args.policy)  # fail here, once, with a clear message
    out = Path(args.out)
    config = EpisodeConfig(control_rate_hz=args.rate, settle_s=args.settle, world=args.world)
    jobs = [
        EpisodeJob(str(take), speed, seed, args.policy, config, plot=not args.no_plots)
        for take in takes
        for speed in speeds
        for seed in seeds
    ]
    backend = make_backend(args, len(jobs))
    with (
        Journal(out, resume=args.resume) as journal,
        tqdm(total=len(jobs), desc="episodes", unit="ep") as bar,
    ):
        outcome = run_sweep(jobs, backend, journal, on_result=bar.update)

    from nao_imitation_env.evaluation.plots import plot_summary
    from nao_imitation_env.evaluation.report import ReportError, write_report

    episode_plots = sorted({job.plot_name for job in jobs if (out / job.plot_name).is_file()})
    try:
        report = write_report(
            out,
            outcome.rows,
            plots=["summary.png"],
            episode_plots=episode_plots,
            not_run=outcome.not_run,
        )
        plot_summary(report, out / "summary.png")
    except ReportError as exc:
        raise ReportError(
            f"{exc} (the episodes are in {journal.path}; --resume writes it)"
        ) from exc
    if outcome.resumed:
        print(f"resumed: {outcome.resumed} episodes from {out / 'episodes.jsonl'}")
    errors = [row["error"] for row in outcome.rows if "error" in row]
    distinct = Counter(errors)
    for error, count in list(distinct.items())[:MAX_ERRORS_PRINTED]:
        times = f" ({count} episodes)" if count > 1 else ""
        print(f"nao-imitate evaluate: error: {error}{times}", file=sys.stderr)
    if len(distinct) > MAX_ERRORS_PRINTED:
        print(
            f"nao-imitate evaluate: {len(distinct) - MAX_ERRORS_PRINTED} more errors in "
            f"{out / 'report.md'}",
            file=sys.stderr,
        )
    _print_summary(report, out)
    if outcome.not_run:
        why = "interrupted" if outcome.interrupted else "stopped"
        print(
            f"nao-imitate evaluate: {why}: {len(outcome.not_run)} episodes not run (listed in "
            f"the report; --resume runs them)",
            file=sys.stderr,
        )
    if outcome.interrupted:
        return 128 + outcome.signal  # 130 after Ctrl-C, 143 after SIGTERM
    return 1 if errors or outcome.not_run else 0


def _print_summary(report: dict, out) -> None:
    s = report["summary"]
    print(
        f"{s['episodes']} episodes, {s['falls']} falls, {s['limit_violations']} limit violations"
        f", {s['errors']} errors, {s['not_run']} not run"
    )
    for g in s["by_speed"]:
        hand = "–" if g["hand_error_mm"] is None else f"{g['hand_error_mm']:.1f} mm"
        rate = "–" if g["fall_rate"] is None else f"{g['fall_rate']:.2f}"
        errors = f", {g['errors']} errors" if g["errors"] else ""
        print(
            f"  {g['speed']:g}x: fall rate {rate} ({g['falls']}/{g['episodes']}), "
            f"mean hand error {hand}{errors}"
        )
    print(f"report: {out / 'report.md'}, {out / 'report.json'}")
