"""Read Xsens MVNX files (schema versions 3 and 4) into a :class:`~.take.Take`.

MVNX is XML in the default namespace ``http://www.xsens.com/mvn/mvnx``::

    <mvnx version="4">
      <mvn version="2018.0.3" build="..."/>  <comment>...</comment>
      <subject label="..." frameRate="60" segmentCount="23" configuration="UpperBody" ...>
        <segments> <segment label="Pelvis" id="1"> <points> <point label="jL5S1">
            <pos_b>x y z</pos_b>   (v3: <pos_s>)  offset in the segment frame, metres
        <joints> <joint label="jL5S1"> (MVN 4.x: jRightC7Shoulder for jRightT4Shoulder) ...
        <frames segmentCount="23" jointCount="22">
          <frame time="0" type="identity|tpose|tpose-isb">   (v3: npose, tpose)  calibration
          <frame time="17" index="1" type="normal">         motion; time in milliseconds
            <orientation> 23 x (w x y z) </orientation>  <position> 23 x (x y z) </position>
            <velocity>, <acceleration>, <angularVelocity>, <angularAcceleration>: 23 x 3
            <jointAngle>, <jointAngleXZY>: 22 x 3 degrees   <centerOfMass>: 3 or 9 values
            <footContacts>: 4 flags (some files)           sensor and ergonomic fields: ignored

MVN 2019+ may add finger tracking (``<fingerTrackingSegments>``/``<fingerTrackingJoints>``,
whose ``<segment>``/``<joint>`` are not body ones, and per-frame ``...FingersLeft``/``Right``
elements) and props (extra ``<segment>`` s in ``<segments>``, counted in ``segmentCount``).

The file (plain or gzip) is read with lxml's ``iterparse``, which reports only the elements
above; every frame element is dropped once converted, so the XML tree is never held. Numbers are
scanned by :class:`~nao_imitation_env.human.decimals.DecimalRows` into blocks of rows (text off
its exact fast path goes to ``np.fromstring``), and the blocks are copied into the output arrays
at the end, each freed once copied: memory is the output arrays plus one block.
"""

from __future__ import annotations

import gzip
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lxml import etree

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import rotations
from nao_imitation_env.human.decimals import DecimalRows, scan_frame
from nao_imitation_env.human.joint_angles import ISB_OFFSETS_WXYZ
from nao_imitation_env.human.segments import (
    JOINT_NAME_ALIASES,
    JOINT_NAMES,
    NUM_JOINTS,
    NUM_SEGMENTS,
    SEGMENT_NAMES,
)
from nao_imitation_env.human.take import CalibrationPose, Take, TakeMetadata

MVNX_NAMESPACE = "http://www.xsens.com/mvn/mvnx"

#: Calibration frame types per schema version (frames of any type but "normal" are kept).
CALIBRATION_TYPES = {3: ("npose", "tpose"), 4: ("identity", "tpose", "tpose-isb")}

#: A unit quaternion written with 6 decimals has |q| within 1e-5 of 1; anything far off is corrupt.
_QUATERNION_NORM_TOLERANCE = 1e-2


class MvnxError(NaoImitationError):
    """An MVNX file that cannot be read: truncated, malformed, inconsistent or non-finite.

    Attributes:
        path: the file.
        frame: the file's ``index`` of the offending frame, if known.
        time_ms: that frame's ``time`` attribute, if known.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        message: str,
        frame: int | None = None,
        time_ms: float | None = None,
    ):
        self.path = str(path)
        self.frame = frame
        self.time_ms = time_ms
        where = self.path
        if frame is not None:
            where += f": frame {frame}"
            if time_ms is not None:
                where += f" (time {time_ms:g} ms)"
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class _Field:
    """How one per-frame MVNX element maps onto a Take array."""

    attribute: str  # Take attribute
    width: int  # values per item
    per: str  # "segment", "joint" or "one"
    degrees: bool = False


_FIELDS: dict[str, _Field] = {
    "orientation": _Field("orientations", 4, "segment"),
    "position": _Field("positions", 3, "segment"),
    "velocity": _Field("velocities", 3, "segment"),
    "acceleration": _Field("accelerations", 3, "segment"),
    "angularVelocity": _Field("angular_velocities", 3, "segment"),
    "angularAcceleration": _Field("angular_accelerations", 3, "segment"),
    "jointAngle": _Field("joint_angles", 3, "joint", degrees=True),
    "jointAngleXZY": _Field("joint_angles_xzy", 3, "joint", degrees=True),
    "centerOfMass": _Field("com", 3, "one"),
    "footContacts": _Field("foot_contacts", 4, "one"),
}
_REQUIRED = ("orientation", "position")


_LOCAL_NAMES: dict[str, str] = {}


def _local(tag: str) -> str:
    """Tag name without its ``{namespace}`` (memoised: a file has a few dozen distinct tags)."""
    name = _LOCAL_NAMES.get(tag)
    if name is None:
        name = tag.rpartition("}")[2] if tag[:1] == "{" else tag
        if len(_LOCAL_NAMES) < 4096:
            _LOCAL_NAMES[tag] = name
    return name


def _parse_floats(text: str | None) -> np.ndarray:
    """Whitespace-separated floats; raises ValueError naming the first bad token."""
    if text is None or text.isspace() or not text:
        # np.fromstring returns [-1.] for a blank string, so blanks are handled here.
        return np.empty(0)
    try:
        return np.fromstring(text, sep=" ")
    except ValueError:
        for token in text.split():
            try:
                float(token)
            except ValueError:
                raise ValueError(f"not a number: {token[:40]!r}") from None
        raise


#: Frames per block of parsed values: a quarter of the frames so far, within these bounds, so
#: blocks hold at most 25 % (or one largest block) more than the output arrays.
_MIN_BLOCK_FRAMES, _MAX_BLOCK_FRAMES = 64, 4096

#: Elements whose events the parser reports (any namespace); everything else, notably the
#: children of every frame, is only seen through its frame.
_EVENT_TAGS = tuple(
    "{*}" + name
    for name in ("subject", "segment", "joint", "frames", "frame", "mvn", "comment")
)  # fmt: skip

#: File name endings of MVNX takes, longest first (see :func:`take_name`).
MVNX_SUFFIXES = (".mvnx.gz", ".mvnx")

_GZIP_MAGIC = b"\x1f\x8b"


def take_name(path: str | os.PathLike) -> str:
    """The take's name: its file name without ``.mvnx.gz`` or ``.mvnx`` (else without the last
    suffix), e.g. ``squat`` for ``squat.mvnx.gz``."""
    name = Path(path).name
    for suffix in MVNX_SUFFIXES:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return Path(name).stem


def is_take_file(path: str | os.PathLike) -> bool:
    """True for a file name ending in ``.mvnx`` or ``.mvnx.gz`` (any case)."""
    return Path(path).name.lower().endswith(MVNX_SUFFIXES)


class _Column:
    """The values of one per-frame element, parsed block by block into float64 rows."""

    def __init__(self, name: str, spec: _Field, width: int, slot: int):
        self.name = name
        self.spec = spec
        self.width = width
        self.rows = DecimalRows(width, slot)
        self.blocks: list[np.ndarray] = []
        self.last_frame = -1  # number of the motion frame that last had this element

    def new_block(self, frames: int) -> None:
        block = np.empty((frames, self.width))
        self.blocks.append(block)
        self.rows.bind(block)


class _Reader:
    """State of one streaming parse (one file)."""

    def __init__(self, path: Path):
        self.path = path
        self.mvnx_version: int | None = None
        self.meta: dict[str, str] = {}
        self.frame_rate: float | None = None
        self.subject_segment_count: int | None = None
        self.segment_labels: list[str] = []
        self.points: dict[str, dict[str, np.ndarray]] = {}
        self.points_tag: str | None = None
        self.joint_labels: list[str] = []
        self.frames_segment_count: int | None = None
        self.frames_joint_count: int | None = None
        self.calibration: dict[str, CalibrationPose] = {}
        self.times_ms: list[float] = []
        self.indices: list[int] = []
        self.columns: dict[str, _Column] = {}  # MVNX element name -> column, first-frame order
        self.by_tag: dict[str, _Column | None] = {}  # qualified tag -> column (None: not read)
        self.rows_by_tag: dict[str, DecimalRows | None] = {}  # the same, for scan_frame
        self.com_width: int | None = None
        self.layout_ready = False
        self.last_frame: tuple[int | None, float | None] = (None, None)
        self.frame_elements: tuple[str, ...] = ()
        self.row = self.block_frames = 0  # next row in the current block, and its rows

    def error(self, message: str, frame: int | None = None, time_ms: float | None = None):
        return MvnxError(self.path, message, frame, time_ms)

    # --- header ---------------------------------------------------------------------------

    def on_root(self, tag: str, version: str | None) -> None:
        ns, _, name = tag[1:].partition("}") if tag[:1] == "{" else ("", "", tag)
        if name != "mvnx":
            raise self.error(f"not an MVNX file: root element is <{name}>, not <mvnx>")
        if ns not in ("", MVNX_NAMESPACE):
            raise self.error(f"not an MVNX file: namespace {ns!r}, expected {MVNX_NAMESPACE!r}")
        if version is not None:
            try:
                self.mvnx_version = int(version)
            except ValueError:
                raise self.error(f"<mvnx version> is not an integer: {version!r}") from None

    def on_subject(self, elem) -> None:
        rate = elem.get("frameRate")
        if rate is not None:
            try:
                self.frame_rate = float(rate)
            except ValueError:
                raise self.error(f"<subject frameRate> is not a number: {rate!r}") from None
            if not (math.isfinite(self.frame_rate) and self.frame_rate > 0):
                raise self.error(f"<subject frameRate> must be positive, got {rate!r}")
        count = elem.get("segmentCount")
        if count is not None:
            self.subject_segment_count = self._int_attr("subject segmentCount", count)
        for key, attr in (
            ("subject", "label"),
            ("configuration", "configuration"),
            ("original_filename", "originalFilename"),
            ("recording_date", "recDate"),
        ):
            self.meta[key] = elem.get(attr, "")

    def _int_attr(self, what: str, value: str) -> int:
        try:
            return int(value)
        except ValueError:
            raise self.error(f"<{what}> is not an integer: {value!r}") from None

    def on_segment(self, elem) -> None:
        label = elem.get("label")
        if not label:
            raise self.error(f"<segment> number {len(self.segment_labels) + 1} has no label")
        if label in self.points:
            raise self.error(f"segment {label!r} is listed twice")
        self.segment_labels.append(label)
        points: dict[str, np.ndarray] = {}
        for point in elem.iter("{*}point"):
            for child in point:
                tag = _local(child.tag) if isinstance(child.tag, str) else ""
                if tag not in ("pos_b", "pos_s"):
                    continue
                self.points_tag = self.points_tag or tag
                try:
                    xyz = _parse_floats(child.text)
                except ValueError as exc:
                    raise self.error(
                        f"segment {label!r} point {point.get('label')!r}: {exc}"
                    ) from None
                if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
                    raise self.error(
                        f"segment {label!r} point {point.get('label')!r}: expected 3 finite "
                        f"numbers in <{tag}>, got {child.text!r}"
                    )
                points[point.get("label", "")] = xyz
        self.points[label] = points

    def on_joint(self, elem) -> None:
        label = elem.get("label", "")
        self.joint_labels.append(JOINT_NAME_ALIASES.get(label, label))

    def on_frames(self, elem) -> None:
        if elem.get("segmentCount") is not None:
            self.frames_segment_count = self._int_attr(
                "frames segmentCount", elem.get("segmentCount")
            )
        if elem.get("jointCount") is not None:
            self.frames_joint_count = self._int_attr("frames jointCount", elem.get("jointCount"))

    def _prepare_layout(self) -> None:
        """Decide, once the header is read, which items of each frame array are the 23 and 22."""
        if not self.segment_labels:
            raise self.error("no <segments> before the first frame")
        missing = [name for name in SEGMENT_NAMES if name not in self.segment_labels]
        if missing:
            raise self.error(f"segments missing from <segments>: {', '.join(missing)}")
        n_seg = len(self.segment_labels)
        for what, count in (
            ("subject segmentCount", self.subject_segment_count),
            ("frames segmentCount", self.frames_segment_count),
        ):
            if count is not None and count != n_seg:
                raise self.error(f"<{what}>={count} but <segments> lists {n_seg} segments")
        self.n_seg = n_seg
        self.seg_idx = np.array([self.segment_labels.index(n) for n in SEGMENT_NAMES])
        self.seg_identity = n_seg == NUM_SEGMENTS and bool(
            np.all(self.seg_idx == np.arange(NUM_SEGMENTS))
        )
        if self.joint_labels:
            n_joint = len(self.joint_labels)
            if self.frames_joint_count is not None and self.frames_joint_count != n_joint:
                raise self.error(
                    f"<frames jointCount>={self.frames_joint_count} but <joints> lists {n_joint}"
                )
            missing = [name for name in JOINT_NAMES if name not in self.joint_labels]
            self.joint_idx = (
                None if missing else np.array([self.joint_labels.index(n) for n in JOINT_NAMES])
            )
            self.joints_missing = missing
        else:
            # No <joints> list: only the standard 22 in standard order can be interpreted.
            n_joint = self.frames_joint_count if self.frames_joint_count is not None else NUM_JOINTS
            self.joint_idx = np.arange(NUM_JOINTS) if n_joint == NUM_JOINTS else None
            self.joints_missing = [] if n_joint == NUM_JOINTS else ["<joints> list"]
        self.n_joint = n_joint
        self.layout_ready = True

    # --- frames ---------------------------------------------------------------------------

    def on_frame(self, elem) -> None:
        if not self.layout_ready:
            self._prepare_layout()
        kind = elem.get("type", "normal")
        index_text = elem.get("index")
        index = None
        if index_text is not None:
            try:
                index = int(index_text)
            except ValueError:
                raise self.error(f"frame index is not an integer: {index_text!r}") from None
        count = len(self.times_ms)
        if kind == "normal" and index is None:
            index = count
        time_text = elem.get("time")
        time_ms = None
        if time_text is not None:
            try:
                time_ms = float(time_text)
            except ValueError:
                raise self.error(f"time is not a number: {time_text!r}", index) from None
            if not math.isfinite(time_ms):
                raise self.error(f"time is not finite: {time_text!r}", index)
        if kind != "normal":
            self._calibration_frame(elem, kind)
            return
        if time_ms is None:
            raise self.error("normal frame without a time attribute", index)
        self.last_frame = (index, time_ms)
        if count and time_ms <= self.times_ms[-1]:
            raise self.error(
                f"time {time_ms:g} ms is not after the previous frame's {self.times_ms[-1]:g} ms",
                index,
                time_ms,
            )
        if not count:
            self._first_frame(elem, index, time_ms)
        row = self.row
        if row == self.block_frames:
            frames = min(_MAX_BLOCK_FRAMES, max(_MIN_BLOCK_FRAMES, count // 4))
            for column in self.columns.values():
                column.new_block(frames)
            self.block_frames = frames
            row = 0
        if not scan_frame(elem, self.rows_by_tag, row, len(self.columns)):
            self._checked_frame(elem, row, count, index, time_ms)
        self.row = row + 1
        self.times_ms.append(time_ms)
        self.indices.append(index)

    def _checked_frame(self, elem, row: int, count: int, index, time_ms) -> None:
        """The frame element by element, with every check (what scan_frame leaves over)."""
        by_tag = self.by_tag
        seen = 0
        for child in elem:
            tag = child.tag
            column = by_tag.get(tag, _UNSEEN)
            if column is _UNSEEN:
                column = self._column_of(tag, index, time_ms)
            if column is None:
                continue
            if column.last_frame == count:
                raise self.error(f"<{column.name}> appears twice", index, time_ms)
            column.last_frame = count
            seen += 1
            text = child.text
            if column.rows.parse(text or "", row) != column.width:
                self._slow_values(column, text, row, index, time_ms)
        if seen != len(self.columns):
            self._missing_elements(count, index, time_ms)

    def _first_frame(self, elem, index, time_ms) -> None:
        """Columns for the elements of the first motion frame, in file order."""
        names = []
        for child in elem:
            if not isinstance(child.tag, str):
                continue
            name = _local(child.tag)
            names.append(name)
            spec = _FIELDS.get(name)
            if spec is None or name in self.columns:
                self.by_tag.setdefault(child.tag, None)
                self.rows_by_tag.setdefault(child.tag, None)
                continue  # a repeated element is reported by the frame loop
            if spec.per == "segment":
                width = self.n_seg * spec.width
            elif spec.per == "joint":
                width = self.n_joint * spec.width
            elif name == "centerOfMass":
                # 3 values (position) or 9 (position, velocity, acceleration); same in every frame.
                try:
                    size = _parse_floats(child.text).size
                except ValueError:
                    size = 3  # the frame loop reports the bad number
                width = self.com_width = size if size in (3, 9) else 3
            else:
                width = spec.width
            column = _Column(name, spec, width, slot=len(self.columns))
            self.columns[name] = self.by_tag[child.tag] = column
            self.rows_by_tag[child.tag] = column.rows
        self.frame_elements = tuple(names)
        for name in _REQUIRED:
            if name not in self.columns:
                raise self.error(f"<{name}> is missing", index, time_ms)

    def _column_of(self, tag, index, time_ms) -> _Column | None:
        """A tag not met in the first frame (or not an element): ignored unless it is a field."""
        if not isinstance(tag, str):
            return None  # a comment or processing instruction
        name = _local(tag)
        column = self.columns.get(name)
        if column is None and name in _FIELDS:
            raise self.error(f"<{name}> appears but the first frame has none", index, time_ms)
        if len(self.by_tag) < 4096:
            self.by_tag[tag] = column
            self.rows_by_tag[tag] = None if column is None else column.rows
        return column

    def _slow_values(self, column: _Column, text, row: int, index, time_ms) -> None:
        """Text off the fast path: the general parser, its checks, and its exact messages."""
        name = column.name
        try:
            values = _parse_floats(text)
        except ValueError as exc:
            raise self.error(f"<{name}>: {exc}", index, time_ms) from None
        if values.size != column.width:
            raise self.error(
                f"<{name}> has {values.size} values, expected {column.width}", index, time_ms
            )
        if not np.all(np.isfinite(values)):
            raise self.error(f"<{name}> has NaN or Inf values", index, time_ms)
        column.blocks[-1][row] = values

    def _missing_elements(self, count: int, index, time_ms) -> None:
        for name in _REQUIRED:
            if name not in self.columns or self.columns[name].last_frame != count:
                raise self.error(f"<{name}> is missing", index, time_ms)
        absent = sorted(n for n, c in self.columns.items() if c.last_frame != count)
        raise self.error(
            f"<{'>, <'.join(absent)}> missing (present in earlier frames)", index, time_ms
        )

    def _calibration_frame(self, elem, kind: str) -> None:
        arrays = {}
        for child in elem:
            name = _local(child.tag) if isinstance(child.tag, str) else ""
            if name in _REQUIRED:
                try:
                    values = _parse_floats(child.text)
                except ValueError as exc:
                    raise self.error(f"calibration frame {kind!r} <{name}>: {exc}") from None
                expected = self.n_seg * _FIELDS[name].width
                if values.size != expected:
                    raise self.error(
                        f"calibration frame {kind!r} <{name}> has {values.size} values, "
                        f"expected {expected}"
                    )
                if not np.all(np.isfinite(values)):
                    raise self.error(f"calibration frame {kind!r} <{name}> has NaN or Inf")
                arrays[name] = values.reshape(self.n_seg, -1)[self.seg_idx]
        for name in _REQUIRED:
            if name not in arrays:
                raise self.error(f"calibration frame {kind!r} has no <{name}>")
        self.calibration[kind] = CalibrationPose(
            positions=arrays["position"], orientations=arrays["orientation"]
        )

    # --- result ---------------------------------------------------------------------------

    def _assemble(self, column: _Column, n: int, v3: bool) -> np.ndarray:
        """The column's blocks as one (n, items, width) array in MVN order, each block freed
        once copied: peak memory is the output plus one block."""
        spec = column.spec
        if spec.per == "segment":
            out = np.empty((n, NUM_SEGMENTS, spec.width))
        elif spec.per == "joint":
            if self.joint_idx is None:
                raise self.error(
                    f"<{column.name}> present but joints {', '.join(self.joints_missing)} are "
                    "not in <joints>"
                )
            out = np.empty((n, NUM_JOINTS, spec.width))
        else:
            out = np.empty((n, column.width))
        blocks = column.blocks
        start = 0
        for b in range(len(blocks)):
            stop = min(n, start + blocks[b].shape[0])
            flat = blocks[b][: stop - start]
            blocks[b] = None
            part = out[start:stop]
            if spec.per == "segment":
                items = flat.reshape(-1, self.n_seg, spec.width)
                part[:] = items if self.seg_identity else items[:, self.seg_idx]
                if column.name == "orientation":
                    self._check_quaternions(part, start)
                    if v3:
                        part[:] = _v3_to_v4_frames(part)
            elif spec.per == "joint":
                part[:] = flat.reshape(-1, self.n_joint, spec.width)[:, self.joint_idx]
                np.deg2rad(part, out=part)
            else:
                part[:] = flat
            del flat, part
            start = stop
        column.blocks = []
        return out

    def _check_quaternions(self, orientations: np.ndarray, start: int) -> None:
        norms = np.linalg.norm(orientations, axis=2)
        bad = np.any(np.abs(norms - 1.0) > _QUATERNION_NORM_TOLERANCE, axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            seg = int(np.argmax(np.abs(norms[k] - 1.0)))
            raise self.error(
                f"<orientation> of {SEGMENT_NAMES[seg]} is not a unit quaternion "
                f"(norm {norms[k, seg]:.4g})",
                self.indices[start + k],
                self.times_ms[start + k],
            )

    def build(self) -> Take:
        if not self.times_ms:
            raise self.error('no motion frames (type="normal")')
        times_ms = np.asarray(self.times_ms)
        indices = np.asarray(self.indices)
        n = times_ms.size
        version = self.mvnx_version
        if version is None:
            version = 3 if self.points_tag == "pos_s" else 4
        v3 = version <= 3
        arrays: dict[str, np.ndarray] = {}
        order = sorted(self.columns, key=lambda name: name != "orientation")
        for name in order:  # orientations first: a bad quaternion is reported before the rest
            arrays[name] = self._assemble(self.columns.pop(name), n, v3)
        contacts = None
        if "footContacts" in arrays:
            raw = arrays.pop("footContacts")
            bad = ~np.all((raw == 0.0) | (raw == 1.0), axis=1)
            if bad.any():
                k = int(np.argmax(bad))
                raise self.error(
                    "<footContacts> values must be 0 or 1", int(indices[k]), times_ms[k]
                )
            contacts = raw.astype(bool)
        com = com_velocity = com_acceleration = None
        if "centerOfMass" in arrays:
            com_all = arrays.pop("centerOfMass")
            com = np.ascontiguousarray(com_all[:, 0:3])
            if com_all.shape[1] == 9:
                com_velocity = np.ascontiguousarray(com_all[:, 3:6])
                com_acceleration = np.ascontiguousarray(com_all[:, 6:9])
            del com_all
        rate = self.frame_rate
        if rate is None:
            if n < 2:
                raise self.error("<subject frameRate> missing and only one frame to infer it")
            rate = float(1000.0 / np.median(np.diff(times_ms)))
        calibration = self.calibration
        if v3:
            calibration = {
                name: CalibrationPose(pose.positions, _v3_to_v4_frames(pose.orientations))
                for name, pose in calibration.items()
            }
        metadata = TakeMetadata(
            mvnx_version=version,
            mvn_version=self.meta.get("mvn_version", ""),
            mvn_build=self.meta.get("mvn_build", ""),
            configuration=self.meta.get("configuration", ""),
            subject=self.meta.get("subject", ""),
            original_filename=self.meta.get("original_filename", ""),
            comment=self.meta.get("comment", ""),
            recording_date=self.meta.get("recording_date", ""),
            source=str(self.path),
            frame_elements=self.frame_elements,
        )
        return Take(
            frame_rate=rate,
            times=times_ms / 1000.0,
            positions=arrays["position"],
            orientations=arrays["orientation"],
            joint_angles=arrays.get("jointAngle"),
            com=com,
            foot_contacts=contacts,
            velocities=arrays.get("velocity"),
            accelerations=arrays.get("acceleration"),
            angular_velocities=arrays.get("angularVelocity"),
            angular_accelerations=arrays.get("angularAcceleration"),
            joint_angles_xzy=arrays.get("jointAngleXZY"),
            com_velocity=com_velocity,
            com_acceleration=com_acceleration,
            calibration=calibration,
            points=self.points,
            metadata=metadata,
            frame_indices=indices,
        )


_UNSEEN = object()


def _v3_to_v4_frames(orientations_wxyz: np.ndarray) -> np.ndarray:
    """MVN 4.x (MVNX v3) writes arm segments in their ISB frames, ``R_v3 = R_v4 C``; undo it.

    Then every Take uses the MVN 2018+ segment frames (aligned with the world in the identity
    T-pose), whatever file it came from. Only the six arm segments change.
    """
    return rotations.multiply(orientations_wxyz, rotations.conjugate(ISB_OFFSETS_WXYZ))


def _open(path: Path):
    """The file as a binary stream, decompressed if it is gzip (by its first bytes)."""
    try:
        source = open(path, "rb")  # noqa: SIM115 - the caller closes it
        magic = source.read(2)
        source.seek(0)
    except OSError as exc:
        raise MvnxError(path, f"cannot open: {exc.strerror or exc}") from None
    if magic == _GZIP_MAGIC:
        return gzip.GzipFile(fileobj=source, mode="rb"), source
    return source, source


def read_mvnx(path: str | os.PathLike) -> Take:
    """Read an MVNX (v3 or v4) file, plain or gzip-compressed (``.mvnx.gz``), into a :class:`Take`.

    Only ``type="normal"`` frames become motion frames; the other frames (calibration poses) go
    to ``Take.calibration`` under their type name (a take may have none, e.g. an excerpt that
    starts mid-motion). Joint angles are converted to radians. The file's segments and joints are
    reordered into MVN order (``SEGMENT_NAMES``, ``JOINT_NAMES``): props (extra ``<segment>`` s
    after the body in ``<segments>``, their values in every per-segment element) are dropped.
    MVN 2019+ finger tracking (``<fingerTrackingSegments>``, ``<fingerTrackingJoints>`` and the
    ``...FingersLeft``/``...FingersRight`` frame elements), sensor and ergonomic elements, and
    any other unknown element are skipped. MVNX v3 arm orientations are converted to the MVN
    2018+ segment frames (see :func:`_v3_to_v4_frames`), so all takes share one convention.

    Memory is the output arrays plus one block of frames: the XML tree is never held.

    Raises:
        MvnxError: the file cannot be opened, is not MVNX, is truncated (plain or gzip) or
            malformed XML, or has missing, inconsistent, miscounted or non-finite values. The
            message names the file and, where known, the frame (its ``index`` attribute) and
            time, or the line of the XML error.
    """
    path = Path(path)
    reader = _Reader(path)
    stream, raw = _open(path)
    try:
        events = etree.iterparse(
            stream,
            events=("start", "end"),
            tag=_EVENT_TAGS,
            resolve_entities=False,
            no_network=True,
            remove_comments=True,
            remove_pis=True,
        )
        root_seen = False
        in_frames = False  # only the <frame>s of <frames> are frames
        for event, elem in events:
            if not root_seen:
                root = elem.getroottree().getroot()
                reader.on_root(root.tag, root.get("version"))
                root_seen = True
            tag = _local(elem.tag)
            if event == "start":
                if tag == "frame":
                    continue
                if tag == "subject":
                    reader.on_subject(elem)
                elif tag == "frames":
                    reader.on_frames(elem)
                    in_frames = True
                continue
            if tag == "frame":
                if in_frames:
                    reader.on_frame(elem)
                # Drop the converted frame and any before it: memory stays one frame of XML.
                elem.clear()
                parent = elem.getparent()
                while elem.getprevious() is not None:
                    del parent[0]
            elif tag == "segment":
                # Only the body and props of <segments>; finger segments are listed elsewhere.
                if _in_subject_list(elem, "segments"):
                    reader.on_segment(elem)
                elem.clear()
            elif tag == "joint":
                if _in_subject_list(elem, "joints"):
                    reader.on_joint(elem)
            elif tag == "frames":
                in_frames = False
            elif tag == "mvn":
                reader.meta["mvn_version"] = elem.get("version", "")
                reader.meta["mvn_build"] = elem.get("build", "")
            elif tag == "comment" and not reader.meta.get("comment"):
                reader.meta["comment"] = (elem.text or "").strip()
        if not root_seen:
            root = events.root
            reader.on_root(root.tag, root.get("version"))
    except etree.XMLSyntaxError as exc:
        message = f"truncated or malformed XML{_after(reader)}: {_xml_error(exc)}"
        raise MvnxError(path, message) from None
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise MvnxError(path, f"truncated or corrupt gzip data{_after(reader)}: {exc}") from None
    except OSError as exc:
        raise MvnxError(path, f"cannot read: {exc.strerror or exc}") from None
    finally:
        stream.close()
        raw.close()
    return reader.build()


def _in_subject_list(elem, name: str) -> bool:
    """``elem`` is a child of ``<subject><name>`` (not of ``<fingerTrackingSegments>`` etc.)."""
    parent = elem.getparent()
    if parent is None or _local(parent.tag) != name:
        return False
    grandparent = parent.getparent()
    return grandparent is not None and _local(grandparent.tag) == "subject"


def _after(reader: _Reader) -> str:
    index, time_ms = reader.last_frame
    return "" if index is None else f" after frame {index} (time {time_ms:g} ms)"


def _xml_error(exc: etree.XMLSyntaxError) -> str:
    message = (exc.msg or str(exc)).strip()
    line = exc.lineno
    if line and f"line {line}" not in message:
        message += f" (line {line})"
    return message
