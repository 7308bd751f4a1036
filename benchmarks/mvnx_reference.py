"""The MVNX reader as it was before the fast one (``xml.etree`` iterparse, ``np.fromstring`` per
element, per-frame arrays stacked at the end): the reference that ``read_mvnx`` must equal bit for
bit (tests/test_mvnx_fast.py) and the baseline of benchmarks/bench_mvnx.py. Not product code.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from nao_imitation_env.human.mvnx import (
    _FIELDS,
    _QUATERNION_NORM_TOLERANCE,
    _REQUIRED,
    MVNX_NAMESPACE,
    MvnxError,
    _Field,
    _v3_to_v4_frames,
)
from nao_imitation_env.human.segments import (
    JOINT_NAME_ALIASES,
    JOINT_NAMES,
    NUM_JOINTS,
    NUM_SEGMENTS,
    SEGMENT_NAMES,
)
from nao_imitation_env.human.take import CalibrationPose, Take, TakeMetadata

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
        self.data: dict[str, list[np.ndarray]] = {}
        self.com_width: int | None = None
        self.layout_ready = False
        self.last_frame: tuple[int | None, float | None] = (None, None)
        self.frame_elements: tuple[str, ...] = ()

    def error(self, message: str, frame: int | None = None, time_ms: float | None = None):
        return MvnxError(self.path, message, frame, time_ms)

    # --- header ---------------------------------------------------------------------------

    def on_root(self, elem: ET.Element) -> None:
        ns, _, name = elem.tag[1:].partition("}") if elem.tag[:1] == "{" else ("", "", elem.tag)
        if name != "mvnx":
            raise self.error(f"not an MVNX file: root element is <{_local(elem.tag)}>, not <mvnx>")
        if ns not in ("", MVNX_NAMESPACE):
            raise self.error(f"not an MVNX file: namespace {ns!r}, expected {MVNX_NAMESPACE!r}")
        version = elem.get("version")
        if version is not None:
            try:
                self.mvnx_version = int(version)
            except ValueError:
                raise self.error(f"<mvnx version> is not an integer: {version!r}") from None

    def on_subject(self, elem: ET.Element) -> None:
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

    def on_segment(self, elem: ET.Element) -> None:
        label = elem.get("label")
        if not label:
            raise self.error(f"<segment> number {len(self.segment_labels) + 1} has no label")
        if label in self.points:
            raise self.error(f"segment {label!r} is listed twice")
        self.segment_labels.append(label)
        points: dict[str, np.ndarray] = {}
        for point in elem.iter():
            if _local(point.tag) != "point":
                continue
            for child in point:
                tag = _local(child.tag)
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

    def on_joint(self, elem: ET.Element) -> None:
        label = elem.get("label", "")
        self.joint_labels.append(JOINT_NAME_ALIASES.get(label, label))

    def on_frames(self, elem: ET.Element) -> None:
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

    def on_frame(self, elem: ET.Element) -> None:
        if not self.layout_ready:
            self._prepare_layout()
        kind = elem.get("type", "normal")
        time_text = elem.get("time")
        index_text = elem.get("index")
        index = None
        if index_text is not None:
            try:
                index = int(index_text)
            except ValueError:
                raise self.error(f"frame index is not an integer: {index_text!r}") from None
        if kind == "normal" and index is None:
            index = len(self.times_ms)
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
        if self.times_ms and time_ms <= self.times_ms[-1]:
            raise self.error(
                f"time {time_ms:g} ms is not after the previous frame's {self.times_ms[-1]:g} ms",
                index,
                time_ms,
            )
        first = not self.times_ms
        seen = set()
        if first:
            self.frame_elements = tuple(_local(child.tag) for child in elem)
        for child in elem:
            name = _local(child.tag)
            spec = _FIELDS.get(name)
            if spec is None:
                continue
            if name in seen:
                raise self.error(f"<{name}> appears twice", index, time_ms)
            seen.add(name)
            if not first and name not in self.data:
                raise self.error(f"<{name}> appears but the first frame has none", index, time_ms)
            values = self._values(child, name, spec, index, time_ms)
            self.data.setdefault(name, []).append(values)
        for name in _REQUIRED:
            if name not in seen:
                raise self.error(f"<{name}> is missing", index, time_ms)
        if not first and len(seen) != len(self.data):
            absent = sorted(set(self.data) - seen)
            raise self.error(
                f"<{'>, <'.join(absent)}> missing (present in earlier frames)", index, time_ms
            )
        self.times_ms.append(time_ms)
        self.indices.append(index)

    def _values(self, child: ET.Element, name: str, spec: _Field, index, time_ms) -> np.ndarray:
        try:
            values = _parse_floats(child.text)
        except ValueError as exc:
            raise self.error(f"<{name}>: {exc}", index, time_ms) from None
        if spec.per == "segment":
            expected = self.n_seg * spec.width
        elif spec.per == "joint":
            expected = self.n_joint * spec.width
        elif name == "centerOfMass":
            # 3 values (position) or 9 (position, velocity, acceleration); same in every frame.
            expected = self.com_width or (values.size if values.size in (3, 9) else 3)
            self.com_width = expected
        else:
            expected = spec.width
        if values.size != expected:
            raise self.error(
                f"<{name}> has {values.size} values, expected {expected}", index, time_ms
            )
        return values

    def _calibration_frame(self, elem: ET.Element, kind: str) -> None:
        arrays = {}
        for child in elem:
            name = _local(child.tag)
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

    def build(self) -> Take:
        if not self.times_ms:
            raise self.error('no motion frames (type="normal")')
        times_ms = np.asarray(self.times_ms)
        indices = np.asarray(self.indices)
        n = times_ms.size
        arrays: dict[str, np.ndarray] = {}
        for name in list(self.data):
            spec = _FIELDS[name]
            # Stack one field at a time and drop its per-frame pieces at once: peak memory is
            # the pieces plus one field's array, not twice everything.
            flat = np.stack(self.data.pop(name))
            bad = ~np.all(np.isfinite(flat), axis=1)
            if bad.any():
                k = int(np.argmax(bad))
                raise self.error(f"<{name}> has NaN or Inf values", int(indices[k]), times_ms[k])
            if spec.per == "segment":
                out = flat.reshape(n, self.n_seg, spec.width)
                if not self.seg_identity:
                    out = out[:, self.seg_idx]
            elif spec.per == "joint":
                if self.joint_idx is None:
                    raise self.error(
                        f"<{name}> present but joints {', '.join(self.joints_missing)} are not "
                        "in <joints>"
                    )
                out = flat.reshape(n, self.n_joint, spec.width)[:, self.joint_idx]
                out = np.deg2rad(out)
            else:
                out = flat
            arrays[name] = out
        norms = np.linalg.norm(arrays["orientation"], axis=2)
        bad = np.any(np.abs(norms - 1.0) > _QUATERNION_NORM_TOLERANCE, axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            seg = int(np.argmax(np.abs(norms[k] - 1.0)))
            raise self.error(
                f"<orientation> of {SEGMENT_NAMES[seg]} is not a unit quaternion "
                f"(norm {norms[k, seg]:.4g})",
                int(indices[k]),
                times_ms[k],
            )
        contacts = None
        if "footContacts" in arrays:
            raw = arrays["footContacts"]
            bad = ~np.all((raw == 0.0) | (raw == 1.0), axis=1)
            if bad.any():
                k = int(np.argmax(bad))
                raise self.error(
                    "<footContacts> values must be 0 or 1", int(indices[k]), times_ms[k]
                )
            contacts = raw.astype(bool)
        com = com_velocity = com_acceleration = None
        if "centerOfMass" in arrays:
            com_all = arrays["centerOfMass"]
            com = com_all[:, 0:3]
            if com_all.shape[1] == 9:
                com_velocity, com_acceleration = com_all[:, 3:6], com_all[:, 6:9]
        rate = self.frame_rate
        if rate is None:
            if n < 2:
                raise self.error("<subject frameRate> missing and only one frame to infer it")
            rate = float(1000.0 / np.median(np.diff(times_ms)))
        version = self.mvnx_version
        if version is None:
            version = 3 if self.points_tag == "pos_s" else 4
        orientations = arrays["orientation"]
        calibration = self.calibration
        if version <= 3:
            orientations = _v3_to_v4_frames(orientations)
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
            orientations=orientations,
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


def read_mvnx_reference(path: str | os.PathLike) -> Take:
    """Read an MVNX (v3 or v4) file into a :class:`Take`.

    Only ``type="normal"`` frames become motion frames; the other frames (calibration poses) go
    to ``Take.calibration`` under their type name. Joint angles are converted to radians. The
    file's segments and joints are reordered into MVN order (``SEGMENT_NAMES``, ``JOINT_NAMES``),
    so files with extra segments (props) read too. MVNX v3 arm orientations are converted to the
    MVN 2018+ segment frames (see :func:`_v3_to_v4_frames`), so all takes share one convention.

    Raises:
        MvnxError: the file cannot be opened, is not MVNX, is truncated or malformed XML, or has
            missing, inconsistent, miscounted or non-finite values. The message names the file
            and, where known, the frame (its ``index`` attribute) and time.
    """
    path = Path(path)
    reader = _Reader(path)
    try:
        source = open(path, "rb")  # noqa: SIM115 - closed in finally; iterparse needs the handle
    except OSError as exc:
        raise MvnxError(path, f"cannot open: {exc.strerror or exc}") from None
    depth_frames = None
    try:
        events = ET.iterparse(source, events=("start", "end"))
        root_seen = False
        for event, elem in events:
            tag = _local(elem.tag)
            if event == "start":
                if not root_seen:
                    reader.on_root(elem)
                    root_seen = True
                elif tag == "subject":
                    reader.on_subject(elem)
                elif tag == "frames":
                    reader.on_frames(elem)
                    depth_frames = elem
                continue
            if tag == "frame":
                reader.on_frame(elem)
                # Drop the converted frame from the tree: memory stays one frame of XML.
                if depth_frames is not None:
                    depth_frames.remove(elem)
                elem.clear()
            elif tag == "segment":
                reader.on_segment(elem)
                elem.clear()
            elif tag == "joint":
                reader.on_joint(elem)
            elif tag == "mvn":
                reader.meta["mvn_version"] = elem.get("version", "")
                reader.meta["mvn_build"] = elem.get("build", "")
            elif tag == "comment" and not reader.meta.get("comment"):
                reader.meta["comment"] = (elem.text or "").strip()
    except ET.ParseError as exc:
        index, time_ms = reader.last_frame
        after = "" if index is None else f" after frame {index} (time {time_ms:g} ms)"
        raise MvnxError(path, f"truncated or malformed XML{after}: {exc}") from None
    finally:
        source.close()
    return reader.build()
