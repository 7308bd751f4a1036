"""Output files: written whole, with the permissions a plain ``open(..., "w")`` would give."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from nao_imitation_env.evaluation.report import write_report
from nao_imitation_env.files import write_text_atomically
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.mvnx_writer import write_mvnx
from nao_imitation_env.human.synth import generate


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_text_is_written_whole_with_the_umask_mode(tmp_path, umask_022):
    path = tmp_path / "new" / "note.md"
    write_text_atomically(path, "ångström – 1\n")
    assert path.read_text(encoding="utf-8") == "ångström – 1\n"
    assert _mode(path) == 0o644
    assert [p.name for p in path.parent.iterdir()] == ["note.md"]  # no temporary file left


_WRITE_PAST_THE_LIMIT = """
import resource, signal, sys
from nao_imitation_env.files import write_text_atomically

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (10_000, resource.RLIM_INFINITY))
try:
    write_text_atomically(sys.argv[1], "new\\n" * 10_000)
except OSError as exc:
    print(exc.strerror)
"""


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "note.md"
    path.write_text("old\n")
    script = subprocess.run(
        [sys.executable, "-c", _WRITE_PAST_THE_LIMIT, str(path)],
        capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    assert script.stdout.strip() == "File too large"
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["note.md"]


def test_takes_and_reports_are_readable_by_others(tmp_path, umask_022):
    take_path = tmp_path / "squat.mvnx"
    write_mvnx(generate("squat", rate_hz=30.0), take_path)
    assert _mode(take_path) == 0o644
    assert read_mvnx(take_path).num_frames > 0
    write_report(tmp_path / "report", [])
    for name in ("report.json", "report.md"):
        assert _mode(tmp_path / "report" / name) == 0o644


_FILL_UNTIL_FULL = """
import resource, signal, sys
from nao_imitation_env.human.mvnx_writer import MvnxAppender
from nao_imitation_env.human.synth import generate

take = generate("kick", 60.0)
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), resource.RLIM_INFINITY))
out = MvnxAppender(sys.argv[1], 60.0)
flushed = 0
def add(i):
    arrays = {"position": take.positions[i], "orientation": take.orientations[i]}
    out.add(float(take.times[i]), arrays)

for i in range(take.num_frames):
    add(i)
    if i % 10 == 9:
        try:
            out.flush()
        except OSError as exc:
            print(flushed, exc.strerror)
            break
        flushed = i + 1
# Space again (the limit lifted): the frames after the lost ones are appended to those kept.
resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
for k in range(i + 1, i + 21):
    add(k)
out.close()
print(i + 1)
"""


def test_a_take_recorded_until_the_disk_is_full_keeps_every_frame_flushed(tmp_path):
    """The appender's file stays a complete MVNX of the frames flushed before a write failed
    (here the process's file-size limit: EFBIG, as a full disk's ENOSPC)."""
    path = tmp_path / "human.mvnx"
    script = subprocess.run(
        [sys.executable, "-c", _FILL_UNTIL_FULL, str(path), "60000"],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    first, second = script.stdout.splitlines()
    flushed, reason = first.split(maxsplit=1)
    flushed, lost_until = int(flushed), int(second)
    assert reason == "File too large" and 0 < flushed < lost_until
    take = read_mvnx(path)
    kept = list(range(flushed)) + list(range(lost_until, lost_until + 20))
    assert take.num_frames == len(kept)
    np.testing.assert_array_equal(take.frame_indices, kept)
    np.testing.assert_allclose(take.positions, generate("kick", 60.0).positions[kept], atol=1e-6)
