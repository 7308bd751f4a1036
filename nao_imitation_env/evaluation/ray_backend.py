"""The ``ray`` backend: each episode a Ray task, on a local Ray instance or a Ray cluster.

Ray schedules the tasks (one CPU each), retries a task whose worker died (``max_retries``) and
carries the inputs: the driver reads each take once and puts the parsed
:class:`~nao_imitation_env.human.take.Take` in the object store, and a policy file's bytes,
so workers need not see the files. Workers need the project installed (same version, same
Python); they run :func:`~.job.run_job`, so a row is the same as with the local backend. A
take that cannot be read becomes error rows on the driver, exactly as a local worker would
write them. A task whose retries ran out is yielded as ``lost``.
"""

from __future__ import annotations

import logging
import signal
import socket
import threading
from collections.abc import Iterator, Sequence

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.evaluation.job import EpisodeJob, error_row, run_job
from nao_imitation_env.evaluation.sweep import Result

INSTALL_HINT = "--backend ray needs Ray: pip install -e '.[cluster]' (or pip install ray)"


class RayBackendError(NaoImitationError):
    """Ray is not installed, or the Ray cluster cannot be reached."""


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raise :class:`RayBackendError` unless a TCP connection to a ``HOST:PORT`` (or
    ``ray://HOST:PORT``) cluster address opens within ``timeout_s``: at a wrong address
    ``ray.init`` retries for minutes. Other addresses (``auto``) are left to Ray."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return
    host = host.strip("[]")  # an IPv6 literal
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except (OSError, OverflowError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise RayBackendError(
            f"--ray-address {address}: no Ray cluster answers at {host}:{port} ({reason})"
        ) from None


def _episode_task(job: EpisodeJob, take, policy_data: bytes | None):
    return run_job(job, take=take, policy_data=policy_data)


class RayBackend:
    """Runs jobs as Ray tasks.

    Args:
        address: a Ray cluster (``auto``, ``HOST:6379``, ``ray://HOST:10001``); None starts a
            new local Ray instance for the sweep (or uses the one this process already
            started), even where a cluster runs on this machine.
        num_cpus: CPUs of a local instance (None: all).
        max_retries: times a task is run again after its worker died.
    """

    name = "ray"

    def __init__(
        self, address: str | None = None, num_cpus: int | None = None, max_retries: int = 3
    ) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise RayBackendError(INSTALL_HINT) from None
        self.address = address
        self.num_cpus = num_cpus
        self.max_retries = max_retries

    def _connect(self) -> bool:
        """Connect (or start a local instance); True if this call did, so it disconnects."""
        import ray

        if ray.is_initialized():
            return False
        if self.address is not None:
            _check_reachable(self.address)
        # ray.init makes SIGTERM exit at once; the sweep keeps its own handling (it reports).
        sigterm = signal.getsignal(signal.SIGTERM)
        try:
            ray.init(
                address=self.address or "local",  # "local": a new instance, not `ray start`'s
                num_cpus=None if self.address else self.num_cpus,
                include_dashboard=False if not self.address else None,
                log_to_driver=False,
                logging_level=logging.ERROR,
                configure_logging=True,
            )
        except Exception as exc:  # ConnectionError, ValueError, RuntimeError, ... by address kind
            text = " ".join(str(exc).split())[:300]
            where = f"--ray-address {self.address}" if self.address else "a local Ray instance"
            raise RayBackendError(f"{where}: cannot start or reach Ray: {text}") from None
        finally:
            if threading.current_thread() is threading.main_thread() and sigterm is not None:
                signal.signal(signal.SIGTERM, sigterm)
        return True

    def results(self, jobs: Sequence[EpisodeJob]) -> Iterator[Result]:
        import ray
        from ray.exceptions import RayTaskError

        from nao_imitation_env.human.mvnx import read_mvnx

        connected = self._connect()
        task = ray.remote(num_cpus=1, max_retries=self.max_retries)(_episode_task)
        pending: dict = {}
        try:
            takes: dict[str, object] = {}  # take file -> object ref, or the exception reading it
            policies: dict[str, object] = {}
            for i, job in enumerate(jobs):
                if job.take_file not in takes:
                    try:
                        takes[job.take_file] = ray.put(read_mvnx(job.take_file))
                    except Exception as exc:  # the same row a local worker writes
                        takes[job.take_file] = exc
                take = takes[job.take_file]
                if isinstance(take, Exception):
                    yield Result(i, error_row(job, take))
                    continue
                if job.policy != "none" and job.policy not in policies:
                    policies[job.policy] = _policy_bytes(job.policy)
                policy = policies.get(job.policy)
                pending[task.remote(job, take, policy)] = i
            takes.clear()  # the object store keeps each take until its tasks are done
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    i = pending.pop(ref)
                    try:
                        row, png = ray.get(ref)
                    except RayTaskError as exc:  # run_job itself failed (it catches episodes)
                        yield Result(i, error_row(jobs[i], exc.cause or exc))
                    except ray.exceptions.RayError as exc:  # worker or node died, retries spent
                        yield Result(i, lost=f"{type(exc).__name__}: the Ray worker was lost")
                    else:
                        yield Result(i, row, png)
        finally:
            if connected:
                # Ctrl-C or the consumer stopped: ending the job stops its unfinished tasks. (A
                # forced cancel of a task that is just finishing can abort Ray's core worker.)
                ray.shutdown()
            else:
                for ref in pending:
                    ray.cancel(ref)


def _policy_bytes(name: str):
    """The policy file's bytes in the object store (a missing file is the worker's error).

    An SB3 .zip trained behind an observation normalisation is refused: its normalisation is a
    second file, which the workers would not get; its ``policy.npz`` holds both."""
    import ray

    from nao_imitation_env.policy.errors import PolicyError
    from nao_imitation_env.policy.normalization import ObsNormalization
    from nao_imitation_env.policy.runner import policy_file

    path = policy_file(name)
    if path.suffix == ".zip" and not ObsNormalization.beside(path).is_identity:
        raise PolicyError(f"{path}: trained with observation normalisation; run its policy.npz")
    try:
        return ray.put(path.read_bytes())
    except OSError:
        return None
