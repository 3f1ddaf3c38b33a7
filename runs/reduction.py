"""The reduction study on the scenarios (DESIGN §4): MSE against order, features against POD.

1. Scenario 2's field (kriged soil classes, ``runs/scenario2.toml``) with its operating-range
   snapshots (:meth:`~pyomo_irr.scenario.Scenario.reduction_settings`: per-ring inputs
   0 … u_max with a dry-down under the season's mean ET): for every clustering feature
   (h, log(−h), θ) and every key below the root zone (ring and layer, the default; layer
   only, clusters spanning rings; ring columns) a sweep of target orders → order r and MSE
   of heads and of θ against the full model in the test case (the first snapshot run from
   the season's initial head), with the POD–Galerkin model of the same order built from the
   same snapshots (computed once per order).
2. Scenarios 1–3 at their config: the order the default settings give, node/face groups and
   MSE (with POD's), and each scenario's sweep (``pyomo-irr reduce``'s table).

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
from pyomo_irr.reduction import (
    plot_clusters,
    plot_sweep,
    pod_sweep,
    reduction_study,
    reduction_sweep,
)
from pyomo_irr.scenario import Scenario, build_scenario

ROOT = Path(__file__).resolve().parents[1]
STUDY_ORDERS = (20, 22, 24, 27, 30, 33, 36, 40, 45, 54, 60, 70, 80, 100, 120)
"""Target orders of the feature study (clamped to what each key structure allows)."""
FEATURES = ("head", "log_suction", "theta")
DEEP_KEYS = ("ring_layer", "layer", "ring")


def scenario(number: int, ntheta: int | None) -> Scenario:
    """Scenario ``number`` of runs/, with ``ntheta`` sectors if given."""
    config = load_config(ROOT / "runs" / f"scenario{number}.toml")
    if ntheta is not None:
        config = replace(config, field=replace(config.field, ntheta=ntheta))
    return build_scenario(config)


def _show(title: str, table: pd.DataFrame) -> None:
    print(f"\n== {title}", flush=True)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3g}"), flush=True)


def feature_study(case: Scenario, out: Path, features: tuple[str, ...] = FEATURES,
                  deep_keys: tuple[str, ...] = DEEP_KEYS) -> pd.DataFrame:
    """Sweep of target orders for every feature and deep key on one scenario's field, POD
    beside (one table, ``scenario2_features.csv``)."""
    model = case.model
    settings = case.reduction_settings()
    train = settings.train_snapshots(model)
    reference = settings.test_case.simulate(model, settings.n_snapshots)
    tables = []
    for deep_key in deep_keys:
        for quantity in features:
            start = time.perf_counter()
            reducer = replace(settings, quantity=quantity, deep_key=deep_key).reducer(1.0)
            sweep = reduction_sweep(model, train, settings.test_case, orders=STUDY_ORDERS,
                                    reducer=reducer, n_snapshots=settings.n_snapshots,
                                    reference=reference).drop_duplicates("order")
            sweep.insert(0, "deep_key", deep_key)
            sweep.insert(0, "quantity", quantity)
            print(f"{quantity}, deep key {deep_key}: {time.perf_counter() - start:.0f} s",
                  flush=True)
            tables.append(sweep)
    table = pd.concat(tables, ignore_index=True)
    start = time.perf_counter()
    pod = pod_sweep(model, train, settings.test_case, table["order"].unique(),
                    n_snapshots=settings.n_snapshots, reference=reference)
    print(f"POD at {len(pod)} orders: {time.perf_counter() - start:.0f} s", flush=True)
    table = table.merge(pod, on="order", how="left")
    table["monotone_mse_m2"] = table.groupby(["quantity", "deep_key"])["mse_m2"].transform(
        lambda mse: mse.sort_index().is_monotonic_decreasing)
    table["at_most_pod"] = table["mse_m2"] <= table["pod_mse_m2"].fillna(float("inf"))
    _show("scenario 2 field: features and deep keys against POD", table)
    atomic_write_csv(out / "scenario2_features.csv", table, index=False)
    for deep_key in deep_keys:
        plot_sweep(table[table["deep_key"] == deep_key],
                   out / f"reduction_scenario2_{deep_key}_sweep.png", by="quantity")
    return table


def scenario_orders(cases: dict[int, Scenario], out: Path) -> pd.DataFrame:
    """Order, groups and MSE (clustering and POD) of every scenario at its config threshold,
    and each scenario's sweep of target orders (``scenario{k}_sweep.csv``)."""
    rows = []
    for number, case in cases.items():
        start = time.perf_counter()
        study = reduction_study(case)
        sweep = study.sweep
        atomic_write_csv(out / f"scenario{number}_sweep.csv", sweep, index=False)
        plot_sweep(sweep, out / f"reduction_scenario{number}_sweep.png")
        plot_clusters(case.grid, study.labels, out / f"scenario{number}_clusters.png")
        _show(f"scenario {number} sweep ({time.perf_counter() - start:.0f} s)", sweep)
        chosen = sweep[sweep["threshold"] == study.threshold].iloc[0].to_dict()
        rows.append({"scenario": number, "quantity": study.settings.quantity,
                     "ring_layers": str(study.settings.ring_layers),
                     "deep_key": study.settings.deep_key, **chosen})
    table = pd.DataFrame(rows)
    _show("scenarios at their config", table)
    atomic_write_csv(out / "scenario_orders.csv", table, index=False)
    return table


def main() -> None:
    """Feature study on scenario 2's field, then the three scenarios' reduced models."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "out" / "reduction")
    parser.add_argument("--ntheta", type=int, default=None, help="sectors (default: config)")
    parser.add_argument("--features", nargs="*", default=FEATURES, choices=FEATURES,
                        help="clustered quantities of the feature study (none: skip it)")
    parser.add_argument("--deep-keys", nargs="+", default=DEEP_KEYS, choices=DEEP_KEYS,
                        help="keys below the root zone of the feature study")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    cases = {number: scenario(number, args.ntheta) for number in (1, 2, 3)}
    if args.features:
        feature_study(cases[2], args.out, tuple(args.features), tuple(args.deep_keys))
    scenario_orders(cases, args.out)
    print(f"\ntotal {time.perf_counter() - start:.0f} s; outputs in {args.out}")


if __name__ == "__main__":
    main()
