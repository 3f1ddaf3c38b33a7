"""Plots of runs (matplotlib, Agg backend), written atomically as PNG."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Save ``fig`` as PNG through a temporary file and ``os.replace``; close it.

    The destination's directory is created if needed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def plot_root_zone(path: str | os.PathLike[str], trajectory: pd.DataFrame,
                   actual_m: Sequence[float], conservative_m: Sequence[float],
                   title: str = "Root-zone pressure head") -> Path:
    """Min/mean/max root-zone head over time with the actual and conservative zones."""
    fig, ax = plt.subplots(figsize=(9, 4))
    t = trajectory["time_day"]
    ax.fill_between(t, trajectory["root_min_m"], trajectory["root_max_m"], alpha=0.3,
                    label="root-zone range")
    ax.plot(t, trajectory["root_mean_m"], lw=1.5, label="root-zone mean")
    for value, style, name in ((actual_m, "-", "actual zone"),
                               (conservative_m, "--", "conservative zone")):
        for k, v in enumerate(value):
            ax.axhline(v, color="k", ls=style, lw=0.8, label=name if k == 0 else None)
    ax.set_xlabel("time (days)")
    ax.set_ylabel("pressure head (m)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    return save_figure(fig, path)


def plot_schedule(path: str | os.PathLike[str], schedule: pd.DataFrame,
                  n_sprinklers: int) -> Path:
    """Depth of each sprinkler per event as grouped bars at the event's start day."""
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / n_sprinklers
    for k in range(n_sprinklers):
        ax.bar(schedule["start_day"] + (k - n_sprinklers / 2) * width,
               schedule[f"depth_mm_{k + 1}"], width=width, label=f"sprinkler {k + 1}")
    ax.set_xlabel("start day")
    ax.set_ylabel("depth (mm)")
    ax.set_title("Irrigation schedule")
    if n_sprinklers <= 8:
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_cumulative_water(path: str | os.PathLike[str], schedules: dict[str, pd.DataFrame],
                          season_days: float, grid: Any) -> Path:
    """Cumulative applied water (mm over the field) of one or several schedules."""
    ring_area = np.bincount(grid.ring[grid.surface_nodes], grid.surface_area, minlength=grid.nr)
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, schedule in schedules.items():
        depths = schedule[[f"depth_mm_{k + 1}" for k in range(grid.nr)]].to_numpy(float)
        mm = depths @ ring_area / ring_area.sum()
        days = np.concatenate([[0.0], schedule["start_day"].to_numpy(float), [season_days]])
        total = np.concatenate([[0.0], np.cumsum(mm), [mm.sum()]])
        ax.step(days, total, where="post", label=f"{name}: {mm.sum():.0f} mm")
    ax.set_xlabel("time (days)")
    ax.set_ylabel("cumulative water (mm)")
    ax.legend(fontsize=8)
    return save_figure(fig, path)
