"""``nao-imitate run``: imitate one take in closed loop on the simulated NAO; print the metrics."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys

from nao_imitation_env.commands.episode_options import add_episode_options, check_settle

HELP = (
    "imitate one MVNX take (default: the bundled both_arms_raise demo) or the live MVN stream "
    "(--listen) in closed loop on the simulated NAO and print the metrics; exit status 1 if it fell"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "take",
        nargs="?",
        default=None,
        help="MVNX file, .mvnx or .mvnx.gz (default: mocap/demo/both_arms_raise.mvnx)",
    )
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed, 0.5 to 3")
    parser.add_argument("--seed", type=int, default=0, help="seed of start offsets, pushes, noise")
    add_episode_options(parser)
    parser.add_argument("--viewer", action="store_true", help="watch in MuJoCo's viewer (display)")
    parser.add_argument("--video", metavar="OUT.mp4", help="render the robot beside the human")
    parser.add_argument("--json", action="store_true", help="print the episode record as JSON")
    live = parser.add_argument_group("live stream (real time, paced to the wall clock)")
    live.add_argument(
        "--listen", metavar="[ADDR:]PORT",
        help="drive the simulated NAO from the MVN UDP stream on this port (address 127.0.0.1 "
        "unless given); the person stands in N-pose for the first second",
    )  # fmt: skip
    live.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    live.add_argument("--record", metavar="DIR", help="keep the session in DIR (see deploy)")
    live.add_argument(
        "--allow-sender", action="append", metavar="ADDR",
        help="accept the stream only from this host (repeatable; default: any)",
    )  # fmt: skip


def format_record(r: dict) -> str:
    """The episode record as text for a person."""

    def mm(name: str) -> str:
        return "–" if r[name] is None else f"{r[name]:.1f} mm"

    verdict = (
        f"FELL at {r['fall_time_s']:.2f} s ({r['fall_reason']})"
        if r["fell"]
        else f"no fall in {r['duration_s']:.2f} s"
    )
    if r.get("settle_s") and not r["fell"]:
        verdict += f" (the take, then {r['settle_s']:g} s holding its last frame)"
    joint = "–" if r["joint_rmse_deg"] is None else f"{r['joint_rmse_deg']:.2f} deg"
    step = (
        "–"
        if r["step_ms_median"] is None
        else f"median {r['step_ms_median']:.2f} ms, p99 {r['step_ms_p99']:.2f} ms"
    )
    return "\n".join(
        [
            f"{r['take']} at {r['speed']:g}x, seed {r['seed']}, policy {r['policy']}, "
            f"world {r['world']}: {verdict}",
            f"  hand error         {mm('hand_error_mm')}",
            f"  swing foot error   {mm('foot_error_mm')}",
            f"  joint RMSE         {joint}",
            f"  CoM error          {mm('com_error_mm')}",
            f"  min ZMP margin     {mm('zmp_margin_min_mm')} (measured CoP to support edge)",
            f"  controller step    {step}",
            f"  limit violations   {r['limit_violations']} "
            f"(safety layer clamped {r['clamped_count']} of {r['ticks']} commands)",
        ]
    )


def _check_display() -> None:
    from nao_imitation_env.errors import NaoImitationError

    if platform.system() == "Linux" and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise NaoImitationError(
            "--viewer needs a display (DISPLAY is not set); use --video OUT.mp4 to render "
            "offscreen instead"
        )


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.errors import NaoImitationError

    if not math.isfinite(args.speed) or not 0.5 <= args.speed <= 3.0:
        raise NaoImitationError(f"--speed {args.speed}: must be between 0.5 and 3")
    check_settle(args.settle)
    if args.viewer:
        _check_display()
    if args.video:
        from nao_imitation_env.evaluation.video import prefer_headless_gl

        prefer_headless_gl()  # before MuJoCo is imported
    if args.listen is not None:
        return _main_live(args)
    for name in ("seconds", "record", "allow_sender"):
        if getattr(args, name) is not None:
            raise NaoImitationError(f"--{name.replace('_', '-')} needs --listen")

    from nao_imitation_env.evaluation.episode import EpisodeConfig, run_episode
    from nao_imitation_env.evaluation.takes import DEFAULT_TAKE, resolve_takes
    from nao_imitation_env.realtime.scheduler import FixedRateScheduler

    take = resolve_takes([args.take or DEFAULT_TAKE])[0]
    policy = None if args.policy == "none" else args.policy
    hooks = _Hooks(video_path=args.video, viewer=args.viewer, pacer_cls=FixedRateScheduler)
    try:
        config = EpisodeConfig(control_rate_hz=args.rate, settle_s=args.settle, world=args.world)
        record = run_episode(take, args.speed, args.seed, policy, config=config, on_tick=hooks)
    finally:
        unfinished = hooks.close()
    print(json.dumps(record, indent=2) if args.json else format_record(record))
    if unfinished is not None:
        raise unfinished  # after the episode's record: the episode ran, its video did not
    if args.video and not args.json:
        print(f"video: {args.video} ({hooks.video_frames} frames)")
    return 1 if record["fell"] or record["limit_violations"] else 0


class _Hooks:
    """Per-tick video frames and viewer updates for ``run``."""

    def __init__(self, video_path: str | None, viewer: bool, pacer_cls) -> None:
        self.video_path = video_path
        self.want_viewer = viewer
        self.pacer_cls = pacer_cls
        self.video = None
        self.viewer = None
        self.figure = None
        self.pacer = None
        self.video_frames = 0

    def __call__(self, loop) -> None:
        robot_xy = loop.truth.com_world_m[:2]
        if self.video_path:
            if self.video is None:
                from nao_imitation_env.evaluation.video import VideoRecorder

                self.video = VideoRecorder(
                    loop.sim.model, self.video_path, loop.sim.control_period_s
                )
            self.video.add(loop.sim.data, loop.frame, robot_xy)
            self.video_frames = self.video.frames
        if self.want_viewer:
            self._update_viewer(loop, robot_xy)

    def _update_viewer(self, loop, robot_xy) -> None:
        if self.viewer is None:
            import mujoco.viewer

            from nao_imitation_env.errors import NaoImitationError

            try:
                self.viewer = mujoco.viewer.launch_passive(loop.sim.model, loop.sim.data)
            except Exception as exc:
                raise NaoImitationError(f"--viewer: cannot open MuJoCo's viewer: {exc}") from exc
            self.pacer = self.pacer_cls(loop.sim.control_period_s)
        if not self.viewer.is_running():
            return  # closed by the user: the episode finishes without it
        if loop.frame is not None and self.figure is None:
            from nao_imitation_env.evaluation.video import StickFigure

            self.figure = StickFigure(loop.frame, robot_xy)
        with self.viewer.lock():
            self.viewer.user_scn.ngeom = 0
            if self.figure is not None and loop.frame is not None:
                self.figure.add_to_scene(self.viewer.user_scn, loop.frame)
        self.viewer.sync()
        self.pacer.wait()

    def close(self) -> Exception | None:
        """Close the video and the viewer; the video's error, if it could not be finished."""
        unfinished = None
        if self.video is not None:
            from nao_imitation_env.evaluation.video import VideoError

            try:
                self.video.close()
            except VideoError as exc:
                unfinished = exc
        if self.viewer is not None:
            self.viewer.close()
        return unfinished


class _NoPacer:
    """The real-time loop paces itself; the viewer must not wait on top."""

    def __init__(self, period_s: float) -> None:
        pass

    def wait(self) -> None:
        pass


class _LiveView:
    """What :class:`_Hooks` reads of a loop, for the real-time loop on MuJoCo."""

    def __init__(self, loop) -> None:
        self.sim = loop.transport
        self.truth = loop.transport.ground_truth()
        pose = loop.last.pose if loop.last is not None else None
        self.frame = None if pose is None else pose.frame


class _LiveVideo:
    """``--video`` of a live run, rendered after it: rendering offscreen takes longer than a
    tick on a machine without a GPU, so the loop only keeps each video frame's ``qpos``, human
    frame and robot position (25 per second) and :meth:`write` renders them at the end."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.kept: list = []
        self.ticks = 0
        self.every = 1
        self.sim = None
        self.frames = 0

    def __call__(self, loop) -> None:
        if self.sim is None:
            self.sim = loop.transport
            self.every = max(1, round(1.0 / (25.0 * self.sim.control_period_s)))
        if self.ticks % self.every == 0:
            pose = loop.last.pose if loop.last is not None else None
            self.kept.append(
                (
                    self.sim.data.qpos.copy(),
                    None if pose is None else pose.frame,
                    self.sim.ground_truth().com_world_m[:2].copy(),
                )
            )
        self.ticks += 1

    def write(self) -> None:
        if self.sim is None:
            return
        import mujoco

        from nao_imitation_env.evaluation.video import VideoRecorder

        data = mujoco.MjData(self.sim.model)
        video = VideoRecorder(self.sim.model, self.path, self.every * self.sim.control_period_s)
        try:
            for qpos, frame, robot_xy in self.kept:
                data.qpos[:] = qpos
                mujoco.mj_forward(self.sim.model, data)
                video.add(data, frame, robot_xy)
        finally:
            video.close()
        self.frames = video.frames


def _main_live(args: argparse.Namespace) -> int:
    """``run --listen``: the real-time loop on the simulated NAO, paced to the wall clock."""
    from nao_imitation_env.errors import NaoImitationError
    from nao_imitation_env.realtime.session import build_and_run, exit_status

    if args.take is not None:
        raise NaoImitationError("give a TAKE or --listen, not both")
    from nao_imitation_env.transport.mujoco_sim import MujocoTransport

    viewer = _Hooks(video_path=None, viewer=args.viewer, pacer_cls=_NoPacer)
    video = _LiveVideo(args.video) if args.video else None

    def on_tick(loop) -> None:
        if video is not None:
            video(loop)
        if args.viewer:
            viewer(_LiveView(loop))

    try:
        record = build_and_run(
            lambda nao: MujocoTransport(nao, control_rate_hz=args.rate),
            listen=args.listen,
            rate_hz=args.rate,
            seconds=args.seconds,
            record_dir=args.record,
            allow_senders=args.allow_sender,
            as_json=args.json,
            on_tick=on_tick,
            policy_path=None if args.policy == "none" else args.policy,
        )
    finally:
        viewer.close()
    if video is not None:
        video.write()
        print(f"video: {args.video} ({video.frames} frames)", file=sys.stderr)
    return exit_status(record)
