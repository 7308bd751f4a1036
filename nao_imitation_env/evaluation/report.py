"""``report.json`` and ``report.md``: the results of an evaluation, for tools and for people.

``report.json`` is ``{"episodes": [...], "not_run": [...], "summary": {...}}``. Each episode
that ran carries EPISODE_FIELDS (take file stem, speed, seed, policy, then the DESIGN.md
metrics; None/null where a metric had no data) and may carry diagnostics after them
(``fall_reason``, ``ticks``, safety counters, the key fields of a sweep). An episode that could
not run (unreadable take, an exception) carries ID_FIELDS and ``error``, one line naming the
file, what and where. ``not_run`` lists the episodes a sweep did not finish (Ctrl-C, a dead
worker): ID_FIELDS and ``reason``. The summary has the totals, the ``world`` the episodes
ran in (``nominal``, ``robot``, or both joined by a comma) and, per playback speed
(``by_speed``, ascending), the episode count, errored episodes (``errors``), falls,
``fall_rate`` = falls / episodes that ran, and the mean of each error metric over the episodes
that have it (the minimum for ``zmp_margin_min_mm``, the maximum for ``step_ms_p99``, the sum
for ``limit_violations``). Where the episodes carry them, the summary also records the settle
time after each take (``settle_s``: one number, or the sorted distinct values) and each speed
group the feasibility guard's totals (``swing_limited_s``, ``guard_events``: summed).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.files import write_text_atomically

#: Fields every episode has, in this order.
EPISODE_FIELDS: tuple[str, ...] = (
    "take",
    "speed",
    "seed",
    "policy",
    "fell",
    "fall_time_s",
    "duration_s",
    "hand_error_mm",
    "foot_error_mm",
    "joint_rmse_deg",
    "com_error_mm",
    "zmp_margin_min_mm",
    "step_ms_median",
    "step_ms_p99",
    "limit_violations",
)
#: Fields that say which episode a row is, in this order (errored and not-run rows have them).
ID_FIELDS: tuple[str, ...] = EPISODE_FIELDS[:4]
#: Metrics averaged per speed in the summary.
MEAN_METRICS: tuple[str, ...] = (
    "hand_error_mm",
    "foot_error_mm",
    "joint_rmse_deg",
    "com_error_mm",
    "step_ms_median",
)
#: The feasibility guard's per-episode diagnostics, summed per speed in the summary.
GUARD_METRICS: tuple[str, ...] = ("swing_limited_s", "guard_events")
#: Episode metrics that are a number, or null when an episode had no data for them.
_NUMBER_OR_NULL = tuple(
    f
    for f in EPISODE_FIELDS[EPISODE_FIELDS.index("fall_time_s") :]
    if f not in ("duration_s", "limit_violations")
)

REPORT_JSON = "report.json"
REPORT_MD = "report.md"


class ReportError(NaoImitationError):
    """An episode record or a report file does not have the documented fields."""


def check_episode(episode: dict[str, Any], where: str = "episode") -> None:
    """Raise :class:`ReportError` naming the field if ``episode`` is not a valid record (one
    that ran, or an errored one: ID_FIELDS and ``error``)."""
    if not isinstance(episode, dict):
        raise ReportError(f"{where}: not an object")
    if "error" in episode:
        _check_identity(episode, where, "error")
        return
    missing = [name for name in EPISODE_FIELDS if name not in episode]
    if missing:
        raise ReportError(f"{where}: missing {', '.join(missing)}")
    _check_identity(episode, where)
    if not isinstance(episode["fell"], bool):
        raise ReportError(f"{where}: fell must be true or false, got {episode['fell']!r}")
    if episode["fell"] != (episode["fall_time_s"] is not None):
        raise ReportError(f"{where}: fall_time_s must be given exactly when fell is true")
    if not _is_number(episode["duration_s"]) or episode["duration_s"] < 0:
        raise ReportError(f"{where}: duration_s must be a number >= 0")
    for name in _NUMBER_OR_NULL:
        value = episode[name]
        if value is not None and not _is_number(value):
            raise ReportError(f"{where}: {name} must be a number or null, got {value!r}")
    violations = episode["limit_violations"]
    if not isinstance(violations, int) or isinstance(violations, bool) or violations < 0:
        raise ReportError(f"{where}: limit_violations must be an integer >= 0")


def _check_identity(row: dict[str, Any], where: str, text_field: str | None = None) -> None:
    """ID_FIELDS, and ``text_field`` as one non-empty line if given."""
    missing = [
        name for name in (*ID_FIELDS, *([text_field] if text_field else [])) if name not in row
    ]
    if missing:
        raise ReportError(f"{where}: missing {', '.join(missing)}")
    if not isinstance(row["take"], str) or not row["take"]:
        raise ReportError(f"{where}: take must be a non-empty file stem")
    if not _is_number(row["speed"]) or row["speed"] <= 0:
        raise ReportError(f"{where}: speed must be a positive number, got {row['speed']!r}")
    if not isinstance(row["seed"], int) or isinstance(row["seed"], bool):
        raise ReportError(f"{where}: seed must be an integer, got {row['seed']!r}")
    if not isinstance(row["policy"], str):
        raise ReportError(f"{where}: policy must be a string ('none' or a path)")
    if text_field is not None:
        text = row[text_field]
        if not isinstance(text, str) or not text or "\n" in text:
            raise ReportError(f"{where}: {text_field} must be one non-empty line")


def check_not_run(row: dict[str, Any], where: str = "not_run") -> None:
    """Raise :class:`ReportError` if ``row`` is not a not-run entry (ID_FIELDS, ``reason``)."""
    if not isinstance(row, dict):
        raise ReportError(f"{where}: not an object")
    _check_identity(row, where, "reason")


def summarize(
    episodes: Sequence[dict[str, Any]], not_run: Sequence[dict[str, Any]] = ()
) -> dict[str, Any]:
    """The ``summary`` of a report (see the module docstring)."""
    speeds = sorted({float(e["speed"]) for e in episodes})
    by_speed = [
        {"speed": s, **_group([e for e in episodes if float(e["speed"]) == s])} for s in speeds
    ]
    overall = _group(episodes)
    return {
        "episodes": overall["episodes"],
        "errors": overall["errors"],
        "not_run": len(not_run),
        "falls": overall["falls"],
        "fall_rate": overall["fall_rate"],
        "limit_violations": overall["limit_violations"],
        "takes": sorted({e["take"] for e in episodes}),
        "policies": sorted({e["policy"] for e in episodes}),
        "world": ",".join(sorted({e.get("world", "nominal") for e in episodes})),
        "by_speed": by_speed,
        "settle_s": _settle_s(episodes),
    }


def _settle_s(episodes: Sequence[dict[str, Any]]) -> float | list[float] | None:
    values = sorted({float(e["settle_s"]) for e in episodes if e.get("settle_s") is not None})
    if not values:
        return None
    return values[0] if len(values) == 1 else values


def build_report(
    episodes: Iterable[dict[str, Any]], not_run: Iterable[dict[str, Any]] = ()
) -> dict[str, Any]:
    """``{"episodes": [...], "not_run": [...], "summary": {...}}``, rows sorted by take,
    speed, seed, policy (then the other fields that say which episode it is).

    NaN/Inf values become None (null) and numpy scalars plain numbers before the checks."""
    records = [finite(dict(e)) for e in episodes]
    for i, episode in enumerate(records):
        check_episode(episode, f"episode {i}")
    missing = [finite(dict(e)) for e in not_run]
    for i, row in enumerate(missing):
        check_not_run(row, f"not_run {i}")
    ordered = [_ordered(e, EPISODE_FIELDS if "error" not in e else ID_FIELDS) for e in records]
    return {
        "episodes": sorted(ordered, key=_sort_key),
        "not_run": sorted((_ordered(e, ID_FIELDS) for e in missing), key=_sort_key),
        "summary": summarize(ordered, missing),
    }


def _ordered(row: dict[str, Any], first: Sequence[str]) -> dict[str, Any]:
    return {name: row[name] for name in first} | {k: v for k, v in row.items() if k not in first}


def _sort_key(row: dict[str, Any]) -> tuple:
    return (
        row["take"],
        float(row["speed"]),
        row["seed"],
        row["policy"],
        str(row.get("world", "")),
        str(row.get("take_file", "")),
    )


def write_report(
    out_dir: str | os.PathLike,
    episodes: Iterable[dict[str, Any]],
    plots: Sequence[str] = (),
    episode_plots: Sequence[str] = (),
    not_run: Iterable[dict[str, Any]] = (),
) -> dict[str, Any]:
    """Write ``report.json`` and ``report.md`` into ``out_dir`` (created); return the report.

    ``plots`` are image files (relative to ``out_dir``) the Markdown shows, ``episode_plots``
    ones it lists as links. Files are written atomically (a reader never sees half a report)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create the report folder {out}: {exc}") from exc
    report = build_report(episodes, not_run)
    for name, text in (
        (REPORT_JSON, json.dumps(finite(report), indent=2) + "\n"),
        (REPORT_MD, markdown(report, plots, episode_plots)),
    ):
        try:
            write_text_atomically(out / name, text)
        except OSError as exc:
            raise ReportError(f"cannot write {out / name}: {exc.strerror or exc}") from exc
    return report


def load_report(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a ``report.json``."""
    path = Path(path)
    try:
        report = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"cannot read {path}: {exc}") from exc
    if not isinstance(report, dict) or not {"episodes", "summary"} <= set(report) <= {
        "episodes",
        "not_run",
        "summary",
    }:
        raise ReportError(f"{path}: expected an object with 'episodes', 'not_run' and 'summary'")
    for i, episode in enumerate(report["episodes"]):
        check_episode(episode, f"{path} episode {i}")
    for i, row in enumerate(report.get("not_run", [])):
        check_not_run(row, f"{path} not_run {i}")
    return report


# -- Markdown ----------------------------------------------------------------------------------
def markdown(
    report: dict[str, Any], plots: Sequence[str] = (), episode_plots: Sequence[str] = ()
) -> str:
    """The report as Markdown tables: per speed, then per episode, then the plots."""
    summary = report["summary"]
    lines = [
        "# nao-imitation evaluation",
        "",
        f"{summary['episodes']} episodes: {len(summary['takes'])} takes "
        f"({', '.join(summary['takes'])}), policy {', '.join(summary['policies'])}, "
        f"world {summary.get('world', 'nominal')}. "
        f"Falls: {summary['falls']} (fall rate {_fmt(summary['fall_rate'], 2)}). "
        f"Limit violations: {summary['limit_violations']}. "
        f"Errors: {summary['errors']} (episodes that could not run). "
        f"Not run: {summary['not_run']}.",
        "",
        "Metrics as defined in DESIGN.md: errors are means over an episode's ticks until the end "
        "of the take or the fall; the ZMP margin is the smallest signed distance of the measured "
        "centre of pressure to the support polygon (positive inside).",
        "",
        *_settle_line(summary.get("settle_s")),
        "## By playback speed",
        "",
        "| speed | episodes | errors | falls | fall rate | hand mm | foot mm | joint RMSE deg "
        "| CoM mm | min ZMP margin mm | step ms median | step ms p99 | limit violations |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for g in summary["by_speed"]:
        lines.append(
            f"| {g['speed']:g}x | {g['episodes']} | {g['errors']} | {g['falls']} "
            f"| {_fmt(g['fall_rate'], 2)} "
            f"| {_fmt(g['hand_error_mm'])} | {_fmt(g['foot_error_mm'])} "
            f"| {_fmt(g['joint_rmse_deg'])} | {_fmt(g['com_error_mm'])} "
            f"| {_fmt(g['zmp_margin_min_mm'])} | {_fmt(g['step_ms_median'], 2)} "
            f"| {_fmt(g['step_ms_p99'], 2)} | {g['limit_violations']} |"
        )
    lines += [
        "",
        "## Episodes",
        "",
        "| take | speed | seed | policy | fell at s | duration s | hand mm | foot mm "
        "| joint RMSE deg | CoM mm | min ZMP margin mm | step ms median | step ms p99 "
        "| limit violations |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for e in report["episodes"]:
        if "error" in e:
            lines.append(
                f"| {e['take']} | {e['speed']:g}x | {e['seed']} | {_cell(e['policy'])} "
                "| error (see Errors) " + "| – " * 9 + "|"
            )
            continue
        fell = _fmt(e["fall_time_s"], 2) if e["fell"] else "no fall"
        lines.append(
            f"| {e['take']} | {e['speed']:g}x | {e['seed']} | {e['policy']} | {fell} "
            f"| {_fmt(e['duration_s'], 2)} | {_fmt(e['hand_error_mm'])} "
            f"| {_fmt(e['foot_error_mm'])} | {_fmt(e['joint_rmse_deg'])} "
            f"| {_fmt(e['com_error_mm'])} | {_fmt(e['zmp_margin_min_mm'])} "
            f"| {_fmt(e['step_ms_median'], 2)} | {_fmt(e['step_ms_p99'], 2)} "
            f"| {e['limit_violations']} |"
        )
    lines += _guard_section([e for e in report["episodes"] if "error" not in e])
    falls = [e for e in report["episodes"] if e.get("fell") and e.get("fall_reason")]
    if falls:
        lines += ["", "## Falls", ""]
        for e in falls:
            lines.append(
                f"- {e['take']} at {e['speed']:g}x, seed {e['seed']}: "
                f"{_fmt(e['fall_time_s'], 2)} s, {e['fall_reason']}"
            )
    errors = [e for e in report["episodes"] if "error" in e]
    if errors:
        lines += ["", "## Errors", "", "Episodes that could not run:", ""]
        lines += [
            f"- {e['take']} at {e['speed']:g}x, seed {e['seed']}: {e['error']}" for e in errors
        ]
    not_run = report.get("not_run", [])
    if not_run:
        lines += [
            "",
            "## Not run",
            "",
            "Episodes of the sweep that did not finish (`--resume` runs them):",
            "",
        ]
        lines += [
            f"- {e['take']} at {e['speed']:g}x, seed {e['seed']}, policy {e['policy']}: "
            f"{e['reason']}"
            for e in not_run
        ]
    if plots or episode_plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{Path(p).stem}]({p})" for p in plots]
    if episode_plots:
        lines += ["", "CoM and measured CoP against the support polygon, per episode:", ""]
        lines += [f"- [{Path(p).stem}]({p})" for p in episode_plots]
    return "\n".join(lines) + "\n"


def _settle_line(settle_s: Any) -> list[str]:
    if settle_s is None:
        return []
    values = settle_s if isinstance(settle_s, list) else [settle_s]
    text = " or ".join(f"{v:g}" for v in values)
    return [
        f"After each take the robot holds its last frame for {text} s; a fall then counts as a "
        "fall, the errors are averaged over the take alone.",
        "",
    ]


def _guard_section(episodes: Sequence[dict[str, Any]]) -> list[str]:
    """What the feasibility guard gave up, per episode in which it acted."""
    acted = [e for e in episodes if (e.get("guard_events") or 0) > 0]
    if not any(e.get("guard_events") is not None for e in episodes):
        return []
    lines = [
        "",
        "## Feasibility guard",
        "",
        f"The guard acted in {len(acted)} of {len(episodes)} episodes (swing slowed, lowered or "
        "held while the measured capture point neared the stance sole's edge).",
    ]
    if acted:
        lines += [
            "",
            "| take | speed | seed | swing limited s | guard events |",
            "|---|---:|---:|---:|---:|",
        ]
        lines += [
            f"| {e['take']} | {e['speed']:g}x | {e['seed']} | {_fmt(e['swing_limited_s'], 2)} "
            f"| {e['guard_events']} |"
            for e in acted
        ]
    return lines


# -- helpers -----------------------------------------------------------------------------------
def _group(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    episodes = [e for e in rows if "error" not in e]
    n = len(episodes)
    falls = sum(1 for e in episodes if e["fell"])
    group: dict[str, Any] = {
        "episodes": n,
        "errors": len(rows) - n,
        "falls": falls,
        "fall_rate": falls / n if n else None,
    }
    for name in MEAN_METRICS:
        values = [e[name] for e in episodes if e[name] is not None]
        group[name] = sum(values) / len(values) if values else None
    margins = [e["zmp_margin_min_mm"] for e in episodes if e["zmp_margin_min_mm"] is not None]
    group["zmp_margin_min_mm"] = min(margins) if margins else None
    p99 = [e["step_ms_p99"] for e in episodes if e["step_ms_p99"] is not None]
    group["step_ms_p99"] = max(p99) if p99 else None
    group["limit_violations"] = sum(int(e["limit_violations"]) for e in episodes)
    for name in GUARD_METRICS:
        values = [e[name] for e in episodes if e.get(name) is not None]
        group[name] = sum(values) if values else None
    return group


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def finite(value: Any) -> Any:
    """JSON has no NaN/Inf: write them as null; numpy scalars and arrays as plain values."""
    if isinstance(value, (np.generic, np.ndarray)):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _fmt(value: float | None, digits: int = 1) -> str:
    if value is None:
        return "–"
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text  # no "-0.0"
