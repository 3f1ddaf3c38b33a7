"""Optimising the rates u and the dry-down T together vs irrigating at the maximum rate.

With the reduced model of scenario 1 (``runs/scenario1.toml``; ``--grid`` replaces the
field's ``nr × ntheta × nz`` through ``dataclasses.replace`` when the default grid is too slow)
one horizon (DESIGN §5) is solved for a few uniform initial heads in three ways:

* ``optimised``: u and T free → (u*, T*);
* ``max_rate_T_free``: every sprinkler of segment 1 held at ``u_max``, T free;
* ``max_rate_T_fixed``: ``u_max`` and T held at T*.

Segment 3 (the next horizon's irrigation) stays free in all three. Water is the mean depth
over the sprinklers in segment 1 (mm, ``HorizonPlan.mean_sprinkler_depth_mm``); the CSV also
has the field depth (``field_depth_mm``, area-weighted over the rings). Prints a table and
writes ``runs/out/motivation_optimised.csv`` (atomic write).

Run: ``python runs/motivation_optimised.py [--grid 3x8x6] [--heads -2.0,-2.5,-2.8]``
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np
import pandas as pd

from pyomo_irr.config import load_config
from pyomo_irr.forcing import SECONDS_PER_DAY
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.reduction import build_reduced_model
from pyomo_irr.scenario import build_scenario
from pyomo_irr.scheduler import HorizonPlan, HorizonScheduler, SchedulerSettings

HERE = pathlib.Path(__file__).resolve().parent
CONFIG = HERE / "scenario1.toml"
OUT = HERE / "out" / "motivation_optimised.csv"
HEADS_M = (-2.0, -2.5, -2.8)


def row(case: str, head_m: float, plan: HorizonPlan,
        reference: HorizonPlan | None = None) -> dict[str, object]:
    water = plan.mean_sprinkler_depth_mm
    out = {
        "initial_head_m": head_m, "case": case, "success": plan.success,
        "water_mm": water, "field_depth_mm": plan.field_depth_mm,
        "T_days": plan.dry_down_s / SECONDS_PER_DAY,
        "mm_per_day_of_T": water / (plan.dry_down_s / SECONDS_PER_DAY),
        "next_water_mm": float(np.mean(plan.next_rates_m_per_s) * plan.irrigation_s * 1e3),
        "objective": plan.objective, "yield_deficiency": plan.yield_deficiency,
        "max_lower_slack_m": plan.max_lower_slack_m, "zone_met": plan.zone_met,
        "iterations": plan.iterations, "wall_s": plan.wall_s,
    }
    out["extra_water_vs_optimised_mm"] = (water - reference.mean_sprinkler_depth_mm
                                          if reference is not None else 0.0)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", help="nr x ntheta x nz, e.g. 3x8x6 (default: the config's)")
    parser.add_argument("--heads", default=",".join(map(str, HEADS_M)),
                        help="comma-separated uniform initial heads (m)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args(argv)

    config = load_config(CONFIG)
    if args.grid:
        nr, ntheta, nz = (int(v) for v in args.grid.lower().split("x"))
        config = dataclasses.replace(config, field=dataclasses.replace(
            config.field, nr=nr, ntheta=ntheta, nz=nz))
    f = config.field
    tic = time.perf_counter()
    scenario = build_scenario(config)
    reduced = build_reduced_model(scenario)
    settings = SchedulerSettings.from_config(config)
    scheduler = HorizonScheduler(reduced, scenario.crop, settings)
    print(f"grid {f.nr}×{f.ntheta}×{f.nz} (n = {scenario.grid.n}), reduced order r = "
          f"{reduced.r}; setup {time.perf_counter() - tic:.1f} s (scheduler build "
          f"{scheduler.build_s:.1f} s)", flush=True)
    u_max = np.full(scenario.grid.nr, settings.u_max_m_per_s)

    rows = []
    for head in (float(v) for v in args.heads.split(",") if v):
        heads0 = reduced.head_of_cluster(reduced.project(np.full(scenario.grid.n, head)))
        scheduler.last_plan = None  # every initial head from the same cold guess
        free = scheduler.solve(heads0, scenario.forcing, 0.0)
        rows.append(row("optimised", head, free))
        at_max = scheduler.solve(heads0, scenario.forcing, 0.0, fix_rates_m_per_s=u_max)
        rows.append(row("max_rate_T_free", head, at_max, free))
        same_t = scheduler.solve(heads0, scenario.forcing, 0.0, fix_rates_m_per_s=u_max,
                                 fix_dry_down_s=free.dry_down_s)
        rows.append(row("max_rate_T_fixed", head, same_t, free))
        for r in rows[-3:]:
            print(f"  h0 {head:+.2f} m {r['case']:>17}: {r['water_mm']:6.2f} mm, "
                  f"T {r['T_days']:5.2f} d, J {r['objective']:+.5f}, ok {r['success']}",
                  flush=True)
    table = pd.DataFrame(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(args.out, table, float_format="%.6g")
    columns = ["initial_head_m", "case", "water_mm", "T_days", "mm_per_day_of_T",
               "extra_water_vs_optimised_mm", "objective", "max_lower_slack_m", "zone_met",
               "success"]
    print(table[columns].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {args.out}")
    failed = int((~table["success"]).sum())
    if failed:
        print(f"{failed} solve(s) did not converge (see the success column)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
