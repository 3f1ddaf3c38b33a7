"""Run a scenario's season with the optimiser and both baselines; tabulate and plot.

Usage: ``python runs/compare.py runs/scenario1.toml --out runs/out/scenario1 [--days N]
[--ntheta N]``

Writes each controller's season files to ``OUT/<controller>/`` (as ``pyomo-irr season``; an
interrupted run resumes from the checkpoints), ``OUT/comparison.csv`` (one row per controller:
the summary.json figures) and ``OUT/cumulative_water.png`` (the three schedules' cumulative
water).
"""

from __future__ import annotations

import argparse

from pyomo_irr.io import atomic_write_csv
from pyomo_irr.plots import plot_cumulative_water
from pyomo_irr.schedule import schedule_frame
from pyomo_irr.studies import add_study_arguments, compare_controllers, study_from_arguments


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_study_arguments(parser)
    study = study_from_arguments(parser.parse_args())
    table, results = compare_controllers(study)
    atomic_write_csv(study.out_dir / "comparison.csv", table, index=False, float_format="%.6g")
    grid = study.scenario().grid
    schedules = {name: schedule_frame(r.events, grid.nr, r.planned_interval_days)
                 for name, r in results.items()}
    plot_cumulative_water(study.out_dir / "cumulative_water.png", schedules,
                          study.config.weather.season_days, grid)
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
