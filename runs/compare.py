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
import logging
from pathlib import Path

from pyomo_irr.config import load_config, with_overrides
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.plots import plot_cumulative_water
from pyomo_irr.schedule import schedule_frame
from pyomo_irr.studies import SeasonStudy, compare_controllers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--out", required=True)
    parser.add_argument("--days", type=int)
    parser.add_argument("--ntheta", type=int, help="replace the field's sectors (quick runs)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    config = load_config(args.config)
    if args.ntheta:
        config = with_overrides(config, {"field.ntheta": args.ntheta})
    study = SeasonStudy(config, Path(args.out), days=args.days)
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
