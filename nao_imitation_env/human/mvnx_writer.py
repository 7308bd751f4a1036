"""Write a :class:`~nao_imitation_env.human.take.Take` as an MVNX v4 file.

The layout is the one MVN 2018+ exports (see :mod:`nao_imitation_env.human.mvnx`), so
:func:`~nao_imitation_env.human.mvnx.read_mvnx` and other MVNX readers read it back. Values are
written with a fixed number of decimals (trailing zeros dropped); reading the file back gives
the take's arrays to within half a unit of the last decimal. Joint angles are written in
degrees, times in milliseconds.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from nao_imitation_env.files import write_text_atomically
from nao_imitation_env.human.mvnx import MVNX_NAMESPACE
from nao_imitation_env.human.segments import FOOT_CONTACT_NAMES, JOINTS, SEGMENT_NAMES
from nao_imitation_env.human.take import CalibrationPose, Take, TakeMetadata

#: Per-frame elements in the order MVN writes them: (element, Take attribute, in degrees).
_FRAME_FIELDS = (
    ("orientation", "orientations", False),
    ("position", "positions", False),
    ("velocity", "velocities", False),
    ("acceleration", "accelerations", False),
    ("angularVelocity", "angular_velocities", False),
    ("angularAcceleration", "angular_accelerations", False),
    ("footContacts", "foot_contacts", False),
    ("jointAngle", "joint_angles", True),
    ("jointAngleXZY", "joint_angles_xzy", True),
    ("centerOfMass", "com", False),
)


def _formatter(decimals: int):
    def fmt(values: np.ndarray) -> str:
        # Round first so "-0.0000" cannot appear; then drop trailing zeros to keep files small.
        rounded = np.round(np.asarray(values, dtype=float).ravel(), decimals) + 0.0
        out = []
        for v in rounded.tolist():
            text = f"{v:.{decimals}f}"
            if "." in text:
                text = text.rstrip("0").rstrip(".")
            out.append("0" if text == "-0" else text)
        return " ".join(out)

    return fmt


def _time_ms(t_s: float) -> str:
    ms = t_s * 1000.0
    nearest = round(ms)
    # MVN writes integer milliseconds; keep exact integers as such, anything else with 3 decimals.
    return str(int(nearest)) if abs(ms - nearest) < 1e-6 else f"{ms:.3f}"


def _frame_arrays(take: Take, i: int) -> dict[str, np.ndarray]:
    arrays = {}
    for element, attribute, degrees in _FRAME_FIELDS:
        value = getattr(take, attribute)
        if value is None:
            continue
        row = value[i]
        if element == "centerOfMass" and take.com_velocity is not None:
            row = np.concatenate((row, take.com_velocity[i], take.com_acceleration[i]))
        if degrees:
            row = np.rad2deg(row)
        if element == "footContacts":
            row = row.astype(float)
        arrays[element] = row
    return arrays


def _places(decimals: int | Mapping[str, int], element: str) -> int:
    if isinstance(decimals, Mapping):
        return int(decimals.get(element, 6))
    return int(decimals)


def _header_lines(
    meta: TakeMetadata,
    frame_rate: float,
    points: Mapping[str, Mapping[str, np.ndarray]],
    calibration: Mapping[str, CalibrationPose],
    foot_contacts: bool,
    formats,
) -> list[str]:
    """Everything before the first motion frame."""
    point_format = _formatter(6)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<mvnx xmlns="{MVNX_NAMESPACE}" version="4">',
        f"\t<mvn version={quoteattr(meta.mvn_version)} build={quoteattr(meta.mvn_build)}/>",
        f"\t<comment>{escape(meta.comment)}</comment>",
    ]
    subject = (
        f"\t<subject label={quoteattr(meta.subject)} frameRate={quoteattr(f'{frame_rate:g}')}"
        f' segmentCount="{len(SEGMENT_NAMES)}" recDate={quoteattr(meta.recording_date)}'
        f" originalFilename={quoteattr(meta.original_filename)}"
    )
    if meta.configuration:
        subject += f" configuration={quoteattr(meta.configuration)}"
    lines += [subject + ">", f"\t\t<comment>{escape(meta.comment)}</comment>", "\t\t<segments>"]
    for number, name in enumerate(SEGMENT_NAMES, start=1):
        lines.append(f'\t\t\t<segment label="{name}" id="{number}">')
        lines.append("\t\t\t\t<points>")
        for label, offset in points.get(name, {}).items():
            lines.append(f"\t\t\t\t\t<point label={quoteattr(label)}>")
            lines.append(f"\t\t\t\t\t\t<pos_b>{point_format(offset)}</pos_b>")
            lines.append("\t\t\t\t\t</point>")
        lines += ["\t\t\t\t</points>", "\t\t\t</segment>"]
    lines += ["\t\t</segments>", "\t\t<joints>"]
    for name, parent, child in JOINTS:
        lines += [
            f'\t\t\t<joint label="{name}">',
            f"\t\t\t\t<connector1>{SEGMENT_NAMES[parent]}/{name}</connector1>",
            f"\t\t\t\t<connector2>{SEGMENT_NAMES[child]}/{name}</connector2>",
            "\t\t\t</joint>",
        ]
    lines.append("\t\t</joints>")
    if foot_contacts:
        lines.append("\t\t<footContactDefinition>")
        for index, label in enumerate(FOOT_CONTACT_NAMES):
            lines.append(f'\t\t\t<contactDefinition label="{label}" index="{index}"/>')
        lines.append("\t\t</footContactDefinition>")
    lines.append(f'\t\t<frames segmentCount="{len(SEGMENT_NAMES)}" jointCount="{len(JOINTS)}">')
    for kind, pose in calibration.items():
        lines += [
            f'\t\t\t<frame time="0" type={quoteattr(kind)}>',
            f"\t\t\t\t<orientation>{formats['orientation'](pose.orientations)}</orientation>",
            f"\t\t\t\t<position>{formats['position'](pose.positions)}</position>",
            "\t\t\t</frame>",
        ]
    return lines


def _frame_lines(time_s: float, index: int, arrays: Mapping[str, np.ndarray], formats) -> list:
    """One motion frame: ``arrays`` maps MVNX element names to values (degrees converted)."""
    lines = [f'\t\t\t<frame time="{_time_ms(time_s)}" index="{index}" type="normal">']
    for element, row in arrays.items():
        lines.append(f"\t\t\t\t<{element}>{formats[element](row)}</{element}>")
    lines.append("\t\t\t</frame>")
    return lines


#: Everything after the last motion frame.
_FOOTER = "\t\t</frames>\n\t</subject>\n</mvnx>\n"


def _formats(decimals: int | Mapping[str, int]) -> dict:
    return {element: _formatter(_places(decimals, element)) for element, _, _ in _FRAME_FIELDS}


def write_mvnx(take: Take, path: str | os.PathLike, decimals: int | Mapping[str, int] = 6) -> None:
    """Write ``take`` to ``path`` as MVNX v4 (atomically: a partial file never replaces ``path``).

    Args:
        take: the take.
        path: output file.
        decimals: decimals per value, one number for all fields or a mapping from MVNX element
            name (``orientation``, ``position``, ``jointAngle`` in degrees, ...) to decimals;
            fields not in the mapping use 6.
    """
    formats = _formats(decimals)
    lines = _header_lines(
        take.metadata,
        take.frame_rate,
        take.points,
        take.calibration,
        take.foot_contacts is not None,
        formats,
    )
    for i in range(take.num_frames):
        lines += _frame_lines(
            float(take.times[i]), int(take.frame_indices[i]), _frame_arrays(take, i), formats
        )
    write_text_atomically(Path(path), "\n".join(lines) + "\n" + _FOOTER)


class MvnxAppender:
    """An MVNX v4 file written frame by frame that is complete after every :meth:`flush`.

    The header goes out with the first flush; each flush writes the frames added since the last
    one over the closing tags and writes the closing tags again after them, so a process that
    dies between flushes leaves a readable take of every frame flushed. Frames must come in
    strictly increasing time; their fields (position, orientation, joint angles and CoM if the
    first frame has them) must be those of the first frame.

    Args:
        path: output file (created or truncated at the first flush).
        frame_rate: the ``frameRate`` attribute, Hz.
        metadata: what the header says (subject, comment...).
    """

    def __init__(
        self, path: str | os.PathLike, frame_rate: float, metadata: TakeMetadata | None = None
    ) -> None:
        self.path = Path(path)
        self.frame_rate = float(frame_rate)
        self.metadata = metadata or TakeMetadata()
        self.frames = 0
        self._formats = _formats(6)
        self._pending: list[str] = []
        self._file = None
        self._tail = 0

    def add(self, time_s: float, arrays: Mapping[str, np.ndarray]) -> None:
        """Format one frame: ``arrays`` maps ``position`` (23, 3), ``orientation`` (23, 4),
        optionally ``jointAngle`` (22, 3, degrees) and ``centerOfMass`` (3,) to values."""
        self._pending += _frame_lines(time_s, self.frames, arrays, self._formats)
        self.frames += 1

    def flush(self) -> None:
        """Write the frames added so far; the file is a complete MVNX afterwards.

        A write that fails (OSError: a full disk) drops those frames and leaves the file a
        complete MVNX of the frames flushed before; the error is raised."""
        body = "\n".join(self._pending) + "\n" if self._pending else ""
        self._pending = []
        if self._file is None:
            self._open()
        tail = self._tail
        try:
            self._file.seek(tail)
            self._file.write(body)
            self._tail = self._file.tell()
            self._file.write(_FOOTER)
            self._file.truncate()
            self._file.flush()
        except OSError:
            self._restore(tail)
            raise

    def _open(self) -> None:
        """Create the file with its header, or reopen the frames written so far."""
        if self._tail == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
            header = _header_lines(self.metadata, self.frame_rate, {}, {}, False, self._formats)
            self._file.write("\n".join(header) + "\n")
            self._tail = self._file.tell()
        else:
            self._file = open(self.path, "r+", encoding="utf-8", newline="\n")  # noqa: SIM115

    def _restore(self, tail: int) -> None:
        """Cut the file back to ``tail`` (the end of the frames flushed before) and close it
        again. The buffered text that failed is dropped with the file object, then the file is
        reopened, so a later flush appends to the frames kept (best effort)."""
        self._tail = tail
        try:
            self._file.close()
        except OSError:
            pass  # the buffer's write failed again; it goes with the file object
        self._file = None
        try:
            self._open()
            self._file.seek(tail)
            self._file.truncate()
            self._file.write(_FOOTER)
            self._file.flush()
        except OSError:
            self.abort()

    def abort(self) -> None:
        """Close the file without the frames not yet flushed (it keeps those flushed)."""
        self._pending = []
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass  # the buffer's write failed again: the file ends at its last good flush
            self._file = None

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None or self._pending:
            self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None
