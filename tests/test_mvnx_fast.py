"""The fast MVNX reader equals the previous one (benchmarks/mvnx_reference.py) bit for bit, and its
decimal scanner equals ``float()`` bit for bit or hands the text to the general parser."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nao_imitation_env.evaluation.takes import bundled_takes
from nao_imitation_env.human.decimals import DecimalRows
from nao_imitation_env.human.mvnx import read_mvnx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from mvnx_reference import read_mvnx_reference  # noqa: E402

FIELDS = (
    "frame_rate", "times", "positions", "orientations", "velocities", "accelerations",
    "angular_velocities", "angular_accelerations", "joint_angles", "joint_angles_xzy", "com",
    "com_velocity", "com_acceleration", "foot_contacts", "frame_indices",
)  # fmt: skip


def bits(value):
    value = np.asarray(value)
    return (value.dtype.str, value.shape, value.tobytes())


def test_every_real_and_bundled_take_reads_bit_for_bit_as_before(real_takes):
    paths = list(real_takes) + bundled_takes()
    assert len(paths) >= 10
    for path in paths:
        new, old = read_mvnx(path), read_mvnx_reference(path)
        for name in FIELDS:
            a, b = getattr(new, name), getattr(old, name)
            assert (a is None) == (b is None), (path.name, name)
            if a is not None:
                assert bits(a) == bits(b), (path.name, name)
        assert list(new.calibration) == list(old.calibration)
        for kind, pose in old.calibration.items():
            assert bits(new.calibration[kind].positions) == bits(pose.positions)
            assert bits(new.calibration[kind].orientations) == bits(pose.orientations)
        assert new.points.keys() == old.points.keys()
        for segment, points in old.points.items():
            assert {k: bits(v) for k, v in new.points[segment].items()} == {
                k: bits(v) for k, v in points.items()
            }
        assert new.metadata == old.metadata


def scan(text: str, width: int = 64) -> np.ndarray | None:
    rows = DecimalRows(width)
    out = np.full((2, width), np.nan)
    rows.bind(out)
    n = rows.parse(text, 1)
    return None if n < 0 else out[1, :n]


decimal_tokens = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.floats(-1e4, 1e4).map(lambda v: f"{v:.6f}"),
    st.floats(-1e3, 1e3).map(lambda v: f"{v:.3e}"),
    st.integers(-(10**20), 10**20).map(str),
    st.from_regex(r"[+-]?[0-9]{0,17}\.?[0-9]{0,17}([eE][+-]?[0-9]{1,3})?", fullmatch=True).filter(
        bool
    ),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(decimal_tokens, max_size=64), st.sampled_from([" ", "\n\t", "  "]))
def test_scanner_equals_float_bit_for_bit_or_defers(tokens, separator):
    text = separator + separator.join(tokens) + separator
    got = scan(text)
    try:
        expected = np.array([float(t) for t in tokens])
    except ValueError:
        assert got is None  # not all numbers: the general parser reports it
        return
    if got is not None:
        assert bits(got) == bits(expected), text


@pytest.mark.parametrize(
    "text",
    ["1 2 x", "1,2", "nan", "inf 1", "1e400", "0x1p3", "1.0-2.0", "--1", "1e", ". 1", "1 2 3"],
)
def test_scanner_defers_what_it_does_not_parse_exactly(text):
    assert scan(text, width=2) is None


def test_scanner_rows_and_bounds():
    rows = DecimalRows(3)
    out = np.zeros((2, 3))
    rows.bind(out)
    assert rows.parse(" -0.000000 1.5\t2 ", 1) == 3
    assert np.signbit(out[1, 0]) and out[1].tolist() == [-0.0, 1.5, 2.0]
    assert rows.parse("", 0) == 0 and rows.parse("7", 0) == 1
    with pytest.raises(IndexError):
        rows.parse("1", 2)
    with pytest.raises(ValueError, match="columns"):
        rows.bind(np.zeros((2, 4)))
