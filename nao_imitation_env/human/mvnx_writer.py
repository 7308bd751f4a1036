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
from nao_imitation_env.human.take import Take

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


def write_mvnx(take: Take, path: str | os.PathLike, decimals: int | Mapping[str, int] = 6) -> None:
    """Write ``take`` to ``path`` as MVNX v4 (atomically: a partial file never replaces ``path``).

    Args:
        take: the take.
        path: output file.
        decimals: decimals per value, one number for all fields or a mapping from MVNX element
            name (``orientation``, ``position``, ``jointAngle`` in degrees, ...) to decimals;
            fields not in the mapping use 6.
    """
    path = Path(path)

    def places(element: str) -> int:
        if isinstance(decimals, Mapping):
            return int(decimals.get(element, 6))
        return int(decimals)

    formats = {element: _formatter(places(element)) for element, _, _ in _FRAME_FIELDS}
    point_format = _formatter(6)
    meta = take.metadata
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<mvnx xmlns="{MVNX_NAMESPACE}" version="4">',
        f"\t<mvn version={quoteattr(meta.mvn_version)} build={quoteattr(meta.mvn_build)}/>",
        f"\t<comment>{escape(meta.comment)}</comment>",
    ]
    subject = (
        f"\t<subject label={quoteattr(meta.subject)} frameRate={quoteattr(f'{take.frame_rate:g}')}"
        f' segmentCount="{len(SEGMENT_NAMES)}" recDate={quoteattr(meta.recording_date)}'
        f" originalFilename={quoteattr(meta.original_filename)}"
    )
    if meta.configuration:
        subject += f" configuration={quoteattr(meta.configuration)}"
    lines += [subject + ">", f"\t\t<comment>{escape(meta.comment)}</comment>", "\t\t<segments>"]
    for number, name in enumerate(SEGMENT_NAMES, start=1):
        lines.append(f'\t\t\t<segment label="{name}" id="{number}">')
        lines.append("\t\t\t\t<points>")
        for label, offset in take.points.get(name, {}).items():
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
    if take.foot_contacts is not None:
        lines.append("\t\t<footContactDefinition>")
        for index, label in enumerate(FOOT_CONTACT_NAMES):
            lines.append(f'\t\t\t<contactDefinition label="{label}" index="{index}"/>')
        lines.append("\t\t</footContactDefinition>")
    lines.append(f'\t\t<frames segmentCount="{len(SEGMENT_NAMES)}" jointCount="{len(JOINTS)}">')
    for kind, pose in take.calibration.items():
        lines += [
            f'\t\t\t<frame time="0" type={quoteattr(kind)}>',
            f"\t\t\t\t<orientation>{formats['orientation'](pose.orientations)}</orientation>",
            f"\t\t\t\t<position>{formats['position'](pose.positions)}</position>",
            "\t\t\t</frame>",
        ]
    for i in range(take.num_frames):
        lines.append(
            f'\t\t\t<frame time="{_time_ms(float(take.times[i]))}"'
            f' index="{int(take.frame_indices[i])}" type="normal">'
        )
        for element, row in _frame_arrays(take, i).items():
            text = formats[element](row)
            lines.append(f"\t\t\t\t<{element}>{text}</{element}>")
        lines.append("\t\t\t</frame>")
    lines += ["\t\t</frames>", "\t</subject>", "</mvnx>", ""]
    write_text_atomically(path, "\n".join(lines))
