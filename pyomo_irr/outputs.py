"""Result files: trajectories, water balances and summaries, written atomically.

Every table has its units in its column names; every run directory gets a ``run.json`` with the
package version and the config it came from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pyomo_irr import __version__
from pyomo_irr.io import atomic_write_csv, atomic_write_json
from pyomo_irr.scenario import Scenario
from pyomo_irr.simulate import Trajectory
from pyomo_irr.units import SECONDS_PER_DAY


def node_label(scenario: Scenario, node: int) -> str:
    """Column name of one node's head, ``h_m_L<layer>_R<ring>_S<sector>`` (1-based)."""
    g = scenario.grid
    return f"h_m_L{g.layer[node] + 1}_R{g.ring[node] + 1}_S{g.sector[node] + 1}"


def trajectory_frame(scenario: Scenario, times_s: np.ndarray, heads_m: np.ndarray
                     ) -> pd.DataFrame:
    """``time_day``, the root zone's min/mean/max head and every root-zone node's head (m),
    from the heads of every node."""
    return trajectory_frame_from_root(scenario, times_s, heads_m[:, scenario.root_nodes()])


def trajectory_frame_from_root(scenario: Scenario, times_s: np.ndarray, root: np.ndarray
                               ) -> pd.DataFrame:
    """As :func:`trajectory_frame`, from the root-zone nodes' heads only."""
    nodes = scenario.root_nodes()
    frame = pd.DataFrame({
        "time_day": np.asarray(times_s) / SECONDS_PER_DAY,
        "root_min_m": root.min(axis=1),
        "root_mean_m": root.mean(axis=1),
        "root_max_m": root.max(axis=1),
    })
    per_node = pd.DataFrame(root, columns=[node_label(scenario, int(i)) for i in nodes])
    return pd.concat([frame, per_node], axis=1)


def run_metadata(scenario: Scenario, **extra: Any) -> dict[str, Any]:
    """Package version and the config the run came from."""
    return {"pyomo_irr_version": __version__, "config": str(scenario.config.source_path),
            **extra}


def write_simulation(out_dir: Path, scenario: Scenario, trajectory: Trajectory,
                     plots: bool = True) -> None:
    """``trajectory.csv``, ``water_balance.json``, ``run.json`` and ``root_heads.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = trajectory_frame(scenario, trajectory.times_s, trajectory.heads_m)
    atomic_write_csv(out_dir / "trajectory.csv", frame, index=False, float_format="%.6g")
    balance = {f"{k}_m3" if k != "relative_error" else k: v
               for k, v in trajectory.water_balance().items()}
    atomic_write_json(out_dir / "water_balance.json", balance)
    stats = trajectory.stats
    atomic_write_json(out_dir / "run.json", run_metadata(
        scenario, command="simulate", wall_s=stats.wall_s, steps=stats.steps,
        newton_iterations=stats.newton_iterations))
    if plots:
        from pyomo_irr.plots import plot_root_zone

        plot_root_zone(out_dir / "root_heads.png", frame, scenario.config.zone.actual_m,
                       scenario.config.zone.conservative_m)


def write_season(out_dir: Path, scenario: Scenario, result: Any, plots: bool = True) -> None:
    """The season files of DESIGN §7, each written atomically.

    ``schedule.csv``, ``trajectory.csv`` (root-zone heads), ``duals.csv``, ``horizons.csv``
    (one row per decision), the variable-rate prescription (``prescription.csv``,
    ``prescription_speed.csv``, ``prescription.geojson``; :mod:`pyomo_irr.prescription`),
    ``summary.json``, ``run.json`` and, with ``plots``,
    ``root_heads.png``, ``schedule.png`` and ``cumulative_water.png``.
    """
    from pyomo_irr.prescription import write_prescription
    from pyomo_irr.schedule import schedule_frame

    out_dir.mkdir(parents=True, exist_ok=True)
    nr = scenario.grid.nr
    schedule = schedule_frame(result.events, nr, result.planned_interval_days)
    atomic_write_csv(out_dir / "schedule.csv", schedule, index=False, float_format="%.6g")
    trajectory = trajectory_frame_from_root(scenario, result.times_s, result.root_heads_m)
    atomic_write_csv(out_dir / "trajectory.csv", trajectory, index=False, float_format="%.6g")
    atomic_write_csv(out_dir / "duals.csv", result.duals, index=False, float_format="%.8g")
    atomic_write_csv(out_dir / "horizons.csv", result.horizons, index=False, float_format="%.6g")
    write_prescription(out_dir, scenario, result.events)
    atomic_write_json(out_dir / "summary.json", result.summary)
    atomic_write_json(out_dir / "run.json", run_metadata(
        scenario, command="season", controller=result.controller, complete=result.complete))
    if plots:
        from pyomo_irr.plots import plot_cumulative_water, plot_root_zone, plot_schedule

        zone = scenario.config.zone
        plot_root_zone(out_dir / "root_heads.png", trajectory, zone.actual_m, zone.conservative_m,
                       title=f"Root-zone pressure head ({result.controller})")
        plot_schedule(out_dir / "schedule.png", schedule, nr)
        plot_cumulative_water(out_dir / "cumulative_water.png", {result.controller: schedule},
                              scenario.config.weather.season_days, scenario.grid)
