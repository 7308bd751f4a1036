"""Plots of an evaluation (PNG, matplotlib's Agg canvas; no display, no pyplot global state).

- :func:`plot_episode`: the robot's CoM and measured centre of pressure against the support
  polygon over time (x and y against time, with the polygon's extent shaded, and a top view),
  with the controller's CoM and ZMP references where it gave them.
- :func:`plot_summary`: fall rate and mean errors against playback speed.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from nao_imitation_env.evaluation.report import ReportError
from nao_imitation_env.files import write_bytes_atomically

_COM = "tab:blue"
_COP = "tab:red"
_REF = "tab:gray"
_ZMP = "tab:orange"
_POLY = "tab:green"


def _save(fig: Figure, path: str | os.PathLike | BinaryIO) -> Path | BinaryIO:
    """Write ``fig`` as PNG to a binary file object, or to a file name (whole or not at all,
    folder created; :class:`~.report.ReportError` if it cannot be written)."""
    if hasattr(path, "write"):
        FigureCanvasAgg(fig).print_png(path)
        return path
    png = io.BytesIO()
    FigureCanvasAgg(fig).print_png(png)
    path = Path(path)
    try:
        write_bytes_atomically(path, png.getvalue())
    except OSError as exc:
        raise ReportError(f"cannot write {path}: {exc.strerror or exc}") from exc
    return path


def plot_episode(
    trace: dict[str, Any],
    path: str | os.PathLike | BinaryIO,
    title: str = "",
    fall_time_s: float | None = None,
) -> Path | BinaryIO:
    """Write the CoM/CoP-against-support-polygon figure of one episode to ``path`` (PNG; a file
    name or a binary file object).

    ``trace`` is :meth:`EpisodeTrace.arrays`: ``time_s`` (K,), ``com_xy_m``, ``com_ref_xy_m``,
    ``cop_xy_m``, ``zmp_ref_xy_m`` (K, 2) world m, ``support_vertices`` K arrays (n, 2)."""
    t = np.asarray(trace["time_s"], dtype=float)
    com = 1000.0 * np.asarray(trace["com_xy_m"], dtype=float).reshape(-1, 2)
    com_ref = 1000.0 * np.asarray(trace["com_ref_xy_m"], dtype=float).reshape(-1, 2)
    cop = 1000.0 * np.asarray(trace["cop_xy_m"], dtype=float).reshape(-1, 2)
    zmp_ref = 1000.0 * np.asarray(trace["zmp_ref_xy_m"], dtype=float).reshape(-1, 2)
    polygons = [1000.0 * np.asarray(v, float).reshape(-1, 2) for v in trace["support_vertices"]]
    lo = np.array([p.min(axis=0) if len(p) else [np.nan, np.nan] for p in polygons]).reshape(-1, 2)
    hi = np.array([p.max(axis=0) if len(p) else [np.nan, np.nan] for p in polygons]).reshape(-1, 2)

    fig = Figure(figsize=(12, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=(2.2, 1))
    for row, axis in enumerate("xy"):
        ax = fig.add_subplot(grid[row, 0])
        if len(t):
            ax.fill_between(
                t, lo[:, row], hi[:, row], color=_POLY, alpha=0.2, step="mid",
                label="support polygon extent",
            )  # fmt: skip
            ax.plot(t, cop[:, row], color=_COP, lw=1.0, label="CoP (measured)")
            ax.plot(t, com[:, row], color=_COM, lw=1.5, label="CoM")
            if np.any(np.isfinite(com_ref[:, row])):
                ax.plot(t, com_ref[:, row], color=_REF, lw=1.0, ls="--", label="CoM reference")
            if np.any(np.isfinite(zmp_ref[:, row])):
                ax.plot(t, zmp_ref[:, row], color=_ZMP, lw=1.0, ls=":", label="ZMP reference")
        if fall_time_s is not None:
            ax.axvline(fall_time_s, color="k", lw=1.0, label="fall")
        ax.set_ylabel(f"{axis} world (mm)")
        ax.grid(True, alpha=0.3)
        if row == 0:
            ax.legend(loc="upper right", fontsize=8)
        else:
            ax.set_xlabel("time since the take started (s)")

    top = fig.add_subplot(grid[:, 1])
    if polygons:
        step = max(1, len(polygons) // 8)
        for k in range(0, len(polygons), step):
            p = polygons[k]
            if len(p):
                closed = np.vstack([p, p[:1]])
                top.plot(closed[:, 0], closed[:, 1], color=_POLY, lw=0.8, alpha=0.6)
    top.plot(cop[:, 0], cop[:, 1], color=_COP, lw=0.8, label="CoP")
    top.plot(com[:, 0], com[:, 1], color=_COM, lw=1.5, label="CoM")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x world (mm)")
    top.set_ylabel("y world (mm)")
    top.set_title("top view (support polygon at 8 instants)", fontsize=9)
    top.grid(True, alpha=0.3)
    top.legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_summary(report: dict[str, Any], path: str | os.PathLike) -> Path:
    """Fall rate and mean errors against playback speed (from ``report["summary"]["by_speed"]``)."""
    groups: Sequence[dict[str, Any]] = report["summary"]["by_speed"]
    speeds = np.array([g["speed"] for g in groups], dtype=float)

    def series(name: str) -> np.ndarray:
        return np.array([np.nan if g[name] is None else g[name] for g in groups], dtype=float)

    fig = Figure(figsize=(11, 4), layout="constrained")
    ax_fall, ax_err, ax_joint = fig.subplots(1, 3)
    ax_fall.bar(speeds, series("fall_rate"), width=0.2, color="tab:red")
    ax_fall.set_ylim(0.0, 1.0)
    ax_fall.set_ylabel("fall rate")
    for name, label in (
        ("hand_error_mm", "hand"),
        ("foot_error_mm", "swing foot"),
        ("com_error_mm", "CoM"),
    ):
        ax_err.plot(speeds, series(name), marker="o", label=label)
    ax_err.set_ylabel("mean error (mm)")
    ax_err.legend(fontsize=8)
    ax_joint.plot(speeds, series("joint_rmse_deg"), marker="o", color="tab:purple")
    ax_joint.set_ylabel("joint RMSE (deg)")
    for ax in (ax_fall, ax_err, ax_joint):
        ax.set_xlabel("playback speed (x)")
        ax.set_xticks(speeds)
        ax.grid(True, alpha=0.3)
    n = report["summary"]["episodes"]
    fig.suptitle(f"{n} episodes: fall rate and errors against playback speed")
    return _save(fig, path)
