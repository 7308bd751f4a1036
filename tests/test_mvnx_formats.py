"""MVNX files as other MVN versions and tools write them, built by editing the real takes in
../shared/mocap (written to tmp_path): gzip, no calibration frames, extra and missing elements,
props, MVN 2019+ finger tracking, truncation. Each reads to the same arrays as the original, or
fails with an MvnxError naming the file and where."""

from __future__ import annotations

import gzip
import json
import re
from pathlib import Path

import numpy as np
import pytest

from nao_imitation_env.cli import main as cli
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.evaluation.takes import resolve_takes
from nao_imitation_env.human.mvnx import MvnxError, read_mvnx, take_name

DEMO = Path(__file__).resolve().parents[1] / "mocap" / "demo"
_FRAME = re.compile(r"[ \t]*<frame ([^>]*)>(.*?)</frame>\n?", re.S)
ARRAYS = (
    "times", "positions", "orientations", "velocities", "accelerations", "angular_velocities",
    "angular_accelerations", "joint_angles", "joint_angles_xzy", "com", "com_velocity",
    "com_acceleration", "foot_contacts", "frame_indices",
)  # fmt: skip


def assert_same_take(a, b, frames=slice(None)) -> None:
    """Every array of ``a`` equals ``b``'s (frames ``frames`` of it) bit for bit."""
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if y is None:
            assert x is None, name
            continue
        np.testing.assert_array_equal(x, y[frames], err_msg=name, strict=True)


def v4_takes(real_takes) -> list[Path]:
    return [p for p in real_takes if 'version="4"' in p.read_text(encoding="utf-8")[:3000]]


@pytest.fixture(scope="module")
def base(real_takes) -> Path:
    """The smallest real full-body v4 take."""
    takes = [p for p in v4_takes(real_takes) if "UpperBody" not in p.read_text()[:3000]]
    return min(takes or v4_takes(real_takes), key=lambda p: p.stat().st_size)


def edit_frames(text: str, edit, kinds=("normal",)) -> str:
    """``text`` with each <frame> body of the given types replaced by edit(attributes, body)."""

    def replace(match: re.Match) -> str:
        attributes, body = match.group(1), match.group(2)
        kind = re.search(r'type="([^"]*)"', attributes).group(1)
        if kind not in kinds:
            return match.group(0)
        return match.group(0).replace(body, edit(attributes, body), 1)

    return _FRAME.sub(replace, text)


def test_gzip_takes_read_like_the_plain_file(tmp_path, real_takes):
    for path in real_takes:
        packed = tmp_path / f"{path.stem}.mvnx.gz"
        packed.write_bytes(gzip.compress(path.read_bytes()))
        assert_same_take(read_mvnx(packed), read_mvnx(path))
        assert take_name(packed) == path.stem == take_name(path)
    # Compressed content is recognised by its bytes, whatever the name says.
    odd = tmp_path / "named_plain.mvnx"
    odd.write_bytes(gzip.compress(real_takes[0].read_bytes()))
    assert read_mvnx(odd).num_frames == read_mvnx(real_takes[0]).num_frames


def test_truncated_gzip_names_the_file_and_the_last_frame(tmp_path, base):
    packed = gzip.compress(base.read_bytes())
    for fraction in (0.3, 0.9, 0.999):
        broken = tmp_path / f"cut_{fraction}.mvnx.gz"
        broken.write_bytes(packed[: int(len(packed) * fraction)])
        with pytest.raises(MvnxError) as info:
            read_mvnx(broken)
        message = str(info.value)
        assert broken.name in message
        assert "truncated or corrupt gzip" in message or "truncated or malformed XML" in message
        assert re.search(r"after frame \d+ \(time \d+ ms\)", message), message
    garbage = tmp_path / "garbage.mvnx.gz"
    garbage.write_bytes(packed[:10] + bytes(range(256)) * 4)
    with pytest.raises(MvnxError, match=r"garbage.mvnx.gz: truncated or corrupt gzip"):
        read_mvnx(garbage)


def test_truncated_plain_file_names_the_line(tmp_path, base):
    data = base.read_bytes()
    cut = data[: len(data) // 2]
    broken = tmp_path / "half.mvnx"
    broken.write_bytes(cut)
    with pytest.raises(MvnxError) as info:
        read_mvnx(broken)
    assert re.search(r"half.mvnx: truncated or malformed XML after frame \d+", str(info.value))
    line = cut.count(b"\n") + 1
    assert f"line {line}" in str(info.value)


def test_info_and_run_accept_gzip_takes(tmp_path, capsys):
    """``info`` and ``run`` read a .mvnx.gz; the episode is named without ``.mvnx.gz``."""
    text = (DEMO / "weight_shift_left.mvnx").read_text(encoding="utf-8")
    frames = [m for m in _FRAME.finditer(text) if 'type="normal"' in m.group(1)]
    short = text[: frames[90].start()] + text[frames[-1].end() :]  # 1.5 s of it
    packed = tmp_path / "short_shift.mvnx.gz"
    packed.write_bytes(gzip.compress(short.encode()))
    assert cli(["info", str(packed), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 90 and info["file"] == str(packed)
    assert resolve_takes([tmp_path]) == [packed]
    cli(["run", "--json", str(packed)])
    record = json.loads(capsys.readouterr().out)
    assert record["take"] == "short_shift" and record["ticks"] > 0


def test_a_take_that_starts_mid_motion_without_calibration_frames(tmp_path, real_takes):
    for path in v4_takes(real_takes) + [p for p in real_takes if p not in v4_takes(real_takes)]:
        text = path.read_text(encoding="utf-8")
        frames = list(_FRAME.finditer(text))
        normal = [m for m in frames if 'type="normal"' in m.group(1)]
        skip = len(normal) // 3
        kept = normal[skip:]
        cut = text[: frames[0].start()] + "".join(m.group(0) for m in kept)
        cut += text[normal[-1].end() :]
        excerpt = tmp_path / f"mid_{path.name}"
        excerpt.write_text(cut, encoding="utf-8")
        take = read_mvnx(excerpt)
        assert take.calibration == {}
        assert_same_take(take, read_mvnx(path), slice(skip, None))
        assert take.start_s > 0 and take.frame_indices[0] == read_mvnx(path).frame_indices[skip]


def test_extra_elements_and_attributes_are_ignored(tmp_path, base):
    text = base.read_text(encoding="utf-8")
    extra = text.replace("<segments>", '<sensors><sensor label="Pelvis"/></sensors><segments>', 1)
    extra = extra.replace('type="normal">', 'type="normal" newAttribute="x">')
    extra = edit_frames(
        extra,
        lambda a, body: (
            body + "<sensorFreeAcceleration>1 2 3</sensorFreeAcceleration>"
            "<somethingNew><nested>4 5</nested></somethingNew>"
            "<jointAngleErgo>1 2 3 4 5 6</jointAngleErgo>"
        ),
    )
    extra = extra.replace("</subject>", "<futureBlock><frame>not a frame</frame></futureBlock>"
                          "</subject>")  # fmt: skip
    path = tmp_path / "extra.mvnx"
    path.write_text(extra, encoding="utf-8")
    take = read_mvnx(path)
    assert_same_take(take, read_mvnx(base))
    assert "somethingNew" in take.metadata.frame_elements


def test_optional_elements_may_be_absent_required_ones_may_not(tmp_path, base):
    text = base.read_text(encoding="utf-8")
    no_velocity = re.sub(r"<velocity>[^<]*</velocity>", "", text)
    path = tmp_path / "no_velocity.mvnx"
    path.write_text(no_velocity, encoding="utf-8")
    take, full = read_mvnx(path), read_mvnx(base)
    assert take.velocities is None
    np.testing.assert_array_equal(take.positions, full.positions, strict=True)
    np.testing.assert_array_equal(take.joint_angles, full.joint_angles, strict=True)
    first = re.search(r'<frame time="([^"]*)" index="([^"]*)" type="normal"', text)
    for element in ("position", "orientation"):
        missing = edit_frames(
            text, lambda a, body, e=element: re.sub(rf"<{e}>[^<]*</{e}>", "", body)
        )
        path = tmp_path / f"no_{element}.mvnx"
        path.write_text(missing, encoding="utf-8")
        with pytest.raises(MvnxError) as info:
            read_mvnx(path)
        assert str(info.value) == (
            f"{path}: frame {first.group(2)} (time {first.group(1)} ms): <{element}> is missing"
        )
        assert isinstance(info.value, NaoImitationError)


def _with_prop(attributes: str, body: str) -> str:
    """One more segment's values at the end of every per-segment element (a prop)."""
    for element, values in (("orientation", " 1 0 0 0"), ("position", " 0.5 0.25 1")):
        body = re.sub(rf"(<{element}>[^<]*)(</{element}>)", rf"\g<1>{values}\g<2>", body)
    for element in ("velocity", "acceleration", "angularVelocity", "angularAcceleration"):
        body = re.sub(rf"(<{element}>[^<]*)(</{element}>)", r"\g<1> 0 0 0\g<2>", body)
    return body


def test_props_are_dropped(tmp_path, real_takes):
    """MVN 2019+ lists a prop as one more <segment> and adds its values to every frame."""
    for path in v4_takes(real_takes):
        text = path.read_text(encoding="utf-8")
        prop = text.replace('segmentCount="23"', 'segmentCount="24"')
        prop = prop.replace(
            "</segments>",
            '<segment label="Prop1" id="24"><points><point label="pProp1">'
            "<pos_b>0 0 0</pos_b></point></points></segment></segments>",
            1,
        )
        prop = edit_frames(prop, _with_prop, kinds=("normal", "identity", "tpose", "tpose-isb"))
        out = tmp_path / f"prop_{path.name}"
        out.write_text(prop, encoding="utf-8")
        take, original = read_mvnx(out), read_mvnx(path)
        assert_same_take(take, original)
        assert "Prop1" not in take.segment_names
        for kind, pose in original.calibration.items():
            np.testing.assert_array_equal(take.calibration[kind].positions, pose.positions)


FINGER_SEGMENTS = [
    f"{side}{name}"
    for side in ("Left", "Right")
    for name in ("Carpus", "FirstMC", "FirstPP", "FirstDP", "SecondMC", "SecondPP", "SecondMP",
                 "SecondDP", "ThirdMC", "ThirdPP", "ThirdMP", "ThirdDP", "FourthMC", "FourthPP",
                 "FourthMP", "FourthDP", "FifthMC", "FifthPP", "FifthMP", "FifthDP")
]  # fmt: skip


def test_finger_tracking_segments_and_joints_are_skipped(tmp_path, base):
    """MVN 2019+ glove data: <segment>/<joint> lists of their own and per-frame elements."""
    text = base.read_text(encoding="utf-8")
    segments = "".join(
        f'<segment label="{name}" id="{k + 1}"><points><point label="p{name}">'
        "<pos_b>0.01 0 0</pos_b></point></points></segment>"
        for k, name in enumerate(FINGER_SEGMENTS)
    )
    joints = "".join(
        f'<joint label="j{a}{b}"><connector1>{a}/j</connector1><connector2>{b}/j</connector2>'
        "</joint>"
        for a, b in zip(FINGER_SEGMENTS[:19], FINGER_SEGMENTS[1:20], strict=True)
    )
    fingers = text.replace(
        "</joints>",
        f"</joints><fingerTrackingSegments>{segments}</fingerTrackingSegments>"
        f"<fingerTrackingJoints>{joints}</fingerTrackingJoints>",
        1,
    )
    per_frame = "".join(
        f"<{kind}Fingers{side}>{' '.join(['0.5'] * (20 * width))}</{kind}Fingers{side}>"
        for side in ("Left", "Right")
        for kind, width in (("orientation", 4), ("position", 3), ("jointAngle", 3))
    )
    fingers = edit_frames(fingers, lambda a, body: body + per_frame)
    path = tmp_path / "fingers.mvnx"
    path.write_text(fingers, encoding="utf-8")
    take = read_mvnx(path)
    assert_same_take(take, read_mvnx(base))
    assert "orientationFingersLeft" in take.metadata.frame_elements
    assert not any(name in take.points for name in FINGER_SEGMENTS)
