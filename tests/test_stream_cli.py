"""``nao-imitate listen`` and ``nao-imitate stream`` end to end, as subprocesses on loopback."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
import threading

import numpy as np
import pytest

from nao_imitation_env.human.listener import MvnListener
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.replayer import MvnReplayer

CLI = [sys.executable, "-m", "nao_imitation_env.cli"]


def start_listen(*options: str) -> tuple[subprocess.Popen, int]:
    """``nao-imitate listen --port 0 ...``; returns the process and the port it bound."""
    proc = subprocess.Popen(
        [*CLI, "listen", "--port", "0", *options],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = proc.stderr.readline()
    match = re.fullmatch(r"listening on 127\.0\.0\.1:(\d+)\n", first)
    if match is None:
        proc.kill()
        pytest.fail(f"listen did not start: {first!r} {proc.communicate()}")
    return proc, int(match.group(1))


def read_line(proc: subprocess.Popen) -> dict:
    """The next JSON line, with a watchdog so a hung process fails the test instead."""
    timer = threading.Timer(20.0, proc.kill)
    timer.start()
    try:
        line = proc.stdout.readline()
    finally:
        timer.cancel()
    assert line, f"listen ended early: {proc.stderr.read()}"
    return json.loads(line)


def assert_line_is(line: dict, frame, sample: int, joints_from=None) -> None:
    f32 = np.float32
    assert line["sample"] == sample
    assert line["time_ms"] == round(frame.time_s * 1000)
    np.testing.assert_array_equal(f32(line["positions"]), frame.positions_world_m.astype(f32))
    np.testing.assert_array_equal(f32(line["orientations"]), frame.orientations_wxyz.astype(f32))
    if joints_from is None:
        assert line["joint_angles"] is None and line["com"] is None
    else:
        np.testing.assert_allclose(line["joint_angles"], joints_from.joint_angles_rad, rtol=2e-6,
                                   atol=1e-7)  # fmt: skip
        np.testing.assert_array_equal(f32(line["com"]), joints_from.com_world_m.astype(f32))


@pytest.fixture(scope="module")
def take(real_takes_dir):
    return read_mvnx(real_takes_dir / "test_mocap.mvnx")


def test_listen_json_prints_one_line_per_pose_sample(take):
    proc, port = start_listen("--frames", "4", "--timeout", "30", "--json")
    first = dataclasses.replace(take.frame(0), joint_angles_rad=None, com_world_m=None)
    with MvnReplayer("127.0.0.1", port) as replayer:
        replayer.send_frame(first, 0)  # no joint angles or CoM yet: null
        replayer.send_frame(take.frame(1), 1)
        lines = [read_line(proc), read_line(proc)]
        for i in (2, 3):
            replayer.send_frame(take.frame(i), i)
            lines.append(read_line(proc))
    assert proc.wait(20) == 0, proc.stderr.read()
    assert_line_is(lines[0], first, 0)
    for i in (1, 2, 3):
        assert_line_is(lines[i], take.frame(i), i, joints_from=take.frame(i))
    assert set(lines[0]) == {
        "sample",
        "time_ms",
        "positions",
        "orientations",
        "joint_angles",
        "com",
    }
    assert np.shape(lines[1]["positions"]) == (23, 3) and np.shape(lines[1]["joint_angles"]) == (
        22, 3)  # fmt: skip
    assert proc.stdout.read() == ""  # exactly --frames lines


def test_listen_summary_reports_frames_and_loss(take):
    proc, port = start_listen("--frames", "3", "--timeout", "30")
    with MvnReplayer("127.0.0.1", port) as replayer:
        for sample in (0, 1, 3):  # sample 2 lost
            replayer.send_frame(take.frame(sample), sample)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    total = out.strip().splitlines()[-1]
    assert re.search(r"^total .* frames 3 .* lost 1 .* rejected 0", total), total


def test_listen_timeout_without_frames_is_an_error():
    proc, port = start_listen("--timeout", "0.3", "--json")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and out == ""
    assert f"no MVN pose sample received on UDP 127.0.0.1:{port} within 0.3 s" in err
    assert "Traceback" not in err


def test_stream_sends_every_frame_of_a_take(take, real_takes_dir):
    samples = {}
    with MvnListener(
        port=0, on_sample=lambda s: samples.__setitem__(s.frame.sample, s)
    ) as listener:
        done = subprocess.run(
            [*CLI, "stream", str(real_takes_dir / "test_mocap.mvnx"), "--to",
             f"127.0.0.1:{listener.port}", "--speed", "3"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        n = take.num_frames
        assert f"sent {n} samples ({3 * n} datagrams" in done.stderr
        # the last sample complete: every datagram before it has been processed too
        assert listener.wait_for_sample(n - 2, timeout_s=10.0, complete=True) is not None
        stats = listener.stats()
    assert (stats.samples, stats.lost, stats.rejected) == (n, 0, 0)
    assert sorted(samples) == list(range(n))
    for i in range(n):
        assert samples[i].complete
        frame, sent = samples[i].frame, take.frame(i)
        np.testing.assert_array_equal(frame.positions_world_m, sent.positions_world_m.astype("f4"))
        np.testing.assert_array_equal(frame.orientations_wxyz, sent.orientations_wxyz.astype("f4"))
        np.testing.assert_allclose(frame.joint_angles_rad, sent.joint_angles_rad, rtol=1e-6,
                                   atol=1e-7)  # fmt: skip
        np.testing.assert_array_equal(frame.com_world_m, sent.com_world_m.astype("f4"))
        assert frame.time_s == round(sent.time_s * 1000) / 1000


def test_stream_rate_resamples_the_take_as_a_240_hz_suit_streams_it(take, real_takes_dir):
    with MvnListener(port=0) as listener:
        done = subprocess.run(
            [*CLI, "stream", str(real_takes_dir / "test_mocap.mvnx"), "--to",
             f"127.0.0.1:{listener.port}", "--speed", "3", "--rate", "240"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        n = int(round(take.duration_s * 240)) + 1  # the same span, four frames per frame
        assert "at 240 Hz (resampled from 60 Hz)" in done.stderr
        assert f"sent {n} samples ({3 * n} datagrams" in done.stderr
        last = listener.wait_for_sample(n - 2, timeout_s=10.0, complete=True)
        stats = listener.stats()
    assert (stats.samples, stats.lost, stats.rejected) == (n, 0, 0)
    assert last.frame.time_s == pytest.approx(take.times[-1], abs=1e-3)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--to", "127.0.0.1:9763", "--rate", "0"], "--rate 0.0: must be a frame rate"),
        (["--to", "127.0.0.1"], "expected HOST:PORT"),
        (["--to", "127.0.0.1:99999"], "outside 1..65535"),
        (["--to", "127.0.0.1:9763", "--speed", "0"], "--speed 0.0: must be a positive number"),
    ],
)
def test_stream_bad_arguments_are_one_line_errors(real_takes_dir, args, words):
    done = subprocess.run(
        [*CLI, "stream", str(real_takes_dir / "test_mocap.mvnx"), *args],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.startswith("nao-imitate stream: error:") and words in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_stream_missing_file_is_a_clear_error(tmp_path):
    done = subprocess.run(
        [*CLI, "stream", str(tmp_path / "nope.mvnx"), "--to", "127.0.0.1:9763"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 1 and "nope.mvnx" in done.stderr and "Traceback" not in done.stderr
