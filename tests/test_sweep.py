"""Evaluation that loses nothing: the journal, --resume, error rows, Ctrl-C and killed workers.

Real episodes in MuJoCo through ``nao-imitate evaluate``, on short takes: the 4-frame real take
Meri-020 and bundled demo takes played fast.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT, file_size_limit

from nao_imitation_env.evaluation.job import EpisodeJob, episode_key, error_row
from nao_imitation_env.evaluation.journal import JOURNAL, Journal, read_journal
from nao_imitation_env.evaluation.report import ReportError, check_episode, load_report
from nao_imitation_env.evaluation.sweep import _Interrupts
from nao_imitation_env.evaluation.takes import resolve_takes

DEMO = PROJECT_ROOT / "mocap" / "demo"


@pytest.fixture(scope="module")
def meri(real_takes_dir) -> Path:
    return real_takes_dir / "Meri-020.mvnx"


@pytest.fixture()
def truncated(meri, tmp_path) -> Path:
    """The first 30 kB of a real take: cut off in the middle of a frame."""
    path = tmp_path / "truncated.mvnx"
    path.write_bytes(meri.read_bytes()[:30_000])
    return path


def as_in_a_terminal() -> None:
    """SIGINT handled as by a terminal's foreground job, also when the tests run as a background
    job (whose children inherit an ignored SIGINT, which ``evaluate`` keeps ignoring)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def evaluate(*args, **popen) -> subprocess.CompletedProcess | subprocess.Popen:
    command = [sys.executable, "-m", "nao_imitation_env.cli", "evaluate", *map(str, args)]
    if popen:
        popen.setdefault("preexec_fn", as_in_a_terminal)
        return subprocess.Popen(command, cwd=PROJECT_ROOT, text=True, **popen)
    return subprocess.run(command, capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=600)


def journal_lines(out: Path) -> list[str]:
    path = out / JOURNAL
    return path.read_text().splitlines() if path.exists() else []


def children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def pool_workers(pid: int) -> list[int]:
    """The multiprocessing workers among ``pid``'s children."""
    found = []
    for child in children(pid):
        try:
            if b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes():
                found.append(child)
        except OSError:
            continue
    return found


def still_alive_after(pids: list[int], seconds: float = 10.0) -> list[int]:
    deadline = time.monotonic() + seconds
    while [p for p in pids if alive(p)] and time.monotonic() < deadline:
        time.sleep(0.1)
    return [p for p in pids if alive(p)]


def test_every_episode_is_journalled_and_resume_runs_none_again(meri, tmp_path):
    out = tmp_path / "out"
    takes = (meri, DEMO / "left_arm_raise.mvnx")
    first = evaluate(*takes, "--speeds", "2,3", "--jobs", "2", "--out", out)
    assert first.returncode == 0, first.stderr
    lines = journal_lines(out)
    assert len(lines) == 4
    rows = [json.loads(line) for line in lines]
    for row in rows:
        check_episode(row)
    assert {(r["take"], r["speed"]) for r in rows} == {
        (t.stem, s) for t in takes for s in (2.0, 3.0)
    }
    report = (out / "report.json").read_text()
    markdown = (out / "report.md").read_text()

    (out / "report.json").unlink()
    (out / "report.md").unlink()
    again = evaluate(*takes, "--speeds", "2,3", "--jobs", "2", "--out", out, "--resume")
    assert again.returncode == 0, again.stderr
    assert "resumed: 4 episodes" in again.stdout
    assert journal_lines(out) == lines  # nothing ran again
    assert (out / "report.json").read_text() == report  # to the last digit, timings included
    assert (out / "report.md").read_text() == markdown

    # A wider sweep resumed: only the new seed runs; the report has all of them.
    wider = evaluate(
        *takes, "--speeds", "2,3", "--seeds", "2", "--jobs", "1", "--out", out, "--resume"
    )
    assert wider.returncode == 0, wider.stderr
    assert journal_lines(out)[:4] == lines and len(journal_lines(out)) == 8
    assert len(load_report(out / "report.json")["episodes"]) == 8
    # Robots no sweep drew yet: seeds A..B-1.
    fresh = evaluate(
        *takes, "--speeds", "2,3", "--seeds", "2:3", "--jobs", "1", "--out", out, "--resume"
    )
    assert fresh.returncode == 0, fresh.stderr
    assert [json.loads(line)["seed"] for line in journal_lines(out)[8:]] == [2] * 4
    assert {e["seed"] for e in load_report(out / "report.json")["episodes"]} == {2}
    for bad, says in (
        ("0", "must be at least 1"),
        ("3:3", "0 <= A < B"),
        ("a:b", "N or A:B"),
        ("1:4294967297", "seeds must be below 2**32"),
        ("99999999999999999999", "seeds must be below 2**32"),
        ("1000001", "1 takes x 3 speeds x 1000001 seeds = 3000003 episodes: more than 1000000"),
    ):
        refused = evaluate(meri, "--seeds", bad, "--out", tmp_path / "bad")
        assert refused.returncode == 1 and says in refused.stderr, refused.stderr

    # Without --resume an earlier sweep's journal is never overwritten.
    refused = evaluate(meri, "--out", out)
    assert refused.returncode == 1
    assert "--resume" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    assert len(journal_lines(out)) == 12


def test_a_torn_last_line_is_dropped_on_resume(meri, tmp_path):
    out = tmp_path / "out"
    result = evaluate(meri, "--speeds", "1,2", "--no-plots", "--out", out)
    assert result.returncode == 0, result.stderr
    lines = journal_lines(out)
    # The process was killed while it wrote the second row: half a line at the end.
    (out / JOURNAL).write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])
    rows, _ = read_journal(out / JOURNAL)
    assert [r["speed"] for r in rows] == [json.loads(lines[0])["speed"]]
    result = evaluate(meri, "--speeds", "1,2", "--no-plots", "--out", out, "--resume")
    assert result.returncode == 0, result.stderr
    assert "resumed: 1 episodes" in result.stdout
    now = journal_lines(out)
    assert len(now) == 2 and now[0] == lines[0]
    assert all(json.loads(line) for line in now)  # the torn half was cut off, not appended to
    assert len(load_report(out / "report.json")["episodes"]) == 2

    # A broken line that is not the last one is not silently skipped.
    (out / JOURNAL).write_text(lines[0][:40] + "\n" + lines[1] + "\n")
    with pytest.raises(ReportError, match=f"{JOURNAL}: line 1: not a JSON object"):
        Journal(out, resume=True)


def test_resume_knows_a_take_by_its_contents_not_its_path(meri, tmp_path):
    out = tmp_path / "out"
    take = tmp_path / "takes" / "meri.mvnx"
    take.parent.mkdir()
    take.write_bytes(meri.read_bytes())
    first = evaluate(take, "--speeds", "1,2", "--no-plots", "--out", out)
    assert first.returncode == 0, first.stderr
    lines = journal_lines(out)
    assert len(lines) == 2

    # The same file named another way (relative to the working folder, through "..").
    other = os.path.relpath(tmp_path / "takes" / ".." / "takes" / "meri.mvnx", PROJECT_ROOT)
    again = evaluate(other, "--speeds", "1,2", "--no-plots", "--out", out, "--resume")
    assert again.returncode == 0, again.stderr
    assert "resumed: 2 episodes" in again.stdout
    assert journal_lines(out) == lines
    assert [e["take_file"] for e in load_report(out / "report.json")["episodes"]] == [str(take)] * 2

    # The file rewritten in place (exported again): its episodes run again, on the new file.
    take.write_bytes(meri.read_bytes() + b"\n")
    rewritten = evaluate(take, "--speeds", "1,2", "--no-plots", "--out", out, "--resume")
    assert rewritten.returncode == 0, rewritten.stderr
    assert "resumed" not in rewritten.stdout
    now = [json.loads(line) for line in journal_lines(out)]
    assert len(now) == 4 and len({row["take_sha256"] for row in now}) == 2
    report = load_report(out / "report.json")["episodes"]
    assert [e["take_sha256"] for e in report] == [now[2]["take_sha256"]] * 2


def evaluate_with_disk_space(limit_bytes: int, *args) -> subprocess.CompletedProcess:
    """``evaluate`` whose files cannot grow past ``limit_bytes`` (:func:`file_size_limit`)."""
    command = [sys.executable, "-m", "nao_imitation_env.cli", "evaluate", *map(str, args)]
    return subprocess.run(
        command, capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=600,
        preexec_fn=file_size_limit(limit_bytes),
    )  # fmt: skip


def test_a_full_disk_stops_the_sweep_keeping_every_episode_journalled(tmp_path):
    out = tmp_path / "out"
    sweep = (DEMO / "squat.mvnx", DEMO / "kick.mvnx", "--speeds", "2,3", "--seeds", "2")
    full = evaluate_with_disk_space(2000, *sweep, "--jobs", "2", "--no-plots", "--out", out)
    assert full.returncode == 1
    (error,) = [line for line in full.stderr.splitlines() if "error" in line]
    assert error == (
        f"nao-imitate evaluate: error: cannot write {out / JOURNAL}: File too large (the "
        "episodes journalled before are kept; --resume runs the others)"
    )
    assert "Traceback" not in full.stderr
    kept = journal_lines(out)
    assert 1 <= len(kept) < 8 and (out / JOURNAL).read_text().endswith("\n")
    for line in kept:
        check_episode(json.loads(line))  # whole rows only: the one that failed is cut off
    assert not (out / "report.json").exists()

    # Room again: the rest runs and the report covers them all.
    resumed = evaluate(*sweep, "--jobs", "2", "--no-plots", "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert journal_lines(out)[: len(kept)] == kept and len(journal_lines(out)) == 8
    assert len(load_report(out / "report.json")["episodes"]) == 8


def test_a_report_that_cannot_be_written_is_one_error_and_resume_writes_it(tmp_path):
    out = tmp_path / "out"
    sweep = (DEMO / "squat.mvnx", "--speeds", "2,3", "--no-plots", "--out", out)
    full = evaluate_with_disk_space(2000, *sweep)
    assert full.returncode == 1 and len(journal_lines(out)) == 2
    assert full.stderr.strip().splitlines()[-1] == (
        f"nao-imitate evaluate: error: cannot write {out / 'report.json'}: File too large (the "
        f"episodes are in {out / JOURNAL}; --resume writes it)"
    )
    assert not (out / "report.json").exists() and not list(out.glob(".*.tmp"))
    resumed = evaluate(*sweep, "--resume")
    assert resumed.returncode == 0 and "resumed: 2 episodes" in resumed.stdout
    assert len(load_report(out / "report.json")["episodes"]) == 2


def test_two_takes_of_one_name_are_refused_and_one_file_runs_once(tmp_path):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
    (tmp_path / "a" / "kick.mvnx").write_bytes((DEMO / "kick.mvnx").read_bytes())
    (tmp_path / "b" / "kick.mvnx").write_bytes((DEMO / "kick_fast.mvnx").read_bytes())
    out = tmp_path / "out"
    refused = evaluate(tmp_path / "a", tmp_path / "b", "--out", out)
    assert refused.returncode == 1
    assert refused.stderr.strip().splitlines() == [
        f"nao-imitate evaluate: error: {tmp_path / 'b' / 'kick.mvnx'}: another take is also "
        f"named 'kick' ({tmp_path / 'a' / 'kick.mvnx'}); episodes are named by their take, "
        "so rename one"
    ]
    assert not out.exists()
    # The same file by two names, and a folder holding it: one take.
    a = tmp_path / "a"
    assert resolve_takes([a / "kick.mvnx", a / ".." / "a" / "kick.mvnx", a]) == [a / "kick.mvnx"]


def test_a_policy_is_known_by_its_contents(tmp_path):
    take = str(DEMO / "kick.mvnx")
    policy = tmp_path / "policy.npz"
    policy.write_bytes((PROJECT_ROOT / "policies" / "ppo_lean_x" / "policy.npz").read_bytes())
    job = EpisodeJob(take, 2.0, 0, policy=str(policy))
    assert job.policy_sha256 and job.take_sha256
    assert EpisodeJob(take, 2.0, 0).policy_sha256 is None
    # The folder holding it, or the file by another path: the same episode.
    for same in (str(tmp_path), str(tmp_path / "." / "policy.npz")):
        assert episode_key(EpisodeJob(take, 2.0, 0, policy=same).identity()) == episode_key(
            job.identity()
        )
    # Trained again into the same file: another episode.
    policy.write_bytes(policy.read_bytes() + b"\0")
    for same_file in (str(policy), str(tmp_path)):
        assert EpisodeJob(take, 2.0, 0, policy=same_file).policy_sha256 != job.policy_sha256
    # Unreadable: no digest to match (the episode becomes an error row).
    assert EpisodeJob(take, 2.0, 0, policy=str(tmp_path / "missing.npz")).policy_sha256 == ""
    assert EpisodeJob(str(tmp_path / "missing.mvnx"), 2.0, 0).take_sha256 == ""


def test_an_unreadable_take_is_an_error_row_and_the_others_run(meri, truncated, tmp_path):
    out = tmp_path / "out"
    missing_frames = tmp_path / "empty.mvnx"
    missing_frames.write_text("")
    result = evaluate(meri, truncated, missing_frames, "--speeds", "1,2", "--out", out)
    assert result.returncode == 1
    report = load_report(out / "report.json")
    rows = report["episodes"]
    assert len(rows) == 6
    good = [r for r in rows if r["take"] == "Meri-020"]
    assert len(good) == 2 and all("error" not in r and r["fell"] is False for r in good)
    bad = [r for r in rows if "error" in r]
    assert {r["take"] for r in bad} == {"truncated", "empty"} and len(bad) == 4
    for row in bad:
        assert row["error"].startswith(row["take_file"] + ": ")
        assert "\n" not in row["error"] and "Traceback" not in row["error"]
    assert "truncated or malformed XML" in next(r for r in bad if r["take"] == "truncated")["error"]
    summary = report["summary"]
    assert (summary["episodes"], summary["errors"], summary["not_run"]) == (2, 4, 0)
    assert summary["takes"] == ["Meri-020", "empty", "truncated"]
    assert [g["errors"] for g in summary["by_speed"]] == [2, 2]
    text = (out / "report.md").read_text()
    assert "## Errors" in text and "Errors: 4" in text
    assert sum(line.startswith("| truncated |") for line in text.splitlines()) == 2
    assert f"{truncated}: truncated or malformed XML" in text
    # What a person reads: one line per distinct error, no Python repr, no traceback.
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 2 and all(line.endswith("(2 episodes)") for line in errors)
    assert "Traceback" not in result.stderr and "{'error'" not in result.stderr + result.stdout


def test_an_episode_that_raises_is_an_error_row(meri, tmp_path):
    """A real SB3 policy trained for another observation loads, then fails at its first step."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import PPO

    class Other(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    policy = tmp_path / "other_env_policy.zip"
    PPO("MlpPolicy", Other(), n_steps=8, batch_size=8, device="cpu").save(policy)
    out = tmp_path / "out"
    result = evaluate(
        meri, DEMO / "squat.mvnx", "--speeds", "2", "--policy", policy, "--no-plots",
        "--jobs", "1", "--out", out,
    )  # fmt: skip
    assert result.returncode == 1
    rows = load_report(out / "report.json")["episodes"]
    assert len(rows) == 2 and all("error" in r for r in rows)
    for row in rows:
        assert row["policy"] == str(policy)
        error = row["error"]
        assert error.startswith(f"{row['take_file']} at 2x seed 0: ValueError: ")
        assert "take time 0.00 s" in error and "in nao_imitation_env/" in error
        assert "\n" not in error
    assert "Traceback" not in result.stderr


def test_error_rows_name_the_code_line_of_an_unexpected_exception():
    job = EpisodeJob("mocap/x.mvnx", 1.5, 2)
    try:
        {}["missing"]
    except KeyError as exc:
        row = error_row(job, exc, take_time_s=1.234)
    assert row["error"].startswith(
        "mocap/x.mvnx at 1.5x seed 2: KeyError: 'missing' (take time 1.23"
    )
    assert "test_sweep.py:" in row["error"]
    assert episode_key(row) == episode_key(job.identity())
    check_episode(row)


def run_until_first_episode(out: Path, *args) -> subprocess.Popen:
    """Start a sweep of 8 demo episodes on two workers; return once one has finished."""
    process = evaluate(
        DEMO / "squat.mvnx", DEMO / "kick.mvnx", "--speeds", "2,3", "--seeds", "2",
        "--jobs", "2", "--no-plots", "--out", out, *args,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while not journal_lines(out):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    return process


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_keeps_what_finished_and_lists_the_rest(tmp_path, signum, status):
    out = tmp_path / "out"
    process = run_until_first_episode(out)
    workers = pool_workers(process.pid)
    assert len(workers) == 2
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == status, stderr
    report = load_report(out / "report.json")
    finished, not_run = report["episodes"], report["not_run"]
    assert finished and not_run and len(finished) + len(not_run) == 8
    assert len(journal_lines(out)) == len(finished)
    assert all(r["reason"] == "interrupted" for r in not_run)
    assert report["summary"]["not_run"] == len(not_run)
    assert "## Not run" in (out / "report.md").read_text()
    assert "episodes not run" in stderr and "Traceback" not in stderr
    assert not still_alive_after(workers)  # the workers were stopped
    if signum != signal.SIGINT:
        return
    # --resume runs exactly the episodes that did not finish.
    result = evaluate(
        DEMO / "squat.mvnx", DEMO / "kick.mvnx", "--speeds", "2,3", "--seeds", "2",
        "--jobs", "2", "--no-plots", "--out", out, "--resume",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert len(journal_lines(out)) == 8
    report = load_report(out / "report.json")
    assert len(report["episodes"]) == 8 and report["not_run"] == []


def test_a_journal_error_during_ctrl_c_is_the_error_not_an_interrupt():
    # Ctrl-C while a row is being journalled is deferred to the row's end; if the row could not
    # be written (a full disk), that error is what the sweep reports, and the signal is recorded.
    with _Interrupts() as interrupts:
        try:
            with interrupts.atomic():
                os.kill(os.getpid(), signal.SIGINT)
                raise ReportError("cannot write episodes.jsonl")
        except KeyboardInterrupt:
            pytest.fail("the deferred Ctrl-C replaced the journal's error")
        except ReportError as exc:
            assert "cannot write" in str(exc)
        else:
            pytest.fail("the journal's error was lost")
        assert interrupts.signum == signal.SIGINT
        with interrupts.atomic():  # nothing deferred is left over
            pass
        with pytest.raises(KeyboardInterrupt):
            with interrupts.atomic():
                os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_killed_worker_keeps_what_finished(tmp_path):
    out = tmp_path / "out"
    process = run_until_first_episode(out)
    workers = pool_workers(process.pid)
    assert len(workers) == 2
    os.kill(workers[0], signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 1, stderr
    report = load_report(out / "report.json")
    assert report["episodes"] and report["not_run"]
    assert len(report["episodes"]) + len(report["not_run"]) == 8
    assert len(journal_lines(out)) == len(report["episodes"])
    assert any("worker process died" in r["reason"] for r in report["not_run"])
    assert not still_alive_after(workers)
