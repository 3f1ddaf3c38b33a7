"""The reduction study on the scenarios (DESIGN §4): MSE against order, features against POD.

1. Scenario 2's field (kriged soil classes, ``runs/scenario2.toml``) with its operating-range
   snapshots (:meth:`~pyomo_irr.scenario.Scenario.reduction_settings`: per-ring inputs
   0 … u_max with a dry-down under the season's mean ET): for every clustering feature
   (log(−h), θ, h) a threshold sweep → order r and MSE of heads against the full model in the
   test case (the first snapshot run from the season's initial head), with the POD–Galerkin
   model of the same order built from the same snapshots.
2. Scenarios 1–3 at their config: reduced order, node/face groups and MSE (with POD's).

Usage: ``python runs/reduction.py [--ntheta N] [--out DIR]``; ``--ntheta`` replaces the
scenarios' 64 sectors (e.g. 16 for a quick run). Tables are printed and written as CSV with
the MSE plots and cluster maps into ``DIR`` (default ``runs/out/reduction``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd

from pyomo_irr.config import load_config
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.reduction import plot_clusters, plot_sweep, reduction_sweep
from pyomo_irr.scenario import Scenario, build_scenario

ROOT = Path(__file__).resolve().parents[1]
FEATURE_THRESHOLDS = {
    "log_suction": (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 14.0),
    "theta": (0.01, 0.02, 0.04, 0.07, 0.1, 0.15, 0.2, 0.3, 0.5),
    "head": (0.7, 1.5, 3.0, 5.0, 8.0, 12.0, 20.0, 30.0),
}
"""Thresholds per clustered quantity (units × √N), spanning orders from about 20 to 200 on
scenario 2 (N = 122 snapshots)."""


def scenario(number: int, ntheta: int | None) -> Scenario:
    """Scenario ``number`` of runs/, with ``ntheta`` sectors if given."""
    config = load_config(ROOT / "runs" / f"scenario{number}.toml")
    if ntheta is not None:
        config = replace(config, field=replace(config.field, ntheta=ntheta))
    return build_scenario(config)


def _show(title: str, table: pd.DataFrame) -> None:
    print(f"\n== {title}")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3g}"))


def feature_study(case: Scenario, out: Path) -> pd.DataFrame:
    """Threshold sweep of every feature on one scenario's field, POD beside (one table)."""
    model = case.model
    settings = case.reduction_settings()
    train = settings.train_snapshots(model)
    reference = settings.test_case.simulate(model, settings.n_snapshots)
    tables = []
    for quantity, thresholds in FEATURE_THRESHOLDS.items():
        start = time.perf_counter()
        reducer = replace(settings, quantity=quantity).reducer(thresholds[0])
        sweep = reduction_sweep(model, train, settings.test_case, thresholds, reducer=reducer,
                                n_snapshots=settings.n_snapshots, pod=True, reference=reference)
        sweep.insert(0, "quantity", quantity)
        _show(f"scenario 2 field, {quantity} ({time.perf_counter() - start:.0f} s)", sweep)
        plot_sweep(sweep, out / f"scenario2_{quantity}_sweep.png")
        tables.append(sweep)
    table = pd.concat(tables, ignore_index=True)
    atomic_write_csv(out / "scenario2_features.csv", table, index=False)
    return table


def scenario_orders(cases: dict[int, Scenario], out: Path) -> pd.DataFrame:
    """Order, groups and MSE (clustering and POD) of every scenario at its config threshold."""
    rows = []
    for number, case in cases.items():
        settings = case.reduction_settings()
        assert settings.threshold is not None  # reduction_settings always fixes it
        train = settings.train_snapshots(case.model)
        sweep = reduction_sweep(case.model, train, settings.test_case, [settings.threshold],
                                reducer=settings.reducer(settings.threshold),
                                n_snapshots=settings.n_snapshots, pod=True)
        fitted = settings.reducer(settings.threshold).fit(case.model, train)
        plot_clusters(case.grid, fitted.labels_, out / f"scenario{number}_clusters.png")
        rows.append({"scenario": number, "quantity": settings.quantity,
                     "ring_layers": str(settings.ring_layers), **sweep.iloc[0].to_dict()})
    table = pd.DataFrame(rows)
    _show("scenarios at their config", table)
    atomic_write_csv(out / "scenario_orders.csv", table, index=False)
    return table


def main() -> None:
    """Feature study on scenario 2's field, then the three scenarios' reduced models."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "out" / "reduction")
    parser.add_argument("--ntheta", type=int, default=None, help="sectors (default: config)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    cases = {number: scenario(number, args.ntheta) for number in (1, 2, 3)}
    feature_study(cases[2], args.out)
    scenario_orders(cases, args.out)
    print(f"\ntotal {time.perf_counter() - start:.0f} s; outputs in {args.out}")


if __name__ == "__main__":
    main()
