"""One episode of a sweep (:class:`EpisodeJob`) and the report row it becomes.

:func:`run_job` runs a job in the calling process and returns its row: the episode record
(:meth:`ClosedLoop.result`) after the job's identity, or, when the take cannot be read or the
episode raises, the identity with ``error``, one line that names the file, what went wrong and
where. Backends call it on their workers, so a row is the same whichever backend ran it.

A row's key (:func:`episode_key`) is ``KEY_FIELDS``, each read with its ``KEY_DEFAULTS`` value
where a record has no such field. It names the take and the policy by their contents, not by
their paths: the same file reached by another path is the same episode, and a take or policy
rewritten in place (a policy trained again) is a new one.
"""

from __future__ import annotations

import functools
import io
import os
import traceback
from dataclasses import dataclass, field
from typing import Any

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.evaluation.episode import EpisodeConfig, run_episode
from nao_imitation_env.files import sha256_of_files
from nao_imitation_env.human.mvnx import take_name
from nao_imitation_env.policy.runner import policy_sha256

#: What makes two rows the same episode (resume skips a job whose key is in the journal).
KEY_FIELDS: tuple[str, ...] = (
    "take",
    "take_sha256",
    "speed",
    "seed",
    "world",
    "policy_sha256",
    "control_rate_hz",
)
#: Values of key fields a record may lack (written before the field existed).
KEY_DEFAULTS: dict[str, Any] = {"world": "nominal"}
#: Longest ``error`` text kept (a message quoting a whole file stays readable).
MAX_ERROR_CHARS = 400


@dataclass(frozen=True)
class EpisodeJob:
    """One episode of a sweep.

    Attributes:
        take_file: the MVNX file, as the user named it (its ``take_name`` names
            the episode).
        speed: playback speed.
        seed: seed of start offsets, pushes and sensor noise.
        policy: "none" or the path of a residual policy file.
        config: the simulation settings.
        plot: whether to render the episode's CoM/CoP plot.
        take_sha256: the take file's SHA-256, read when the job is made ("" if the file
            cannot be read: the episode then errors).
        policy_sha256: the policy's (:func:`~nao_imitation_env.policy.runner.policy_sha256`),
            None for no policy, "" if it cannot be read.
    """

    take_file: str
    speed: float
    seed: int
    policy: str = "none"
    config: EpisodeConfig = EpisodeConfig()
    plot: bool = False
    take_sha256: str = field(init=False)
    policy_sha256: str | None = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "take_sha256", _take_sha256(self.take_file))
        object.__setattr__(self, "policy_sha256", _policy_sha256(self.policy))

    @property
    def take(self) -> str:
        return take_name(self.take_file)

    @property
    def world(self) -> Any:
        return getattr(self.config, "world", KEY_DEFAULTS["world"])

    @property
    def plot_name(self) -> str:
        """The plot's file, relative to the report folder (the world named unless nominal)."""
        world = "" if self.world == KEY_DEFAULTS["world"] else f"_{self.world}"
        return f"episodes/{self.take}_{self.speed:g}x_seed{self.seed}{world}.png"

    def identity(self) -> dict[str, Any]:
        """The fields that say which episode this is (report fields, then the key's)."""
        return {
            "take": self.take,
            "speed": float(self.speed),
            "seed": int(self.seed),
            "policy": self.policy,
            "take_file": self.take_file,
            "take_sha256": self.take_sha256,
            "policy_sha256": self.policy_sha256,
            "world": self.world,
            "control_rate_hz": self.config.control_rate_hz,
        }

    def describe(self) -> str:
        return f"{self.take_file} at {self.speed:g}x seed {self.seed}"


def _take_sha256(path: str) -> str:
    """The take file's SHA-256, "" if it cannot be read; read again only when the file's
    inode, size or modification time change (a sweep makes many jobs of one take)."""
    try:
        stat = os.stat(path)
    except OSError:
        return ""
    return _cached_sha256(path, (stat.st_ino, stat.st_size, stat.st_mtime_ns))


@functools.lru_cache(maxsize=1024)
def _cached_sha256(path: str, version: tuple) -> str:
    try:
        return sha256_of_files(path)
    except OSError:
        return ""


def _policy_sha256(path: str) -> str | None:
    """None for no policy; else :func:`policy_sha256`, "" if it cannot be read."""
    if path == "none":
        return None
    try:
        return policy_sha256(path)
    except OSError:
        return ""


def episode_key(row: dict[str, Any]) -> tuple:
    """The key of a row or record: its ``KEY_FIELDS`` (defaults where absent)."""
    values = (row.get(f, KEY_DEFAULTS.get(f)) for f in KEY_FIELDS)
    return tuple(float(v) if isinstance(v, int | float) else v for v in values)


# -- one episode, in a worker ------------------------------------------------------------------
class _WorkerCache:
    """What a worker process keeps between episodes: the loaded model and policies."""

    def __init__(self) -> None:
        self.nao = None
        self.policies: dict[str, Any] = {}

    def model(self):
        if self.nao is None:
            from nao_imitation_env.robot import NaoModel

            self.nao = NaoModel.load()
        return self.nao

    def policy(self, name: str, data: bytes | None):
        if name == "none":
            return None
        if name not in self.policies:
            from nao_imitation_env.evaluation.policy import load_policy

            self.policies[name] = load_policy(name, data)
        return self.policies[name]


_CACHE = _WorkerCache()


def run_job(
    job: EpisodeJob, take=None, policy_data: bytes | None = None
) -> tuple[dict[str, Any], bytes | None]:
    """Run ``job`` here; its row and its plot's PNG bytes (None without a plot or on error).

    ``take``: the take already read (else read from ``job.take_file``); ``policy_data``: the
    policy file's bytes (else read from ``job.policy``). Never raises for a failing episode:
    any exception becomes the row's ``error``."""
    progress: dict[str, float] = {}

    def watch(loop) -> None:
        if loop.source is not None:
            progress["take_time_s"] = (loop.sim.time_s - loop.source.start_s) * loop.speed

    plot = io.BytesIO() if job.plot else None
    try:
        record = run_episode(
            job.take_file,
            job.speed,
            job.seed,
            _CACHE.policy(job.policy, policy_data),
            nao=_CACHE.model(),
            config=job.config,
            plot_path=plot,
            on_tick=watch,
            take=take,
        )
    except Exception as exc:  # every failure is a row: the sweep goes on
        return error_row(job, exc, progress.get("take_time_s")), None
    record["policy"] = job.policy  # the name as given, also when loaded from bytes
    return job.identity() | record, None if plot is None else plot.getvalue()


def error_row(job: EpisodeJob, exc: BaseException, take_time_s: float | None = None) -> dict:
    """The row of a job that failed with ``exc``: its identity and ``error``."""
    return job.identity() | {"error": error_message(job, exc, take_time_s)}


def error_message(job: EpisodeJob, exc: BaseException, take_time_s: float | None = None) -> str:
    """One line: the file, what went wrong, where (the take time and the code line for an
    unexpected exception; a user-caused error's message says where itself)."""
    text = " ".join(str(exc).split())
    if isinstance(exc, NaoImitationError):
        what = text or type(exc).__name__
    else:
        what = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        where = [f"take time {take_time_s:.2f} s"] if take_time_s is not None else []
        line = _code_line(exc)
        if line:
            where.append(f"in {line}")
        if where:
            what += f" ({', '.join(where)})"
    if not what.startswith(job.take_file):
        what = f"{job.describe()}: {what}"
    if len(what) > MAX_ERROR_CHARS:
        what = what[: MAX_ERROR_CHARS - 3] + "..."
    return what


def _code_line(exc: BaseException) -> str:
    """``package/module.py:LINE`` of the innermost frame in this project (else the innermost)."""
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return ""
    ours = [f for f in frames if f"{os.sep}nao_imitation_env{os.sep}" in f.filename]
    frame = (ours or frames)[-1]
    path = frame.filename
    if ours:
        path = path[path.rindex(f"{os.sep}nao_imitation_env{os.sep}") + 1 :]
    else:
        path = os.path.basename(path)
    return f"{path}:{frame.lineno}"
