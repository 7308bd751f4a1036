"""Shared fixtures: where the real Xsens recordings are; an episode with the robot's soles and
joints recorded tick by tick; a take without its derivatives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import nao_imitation_env  # noqa: F401  (before any test module imports pinocchio: libqi first)

PROJECT_ROOT = Path(__file__).resolve().parents[1]


#: The per-frame derivatives of a take, which a transformed copy drops (they would not match).
DERIVATIVES = (
    "velocities",
    "accelerations",
    "angular_velocities",
    "angular_accelerations",
    "com_velocity",
    "com_acceleration",
)


def without_derivatives(take):
    """``take`` without its :data:`DERIVATIVES` (None)."""
    import dataclasses

    return dataclasses.replace(take, **dict.fromkeys(DERIVATIVES))


def play_recording(path: Path, take, speed: float, nao):
    """:func:`~nao_imitation_env.evaluation.episode.run_episode` of ``take`` (named by ``path``),
    seed 0: the record, the soles' world positions (T, 2, 3) and the joint angles (T, 24) at
    every tick."""
    import numpy as np

    from nao_imitation_env.evaluation.episode import run_episode

    soles, q_rad = [], []

    def on_tick(loop):
        soles.append(loop.truth.sole_world_m)
        q_rad.append(loop.truth.q_rad)

    record = run_episode(path, speed, seed=0, nao=nao, take=take, on_tick=on_tick)
    return record, np.array(soles), np.array(q_rad)


def takes_dir() -> Path:
    """The folder of real MVNX takes: ``NAO_IMITATION_TAKES`` or ``../shared/mocap``."""
    return Path(os.environ.get("NAO_IMITATION_TAKES", PROJECT_ROOT.parent / "shared" / "mocap"))


@pytest.fixture(scope="session")
def real_takes_dir() -> Path:
    path = takes_dir()
    if not any(path.glob("*.mvnx")):
        pytest.fail(f"no real MVNX takes in {path}: set NAO_IMITATION_TAKES to the folder of takes")
    return path


@pytest.fixture(scope="session")
def real_takes(real_takes_dir: Path) -> list[Path]:
    return sorted(real_takes_dir.glob("*.mvnx"))


@pytest.fixture(scope="module")
def standin():
    """A stand-in NAO in its own process (``tests/standin_process.py``), one per test module.

    Yields the :class:`StandinProcess`; ``standin.url`` is its ``tcp://127.0.0.1:PORT``.
    """
    from nao_imitation_env.standin.process import StandinProcess

    with StandinProcess() as process:
        yield process


@pytest.fixture(scope="module")
def standin_client(standin):
    """A second libqi client of the module's stand-in (the person watching the robot)."""
    import qi

    client = qi.Session()
    client.connect(standin.url)
    yield client
    client.close()


@pytest.fixture()
def standin_robot(standin_client):
    """(ALMotion, ALMemory, StandIn) of the stand-in, freshly reset."""
    standin = standin_client.service("StandIn")
    standin.reset()
    return standin_client.service("ALMotion"), standin_client.service("ALMemory"), standin


def file_size_limit(limit_bytes: int):
    """A ``preexec_fn`` for a child whose files cannot grow past ``limit_bytes``: a write past it
    fails with EFBIG (SIGXFSZ ignored), as one on a full disk fails with ENOSPC."""
    import resource
    import signal

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, resource.RLIM_INFINITY))

    return limited
