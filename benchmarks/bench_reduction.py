"""Benchmark: clustering reduced model vs full model (and POD) on the default 1920-node grid.

Times, in one process, the right-hand side and Jacobian evaluations and a 5-day scipy BDF
simulation (IC −3.0 m, constant 5e-7 m/s surface flux, below every soil's Ks) of the full
model, the conservative aggregated reduced model of order 30 (clusters of IC −4.0 m
snapshots under the same input, ring a key in every layer, the threshold of that order) and the
POD–Galerkin model of the same order, on scenario 1's uniform loam and scenario 2's kriged
soil classes. Prints ratios; no assertions.

Usage: ``python benchmarks/bench_reduction.py``
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from pyomo_irr.pod import PODModel
from pyomo_irr.reduction import (
    ClusteringReducer,
    ReducedModel,
    ReductionCase,
    mean_squared_error_m2,
)
from pyomo_irr.richards import RichardsModel

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runs"))
from reduction import scenario  # noqa: E402  (the runs script's scenarios)

T = TypeVar("T")
TARGET_ORDER = 30
TRAIN = ReductionCase(h0_m=-4.0, u_m_per_s=5e-7, days=5.0)
TEST = ReductionCase(h0_m=-3.0, u_m_per_s=5e-7, days=5.0)
N_SNAPSHOTS = 61
RING_LAYERS = (0, 1, 2)


def per_call_s(function: Callable[[], object], min_time_s: float = 0.3) -> float:
    """Mean wall time of one call (s), repeated for at least ``min_time_s``."""
    function()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_time_s:
        function()
        calls += 1
    return elapsed / calls


def wall_s(function: Callable[[], T]) -> tuple[float, T]:
    """Wall time (s) and result of one call."""
    start = time.perf_counter()
    result = function()
    return time.perf_counter() - start, result


def bench(name: str, model: RichardsModel) -> None:
    """Print evaluation and simulation times of the full, reduced and POD models."""
    train = TRAIN.simulate(model, N_SNAPSHOTS)
    reducer = ClusteringReducer(split_layers=True, ring_layers=RING_LAYERS)
    threshold = reducer.thresholds_for_orders(model, train, [TARGET_ORDER])[0]
    reduced = ReducedModel(model, reducer.with_threshold(threshold).fit(model, train).labels_)
    pod = PODModel(model, train.heads_m, reduced.r)
    u = TEST.u_surface(model.grid)
    h = train.heads_m[:, N_SNAPSHOTS // 4]
    xi, a = reduced.project(h), pod.project(h)
    print(f"\n== {name}: n = {model.n}, {len(model.soil.soils)} soils; threshold "
          f"{threshold:.3g} → order r = {reduced.r}, {reduced.n_node_groups} node "
          f"groups, {reduced.n_face_groups} face groups")
    rows = [
        ("rhs", lambda: model.rhs(h, u), lambda: reduced.rhs(xi, u), lambda: pod.rhs(a, u)),
        ("jacobian", lambda: model.jacobian(h, u), lambda: reduced.jacobian(xi, u),
         lambda: pod.jacobian(a, u)),
    ]
    print(f"{'evaluation':<12}{'full (ms)':>12}{'reduced (ms)':>14}{'POD (ms)':>12}"
          f"{'full/reduced':>14}{'full/POD':>10}")
    for label, full, red, pod_call in rows:
        t_full, t_red, t_pod = per_call_s(full), per_call_s(red), per_call_s(pod_call)
        print(f"{label:<12}{1e3 * t_full:>12.3f}{1e3 * t_red:>14.4f}{1e3 * t_pod:>12.3f}"
              f"{t_full / t_red:>14.1f}{t_full / t_pod:>10.2f}")
    t_lit = per_call_s(lambda: reduced.literal_rhs(xi, u))
    t_agg = per_call_s(lambda: reduced.rhs(xi, u))
    print(f"node-by-node rhs: {1e3 * t_lit:.3f} ms; aggregated is {t_lit / t_agg:.1f}× faster")

    t_full, reference = wall_s(lambda: TEST.simulate(model, N_SNAPSHOTS))
    t_red, lifted = wall_s(lambda: TEST.simulate_reduced(reduced, reference.times_s))
    t_pod, pod_run = wall_s(lambda: TEST.simulate_reduced(pod, reference.times_s))
    print(f"5-day BDF simulation: full {t_full:.2f} s, reduced {t_red:.3f} s "
          f"({t_full / t_red:.0f}×), POD {t_pod:.2f} s ({t_full / t_pod:.1f}×)")
    print(f"MSE vs full: reduced {mean_squared_error_m2(reference, lifted):.3g} m², "
          f"POD {mean_squared_error_m2(reference, pod_run):.3g} m²")


def main() -> None:
    """Benchmark scenario 1's uniform loam and scenario 2's kriged soil classes."""
    bench("uniform loam (scenario 1)", scenario(1, None).model)
    bench("kriged soil classes (scenario 2)", scenario(2, None).model)


if __name__ == "__main__":
    main()
