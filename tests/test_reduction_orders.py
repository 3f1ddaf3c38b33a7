"""Sweeps by target order, per-feature thresholds, and accuracy against order on a kriged field.

The kriged field is scenario 2 (runs/scenario2.toml: six soil classes) on a 5 × 4 × 6 grid
with 6-day snapshot runs; its comparison with POD is ``slow``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_reduction_conservation import scenario_on_grid

from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction import (
    FEATURE_THRESHOLDS,
    ClusteringReducer,
    ReducedModel,
    ReductionCase,
    ReductionSettings,
    Snapshots,
    clustering_keys,
    reduction_sweep,
    ring_to_surface,
    simulate_snapshots,
    thresholds_for_orders,
)
from pyomo_irr.richards import RichardsModel
from pyomo_irr.scenario import Scenario

U_RING = (1e-7, 3e-7, 2e-7)
KRIGED_ORDERS = (30, 36, 45, 54, 70)


@pytest.fixture(scope="module")
def mixed_case(small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]
               ) -> tuple[RichardsModel, Snapshots]:
    """Three soils scattered over the small grid's nodes, 1 day of snapshots."""
    model = make_model(small_grid, "mixed", "grass")
    u = ring_to_surface(model.grid, U_RING)
    return model, simulate_snapshots(model, -4.0, u, days=1.0, n_snapshots=11)


def test_thresholds_for_orders_give_the_orders(mixed_case: tuple[RichardsModel, Snapshots]
                                               ) -> None:
    model, snaps = mixed_case
    reducer = ClusteringReducer(1.0, split_layers=True, ring_layers=(0, 1))
    n_keys = np.unique(clustering_keys(model.grid, True, (0, 1))).size
    orders = [n_keys + 1, n_keys + 5, n_keys + 20, 60]
    thresholds = reducer.thresholds_for_orders(model, snaps, orders)
    fitted = reducer.fit_thresholds(model, snaps, thresholds)
    assert [f.n_clusters_ for f in fitted] == orders  # trajectories differ: no ties
    assert thresholds == sorted(thresholds, reverse=True)
    # Clamped: below the keys every key is one cluster; above, every distinct trajectory.
    low, high = reducer.thresholds_for_orders(model, snaps, [1, 10 * model.n])
    assert reducer.with_threshold(low).fit(model, snaps).n_clusters_ == n_keys
    assert reducer.with_threshold(high).fit(model, snaps).n_clusters_ == model.n
    keys = clustering_keys(model.grid, True, (0, 1))
    assert thresholds_for_orders(snaps.heads_m, keys, orders) == thresholds


@pytest.mark.parametrize("quantity", sorted(FEATURE_THRESHOLDS))
def test_the_sweep_range_follows_the_feature(quantity: str,
                                             mixed_case: tuple[RichardsModel, Snapshots]
                                             ) -> None:
    model, snaps = mixed_case
    settings = ReductionSettings(quantity=quantity, split_layers=True, ring_layers=(0, 1))
    assert settings.sweep_thresholds(model, snaps) == tuple(sorted(FEATURE_THRESHOLDS[quantity]))
    with_choice = replace(settings, threshold=123.0).sweep_thresholds(model, snaps)
    assert 123.0 in with_choice and list(with_choice) == sorted(with_choice)
    by_order = replace(settings, orders=(20, 40)).sweep_thresholds(model, snaps)
    reducer = settings.reducer(1.0)
    assert [f.n_clusters_ for f in reducer.fit_thresholds(model, snaps, by_order)] == [40, 20]
    assert by_order == tuple(sorted(reducer.thresholds_for_orders(model, snaps, (20, 40))))


def test_log_suction_and_head_sweeps_differ_in_scale(mixed_case: tuple[RichardsModel, Snapshots]
                                                     ) -> None:
    """The same target orders need thresholds in the feature's own units."""
    model, snaps = mixed_case
    thresholds = {q: ReductionSettings(quantity=q, ring_layers=(0,), orders=(30,))
                  .sweep_thresholds(model, snaps)[0] for q in ("head", "theta")}
    assert thresholds["theta"] < 0.1 * thresholds["head"]


def test_thresholds_and_orders_are_exclusive() -> None:
    with pytest.raises(InputError, match="orders"):
        ReductionSettings(thresholds=(1.0,), orders=(20,))
    with pytest.raises(InputError, match="orders"):
        ReductionSettings(orders=(0,))
    with pytest.raises(InputError, match="deep_key"):
        ReductionSettings(deep_key="column")


@pytest.fixture(scope="module")
def kriged(tmp_path_factory: pytest.TempPathFactory
           ) -> tuple[Scenario, ReductionSettings, Snapshots, Snapshots]:
    """Scenario 2's kriged field on 5 × 4 × 6 nodes: settings, training and test runs."""
    scenario = scenario_on_grid(2, tmp_path_factory.mktemp("kriged"), ntheta=4,
                                extra_toml="[reduction]\nsnapshot_days = 6.0\n")
    assert scenario.reduction_settings().soil_layers == (2,)  # the default: soil key in layer 3
    # The orders of docs/reduction.md's ring-key study: soil classes not a key.
    settings = replace(scenario.reduction_settings(), soil_layers=())
    train = settings.train_snapshots(scenario.model)
    return scenario, settings, train, settings.test_case.simulate(scenario.model,
                                                                  settings.n_snapshots)


def _sweep(kriged: tuple[Scenario, ReductionSettings, Snapshots, Snapshots], pod: bool,
           orders: tuple[int, ...] = KRIGED_ORDERS, **changes: str) -> pd.DataFrame:
    scenario, settings, train, reference = kriged
    reducer = replace(settings, **changes).reducer(1.0)
    test: ReductionCase = settings.test_case
    return reduction_sweep(scenario.model, train, test, orders=orders, reducer=reducer,
                           pod=pod, reference=reference)


def test_kriged_field_error_falls_with_the_order(
        kriged: tuple[Scenario, ReductionSettings, Snapshots, Snapshots]) -> None:
    sweep = _sweep(kriged, pod=False)
    assert list(sweep["order"]) == list(KRIGED_ORDERS)
    assert sweep["mse_m2"].is_monotonic_decreasing
    assert sweep["theta_mse"].is_monotonic_decreasing
    # The scenarios' defaults: ring (and layer) keys in every layer, the head feature.
    assert kriged[1].deep_key == "ring_layer" and kriged[1].quantity == "head"


@pytest.mark.slow
def test_kriged_field_is_at_most_pod_and_deep_ring_keys_matter(
        kriged: tuple[Scenario, ReductionSettings, Snapshots, Snapshots]) -> None:
    """At orders 36 and 54 the ring-keyed clustering beats POD in heads and θ; with clusters
    spanning rings below the root zone it does not."""
    ringed = _sweep(kriged, pod=True, orders=(36, 54))
    assert (ringed["mse_m2"] <= ringed["pod_mse_m2"]).all()
    assert (ringed["theta_mse"] <= ringed["pod_theta_mse"]).all()
    spanning = _sweep(kriged, pod=True, orders=(36,), deep_key="layer")
    assert (spanning["mse_m2"] > spanning["pod_mse_m2"]).all()
    assert float(spanning["mse_m2"].iloc[0]) > 2 * float(ringed["mse_m2"].iloc[0])


def test_mixed_case_sweep_by_orders_has_the_orders(
        mixed_case: tuple[RichardsModel, Snapshots], tmp_path: Path) -> None:
    model, snaps = mixed_case
    test = ReductionCase(h0_m=-3.0, u_m_per_s=U_RING, days=0.5)
    reducer = ClusteringReducer(split_layers=True, ring_layers=(0, 1))
    sweep = reduction_sweep(model, snaps, test, orders=(30, 45), reducer=reducer,
                            n_snapshots=6)
    assert list(sweep["order"]) == [30, 45]
    errors = sweep[["mse_m2", "max_abs_error_m", "theta_mse"]].to_numpy()
    assert np.isfinite(errors).all() and (errors[1] < errors[0]).all()
    with pytest.raises(InputError, match="orders"):
        reduction_sweep(model, snaps, test, [1.0], orders=(30,), reducer=reducer)


def test_orders_of_a_uniform_field_stop_at_its_distinct_trajectories(
        small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]) -> None:
    """Sectors of a uniform field differ only by round-off: no target order splits them."""
    model = make_model(small_grid, "loam", None)
    snaps = simulate_snapshots(model, -4.0, ring_to_surface(small_grid, U_RING), days=1.0,
                               n_snapshots=11)
    reducer = ClusteringReducer(split_layers=True, ring_layers=(0,))
    for threshold in reducer.thresholds_for_orders(model, snaps, [12, 50, 90]):
        fitted = reducer.with_threshold(threshold).fit(model, snaps)
        assert fitted.n_clusters_ == small_grid.nr * small_grid.nz


def test_soil_key_in_every_layer_lumps_equivalent_nodes_exactly(
        kriged: tuple[Scenario, ReductionSettings, Snapshots, Snapshots],
        tmp_path: Path) -> None:
    """Nodes of one ring, layer and soil class get the same input and hold the same soil, so
    they move together; a partition into those groups (``soil_key = "all"``, every merge
    allowed) reproduces the full model up to the weak lateral flux between sectors of
    different soils, while one whose states span soils outside the root layer (``"root"``)
    does not."""
    scenario, settings, train, reference = kriged
    grid, soil = scenario.grid, scenario.model.soil.soil_index
    for key, layers in (("all", tuple(range(grid.nz))), ("surface", (0, 1, 2))):
        configured = scenario_on_grid(2, tmp_path, ntheta=4,
                                      extra_toml=f'[reduction]\nsoil_key = "{key}"\n')
        assert configured.reduction_settings().soil_layers == layers
    errors = {}
    for name, layers in (("all", tuple(range(grid.nz))), ("root", (2,))):
        reducer = replace(settings, soil_layers=layers).reducer(1e6).fit(scenario.model, train)
        lifted = settings.test_case.simulate_reduced(
            ReducedModel(scenario.model, reducer.labels_), reference.times_s)
        errors[name] = float(np.abs(reference.heads_m - lifted.heads_m).max())
        if name == "all":
            groups = np.unique(np.stack([grid.ring, grid.layer, soil]), axis=1).shape[1]
            assert reducer.n_clusters_ == groups
    assert errors["all"] < 0.02
    assert errors["root"] > 10 * errors["all"]
