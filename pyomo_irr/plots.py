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
from numpy.typing import NDArray  # noqa: E402

FloatArray = NDArray[np.float64]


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


def plot_field_layer(path: str | os.PathLike[str], grid: Any, heads_m: FloatArray, layer: int,
                     title: str) -> Path:
    """A polar map of one layer's heads (``layer`` 0-based), rings by radius, sectors by angle."""
    nodes = grid.layer_nodes(layer)
    values = np.empty((grid.nr, grid.ntheta))
    values[grid.ring[nodes], grid.sector[nodes]] = np.asarray(heads_m, dtype=float)[nodes]
    theta_edges = np.linspace(0.0, 2.0 * np.pi, grid.ntheta + 1)
    r_edges = np.linspace(0.0, grid.radius_m, grid.nr + 1)
    fig, ax = plt.subplots(figsize=(5.5, 5), subplot_kw={"projection": "polar"})
    mesh = ax.pcolormesh(theta_edges, r_edges, values, shading="flat", cmap="viridis")
    ax.set_yticks(r_edges[1:])
    ax.set_yticklabels([f"{r:.0f} m" for r in r_edges[1:]], fontsize=7)
    fig.colorbar(mesh, ax=ax, pad=0.1, label="pressure head (m)")
    ax.set_title(title)
    return save_figure(fig, path)


def plot_layers_with_weather(path: str | os.PathLike[str], trajectory_days: FloatArray,
                             layer_heads_m: dict[str, FloatArray], weather_days: FloatArray,
                             rain_mm: FloatArray, eto_mm: FloatArray,
                             actual_m: Sequence[float], title: str) -> Path:
    """Mean head of each layer over time above the daily rain and ETo."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1]})
    for name, heads in layer_heads_m.items():
        top.plot(trajectory_days, heads, lw=1.2, label=name)
    for value in actual_m:
        top.axhline(value, color="k", lw=0.8)
    top.set_ylabel("mean pressure head (m)")
    top.set_title(title)
    top.legend(fontsize=8, ncol=3, loc="lower left")
    bottom.bar(weather_days + 0.5, rain_mm, width=0.9, label="rain")
    bottom.plot(weather_days + 0.5, eto_mm, color="tab:red", lw=1.2, label="ETo")
    bottom.set_xlabel("time (days)")
    bottom.set_ylabel("mm/day")
    bottom.legend(fontsize=8)
    return save_figure(fig, path)


TRADEOFF_LABELS = {"weights.water": "water", "weights.time": "time",
                   "horizon.irrigation_revolutions": "rev"}
"""Short names of the swept config keys in the trade-off figure's labels."""


def _short(value: object) -> str:
    """A swept value as a label: numbers in ``g`` format, anything else as it is."""
    return format(value, "g") if isinstance(value, float | int) else str(value)


def plot_tradeoff(path: str | os.PathLike[str], table: pd.DataFrame, title: str) -> Path:
    """Total water against pivot runs, one point per season, coloured by hours below the zone.

    ``table``: rows of :func:`pyomo_irr.studies.tradeoff_study` (``point``, ``controller``,
    ``n_events``, ``total_water_mm``, ``hours_below_lower_zone`` and the swept config keys,
    ``section.key``, with which each optimiser point is labelled).
    """
    fig, ax = plt.subplots(figsize=(7, 5))
    mpc = table[table["controller"] == "mpc"]
    hours = mpc["hours_below_lower_zone"]
    points = ax.scatter(mpc["n_events"], mpc["total_water_mm"], c=hours, cmap="viridis_r", s=50,
                        vmin=0.0, vmax=max(1.0, float(hours.max())), label="optimiser",
                        zorder=3)
    swept = [column for column in table.columns if "." in column]
    for _, row in mpc.iterrows():
        label = ", ".join(f"{TRADEOFF_LABELS.get(key, key.split('.')[-1])} "
                          f"{_short(row[key])}" for key in swept) or row["point"]
        ax.annotate(label, (row["n_events"], row["total_water_mm"]), fontsize=7,
                    xytext=(4, 3), textcoords="offset points")
    for (_, row), marker in zip(table[table["controller"] != "mpc"].iterrows(), "sD^v",
                                strict=False):
        ax.scatter(row["n_events"], row["total_water_mm"], marker=marker, color="tab:red", s=60,
                   label=f"{row['controller']} ({row['hours_below_lower_zone']:.0f} h below)",
                   zorder=3)
    fig.colorbar(points, ax=ax, label="hours below the actual zone (optimiser)")
    ax.set_xlabel("pivot runs (events)")
    ax.set_ylabel("total water (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_initial_states(path: str | os.PathLike[str],
                        runs: dict[str, tuple[FloatArray, FloatArray, pd.DataFrame]],
                        actual_m: Sequence[float], season_days: float) -> Path:
    """One root-zone node's head and sprinkler 1's depth per event, for several initial states.

    ``runs``: label → (time in days, that node's head in m, the season's schedule table).
    """
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, (days, heads, schedule) in runs.items():
        line, = top.plot(days, heads, lw=1.2, label=label)
        bottom.step(np.concatenate([[0.0], schedule["start_day"].to_numpy(float), [season_days]]),
                    np.concatenate([[0.0], schedule["depth_mm_1"].to_numpy(float), [0.0]]),
                    where="post", color=line.get_color(), lw=1.0)
        bottom.plot(schedule["start_day"], schedule["depth_mm_1"], "o", ms=3,
                    color=line.get_color())
    for value in actual_m:
        top.axhline(value, color="k", lw=0.8)
    top.set_ylabel("root-zone head (m)")
    top.legend(fontsize=8)
    bottom.set_xlabel("time (days)")
    bottom.set_ylabel("sprinkler 1 depth (mm)")
    return save_figure(fig, path)
