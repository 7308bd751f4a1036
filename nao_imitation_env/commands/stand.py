"""``nao-imitate stand``: simulate NAO holding its ``stand`` keyframe and print what it measured."""

from __future__ import annotations

import argparse
import json
import math

HELP = (
    "simulate NAO standing in its `stand` keyframe (MuJoCo) and print what it measured; "
    "exit status 1 if it fell (without --push: or did not stand still)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="simulated time, s (default 10)"
    )
    parser.add_argument(
        "--push",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("VX", "VY"),
        help="shove at t = 0: initial horizontal velocity of the robot, m/s (default 0 0)",
    )
    parser.add_argument("--json", action="store_true", help="print the measurements as JSON")


def format_report(r) -> str:
    """The StandReport as text for a person (mm, deg, N)."""
    com0, com1 = r.com_start_world_m, r.com_end_world_m
    verdict = (
        f"FELL at {r.fall_time_s:.3f} s: {r.fall_reason}"
        if r.fell
        else ("stood still" if r.stood_still else "stayed up but did not stand still")
    )
    fsr = "  ".join(f"{k} {v:5.1f}" for k, v in r.fsr_force_end_n.items())
    return "\n".join(
        [
            f"NAO V5 standing in `stand` for {r.seconds:g} s simulated "
            f"(MuJoCo, timestep {r.timestep_s * 1e3:g} ms): {verdict}",
            f"  torso height   {r.torso_height_start_m * 1e3:.1f} mm -> "
            f"{r.torso_height_end_m * 1e3:.1f} mm (largest change "
            f"{r.torso_height_change_max_m * 1e3:.2f} mm; limit 10 mm)",
            f"  torso tilt     max {r.tilt_max_deg:.2f} deg (limit 2 deg)",
            f"  CoM (world)    ({com0[0] * 1e3:.1f}, {com0[1] * 1e3:.1f}, {com0[2] * 1e3:.1f}) mm"
            f" -> ({com1[0] * 1e3:.1f}, {com1[1] * 1e3:.1f}, {com1[2] * 1e3:.1f}) mm",
            f"  drift (xy)     torso {r.torso_drift_xy_m * 1e3:.2f} mm, "
            f"CoM {r.com_drift_xy_m * 1e3:.2f} mm",
            f"  foot forces    left {r.foot_force_end_n['left']:.1f} N, right "
            f"{r.foot_force_end_n['right']:.1f} N (weight {r.weight_n:.1f} N)",
            f"  FSR forces (N) {fsr}",
        ]
    )


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.robot import NaoModel
    from nao_imitation_env.robot.standing import simulate_stand

    if not (math.isfinite(args.seconds) and 0.0 < args.seconds <= 3600.0):
        raise NaoImitationError(f"--seconds {args.seconds}: must be a number in (0, 3600]")
    if not all(math.isfinite(v) and abs(v) <= 10.0 for v in args.push):
        raise NaoImitationError(f"--push {args.push[0]} {args.push[1]}: must be within +-10 m/s")
    report = simulate_stand(NaoModel.load(), seconds=args.seconds, push_world_m_s=tuple(args.push))
    print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
    pushed = any(v != 0.0 for v in args.push)
    return 1 if report.fell or not (pushed or report.stood_still) else 0
