"""Tests of the clustering-based reduced model (pyomo_irr.reduction) and the POD baseline."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyomo.environ as pe
import pytest

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.pod import PODModel
from pyomo_irr.reduction import (
    ClusteringReducer,
    ReducedDynamics,
    ReducedModel,
    ReducedOrderModel,
    ReductionCase,
    Snapshots,
    cluster_nodes,
    cluster_nodes_sweep,
    clustering_keys,
    grid_connectivity,
    mean_squared_error_m2,
    plot_clusters,
    plot_sweep,
    reduction_sweep,
    renumber_labels,
    ring_to_surface,
    simulate_reduced,
    simulate_snapshots,
    split_by_layer,
    split_by_ring,
)
from pyomo_irr.richards import RichardsModel

U_RING = [1e-7, 3e-7, 2e-7]
TP, EV = 3e-8, 1e-8


@pytest.fixture
def mixed_model(small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]
                ) -> RichardsModel:
    """Three soils scattered over the nodes, grass roots, free drainage."""
    return make_model(small_grid, "mixed", "grass")


@pytest.fixture
def random_reduced(mixed_model: RichardsModel) -> ReducedModel:
    labels = renumber_labels(np.random.default_rng(2).integers(0, 9, mixed_model.n))
    return ReducedModel(mixed_model, labels)


def _state(reduced: ReducedModel, seed: int = 3) -> np.ndarray:
    heads = np.random.default_rng(seed).uniform(-6.0, -0.5, reduced.r)
    return reduced.xi_of_heads(heads)


def test_projection_is_orthonormal_and_partitions_nodes(random_reduced: ReducedModel) -> None:
    u = random_reduced.U.toarray()
    np.testing.assert_allclose(u.T @ u, np.eye(random_reduced.r), atol=1e-14)
    assert np.all(np.count_nonzero(u, axis=1) == 1)
    xi = _state(random_reduced)
    np.testing.assert_allclose(random_reduced.project(random_reduced.lift(xi)), xi, rtol=1e-14)
    heads = random_reduced.head_of_cluster(xi)
    np.testing.assert_allclose(random_reduced.lift(xi), heads[random_reduced.labels])


def test_invalid_labels_raise(mixed_model: RichardsModel) -> None:
    with pytest.raises(InputError, match="labels"):
        ReducedModel(mixed_model, np.full(mixed_model.n, 1))
    with pytest.raises(InputError, match="labels"):
        ReducedModel(mixed_model, np.zeros(3, dtype=int))


def test_one_cluster_per_node_equals_full_model(mixed_model: RichardsModel) -> None:
    reduced = ReducedModel(mixed_model, np.arange(mixed_model.n))
    h = np.random.default_rng(4).uniform(-5.0, -0.3, mixed_model.n)
    u = ring_to_surface(mixed_model.grid, U_RING)
    full = mixed_model.rhs(h, u, TP, EV)
    np.testing.assert_allclose(reduced.rhs(h, u, TP, EV), full, rtol=1e-12,
                               atol=1e-14 * np.abs(full).max())
    np.testing.assert_allclose(reduced.jacobian(h, u, TP, EV).toarray(),
                               mixed_model.jacobian(h, u, TP, EV).toarray(),
                               rtol=1e-12, atol=1e-14 * np.abs(full).max())


def test_aggregated_equals_literal(random_reduced: ReducedModel) -> None:
    u = ring_to_surface(random_reduced.full_model.grid, U_RING)
    for seed in range(3):
        xi = _state(random_reduced, seed)
        literal = random_reduced.literal_rhs(xi, u, TP, EV)
        aggregated = random_reduced.rhs(xi, u, TP, EV)
        assert np.max(np.abs(aggregated - literal)) <= 1e-10 * np.max(np.abs(literal))
    assert random_reduced.n_node_groups < random_reduced.full_model.n


def test_jacobian_matches_finite_differences(random_reduced: ReducedModel) -> None:
    u = ring_to_surface(random_reduced.full_model.grid, U_RING)
    xi = _state(random_reduced)
    jac = random_reduced.jacobian(xi, u, TP, EV).toarray()
    step = 1e-6 * np.maximum(1.0, np.abs(xi))
    columns = []
    for k in range(random_reduced.r):
        e = np.zeros(random_reduced.r)
        e[k] = step[k]
        columns.append((random_reduced.rhs(xi + e, u, TP, EV)
                        - random_reduced.rhs(xi - e, u, TP, EV)) / (2 * step[k]))
    np.testing.assert_allclose(jac, np.column_stack(columns), rtol=1e-5,
                               atol=1e-7 * np.abs(jac).max())


def test_net_fluxes_sum_to_boundary_fluxes(random_reduced: ReducedModel) -> None:
    model = random_reduced.full_model
    u = ring_to_surface(model.grid, U_RING)
    xi = _state(random_reduced)
    net = random_reduced.net_flux(xi, u, TP, EV)
    h = random_reduced.lift(xi)
    per_cluster = np.bincount(random_reduced.labels, model.net_flux(h, u, TP, EV))
    np.testing.assert_allclose(net, per_cluster, rtol=1e-10, atol=1e-14 * np.abs(net).max())
    b = model.boundary_fluxes(h, u, TP, EV)
    total = b["inflow"] - b["evaporation"] - b["uptake"] - b["drainage"]
    assert net.sum() == pytest.approx(total, rel=1e-10)


def test_storage_rate_equals_boundary_fluxes_for_homogeneous_clusters(
        small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]) -> None:
    # One soil and clusters inside one ring: V·c is uniform in every cluster.
    model = make_model(small_grid, "loam", "grass")
    labels = renumber_labels(small_grid.ring * small_grid.nz + small_grid.layer
                             + 100 * (small_grid.sector < 3))
    reduced = ReducedModel(model, labels)
    u = ring_to_surface(small_grid, U_RING)
    xi = _state(reduced)
    rate = reduced.rhs(xi, u, TP, EV)
    eps = 1e-3
    storage_rate = (reduced.storage_m3(xi + eps * rate).sum()
                    - reduced.storage_m3(xi - eps * rate).sum()) / (2 * eps)
    assert storage_rate == pytest.approx(reduced.net_flux(xi, u, TP, EV).sum(), rel=1e-6)


def test_pyomo_builder_matches_smooth_numpy(random_reduced: ReducedModel) -> None:
    xi = _state(random_reduced)
    heads = random_reduced.head_of_cluster(xi)
    m = pe.ConcreteModel()
    m.h = pe.Var(range(random_reduced.r))
    m.u = pe.Var(range(len(U_RING)))
    m.tp = pe.Param(mutable=True, initialize=TP)
    m.ev = pe.Param(mutable=True, initialize=EV)
    for j, value in enumerate(heads):
        m.h[j].value = value
    for i, value in enumerate(U_RING):
        m.u[i].value = value
    rates = random_reduced.pyomo_rhs(list(m.h.values()), list(m.u.values()), m.tp, m.ev)
    expected = random_reduced.head_rhs(heads, ring_to_surface(random_reduced.full_model.grid,
                                                              U_RING), TP, EV, smooth=True)
    got = np.array([pe.value(rate) for rate in rates])
    assert np.max(np.abs(got - expected)) <= 1e-10 * np.max(np.abs(expected))
    # Disturbances are data: a new Param value changes the expressions' values.
    m.tp = 2 * TP
    crop = random_reduced.full_model.crop
    assert crop is not None
    h3 = float(crop.h3(TP))
    expected = random_reduced.head_rhs(heads, ring_to_surface(random_reduced.full_model.grid,
                                                              U_RING), 2 * TP, EV, smooth=True,
                                       h3_m=h3)
    got = np.array([pe.value(rate) for rate in rates])
    assert np.max(np.abs(got - expected)) <= 1e-10 * np.max(np.abs(expected))
    # The smooth α is close to the exact one away from the Feddes kinks.
    u = ring_to_surface(random_reduced.full_model.grid, U_RING)
    exact = random_reduced.head_rhs(heads, u, TP, EV)
    smooth = random_reduced.head_rhs(heads, u, TP, EV, smooth=True)
    np.testing.assert_allclose(smooth, exact, rtol=0.05, atol=1e-3 * np.abs(exact).max())


def test_output_matrix_gives_cluster_heads_of_layers(
        small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]) -> None:
    model = make_model(small_grid, "loam", None)
    labels = renumber_labels(small_grid.ring + 10 * (small_grid.layer >= 2))
    reduced = ReducedModel(model, labels)
    xi = _state(reduced)
    top = reduced.output_matrix([0])
    np.testing.assert_allclose(top @ xi, reduced.head_of_cluster(xi)[reduced.output_clusters([0])])
    assert top.shape == (small_grid.nr, reduced.r)
    assert reduced.output_matrix([0, 1, 2]).shape[0] == reduced.r
    with pytest.raises(InputError, match="layers"):
        reduced.output_matrix([small_grid.nz])


@pytest.fixture(scope="module")
def uniform_case(small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]
                 ) -> tuple[RichardsModel, np.ndarray, Snapshots]:
    """Uniform loam without a crop on the small grid, and 2 days of snapshots from −4 m
    under :data:`U_RING` (simulated once per module)."""
    model = make_model(small_grid, "loam", None)
    u = ring_to_surface(small_grid, U_RING)
    return model, u, simulate_snapshots(model, -4.0, u, days=2.0, n_snapshots=21)


def test_uniform_field_clusters_sectors_together(
        uniform_case: tuple[RichardsModel, np.ndarray, Snapshots]) -> None:
    model, _, snaps = uniform_case
    grid = model.grid
    for connectivity in (None, grid_connectivity(grid)):
        labels = cluster_nodes(snaps.heads_m, 1e-3, connectivity=connectivity)
        by_node = labels.reshape(grid.nz, grid.nr, grid.ntheta)
        assert np.all(by_node == by_node[:, :, :1])  # every sector alike
        assert np.unique(labels).size == grid.nz * grid.nr  # rings and layers differ
        assert labels[0] == 0 and np.all(np.diff(np.unique(labels)) == 1)


def test_threshold_order_is_monotone_and_split_by_layer(mixed_model: RichardsModel) -> None:
    u = ring_to_surface(mixed_model.grid, U_RING)
    snaps = simulate_snapshots(mixed_model, -4.0, u, days=2.0, n_snapshots=21, tp_m_per_s=TP,
                               ev_m_per_s=EV)
    orders = [np.unique(cluster_nodes(snaps.heads_m, t)).size for t in (0.1, 0.5, 1.0, 3.0, 9.0)]
    assert all(a >= b for a, b in zip(orders, orders[1:], strict=False))
    labels = split_by_layer(cluster_nodes(snaps.heads_m, 3.0), mixed_model.grid)
    for j in np.unique(labels):
        assert np.unique(mixed_model.grid.layer[labels == j]).size == 1


def test_reduced_and_pod_simulations_track_full_model(
        uniform_case: tuple[RichardsModel, np.ndarray, Snapshots]) -> None:
    model, u, snaps = uniform_case
    labels = cluster_nodes(snaps.heads_m, 0.5)
    reduced = ReducedModel(model, labels)
    lifted = simulate_reduced(reduced, snaps.heads_m[:, 0], u, snaps.times_s)
    assert reduced.r < model.n
    assert mean_squared_error_m2(snaps, lifted) < 1e-2
    pod = PODModel(model, snaps.heads_m, reduced.r)
    np.testing.assert_allclose(pod.basis.T @ pod.basis, np.eye(reduced.r), atol=1e-12)
    pod_run = simulate_reduced(pod, snaps.heads_m[:, 0], u, snaps.times_s)
    assert mean_squared_error_m2(snaps, pod_run) < 1e-2


def test_reduction_sweep_table(
        uniform_case: tuple[RichardsModel, np.ndarray, Snapshots]) -> None:
    model, u, snaps = uniform_case
    test = ReductionCase(h0_m=-3.0, u_m_per_s=tuple(U_RING), days=1.0)
    table = reduction_sweep(model, snaps, test, thresholds=[0.05, 0.5, 2.0], n_snapshots=11,
                            pod=True)
    assert list(table["threshold"]) == [0.05, 0.5, 2.0]
    assert table["order"].is_monotonic_decreasing
    assert (table["mse_m2"] >= 0).all() and (table["pod_mse_m2"] >= 0).all()


def test_sweep_cut_equals_direct_scikit_learn(mixed_model: RichardsModel) -> None:
    from sklearn.cluster import AgglomerativeClustering

    u = ring_to_surface(mixed_model.grid, U_RING)
    snaps = simulate_snapshots(mixed_model, -4.0, u, days=1.0, n_snapshots=11)
    thresholds = [0.05, 0.3, 1.0, 4.0]
    for connectivity in (None, grid_connectivity(mixed_model.grid)):
        cuts = cluster_nodes_sweep(snaps.heads_m, thresholds, connectivity)
        for threshold, labels in zip(thresholds, cuts, strict=True):
            direct = AgglomerativeClustering(n_clusters=None, distance_threshold=threshold,
                                             linkage="average", connectivity=connectivity)
            np.testing.assert_array_equal(labels,
                                          renumber_labels(direct.fit_predict(snaps.heads_m)))


def test_plots_are_written(tmp_path: Path, small_grid: CylindricalGrid) -> None:
    import pandas as pd

    table = pd.DataFrame({"order": [5, 3], "mse_m2": [1e-4, 1e-3], "pod_mse_m2": [1e-5, 1e-2]})
    assert plot_sweep(table, tmp_path / "sweep.png").stat().st_size > 0
    labels = renumber_labels(small_grid.ring + small_grid.layer)
    assert plot_clusters(small_grid, labels, tmp_path / "clusters.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clusters.png", "sweep.png"]


def test_split_by_ring_separates_only_the_chosen_layers() -> None:
    """Rings part in the chosen layers, clusters elsewhere stay whole, every state stays in one
    original cluster."""
    grid = CylindricalGrid(nr=3, ntheta=4, nz=3)
    labels = grid.layer.copy()  # one cluster per layer
    split = split_by_ring(labels, grid, (0, 2))
    assert np.unique(split).size == 3 + 1 + 3
    for cluster in np.unique(split):
        members = split == cluster
        assert np.unique(labels[members]).size == 1
        layer = grid.layer[members][0]
        assert np.unique(grid.ring[members]).size == (1 if layer in (0, 2) else 3)


def test_clustering_reducer_clusters_within_layer_and_ring_keys(
        mixed_model: RichardsModel) -> None:
    u = ring_to_surface(mixed_model.grid, U_RING)
    snaps = simulate_snapshots(mixed_model, -4.0, u, days=1.0, n_snapshots=11)
    grid = mixed_model.grid
    reducer = ClusteringReducer(1.0, split_layers=True, ring_layers=(0, 2),
                                deep_key="layer").fit(mixed_model, snaps)
    keys = grid.layer * 10 + np.where(np.isin(grid.layer, (0, 2)), grid.ring + 1, 0)
    expected = np.empty(grid.n, dtype=np.int64)
    for key in np.unique(keys):
        rows = keys == key
        expected[rows] = 1000 * key + cluster_nodes(snaps.heads_m[rows], 1.0)
    expected = renumber_labels(expected)
    np.testing.assert_array_equal(reducer.labels_, expected)
    assert reducer.n_clusters_ == np.unique(expected).size
    theta = ClusteringReducer(0.02, quantity="theta", connectivity=True).fit(mixed_model, snaps)
    np.testing.assert_array_equal(theta.labels_, cluster_nodes(snaps.matrix(mixed_model, "theta"),
                                                               0.02, grid_connectivity(grid)))
    # One merge tree cut at several thresholds gives what a fit at each threshold gives.
    swept = reducer.fit_thresholds(mixed_model, snaps, [0.3, 1.0, 3.0])
    assert [r.threshold for r in swept] == [0.3, 1.0, 3.0]
    for fitted in swept:
        again = reducer.with_threshold(fitted.threshold).fit(mixed_model, snaps)
        np.testing.assert_array_equal(fitted.labels_, again.labels_)
    assert swept[0].n_clusters_ >= swept[1].n_clusters_ >= swept[2].n_clusters_


def test_soil_layers_keep_each_state_in_one_soil(mixed_model: RichardsModel) -> None:
    u = ring_to_surface(mixed_model.grid, U_RING)
    snaps = simulate_snapshots(mixed_model, -4.0, u, days=1.0, n_snapshots=11)
    grid, soil = mixed_model.grid, mixed_model.soil.soil_index
    # a threshold above every merge distance: one cluster per key
    mixed = ClusteringReducer(1e6, split_layers=True).fit(mixed_model, snaps)
    split = ClusteringReducer(1e6, split_layers=True, soil_layers=(1,)).fit(mixed_model, snaps)
    assert mixed.n_clusters_ == grid.nz
    assert split.n_clusters_ == grid.nz - 1 + np.unique(soil[grid.layer == 1]).size
    for cluster in np.unique(split.labels_):
        members = split.labels_ == cluster
        soils = np.unique(soil[members]).size
        assert soils == 1 if grid.layer[members][0] == 1 else soils > 1


@pytest.mark.parametrize("deep_key, rings_per_key, layers_per_key, n_keys", [
    ("ring_layer", 1, 1, 3 + 1 + 3 * 3),  # layers 0, 2 and the deep 3, 4 by ring; layer 1 whole
    ("layer", 1, 1, 3 + 1 + 3 + 1 + 1),   # deep layers 3 and 4 each span the rings
    ("ring", 1, 2, 3 + 1 + 3 + 3),        # one column of layers 3-4 per ring
])
def test_deep_key_says_what_keys_hold_below_the_ring_layers(
        deep_key: str, rings_per_key: int, layers_per_key: int, n_keys: int) -> None:
    grid = CylindricalGrid(nr=3, ntheta=4, nz=5)
    keys = clustering_keys(grid, True, (0, 2), deep_key)
    assert np.unique(keys).size == n_keys
    deep = grid.layer >= 3
    for key in np.unique(keys[deep]):
        members = keys == key
        assert np.all(deep[members])
        assert np.unique(grid.ring[members]).size == (rings_per_key if deep_key != "layer" else 3)
        assert np.unique(grid.layer[members]).size == layers_per_key
    for key in np.unique(keys[~deep]):  # above: layer keys, rings split in layers 0 and 2
        members = keys == key
        assert np.unique(grid.layer[members]).size == 1
        assert np.unique(grid.ring[members]).size == (3 if grid.layer[members][0] == 1 else 1)


@pytest.mark.parametrize("kwargs, name", [({"threshold": 0.0}, "threshold"),
                                          ({"quantity": "pressure"}, "quantity"),
                                          ({"deep_key": "column"}, "deep_key")])
def test_clustering_reducer_rejects_bad_settings(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(InputError, match=name):
        ClusteringReducer(**kwargs)


def test_reduced_models_satisfy_the_protocols(random_reduced: ReducedModel) -> None:
    assert isinstance(random_reduced, ReducedOrderModel)
    model = random_reduced.full_model
    pod = PODModel(model, np.random.default_rng(5).uniform(-4, -1, (model.n, 6)), 3)
    assert isinstance(pod, ReducedDynamics) and not isinstance(pod, ReducedOrderModel)


def test_integration_failure_is_a_solver_error(monkeypatch: pytest.MonkeyPatch,
                                               random_reduced: ReducedModel) -> None:
    import pyomo_irr.integration as integration

    def singular(*args: object, **kwargs: object) -> None:
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(integration, "solve_ivp", singular)
    with pytest.raises(SolverError, match="singular"):
        simulate_reduced(random_reduced, -2.0, 0.0, np.linspace(0.0, 60.0, 3))


REDUCTION = """[reduction]
snapshot_days = 1.0
distance_threshold = 0.6
"""


def test_reduction_study_reports_the_clustering_the_season_uses(
        tmp_path: Path, write_scenario: Callable[..., Path]) -> None:
    from pyomo_irr.config import load_config
    from pyomo_irr.reduction import build_reduced_model, reduction_study
    from pyomo_irr.scenario import build_scenario

    path = write_scenario(tmp_path, days=2, grid=(3, 8, 6), extra_toml=REDUCTION)
    scenario = build_scenario(load_config(path))
    reduced = build_reduced_model(scenario)
    study = reduction_study(scenario)
    assert study.threshold == 0.6
    np.testing.assert_array_equal(study.labels, reduced.labels)
    assert study.order == reduced.r
    row = study.sweep[study.sweep["threshold"] == 0.6]
    assert len(row) == 1 and int(row["order"].iloc[0]) == reduced.r
    assert study.sweep["threshold"].is_monotonic_increasing and "pod_mse_m2" in study.sweep
    # Ring is a key in every layer (ring-layer keys below the root layer).
    grid = scenario.grid
    for layer in range(grid.nz):
        nodes = grid.layer_nodes(layer)
        for cluster in np.unique(reduced.labels[nodes]):
            assert np.unique(grid.ring[nodes][reduced.labels[nodes] == cluster]).size == 1
    assert study.settings.ring_layers == (0, 1) and study.settings.split_layers
