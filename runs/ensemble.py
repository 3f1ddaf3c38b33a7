"""Weather ensembles against the deterministic forecast: the optimiser's season per member count.

Scenario 3 by default, with forecast noise, planned against the forecast then climatology
(``ensemble_members = 0``) and against ``N`` members of past years' weather
(``[weather] ensemble_members``, docs/scheduler.md). One reduced model for all seasons.

Usage: ``python runs/ensemble.py runs/scenario3.toml --out runs/out/ensemble
[--members 0,3,5] [--noise 0.3] [--days N]``

Writes each season's files in ``OUT/members_<N>/`` and ``OUT/ensemble.csv``: per member count
the season's figures (events, water, hours below the actual zone, yield deficiency, solver
failures), the controller's build time (model and persistent solver, s), the first solve (s,
with the derivative build) and the median and largest wall time of the later solves (s).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from pyomo_irr.closedloop import make_controller, run_season
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.outputs import write_season
from pyomo_irr.studies import add_study_arguments, study_from_arguments

COLUMNS = ["ensemble_members", "n_events", "total_water_mm", "hours_below_lower_zone",
           "min_root_head_m", "yield_deficiency", "solver_failures", "horizons", "build_s",
           "first_solve_s", "median_solve_s", "max_solve_s", "median_iterations"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_study_arguments(parser)
    parser.add_argument("--members", default="0,3,5", help="member counts, comma-separated")
    parser.add_argument("--noise", type=float, default=0.3,
                        help="[weather] forecast_noise_rel of every season")
    args = parser.parse_args()
    study = study_from_arguments(args, plots=False)
    rows = []
    for members in (int(v) for v in args.members.split(",") if v):
        overrides = {"weather.ensemble_members": members,
                     "weather.forecast_noise_rel": args.noise}
        scenario = study.scenario(overrides)
        reduced = study.reduced_model(scenario, overrides)
        tic = time.perf_counter()
        controller = make_controller(scenario, "mpc", reduced)
        build_s = time.perf_counter() - tic
        result = run_season(scenario, controller, progress=False)
        directory = study.out_dir / f"members_{members}"
        write_season(directory, scenario, result, plots=False)
        solves = result.horizons["solve_wall_s"].to_numpy(float)
        rows.append({**result.summary, "horizons": len(result.horizons), "build_s": build_s,
                     "first_solve_s": solves[0],
                     "median_solve_s": float(np.median(solves[1:])) if solves.size > 1
                     else np.nan,
                     "max_solve_s": float(solves[1:].max()) if solves.size > 1 else np.nan,
                     "median_iterations": float(result.horizons["iterations"].median())})
        table = pd.DataFrame(rows)[COLUMNS]
        atomic_write_csv(study.out_dir / "ensemble.csv", table, index=False,
                         float_format="%.6g")
        print(table.to_string(index=False), flush=True)


if __name__ == "__main__":
    main()
