"""``nao-imitate info FILE [--json]``: what an MVNX take contains (frames, rate, fields, body)."""

from __future__ import annotations

import argparse
import json

HELP = "summarise an MVNX take: frames, rate, duration, MVNX/MVN version, fields, calibration"

#: Take attribute -> MVNX element name, in the order MVN writes them.
_ELEMENTS = {
    "orientations": "orientation",
    "positions": "position",
    "velocities": "velocity",
    "accelerations": "acceleration",
    "angular_velocities": "angularVelocity",
    "angular_accelerations": "angularAcceleration",
    "foot_contacts": "footContacts",
    "joint_angles": "jointAngle",
    "joint_angles_xzy": "jointAngleXZY",
    "com": "centerOfMass",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="MVNX recording (.mvnx or .mvnx.gz)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def summarise(take) -> dict:
    """The take's facts as a JSON-ready dict (times s, lengths m)."""
    import numpy as np

    from nao_imitation_env.human.segments import segment_index

    meta = take.metadata
    read = [_ELEMENTS[name] for name in _ELEMENTS if getattr(take, name) is not None]
    if take.com_velocity is not None:
        read[read.index("centerOfMass")] = "centerOfMass(9)"
    pelvis_z = take.positions[:, segment_index("Pelvis"), 2]
    hands_z = take.positions[:, [segment_index("LeftHand"), segment_index("RightHand")], 2]
    feet_z = take.positions[:, [segment_index("LeftFoot"), segment_index("RightFoot")], 2]
    summary = {
        "file": meta.source,
        "frames": take.num_frames,
        "frame_rate": take.frame_rate,
        "duration_s": round(take.duration_s, 6),
        "start_s": round(take.start_s, 6),
        "mvnx_version": meta.mvnx_version,
        "mvn_version": meta.mvn_version,
        "mvn_build": meta.mvn_build,
        "configuration": meta.configuration or "FullBody",
        "subject": meta.subject,
        "original_filename": meta.original_filename,
        "recording_date": meta.recording_date,
        "comment": meta.comment,
        "fields": read,
        "ignored_fields": [e for e in meta.frame_elements if e not in _ELEMENTS.values()],
        "segments": list(take.segment_names),
        "joints": list(take.joint_names),
        "has_foot_contacts": take.foot_contacts is not None,
        "calibration_poses": list(take.calibration),
        "segments_with_points": sum(1 for points in take.points.values() if points),
        "pelvis_z_m": _range(pelvis_z),
        "feet_z_m": _range(feet_z),
        "hands_z_max_m": round(float(np.max(hands_z)), 4),
    }
    if take.com is not None:
        summary["com_z_m"] = _range(take.com[:, 2])
    return summary


def _range(values) -> dict:
    import numpy as np

    return {"min": round(float(np.min(values)), 4), "max": round(float(np.max(values)), 4)}


def _text(s: dict) -> str:
    body = "full body" if s["configuration"] == "FullBody" else s["configuration"]
    mvn = f"MVN {s['mvn_version']}" if s["mvn_version"] else "no MVN version"
    lines = [
        f"{s['file']}: MVNX v{s['mvnx_version']}, {mvn}, {body}, subject {s['subject']!r}",
        f"  {s['frames']} frames at {s['frame_rate']:g} Hz, {s['duration_s']:.3f} s"
        f" (t = {s['start_s']:.3f} s to {s['start_s'] + s['duration_s']:.3f} s)",
        f"  fields: {', '.join(s['fields'])}",
    ]
    if s["ignored_fields"]:
        lines.append(f"  not read: {', '.join(s['ignored_fields'])}")
    lines += [
        f"  foot contacts: {'yes' if s['has_foot_contacts'] else 'no'};"
        f" calibration poses: {', '.join(s['calibration_poses']) or 'none'}",
        f"  pelvis z {s['pelvis_z_m']['min']:.3f} to {s['pelvis_z_m']['max']:.3f} m,"
        f" feet (ankles) z {s['feet_z_m']['min']:.3f} to {s['feet_z_m']['max']:.3f} m,"
        f" hands up to {s['hands_z_max_m']:.3f} m",
    ]
    if "com_z_m" in s:
        lines.append(f"  CoM z {s['com_z_m']['min']:.3f} to {s['com_z_m']['max']:.3f} m")
    if s["comment"]:
        lines.append(f"  comment: {s['comment']}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from nao_imitation_env.human.mvnx import read_mvnx

    summary = summarise(read_mvnx(args.file))
    print(json.dumps(summary) if args.json else _text(summary))
    return 0
