"""``nao-imitate evaluate``: every take at every speed and seed, in parallel; report and plots."""

from __future__ import annotations

import argparse
import math
import os

HELP = (
    "imitate every take at every speed and seed on the simulated NAO (parallel processes) and "
    "write DIR/report.json, DIR/report.md and plots"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("takes", nargs="+", metavar="TAKES", help="MVNX files or folders of them")
    parser.add_argument(
        "--speeds", default="1.0,1.5,2.0", help="comma-separated playback speeds (0.5 to 3)"
    )
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 per take and speed")
    parser.add_argument(
        "--world", default="nominal", choices=("nominal", "robot"),
        help="nominal: the model exactly; robot: latency, servo, mass, friction and sensor "
        "errors drawn per seed (see transport/robot_world.py)",
    )  # fmt: skip
    parser.add_argument(
        "--policy", default="none", help="'none', a policy.npz (or its folder) or an SB3 model.zip"
    )
    parser.add_argument(
        "--rate", type=float, default=50.0, choices=(50.0, 100.0), metavar="HZ",
        help="control rate: 50 (as ALMotion, default) or 100 (as the DCM)",
    )  # fmt: skip
    parser.add_argument(
        "--settle", type=float, default=1.5, metavar="S",
        help="seconds the robot holds each take's last frame after it; a fall then counts (1.5)",
    )  # fmt: skip
    parser.add_argument("--out", required=True, metavar="DIR", help="folder for the report")
    parser.add_argument(
        "--jobs", type=int, default=0, help="worker processes (default: one per core)"
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the per-episode plots")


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


# -- worker side (spawned processes: each builds its own models) -------------------------------
_NAO = None


def _init_worker() -> None:
    global _NAO
    from nao_imitation_env.robot import NaoModel

    _NAO = NaoModel.load()


def _run_job(job: tuple[str, float, int, str, str | None, float, float, str]) -> dict:
    """One episode; user-caused errors come back as an ``error`` record instead of raising."""
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.evaluation.episode import EpisodeConfig, run_episode

    take, speed, seed, policy, plot, rate_hz, settle_s, world = job
    try:
        return run_episode(
            take,
            speed,
            seed,
            None if policy == "none" else policy,
            nao=_NAO,
            config=EpisodeConfig(control_rate_hz=rate_hz, settle_s=settle_s, world=world),
            plot_path=plot,
        )
    except NaoImitationError as exc:
        return {"error": f"{take} at {speed:g}x seed {seed}: {exc}"}


def episode_plot_name(take_stem: str, speed: float, seed: int) -> str:
    return f"episodes/{take_stem}_{speed:g}x_seed{seed}.png"


def main(args: argparse.Namespace) -> int:
    import multiprocessing as mp
    from pathlib import Path

    from tqdm import tqdm

    from nao_imitation_env.commands.run import check_settle
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.evaluation.takes import resolve_takes

    speeds = parse_speeds(args.speeds)
    check_settle(args.settle)
    if args.seeds < 1:
        raise NaoImitationError(f"--seeds {args.seeds}: must be at least 1")
    if args.jobs < 0:
        raise NaoImitationError(f"--jobs {args.jobs}: must be >= 0 (0: one per core)")
    takes = resolve_takes(args.takes)
    if args.policy != "none":
        from nao_imitation_env.evaluation.policy import load_policy

        load_policy(args.policy)  # fail here, once, with a clear message
    out = Path(args.out)
    jobs = [
        (
            str(take),
            speed,
            seed,
            args.policy,
            None if args.no_plots else str(out / episode_plot_name(take.stem, speed, seed)),
            args.rate,
            args.settle,
            args.world,
        )
        for take in takes
        for speed in speeds
        for seed in range(args.seeds)
    ]
    workers = min(args.jobs or os.cpu_count() or 1, len(jobs))
    records, errors = [], []
    with tqdm(total=len(jobs), desc="episodes", unit="ep") as bar:
        if workers > 1:
            ctx = mp.get_context("spawn")
            with ctx.Pool(workers, initializer=_init_worker) as pool:
                for record in pool.imap_unordered(_run_job, jobs):
                    (errors if "error" in record else records).append(record)
                    bar.update()
        else:
            _init_worker()
            for job in jobs:
                record = _run_job(job)
                (errors if "error" in record else records).append(record)
                bar.update()

    from nao_imitation_env.evaluation.plots import plot_summary
    from nao_imitation_env.evaluation.report import write_report

    for error in errors:
        print(f"nao-imitate evaluate: error: {error}")
    if not records:
        raise NaoImitationError("no episode ran")
    episode_plots = []
    if not args.no_plots:
        episode_plots = sorted(episode_plot_name(r["take"], r["speed"], r["seed"]) for r in records)
    report = write_report(out, records, plots=["summary.png"], episode_plots=episode_plots)
    plot_summary(report, out / "summary.png")
    _print_summary(report, out)
    return 1 if errors else 0


def _print_summary(report: dict, out) -> None:
    s = report["summary"]
    print(f"{s['episodes']} episodes, {s['falls']} falls, {s['limit_violations']} limit violations")
    for g in s["by_speed"]:
        hand = "–" if g["hand_error_mm"] is None else f"{g['hand_error_mm']:.1f} mm"
        print(
            f"  {g['speed']:g}x: fall rate {g['fall_rate']:.2f} ({g['falls']}/{g['episodes']}), "
            f"mean hand error {hand}"
        )
    print(f"report: {out / 'report.md'}, {out / 'report.json'}")
