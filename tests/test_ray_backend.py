"""The Ray backend: the same report as the local process pool, and retries of killed workers.

One local Ray instance (2 CPUs) for the module; real episodes in MuJoCo on short takes.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT
from test_sweep import DEMO, children, evaluate, journal_lines, still_alive_after

from nao_imitation_env.evaluation.job import EpisodeJob
from nao_imitation_env.evaluation.journal import Journal
from nao_imitation_env.evaluation.local_backend import LocalBackend
from nao_imitation_env.evaluation.ray_backend import RayBackend
from nao_imitation_env.evaluation.report import build_report, load_report
from nao_imitation_env.evaluation.sweep import run_sweep
from nao_imitation_env.policy.mlp import MlpPolicy

TIMING = ("step_ms_median", "step_ms_p99")


def descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        kids = children(todo.pop())
        found += kids
        todo += kids
    return found


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


@pytest.fixture(scope="module")
def ray_address():
    """A local Ray instance with 2 CPUs; after the module, Ray and all its processes are gone."""
    import ray

    ray.init(
        address="local",  # a new instance, whatever else runs on this machine
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.ERROR,
    )
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        processes = [pid for pid in descendants(os.getpid()) if b"ray" in cmdline(pid)]
        assert len(processes) >= 3  # GCS, raylet, workers...
        ray.shutdown()
        assert not still_alive_after(processes, 30.0), "Ray left processes running"


@pytest.fixture()
def truncated(real_takes_dir, tmp_path) -> Path:
    path = tmp_path / "truncated.mvnx"
    path.write_bytes((real_takes_dir / "Meri-020.mvnx").read_bytes()[:30_000])
    return path


def without_timing(value):
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def test_ray_report_equals_local_report(ray_address, real_takes_dir, truncated, tmp_path):
    meri = str(real_takes_dir / "Meri-020.mvnx")
    policy = MlpPolicy.random().save(tmp_path / "policy")  # a policy.npz folder
    jobs = [
        EpisodeJob(meri, 1.0, 0, plot=True),
        EpisodeJob(meri, 2.0, 1, plot=True),
        EpisodeJob(str(DEMO / "single_leg_stance_left.mvnx"), 3.0, 0),
        EpisodeJob(str(truncated), 1.0, 0),
        # Workers load the policy from its bytes in the object store (Ray) or the file (local).
        EpisodeJob(meri, 1.5, 0, policy=str(policy)),
    ]
    reports = {}
    for name, backend in (("local", LocalBackend(2)), ("ray", RayBackend())):
        with Journal(tmp_path / name) as journal:
            outcome = run_sweep(jobs, backend, journal)
        assert not outcome.not_run and not outcome.interrupted
        assert len(journal_lines(tmp_path / name)) == len(jobs)
        reports[name] = build_report(outcome.rows)
    local, ray = reports["local"], reports["ray"]
    assert without_timing(ray) == without_timing(local)
    rows = {e["take"]: e for e in ray["episodes"] if e["policy"] == "none"}
    with_policy = [e for e in ray["episodes"] if e["policy"] != "none"]
    assert len(with_policy) == 1 and "error" not in with_policy[0]
    assert rows["single_leg_stance_left"]["ticks"] > 50  # the episode really ran
    assert rows["single_leg_stance_left"]["fell"] is False
    assert rows["truncated"]["error"].startswith(f"{truncated}: truncated or malformed XML")
    for job in jobs[:2]:  # the workers' plots came back to the driver
        plot = (tmp_path / "ray" / job.plot_name).read_bytes()
        assert len(plot) > 10_000 and plot == (tmp_path / "local" / job.plot_name).read_bytes()


def test_evaluate_on_a_running_cluster_retries_a_killed_worker(ray_address, tmp_path):
    """``--ray-address`` of a running Ray instance; a worker killed in the middle of an episode
    is replaced and its episode run again: the report has every episode."""
    out = tmp_path / "out"
    process = evaluate(
        DEMO / "kick.mvnx", DEMO / "squat.mvnx", "--speeds", "2", "--no-plots",
        "--backend", "ray", "--ray-address", ray_address, "--out", out,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    killed = None
    deadline = time.monotonic() + 300
    while killed is None and time.monotonic() < deadline and process.poll() is None:
        for pid in descendants(os.getpid()):
            if cmdline(pid).startswith(b"ray::_episode_task"):
                os.kill(pid, signal.SIGKILL)
                killed = pid
                break
        time.sleep(0.02)
    stdout, stderr = process.communicate(timeout=300)
    assert killed is not None, "no Ray task seen running"
    assert process.returncode == 0, stderr
    report = load_report(out / "report.json")
    assert {e["take"] for e in report["episodes"]} == {"kick", "squat"}
    assert report["not_run"] == [] and len(journal_lines(out)) == 2
    assert all("error" not in e and e["ticks"] > 100 for e in report["episodes"])


def test_ctrl_c_on_a_cluster_keeps_what_finished(ray_address, tmp_path):
    out = tmp_path / "out"
    process = evaluate(
        DEMO / "squat.mvnx", DEMO / "kick.mvnx", "--speeds", "1.5,2", "--seeds", "2",
        "--no-plots", "--backend", "ray", "--ray-address", ray_address, "--out", out,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while not journal_lines(out):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    report = load_report(out / "report.json")
    assert report["episodes"] and report["not_run"]
    assert len(report["episodes"]) + len(report["not_run"]) == 8
    assert len(journal_lines(out)) == len(report["episodes"])
    assert "Traceback" not in stderr


def test_without_ray_the_backend_says_how_to_install_it(real_takes_dir, tmp_path):
    code = (
        "import sys; sys.modules['ray'] = None\n"  # as if Ray were not installed
        "from nao_imitation_env.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    take = str(real_takes_dir / "Meri-020.mvnx")
    result = subprocess.run(
        [sys.executable, "-c", code, "evaluate", take, "--backend", "ray", "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=PROJECT_ROOT, timeout=120,
    )  # fmt: skip
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "nao-imitate evaluate: error: --backend ray needs Ray: pip install -e '.[cluster]' "
        "(or pip install ray)"
    ]
    result = evaluate(take, "--ray-address", "auto", "--out", tmp_path)
    assert result.returncode == 1 and "--ray-address needs --backend ray" in result.stderr


def test_a_cluster_address_where_nothing_answers_is_an_error_at_once(tmp_path):
    """Not Ray's minutes of retries: one line naming the address, before any episode."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"  # closed before evaluate connects
    for given in (address, f"ray://{address}"):
        started = time.monotonic()
        result = evaluate(
            DEMO / "kick.mvnx", "--backend", "ray", "--ray-address", given, "--no-plots",
            "--out", tmp_path / "out",
        )  # fmt: skip
        assert result.returncode == 1 and time.monotonic() - started < 60
        assert result.stderr.strip().splitlines()[-1] == (
            f"nao-imitate evaluate: error: --ray-address {given}: no Ray cluster answers at "
            f"{address} (Connection refused)"
        )
        assert journal_lines(tmp_path / "out") == []
