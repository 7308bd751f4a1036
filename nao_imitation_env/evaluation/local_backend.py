"""The ``local`` backend: episodes in a pool of processes on this machine (one per core).

Workers are spawned (each loads its own model once) and ignore SIGINT: Ctrl-C reaches the
sweep, which then stops them, so an episode is never cut off half-written. A worker that dies
(killed, out of memory) breaks the pool; the episodes it had not finished are yielded as
``lost``. One worker runs the episodes in this process.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from nao_imitation_env.evaluation.job import EpisodeJob, run_job
from nao_imitation_env.evaluation.sweep import Result


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalBackend:
    """Runs jobs on ``workers`` processes of this machine (1: in this process)."""

    name = "local"

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))

    def results(self, jobs: Sequence[EpisodeJob]) -> Iterator[Result]:
        if self.workers == 1 or len(jobs) <= 1:
            for i, job in enumerate(jobs):
                row, png = run_job(job)
                yield Result(i, row, png)
            return
        pool = ProcessPoolExecutor(
            min(self.workers, len(jobs)),
            mp_context=mp.get_context("spawn"),
            initializer=_ignore_sigint,
        )
        finished = False
        try:
            futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
            for future in as_completed(futures):
                try:
                    row, png = future.result()
                except BrokenProcessPool:
                    yield Result(futures[future], lost="a worker process died (killed?)")
                    continue
                yield Result(futures[future], row, png)
            finished = True
        finally:
            if finished:
                pool.shutdown(wait=True)
            else:  # Ctrl-C or the consumer stopped: stop the running episodes now
                pool.shutdown(wait=False, cancel_futures=True)
                for process in mp.active_children():
                    process.terminate()
                for process in mp.active_children():
                    process.join(5.0)
