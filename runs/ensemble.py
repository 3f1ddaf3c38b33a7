"""Weather ensembles against the deterministic forecast: the optimiser's season per member count.

Scenario 3 by default, with forecast noise, planned against the forecast then climatology
(``ensemble_members = 0``) and against ``N`` members of past years' weather
(``[weather] ensemble_members``, docs/scheduler.md). One reduced model for all seasons.

Usage: ``python runs/ensemble.py runs/scenario3.toml --out runs/out/ensemble
[--members 0,3,5] [--noise 0.3] [--spread 0] [--seeds 0] [--days N]``

``--spread s`` makes members 2 … N see the forecast days drier or wetter (``[weather]
member_forecast_spread_rel``: ETo times ``1 + s z``, rain times ``1 − s z``, ``z`` from +1 to
−1), so that the members bound the forecast's error; member counts below 2 run without it.

``--seeds`` runs every member count once per ``[closedloop] seed`` (the forecast noise's
draw): one run says little, as a season's hours below hang on a few noisy forecast days.

Writes each season's files in ``OUT/seed_<S>/members_<N>/`` and ``OUT/ensemble.csv``: per seed
and member count (with its spread) the season's figures (events, water, hours below the
actual zone, yield deficiency, solver failures), the controller's build time (model and
persistent solver, s), the first solve (s, with the derivative build) and the median and
largest wall time of the later solves (s); with several seeds, a table per member count over
the seeds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from pyomo_irr.closedloop import make_controller, run_season
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.outputs import write_season
from pyomo_irr.studies import SeasonStudy, add_study_arguments, study_from_arguments

COLUMNS = ["seed", "ensemble_members", "member_forecast_spread_rel", "n_events",
           "total_water_mm", "hours_below_lower_zone", "min_root_head_m", "yield_deficiency",
           "solver_failures", "horizons", "build_s", "first_solve_s", "median_solve_s",
           "max_solve_s", "median_iterations"]


def counts(text: str) -> list[int]:
    """A comma-separated list of whole numbers ≥ 0, at least one (an ``argparse`` type)."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not whole numbers: {text!r}") from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError(f"need whole numbers >= 0, got {text!r}")
    return values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_study_arguments(parser)
    parser.add_argument("--members", type=counts, default=[0, 3, 5],
                        help="member counts, comma-separated (default 0,3,5)")
    parser.add_argument("--noise", type=float, default=0.3,
                        help="[weather] forecast_noise_rel of every season")
    parser.add_argument("--spread", type=float, default=0.0,
                        help="[weather] member_forecast_spread_rel of the seasons with 2 or "
                             "more members (default 0: the members share the forecast days)")
    parser.add_argument("--seeds", type=counts, default=[0],
                        help="[closedloop] seed values, comma-separated (default 0)")
    args = parser.parse_args()
    study = study_from_arguments(args, plots=False)
    rows = []
    for seed in args.seeds:
        for members in args.members:
            spread = args.spread if members >= 2 else 0.0
            rows.append({"seed": seed, "member_forecast_spread_rel": spread,
                         **season(study, members, args.noise, spread, seed)})
            table = pd.DataFrame(rows)[COLUMNS]
            atomic_write_csv(study.out_dir / "ensemble.csv", table, index=False,
                             float_format="%.6g")
            print(table.to_string(index=False), flush=True)
    if len(args.seeds) > 1:
        print(over_seeds(table).to_string(), flush=True)


def season(study: SeasonStudy, members: int, noise: float, spread: float,
           seed: int) -> dict[str, float]:
    """One season with ``members`` weather members (0: the deterministic forecast) under
    forecast noise ``noise`` drawn with ``seed``, members 2 … N spread by ``spread`` on the
    forecast days: its summary and solve times."""
    overrides = {"weather.ensemble_members": members, "weather.forecast_noise_rel": noise,
                 "weather.member_forecast_spread_rel": spread, "closedloop.seed": seed}
    scenario = study.scenario(overrides)
    reduced = study.reduced_model(scenario, overrides)
    tic = time.perf_counter()
    controller = make_controller(scenario, "mpc", reduced)
    build_s = time.perf_counter() - tic
    result = run_season(scenario, controller, progress=False)
    write_season(study.out_dir / f"seed_{seed}" / f"members_{members}", scenario, result,
                 plots=False)
    solves = result.horizons["solve_wall_s"].to_numpy(float)
    later = solves[1:]
    return {**result.summary, "horizons": len(result.horizons), "build_s": build_s,
            "first_solve_s": solves[0],
            "median_solve_s": float(np.median(later)) if later.size else np.nan,
            "max_solve_s": float(later.max()) if later.size else np.nan,
            "median_iterations": float(result.horizons["iterations"].median())}


def over_seeds(table: pd.DataFrame) -> pd.DataFrame:
    """Per member count over the seeds: seasons, mean events and water, mean and largest
    hours below the zone, seasons with none, failed horizons."""
    grouped = table.groupby("ensemble_members")
    hours = grouped["hours_below_lower_zone"]
    return pd.DataFrame({
        "seasons": grouped.size(),
        "mean_events": grouped["n_events"].mean(),
        "mean_water_mm": grouped["total_water_mm"].mean(),
        "mean_hours_below": hours.mean(),
        "max_hours_below": hours.max(),
        "seasons_with_0_h": hours.apply(lambda h: int((h == 0).sum())),
        "solver_failures": grouped["solver_failures"].sum(),
    })


if __name__ == "__main__":
    main()
