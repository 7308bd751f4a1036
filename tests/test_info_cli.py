"""``nao-imitate info``: one JSON object per file, a readable summary, one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from nao_imitation_env.cli import main as cli

DEMO = Path(__file__).resolve().parents[1] / "mocap" / "demo"


def raw_facts(path: Path) -> dict:
    """Frames, rate and per-frame elements of a file, counted in the raw text."""
    text = path.read_text(encoding="utf-8")
    frames = re.findall(r'<frame [^>]*type="normal"[^>]*>(.*?)</frame>', text, re.S)
    return {
        "frames": len(frames),
        "frame_rate": float(re.search(r'frameRate="([^"]*)"', text).group(1)),
        "mvnx_version": int(re.search(r'<mvnx [^>]*version="(\d+)"', text).group(1)),
        "elements": re.findall(r"<(\w+)>", frames[0]),
        "last_time_ms": float(re.findall(r'<frame time="([^"]*)"', text)[-1]),
        "first_time_ms": float(
            re.search(r'<frame time="([^"]*)"[^>]*type="normal"', text).group(1)
        ),
    }


def test_json_has_the_documented_keys_and_true_values(real_takes, capsys):
    for path in real_takes:
        assert cli(["info", str(path), "--json"]) == 0
        out = capsys.readouterr().out
        assert out.count("\n") == 1, "exactly one JSON object on one line"
        info = json.loads(out)
        raw = raw_facts(path)
        assert info["frames"] == raw["frames"]
        assert info["frame_rate"] == raw["frame_rate"]
        assert info["mvnx_version"] == raw["mvnx_version"]
        expected_s = (raw["last_time_ms"] - raw["first_time_ms"]) / 1000.0
        assert abs(info["duration_s"] - expected_s) < 1e-9
        read = [f.split("(")[0] for f in info["fields"]]
        assert set(read) | set(info["ignored_fields"]) == set(raw["elements"])
        assert {"orientation", "position", "jointAngle", "centerOfMass"} <= set(read)
        assert info["has_foot_contacts"] == ("footContacts" in raw["elements"])
        assert len(info["segments"]) == 23 and len(info["joints"]) == 22
        assert info["calibration_poses"] and info["mvn_version"]


def test_human_readable_summary(real_takes, capsys):
    path = real_takes[0]
    assert cli(["info", str(path)]) == 0
    out = capsys.readouterr().out
    raw = raw_facts(path)
    assert f"{raw['frames']} frames at {raw['frame_rate']:g} Hz" in out
    assert f"MVNX v{raw['mvnx_version']}" in out and not out.lstrip().startswith("{")


def test_synthetic_take_says_it_is_synthetic(capsys):
    assert cli(["info", str(DEMO / "kick.mvnx"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "SYNTHETIC" in info["comment"] and info["has_foot_contacts"]
    assert info["fields"] == [
        "orientation",
        "position",
        "footContacts",
        "jointAngle",
        "centerOfMass",
    ]


def test_broken_file_gives_one_line_and_exit_1(tmp_path, real_takes):
    data = real_takes[0].read_bytes()
    broken = tmp_path / "cut.mvnx"
    broken.write_bytes(data[: len(data) // 2])
    result = subprocess.run(
        [sys.executable, "-m", "nao_imitation_env.cli", "info", str(broken), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "cut.mvnx" in lines[0] and "truncated" in lines[0]


def test_missing_file(tmp_path, capsys):
    assert cli(["info", str(tmp_path / "nope.mvnx")]) == 1
    err = capsys.readouterr().err
    assert "nope.mvnx" in err and "cannot open" in err
