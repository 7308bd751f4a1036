"""Ticks take the stream's pose fresh, and a silent stream never makes a tick wait.

Real processes on loopback: ``nao-imitate stream --rate 240`` plays a real take as an MVN Link
suit streams it, over UDP to the live source; the real-time loop drives a stand-in NAO (its own
process, libqi, MuJoCo) through the NaoqiTransport; then the stream stops. Counts and structure are
checked, not times (the machine may be loaded): the poses of ticks with time to spare arrived
after their tick had read the robot state, no tick planned to wait past its period, and no tick
of a stale stream waited.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nao_imitation_env.control.controller import Controller, ControllerConfig
from nao_imitation_env.realtime.live_source import LiveSource
from nao_imitation_env.realtime.loop import LoopConfig, Mode, RealtimeLoop
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.transport.naoqi import NaoqiTransport

PROJECT_ROOT = Path(__file__).resolve().parents[1]
STREAM_HZ = 240
HOLD_S = 2.5  # 1 s of calibration, then the engagement onto the held first frame
ROOMY = 60  # imitate until this many ticks had room to wait (a loaded machine takes longer)
IMITATE_S = 8.0  # or this long
SILENT_S = 0.8  # after the stream stops; stale after 0.2 s


@pytest.fixture()
def robot():
    from standin_process import StandinProcess

    with StandinProcess() as process:
        yield process


def test_ticks_take_fresh_poses_while_the_stream_runs_and_never_wait_on_a_silent_one(
    robot, real_takes_dir
):
    source = LiveSource("127.0.0.1", 0)
    transport = NaoqiTransport(robot.url)
    transport.connect()
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join((str(PROJECT_ROOT), os.environ.get("PYTHONPATH", ""))),
    )
    stream = subprocess.Popen(
        [sys.executable, "-m", "nao_imitation_env.cli", "stream",
         str(real_takes_dir / "left_arm_up.mvnx"),
        "--loop", "--rate", str(STREAM_HZ), "--hold", str(HOLD_S),
         "--to", f"127.0.0.1:{source.address[1]}"],
        env=env, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    records = []  # (tick record, whether the tick had room to wait)
    silent_from = []
    counts = {"roomy": 0, "imitating": 0}

    def fresh(r) -> bool:
        """The tick's pose arrived after the tick had read the robot state."""
        read_end_s = loop.start_s + r.time_s + r.stages_s["state"]
        return r.latency_s is not None and r.pose.arrival_s > read_end_s

    def keep(lp: RealtimeLoop) -> None:  # quick: it is part of the tick's work
        # Room: the time the tick planned with for its read and for the work after the pose
        # left a whole stream period to wait in, and it started on time. An overloaded machine
        # leaves none (the window shrinks to keep the ticks in their period).
        b = lp.pose_window.budgets
        spare_s = lp.period_s - lp.config.tick_margin_s - b.read - b.after - lp.last.lateness_s
        roomy = lp.last.mode == Mode.IMITATING and spare_s > 1.0 / STREAM_HZ
        records.append((lp.last, roomy))
        counts["roomy"] += roomy
        counts["imitating"] += lp.last.mode == Mode.IMITATING
        enough = counts["roomy"] >= ROOMY or counts["imitating"] * lp.period_s >= IMITATE_S
        if not silent_from and enough:
            stream.terminate()  # the stream stops
            silent_from.append(lp.last.time_s)
        elif silent_from and lp.last.time_s - silent_from[0] >= SILENT_S:
            lp.request_stop("duration")

    loop = RealtimeLoop(
        transport,
        Controller(NaoModel.load(), ControllerConfig()),
        source,
        LoopConfig(duration_s=3.0 + HOLD_S + IMITATE_S + SILENT_S),
        on_tick=keep,
    )
    try:
        result = loop.run()
    finally:
        stream.kill()
        stream.wait()
        source.close()
    assert result["stop_reason"] == "duration" and not result["fell"]
    assert result["limit_violations"] == 0

    period = loop.period_s
    roomy = [r for r, room in records if room and r.latency_s is not None]
    ticks = [r for r, _ in records]
    for r in ticks:  # no tick planned to wait past its period, nor waited past its bound
        if r.wait_until_s is None:
            continue
        due = loop.start_s + r.time_s - r.lateness_s
        assert r.wait_until_s <= due + period - loop.config.tick_margin_s
        taken = loop.start_s + r.time_s
        taken += sum(r.stages_s[k] for k in ("state", "prepare", "pose_wait"))
        assert taken <= r.wait_until_s + 0.05

    # Silent: once stale no tick waits, neither for the read nor for a pose; nor before the
    # first pose or the calibration (those poses are not imitated).
    stale = [r for r in ticks if loop.config.stale_s <= r.stream_age_s < math.inf]
    assert len(stale) >= 0.4 * (SILENT_S - 0.2) / period
    assert result["stream_stale_ticks"] == len(stale)
    first = next(i for i, r in enumerate(ticks) if r.stream_age_s < math.inf)
    calibrating = ticks[: first + int(0.9 / period)]
    assert all(r.mode == Mode.STANDBY for r in calibrating)
    for r in stale + calibrating:
        assert r.wait_until_s is None
        assert 0.0 <= r.lateness_s < 0.01  # read at the due time: no reading ahead, no idling

    # Taken fresh: with room to wait, most ticks' poses arrived after they had read the robot
    # state (some miss: a read slower than its budget, a streamer late on a loaded machine);
    # without waiting only the few landing in the ~0.1 ms between the read and the poll would
    # (none of 41 in a run like this one with wait_for_pose=False).
    if len(roomy) < ROOMY // 2:
        pytest.skip(f"the machine is overloaded: {len(roomy)} ticks had room to wait for a pose")
    assert sum(map(fresh, roomy)) >= 0.5 * len(roomy), (sum(map(fresh, roomy)), len(roomy))
