"""Run a scenario's season with the optimiser and both baselines; tabulate and plot.

Usage: ``python runs/compare.py runs/scenario1.toml --out runs/out/scenario1 [--days N]``

Writes each controller's season files to ``OUT/<controller>/`` (as ``pyomo-irr season``),
``OUT/comparison.csv`` (one row per controller: the summary.json figures) and
``OUT/cumulative_water.png`` (the three schedules' cumulative water).
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace
from pathlib import Path

import pandas as pd

from pyomo_irr.closedloop import (
    FixedCalendarController,
    MadController,
    RecedingHorizonController,
    run_season,
)
from pyomo_irr.config import load_config
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.outputs import write_season
from pyomo_irr.plots import plot_cumulative_water
from pyomo_irr.reduction import build_reduced_model
from pyomo_irr.scenario import build_scenario
from pyomo_irr.schedule import schedule_frame

COLUMNS = ["controller", "n_events", "mean_interval_days", "total_water_mm", "yield_deficiency",
           "min_root_head_m", "hours_below_lower_zone", "hours_below_conservative_zone",
           "hours_above_upper_zone", "mass_balance_rel_error", "solver_failures", "wall_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out", required=True)
    parser.add_argument("--days", type=int)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    config = load_config(args.config)
    if args.days:
        config = replace(config, weather=replace(config.weather, season_days=args.days))
    scenario = build_scenario(config)
    out = Path(args.out)
    controllers = [RecedingHorizonController(scenario, build_reduced_model(scenario)),
                   FixedCalendarController(scenario), MadController(scenario)]
    rows, schedules = [], {}
    for controller in controllers:
        directory = out / controller.name
        directory.mkdir(parents=True, exist_ok=True)
        result = run_season(scenario, controller, checkpoint_dir=directory)
        write_season(directory, scenario, result)
        rows.append(result.summary)
        schedules[controller.name] = schedule_frame(result.events, scenario.grid.nr,
                                                    result.planned_interval_days)
    table = pd.DataFrame(rows)[COLUMNS]
    atomic_write_csv(out / "comparison.csv", table, index=False, float_format="%.6g")
    plot_cumulative_water(out / "cumulative_water.png", schedules,
                          scenario.config.weather.season_days, scenario.grid)
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
