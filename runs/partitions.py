"""How the reduced model's partition sets its prediction error and its horizon's cost.

On scenario 2's kriged soil classes on a small grid (default 5×16×6, 480 nodes), each
partition below becomes a :class:`~pyomo_irr.reduction.ReducedModel` in a
:class:`~pyomo_irr.scheduler.HorizonScheduler` with the scenario's settings. Its first horizon
is solved, then re-solved from heads 0.2 m lower (the warm start, as in a season), and its
first plan is integrated with scipy on the reduced and on the full model (the prediction
line of ``benchmarks/bench_scheduler.py``, whose function it calls). Printed per partition:
the order, the largest root-layer head error at the horizon's end and over it, the driest
root node at the end on both models, the plan's objective, water and ``T``, and the
re-solve's IPOPT iterations and seconds per iteration.

Partitions: the scenario's clustering with the soil key in other layers
(``[reduction] soil_key``, ``deep_key``; the threshold of the config), and hand-made
partitions below the root layer that merge rings or layers outright.

Usage: ``python runs/partitions.py [--config runs/scenario2.toml] [--grid 5x16x6]
[--partitions root,all,...]``. About 2–3 minutes per partition and 2 minutes for the full
model's build.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from pyomo_irr.config import load_config
from pyomo_irr.reduction import ReducedModel
from pyomo_irr.reduction.clustering import renumber_labels
from pyomo_irr.scenario import Scenario, build_scenario
from pyomo_irr.scheduler import HorizonScheduler, SchedulerSettings

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_scheduler import prediction_record  # noqa: E402  (the benchmark's prediction line)

DELTA_HEAD_M = -0.2

KEYED = ("none", "root", "surface", "all", "all/deep layer", "all/deep ring", "root+deep",
         "root+deep/deep layer", "root+next layer")
"""Partitions by clustering keys: ``"none"``, ``"root"``, ``"surface"`` and ``"all"`` are
``[reduction] soil_key``'s values; ``root+deep`` has the soil key in the root layers and every
layer below, ``root+next layer`` in the root layers and the one below; ``/deep layer`` and
``/deep ring`` are ``deep_key = "layer"`` and ``"ring"`` (default ``"ring_layer"``)."""


def _keys(scenario: Scenario, name: str) -> tuple[tuple[int, ...], str]:
    """0-based layers of the soil key and the deep key of a :data:`KEYED` partition."""
    root = tuple(scenario.root_layers)
    deep = tuple(range(max(root) + 1, scenario.grid.nz))
    soil, _, deep_key = name.partition("/deep ")
    layers = {"none": (), "root": root, "surface": tuple(range(max(root) + 1)),
              "all": tuple(range(scenario.grid.nz)), "root+deep": root + deep,
              "root+next layer": root + deep[:1]}[soil]
    return layers, deep_key.replace(" ", "_") or "ring_layer"


def _combined(*keys: np.ndarray) -> np.ndarray:
    """One label per distinct tuple of the integer keys."""
    label = np.zeros(keys[0].size, dtype=np.int64)
    for key in keys:
        label = label * (int(key.max()) + 1) + key
    return renumber_labels(label)


def _by_hand(scenario: Scenario) -> dict[str, np.ndarray]:
    """Soil, ring and layer above the deepest root layer; below it rings merged outright
    and layers kept, all merged, or all merged but the first."""
    grid, soil = scenario.grid, scenario.model.soil.soil_index
    deep_from = max(scenario.root_layers) + 1
    deep = grid.layer >= deep_from
    ring = np.where(deep, 0, grid.ring)
    return {
        "deep rings merged": _combined(soil, ring, grid.layer),
        "deep one per soil": _combined(soil, ring, np.where(deep, deep_from, grid.layer)),
        "deep: layers below the first merged": _combined(
            soil, ring, np.minimum(grid.layer, deep_from + 1)),
    }


def partitions(scenario: Scenario, names: list[str]) -> dict[str, np.ndarray]:
    """Labels of every named partition (:data:`KEYED` or :func:`_by_hand`)."""
    base = scenario.reduction_settings()
    assert base.threshold is not None  # reduction_settings always fixes it
    hand = _by_hand(scenario)
    unknown = [name for name in names if name not in hand and name not in KEYED]
    if unknown:
        raise SystemExit(f"unknown partition(s) {unknown}; use {', '.join([*KEYED, *hand])}")
    keyed = [name for name in names if name in KEYED]
    snapshots = base.train_snapshots(scenario.model) if keyed else None
    labels = {name: hand[name] for name in names if name in hand}
    for name in keyed:
        soil_layers, deep_key = _keys(scenario, name)
        settings = dataclasses.replace(base, soil_layers=soil_layers, deep_key=deep_key)
        assert snapshots is not None  # taken when a keyed partition is named
        labels[name] = settings.reducer(base.threshold).fit(scenario.model, snapshots).labels_
    return labels


def measure(scenario: Scenario, settings: SchedulerSettings, full: HorizonScheduler,
            name: str, labels: np.ndarray) -> str:
    """Solve, re-solve and predict with one partition; its table row."""
    reduced = ReducedModel(scenario.model, labels)
    scheduler = HorizonScheduler(reduced, scenario.crop, settings)
    heads0 = reduced.head_of_cluster(reduced.project(scenario.h0_m))
    plan = scheduler.solve(heads0, scenario.forcing, 0.0, start_s=0.0)
    again = scheduler.solve(heads0 + DELTA_HEAD_M, scenario.forcing, 0.0, start_s=0.0)
    prediction = prediction_record((scheduler, heads0, plan), (full, scenario.h0_m, None),
                                   labels, np.isin(scenario.grid.layer, settings.output_layers),
                                   scenario.forcing)
    per_iteration_s = again.solver_timing["ipopt_s"] / max(again.iterations, 1)
    return (f"| {name} | {reduced.r} | {prediction['end_error_m']:.4f} "
            f"| {prediction['max_error_m']:.4f} | {prediction['end_min_reduced_m']:.3f} "
            f"| {prediction['end_min_full_m']:.3f} | {plan.objective:.5f} "
            f"| {plan.mean_sprinkler_depth_mm:.2f} | {plan.dry_down_s / 86400:.2f} "
            f"| {'yes' if plan.success and again.success else 'NO'} | {again.iterations} "
            f"| {per_iteration_s:.2f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT / "runs" / "scenario2.toml")
    parser.add_argument("--grid", default="5x16x6", help="nr x ntheta x nz")
    parser.add_argument("--partitions", default=",".join(KEYED),
                        help="comma-separated names (default: every keyed partition; also "
                             "'deep rings merged', 'deep one per soil', "
                             "'deep: layers below the first merged')")
    args = parser.parse_args(argv)
    nr, ntheta, nz = (int(v) for v in args.grid.lower().split("x"))
    config = load_config(args.config)
    config = dataclasses.replace(config, field=dataclasses.replace(
        config.field, nr=nr, ntheta=ntheta, nz=nz))
    scenario = build_scenario(config)
    settings = SchedulerSettings.from_config(config)
    names = [name.strip() for name in args.partitions.split(",") if name.strip()]
    labels = partitions(scenario, names)
    tic = time.perf_counter()
    full = HorizonScheduler(ReducedModel(scenario.model, np.arange(scenario.grid.n)),
                            scenario.crop, settings)
    print(f"{scenario.grid.n} nodes; the full model's horizon built in "
          f"{time.perf_counter() - tic:.0f} s", flush=True)
    print("| partition | states | root-layer head error at the end, m | at most, m "
          "| driest root node at the end, reduced m | full m | J | water mm | T d | converged "
          "| re-solve iterations | IPOPT s per iteration |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        print(measure(scenario, settings, full, name, labels[name]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
