"""Output files: written whole, with the permissions a plain ``open(..., "w")`` would give."""

from __future__ import annotations

import os
import stat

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


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "note.md"
    path.write_text("old\n")
    with pytest.raises(TypeError):
        write_text_atomically(path, None)  # type: ignore[arg-type]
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
