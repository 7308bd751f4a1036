"""``DIR/episodes.jsonl``: every finished episode of a sweep, appended the moment it finishes.

One JSON object per line (a report row: an episode record, or an errored episode's identity
and ``error``), written unbuffered and synced, so a kill loses at most the line being written.
A line that cannot be written (a full disk) is cut off again and raises :class:`ReportError`:
the lines before it stay. Reading tolerates a torn last line (it is dropped, and cut off the
file before anything is appended); any other line that is not a JSON object is an error naming
the line.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from nao_imitation_env.evaluation.report import ReportError, check_episode, finite

JOURNAL = "episodes.jsonl"


class Journal:
    """The journal of the report folder ``out_dir``, open for appending (a context manager).

    Args:
        out_dir: the report folder (created).
        resume: keep the rows already there (:attr:`rows`); without it a journal that has rows
            is refused, so a new sweep never overwrites an earlier one's results.
    """

    def __init__(self, out_dir: str | os.PathLike, resume: bool = False) -> None:
        self.path = Path(out_dir) / JOURNAL
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ReportError(f"cannot create the report folder {self.path.parent}: {exc}") from exc
        self.rows, good_bytes = read_journal(self.path)
        if self.rows and not resume:
            raise ReportError(
                f"{self.path} holds {len(self.rows)} episodes of an earlier sweep: add --resume "
                "to continue it, or write to another --out folder"
            )
        try:
            # Unbuffered: nothing is left in a buffer to be written (or fail) later.
            self._file = open(self.path, "ab", buffering=0)  # noqa: SIM115 - closed in close()
            if self._file.tell() > good_bytes:  # a torn last line: cut it off
                self._file.truncate(good_bytes)
            if good_bytes and self.path.read_bytes()[good_bytes - 1 : good_bytes] != b"\n":
                self._write(b"\n")  # a complete last row that lost only its newline
        except OSError as exc:
            raise ReportError(f"cannot write {self.path}: {exc}") from exc

    def append(self, row: dict[str, Any]) -> None:
        """Write ``row`` as one line, synced to disk; :class:`ReportError` if it cannot be."""
        line = json.dumps(finite(row), separators=(",", ":")) + "\n"
        start = self._file.tell()
        try:
            self._write(line.encode("utf-8"))
            os.fsync(self._file.fileno())
        except OSError as exc:
            try:
                self._file.truncate(start)
            except OSError:
                pass  # a torn last line: dropped when the journal is read
            raise ReportError(
                f"cannot write {self.path}: {exc.strerror or exc} (the episodes journalled "
                "before are kept; --resume runs the others)"
            ) from exc

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:  # an unbuffered write may take part of it
            view = view[self._file.write(view) :]

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def read_journal(path: str | os.PathLike) -> tuple[list[dict[str, Any]], int]:
    """The rows of a journal (none if the file is missing) and the byte length of its
    complete lines. Each row is checked (:func:`~.report.check_episode`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], 0
    except OSError as exc:
        raise ReportError(f"cannot read {path}: {exc}") from exc
    rows: list[dict[str, Any]] = []
    good = 0
    lines = data.split(b"\n")
    for number, line in enumerate(lines, start=1):
        last = number == len(lines)
        if not line.strip():
            good += len(line) + (0 if last else 1)
            continue
        try:
            row = json.loads(line)
            if not isinstance(row, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            if last:  # torn by a kill while it was written
                break
            raise ReportError(f"{path}: line {number}: not a JSON object ({exc})") from None
        check_episode(row, f"{path}: line {number}")
        rows.append(row)
        good += len(line) + (0 if last else 1)
    return rows, good
