"""The figure of ``nao-imitate retarget --plot``: balance and hand tracking over a take."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from nao_imitation_env.control.offline import OfflineResult


def plot_retarget(result: OfflineResult, path: str | os.PathLike, title: str = "") -> Path:
    """Write a PNG: CoM and ZMP reference against the support polygon's extent (x and y over
    time, and a top view), and each hand's target height against the robot's."""
    t = result.time
    fig = Figure(figsize=(12, 8), constrained_layout=True)
    axes = fig.subplots(2, 2)
    lo = np.array([v.min(axis=0) for v in result.polygon_vertices]) * 1e3
    hi = np.array([v.max(axis=0) for v in result.polygon_vertices]) * 1e3
    for i, axis_name in enumerate("xy"):
        ax = axes[0, i]
        ax.fill_between(t, lo[:, i], hi[:, i], color="tab:green", alpha=0.2, label="support")
        ax.plot(t, result.com[:, i] * 1e3, color="tab:blue", label="CoM (robot)")
        ax.plot(t, result.com_ref[:, i] * 1e3, "--", color="tab:gray", label="CoM reference")
        ax.plot(t, result.zmp_ref[:, i] * 1e3, color="tab:orange", lw=0.8, label="ZMP reference")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{axis_name} (mm, world)")
        ax.legend(loc="best", fontsize=8)
    ax = axes[1, 0]
    for k, (name, color) in enumerate((("left", "tab:blue"), ("right", "tab:red"))):
        ax.plot(t, result.hand_targets[:, k, 2] * 1e3, "--", color=color, label=f"{name} target")
        ax.plot(t, result.hands[:, k, 2] * 1e3, color=color, label=f"{name} robot")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("hand height (mm)")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1, 1]
    for verts in result.polygon_vertices[:: max(1, len(t) // 8)]:
        closed = np.vstack([verts, verts[:1]]) * 1e3
        ax.plot(closed[:, 0], closed[:, 1], color="tab:green", alpha=0.4)
    ax.plot(result.com[:, 0] * 1e3, result.com[:, 1] * 1e3, color="tab:blue", label="CoM")
    ax.plot(
        result.zmp_ref[:, 0] * 1e3,
        result.zmp_ref[:, 1] * 1e3,
        color="tab:orange",
        lw=0.8,
        label="ZMP reference",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title("top view")
    ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig).print_png(str(path))
    return path
