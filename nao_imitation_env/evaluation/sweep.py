"""A sweep of episodes (takes x speeds x seeds) run by a backend, journalled as it goes.

A backend (:mod:`.local_backend`, :mod:`.ray_backend`) runs :func:`~.job.run_job` on its
workers and yields a :class:`Result` per job. :func:`run_sweep` drives it: it skips the
episodes already in the journal (``episodes.jsonl``, :mod:`.journal`), appends every row as it
arrives, writes the episode plots, and on Ctrl-C, SIGTERM or a lost worker returns what
finished and what did not run.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from nao_imitation_env.evaluation.job import EpisodeJob, episode_key
from nao_imitation_env.evaluation.journal import Journal
from nao_imitation_env.evaluation.report import ReportError
from nao_imitation_env.files import write_bytes_atomically


@dataclass(frozen=True)
class Result:
    """What a backend yields per job: ``row`` (finished or errored) and its plot, or ``lost``:
    why the episode did not finish (its worker died and retries ran out)."""

    index: int
    row: dict[str, Any] | None = None
    plot_png: bytes | None = None
    lost: str | None = None


class Backend(Protocol):
    """Runs jobs somewhere and yields a :class:`Result` per job as each finishes. On Ctrl-C
    (KeyboardInterrupt) or when the consumer stops early it stops its workers."""

    name: str

    def results(self, jobs: Sequence[EpisodeJob]) -> Iterator[Result]: ...


@dataclass
class SweepOutcome:
    """``rows``: finished and errored episodes (resumed ones included), in job order;
    ``not_run``: identity and ``reason`` of the others; ``resumed``: rows from the journal;
    ``signal``: the signal that stopped the sweep (SIGINT for Ctrl-C, SIGTERM), else None."""

    rows: list[dict[str, Any]]
    not_run: list[dict[str, Any]]
    resumed: int = 0
    signal: int | None = None

    @property
    def interrupted(self) -> bool:
        return self.signal is not None


class _Interrupts:
    """While active, SIGINT and SIGTERM raise KeyboardInterrupt, except inside :meth:`atomic`,
    which defers them to its end (so a row is in both the journal and the outcome, or in
    neither); an error raised inside it wins over a deferred signal. A SIGINT that was ignored
    (a background job) stays ignored. Main thread only."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._atomic = False
        self._pending = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(signum) is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame) -> None:
        self.signum = signum
        if self._atomic:
            self._pending = True
            return
        raise KeyboardInterrupt

    @contextmanager
    def atomic(self) -> Iterator[None]:
        self._atomic = True
        try:
            yield
        finally:
            self._atomic = False
            pending, self._pending = self._pending, False
        # Reached only if the block succeeded: its own error says more than a deferred signal.
        if pending:
            raise KeyboardInterrupt


def run_sweep(
    jobs: Sequence[EpisodeJob],
    backend: Backend,
    journal: Journal,
    on_result: Callable[[int], object] | None = None,
) -> SweepOutcome:
    """Run the jobs not yet in ``journal`` (finished rows in it are kept; errored ones run
    again), appending each row to it as it arrives; plots go next to it.

    Ctrl-C or SIGTERM stops the backend and returns what finished (``signal`` says which). A
    row or plot that cannot be written stops it too and raises :class:`ReportError` (the rows
    journalled before stay). ``on_result(n)`` is told of n more rows (a progress bar's
    ``update``), the resumed ones first."""
    out = journal.path.parent
    keys = [episode_key(job.identity()) for job in jobs]
    wanted = set(keys)
    done = {
        episode_key(row): row
        for row in journal.rows
        if "error" not in row and episode_key(row) in wanted
    }
    todo = [i for i, key in enumerate(keys) if key not in done]
    rows: dict[int, dict[str, Any]] = {i: done[k] for i, k in enumerate(keys) if k in done}
    lost: dict[int, str] = {}
    if done and on_result is not None:
        on_result(len(done))
    with _Interrupts() as interrupts:
        try:
            # closing(): an error here (a journal that cannot be written) stops the workers now.
            with closing(backend.results([jobs[i] for i in todo])) as results:
                for result in results:
                    i = todo[result.index]
                    if result.row is None:
                        lost[i] = result.lost or "lost"
                        continue
                    with interrupts.atomic():
                        journal.append(result.row)
                        rows[i] = result.row
                    if result.plot_png is not None:
                        _write_plot(out / jobs[i].plot_name, result.plot_png)
                    if on_result is not None:
                        on_result(1)
        except KeyboardInterrupt:
            interrupts.signum = interrupts.signum or signal.SIGINT
        else:
            interrupts.signum = None
    not_run = [
        jobs[i].identity() | {"reason": lost.get(i, "interrupted")}
        for i in range(len(jobs))
        if i not in rows
    ]
    return SweepOutcome(
        rows=[rows[i] for i in sorted(rows)],
        not_run=not_run,
        resumed=len(done),
        signal=interrupts.signum,
    )


def _write_plot(path: Path, png: bytes) -> None:
    try:
        write_bytes_atomically(path, png)
    except OSError as exc:
        raise ReportError(
            f"cannot write {path}: {exc.strerror or exc} (the episodes journalled are kept; "
            "--resume runs the others)"
        ) from exc
