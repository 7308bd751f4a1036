"""``deploy`` and ``run --listen`` end to end, real processes on loopback.

replayer -> UDP -> listener -> controller -> NaoqiTransport -> stand-in process (libqi) ->
MuJoCo. Each test runs ``nao-imitate`` as a subprocess and checks what a person at the robot
would: it imitated without falling or leaving the limits, it held and stood when the stream
stopped, it stopped safely on Ctrl-C, it said clearly why when the robot was gone.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import file_size_limit

from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.replayer import MvnReplayer, held_then_played
from nao_imitation_env.realtime.recording import read_robot_log
from nao_imitation_env.robot.model import NaoModel

PROJECT_ROOT = Path(__file__).resolve().parents[1]
TAKE = "left_arm_up.mvnx"
HOLD_S = 2.5  # the person stands in the start pose: 1 s calibration, then the engagement
PERIOD_S = 0.02


class Command:
    """``nao-imitate ARGS`` in a child process; stderr lines collected with their times.
    ``launcher``: the Python arguments that run the CLI (default ``-m nao_imitation_env.cli``)."""

    def __init__(
        self,
        *args: str,
        launcher: tuple[str, ...] = ("-m", "nao_imitation_env.cli"),
        preexec_fn=None,
    ):
        env = dict(os.environ, QI_LOG_LEVEL="silent", PYTHONUNBUFFERED="1")
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(PROJECT_ROOT), env.get("PYTHONPATH", "")) if p
        )
        self.proc = subprocess.Popen(
            [sys.executable, *launcher, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            text=True,
            preexec_fn=preexec_fn,
        )
        self.lines: list[tuple[float, str]] = []
        self._out: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._out_reader = threading.Thread(
            target=lambda: self._out.append(self.proc.stdout.read()), daemon=True
        )
        self._out_reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_for_line(self, text: str, timeout_s: float = 30.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for _, line in self.lines:
                if text in line:
                    return line
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.01)
        raise AssertionError(f"no stderr line with {text!r}: {self.stderr()}")

    def finish(self, timeout_s: float = 60.0) -> tuple[int, str]:
        """Wait for the exit (killed if it does not come); (exit status, all of stdout)."""
        try:
            self.proc.wait(timeout=timeout_s)
        finally:
            self.kill()
        self._reader.join(timeout=5)
        self._out_reader.join(timeout=5)
        return self.proc.returncode, "".join(self._out)

    def stderr(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture()
def robot():
    """A stand-in NAO of its own: the stand-in's robot, put to rest (crouched, limp) by one
    session, tips over within seconds, and the next session would rightly find it fallen."""
    from standin_process import StandinProcess

    with StandinProcess() as process:
        yield process


@pytest.fixture(scope="module")
def take_path(real_takes_dir):
    return real_takes_dir / TAKE


@pytest.fixture(scope="module")
def stand_rad():
    return NaoModel.load().stand_joints_rad()


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def assert_rate_limits_hold(q_cmd: np.ndarray) -> None:
    bad = [
        k
        for k in range(1, len(q_cmd))
        if not command_within_limits(q_cmd[k], q_cmd[k - 1], PERIOD_S)
    ]
    assert not bad, f"commands outside the limits at ticks {bad[:10]}"


def segments(mode: np.ndarray) -> list[tuple[int, int, int]]:
    """(mode, first tick, end tick) runs of the mode array."""
    edges = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [len(mode)]))
    return [(int(mode[a]), int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def test_deploy_imitates_a_take_like_run_ignores_garbage_and_keeps_a_replayable_record(
    robot, take_path, tmp_path
):
    take = read_mvnx(take_path)
    frames = held_then_played(take, HOLD_S)
    port = free_udp_port()
    record = tmp_path / "session"
    seconds = HOLD_S + take.duration_s + 0.1
    deploy = Command(
        "deploy", "--robot", robot.url, "--source", f"udp://127.0.0.1:{port}",
        "--seconds", f"{seconds:.2f}", "--json", "--record", str(record),
    )  # fmt: skip
    garbage = []
    try:
        deploy.wait_for_line("listening for the MVN stream")
        deploy.wait_for_line("tick 0 ")
        replayer = MvnReplayer("127.0.0.1", port)
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def interleave(sample, frame):
            if sample % 7 == 3:  # a stray datagram and a truncated pose between real ones
                pose = replayer.datagrams(frame, sample + 1, 0)[0]
                for packet in (b"not an MVN datagram", pose[: len(pose) // 2]):
                    junk.sendto(packet, ("127.0.0.1", port))
                    garbage.append(packet)

        replayer.play(frames, on_sample=interleave)
        code, out = deploy.finish()
    finally:
        deploy.kill()
    assert code == 0, deploy.stderr()
    result = json.loads(out)  # exactly one JSON object on stdout
    assert result["stop_reason"] == "duration"
    assert not result["fell"] and result["fall_time_s"] is None
    assert result["limit_violations"] == 0
    assert result["datagrams_rejected"] == len(garbage) > 0
    assert result["ticks"] > 0.9 * seconds / PERIOD_S
    assert result["latency_ms_median"] is not None

    offline = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "run", str(take_path), "--json"],
        capture_output=True, text=True, check=False, cwd=PROJECT_ROOT,
    )  # fmt: skip
    reference = json.loads(offline.stdout)
    assert abs(result["hand_error_mm"] - reference["hand_error_mm"]) <= 10.0, (
        result["hand_error_mm"],
        reference["hand_error_mm"],
    )

    # The record: every tick, every command inside the limits, and a take that `run` replays.
    log = read_robot_log(record)
    assert len(log["q_cmd_rad"]) == result["ticks"]
    assert_rate_limits_hold(log["q_cmd_rad"])
    session = json.loads((record / "session.json").read_text())
    assert session["status"] == "finished" and session["record"]["ticks"] == result["ticks"]
    human = read_mvnx(record / "human.mvnx")
    assert human.num_frames > 0.9 * len(frames)
    np.testing.assert_allclose(
        human.positions[-1], frames[human.num_frames - 1].positions_world_m, atol=1e-5
    )
    human_take = str(record / "human.mvnx")
    replay = subprocess.run(  # at 3x: it replays, no need to watch it all
        [sys.executable, "-m", "nao_imitation_env.cli", "run", human_take, "--speed", "3"]
        + ["--json"],
        capture_output=True, text=True, check=False, cwd=PROJECT_ROOT,
    )  # fmt: skip
    replayed = json.loads(replay.stdout)
    assert replayed["ticks"] > 0 and not replayed["fell"]


def test_stream_gap_holds_then_stands_then_imitates_again_and_ctrl_c_stops_safely(
    robot, take_path, tmp_path, stand_rad
):
    take = read_mvnx(take_path)
    frames = held_then_played(take, HOLD_S)
    split = int((HOLD_S + 2.0) * take.frame_rate)
    port = free_udp_port()
    record = tmp_path / "gap"
    deploy = Command(
        "deploy", "--robot", robot.url, "--source", f"udp://127.0.0.1:{port}",
        "--json", "--record", str(record),
    )  # fmt: skip
    try:
        deploy.wait_for_line("tick 0 ")
        with MvnReplayer("127.0.0.1", port) as replayer:
            replayer.play(frames[:split])
            time.sleep(3.0)
            replayer.play(frames[split:], first_sample=split)
        time.sleep(0.5)
        deploy.proc.send_signal(signal.SIGINT)
        code, out = deploy.finish()
    finally:
        deploy.kill()
    assert code == 0, deploy.stderr()
    result = json.loads(out)
    assert result["stop_reason"] == "interrupted"
    assert not result["fell"] and result["limit_violations"] == 0
    assert result["stream_stale_ticks"] >= 120  # the gap: 3 s less the 0.2 s before stale

    log = read_robot_log(record)
    q, mode, t = log["q_cmd_rad"], log["mode"], log["time_s"]
    assert_rate_limits_hold(q)
    runs = segments(mode)
    imitating = [r for r in runs if r[0] == 1]
    assert len(imitating) == 2, runs  # before the gap and after it
    gap = next(r for r in runs if r[0] == 0 and r[1] == imitating[0][2])
    a, b = gap[1], gap[2]
    # Hold: the last command stays until the stream has been silent 2 s (1.8 s after stale).
    hold_end = a + int(round(1.7 / PERIOD_S))
    assert np.ptp(q[a:hold_end], axis=0).max() < 1e-9
    # Then towards stand: the distance to stand never grows.
    distance = np.abs(q[hold_end + 1 : b] - stand_rad).max(axis=1)
    assert distance.size > 10 and np.all(np.diff(distance) <= 1e-9)
    assert t[b] - t[a] == pytest.approx(2.8, abs=0.3)
    assert np.all(log["stream_age_s"][a:b] >= 0.2) and log["stream_age_s"][b] < 0.2
    # The safe stop ends at stand.
    assert mode[-1] == 0
    np.testing.assert_allclose(q[-1], stand_rad, atol=0.02)
    lines = deploy.stderr()
    assert "Traceback" not in lines and "put the robot to rest" in out


def test_a_robot_killed_mid_run_is_noticed_within_half_a_second_and_deploy_exits_non_zero(
    robot, take_path
):
    deploy = Command("deploy", "--robot", robot.url, "--source", str(take_path), "--json")
    try:
        deploy.wait_for_line("imitating", timeout_s=60)
        killed_at = time.monotonic()
        robot.kill()
        code, out = deploy.finish(timeout_s=20)  # no hang
    finally:
        deploy.kill()
    assert code != 0
    result = json.loads(out)
    assert result["stop_reason"] == "robot_disconnected"
    assert result["stopped_at_monotonic_s"] - killed_at <= 0.5
    assert deploy.lines[-1][1].startswith("error: the robot disconnected"), deploy.stderr()
    assert "Traceback" not in deploy.stderr()


def test_nothing_listening_is_a_clear_error_within_five_seconds():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        url = f"tcp://127.0.0.1:{s.getsockname()[1]}"  # closed when the test connects
    deploy = Command("deploy", "--robot", url, "--source", "udp://127.0.0.1:0", "--json")
    code, out = deploy.finish()
    connecting = next(t for t, line in deploy.lines if "connecting to" in line)
    error_at, error = deploy.lines[-1]
    assert code == 1 and out == ""
    assert error_at - connecting <= 5.0
    assert url in error and "Traceback" not in deploy.stderr()


def test_a_malformed_robot_address_is_one_line_before_anything_listens():
    deploy = Command("deploy", "--robot", "http://nao.local:9559", "--source", "udp://127.0.0.1:0")
    code, out = deploy.finish()
    assert code == 1 and out == ""
    assert deploy.stderr().splitlines() == [
        "nao-imitate deploy: error: robot address 'http://nao.local:9559': expected "
        "tcp://HOST:PORT, e.g. tcp://192.168.1.12:9559"
    ]


def test_dry_run_says_so_on_every_status_line_sends_nothing_and_sigterm_stops_it(
    standin, take_path
):
    deploy = Command(
        "deploy", "--robot", standin.url, "--source", str(take_path), "--dry-run", "--json"
    )  # fmt: skip
    try:
        deploy.wait_for_line(" 2.0 s  tick", timeout_s=60)
        deploy.proc.send_signal(signal.SIGTERM)
        code, out = deploy.finish()
    finally:
        deploy.kill()
    assert code == 0, deploy.stderr()
    result = json.loads(out)
    assert result["stop_reason"] == "interrupted"
    status = [line for _, line in deploy.lines if " tick " in line]
    assert len(status) >= 3 and all("DRY RUN: no command sent" in line for line in status)
    assert result["dry_run"] and "nothing was sent" in result["transport_close"]


def test_run_listen_drives_the_simulated_nao_from_a_replayer(take_path):
    run = Command("run", "--listen", "0", "--seconds", "4", "--json")
    stream = None
    try:
        line = run.wait_for_line("listening for the MVN stream on UDP")
        port = line.rsplit(":", 1)[1]
        stream = Command("stream", str(take_path), "--to", f"127.0.0.1:{port}", "--hold", "1.5")
        code, out = run.finish()
    finally:
        run.kill()
        if stream is not None:
            stream.kill()
    assert code == 0, run.stderr()
    result = json.loads(out)
    assert result["stop_reason"] == "duration"
    assert not result["fell"] and result["limit_violations"] == 0
    assert result["hand_error_mm"] is not None and result["hand_error_mm"] < 30.0
    assert result["latency_ms_median"] is not None


def test_a_session_killed_outright_keeps_its_record_up_to_the_last_flush(take_path, tmp_path):
    record = tmp_path / "killed"
    run = Command("run", "--listen", "0", "--record", str(record))
    stream = None
    try:
        port = run.wait_for_line("listening for the MVN stream on UDP").rsplit(":", 1)[1]
        stream = Command("stream", str(take_path), "--to", f"127.0.0.1:{port}", "--hold", "2.5")
        run.wait_for_line("support double", timeout_s=30)  # imitating
        time.sleep(1.5)
        os.kill(run.proc.pid, signal.SIGKILL)  # no finally, no flush at the stop
        run.finish()
    finally:
        run.kill()
        if stream is not None:
            stream.kill()
    session = json.loads((record / "session.json").read_text())
    assert session["status"] == "running"  # it never finished
    log = read_robot_log(record)  # from the chunks: robot.npz was never joined
    assert not (record / "robot.npz").exists()
    ticks = len(log["time_s"])
    assert ticks >= 100 and np.all(np.diff(log["time_s"]) > 0)
    assert np.any(log["mode"] == 1)
    human = read_mvnx(record / "human.mvnx")  # complete up to its last flush
    assert human.num_frames >= 100


def test_a_recording_that_cannot_be_written_stops_and_the_robot_goes_on(robot, tmp_path):
    """A full disk in the middle of a session: the recording stops with a warning, keeps what it
    flushed before, and the session runs to its end as without a recording."""
    record = tmp_path / "full"
    seconds = 4.0
    deploy = Command(
        "deploy", "--robot", robot.url, "--source", str(PROJECT_ROOT / "mocap/demo/kick.mvnx"),
        "--seconds", f"{seconds}", "--json", "--record", str(record),
        # About a second of poses fits in human.mvnx, not two (:func:`file_size_limit`).
        preexec_fn=file_size_limit(150_000),
    )  # fmt: skip
    code, out = deploy.finish()
    assert code == 0, deploy.stderr()
    result = json.loads(out)
    assert result["stop_reason"] == "duration" and not result["fell"]
    assert result["limit_violations"] == 0 and result["ticks"] > 0.9 * seconds / PERIOD_S
    (warning,) = result["warnings"]
    assert warning == f"recording stopped: {record / 'human.mvnx'}: File too large"
    assert sum(warning in line for _, line in deploy.lines) == 1  # said once, on a status line
    session = json.loads((record / "session.json").read_text())
    assert session["status"] == "failed" and session["error"] == warning.split(": ", 1)[1]
    assert session["record"]["ticks"] == result["ticks"]
    # What was flushed before the failure stays readable and whole.
    log = read_robot_log(record)
    assert 0 < len(log["time_s"]) < result["ticks"] and np.all(np.diff(log["time_s"]) > 0)
    assert_rate_limits_hold(log["q_cmd_rad"])
    assert read_mvnx(record / "human.mvnx").num_frames > 0  # a complete take of what it kept
    assert not list(record.rglob(".*.tmp"))


def test_a_recording_folder_that_cannot_be_made_is_refused_before_connecting(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    deploy = Command(
        "deploy", "--robot", "tcp://127.0.0.1:9", "--source", "udp://127.0.0.1:0",
        "--record", str(blocker / "session"),
    )  # fmt: skip
    code, out = deploy.finish()
    assert code == 1 and out == ""
    assert deploy.stderr().splitlines() == [
        f"nao-imitate deploy: error: cannot record to {blocker / 'session'}: Not a directory"
    ]
