"""The reduced model sees every sprinkler and conserves water, on the three scenarios' fields.

Scenarios 1–3 (runs/scenario*.toml) are built on a coarse 5 × 8 × 6 grid with short snapshot
runs; the full-size check is ``slow``.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from pyomo_irr.config import load_config
from pyomo_irr.reduction import ReducedModel, build_reduced_model, ring_to_surface
from pyomo_irr.scenario import Scenario, build_scenario

RUNS = Path(__file__).resolve().parents[1] / "runs"
U_RING_M_PER_S = 3e-7


def scenario_on_grid(number: int, directory: Path, ntheta: int | None = 8,
                     extra_toml: str = "[reduction]\nsnapshot_days = 4.0\n") -> Scenario:
    """Scenario ``number`` of runs/ with ``ntheta`` sectors (None: as written) and extra keys."""
    text = (RUNS / f"scenario{number}.toml").read_text()
    text = text.replace('"../data/', f'"{RUNS.parent / "data"}/')
    if ntheta is not None:
        text = re.sub(r"(?m)^ntheta = \d+$", f"ntheta = {ntheta}", text)
    path = directory / f"scenario{number}.toml"
    path.write_text(text + extra_toml)
    return build_scenario(load_config(path))


@pytest.fixture(scope="module", params=[1, 2, 3])
def scenario_reduced(request: pytest.FixtureRequest,
                     tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, ReducedModel]:
    scenario = scenario_on_grid(request.param, tmp_path_factory.mktemp("scenario"))
    return scenario, build_reduced_model(scenario)


def _plant_heads(scenario: Scenario, seed: int = 0) -> np.ndarray:
    """Heads that differ from node to node (m), between −6 and −0.3 m."""
    rng = np.random.default_rng(seed)
    return np.clip(scenario.h0_m + rng.normal(0.0, 0.8, scenario.model.n), -6.0, -0.3)


def _forcing(scenario: Scenario) -> tuple[float, float]:
    return (float(np.mean(scenario.forcing.tp_m_per_s)),
            float(np.mean(scenario.forcing.ev_m_per_s)))


def input_map(reduced: ReducedModel, heads_m: np.ndarray, tp: float, ev: float) -> np.ndarray:
    """Reduced head rates per unit input on each ring, ``∂η̇/∂u_ring`` (1/m · s/s), (r × nr)."""
    grid = reduced.full_model.grid
    base = reduced.head_rhs(heads_m, 0.0, tp, ev)
    columns = [(reduced.head_rhs(heads_m, ring_to_surface(grid, np.eye(grid.nr)[i]), tp, ev)
                - base) for i in range(grid.nr)]
    return np.column_stack(columns)


def test_input_map_has_rank_nr(scenario_reduced: tuple[Scenario, ReducedModel]) -> None:
    scenario, reduced = scenario_reduced
    grid = scenario.grid
    eta = reduced.head_of_cluster(reduced.project(_plant_heads(scenario)))
    b = input_map(reduced, eta, *_forcing(scenario))
    assert np.linalg.matrix_rank(b, tol=1e-9 * np.abs(b).max()) == grid.nr
    # Every ring's input reaches only clusters of that ring.
    for ring in range(grid.nr):
        reached = np.flatnonzero(np.abs(b[:, ring]) > 1e-12 * np.abs(b).max())
        member_rings = [np.unique(grid.ring[reduced.labels == j]) for j in reached]
        assert all(rings.tolist() == [ring] for rings in member_rings)
    # Ring is a key in every layer from the surface down to the deepest root layer.
    for layer in range(max(scenario.root_layers) + 1):
        nodes = grid.layer_nodes(layer)
        for cluster in np.unique(reduced.labels[nodes]):
            assert np.unique(grid.ring[reduced.labels == cluster]).size == 1


@pytest.mark.parametrize("ring", range(5))
def test_lifted_storage_changes_at_the_boundary_flux(
        scenario_reduced: tuple[Scenario, ReducedModel], ring: int) -> None:
    scenario, reduced = scenario_reduced
    model = scenario.model
    tp, ev = _forcing(scenario)
    u = ring_to_surface(scenario.grid, U_RING_M_PER_S * np.eye(scenario.grid.nr)[ring])
    xi = reduced.project(_plant_heads(scenario, seed=ring))
    h = reduced.lift(xi)
    head_rate = reduced.lift(reduced.rhs(xi, u, tp, ev))  # every node at its cluster's η̇
    storage_rate = float(np.sum(model.grid.volumes * model.capacity(h)[0] * head_rate))
    b = model.boundary_fluxes(h, u, tp, ev)
    boundary = b["inflow"] - b["evaporation"] - b["uptake"] - b["drainage"]
    assert abs(storage_rate - boundary) <= 1e-6 * max(abs(boundary), b["inflow"])
    assert b["inflow"] > 0


def test_projection_keeps_every_clusters_water(
        scenario_reduced: tuple[Scenario, ReducedModel]) -> None:
    scenario, reduced = scenario_reduced
    model = scenario.model
    h = _plant_heads(scenario, seed=7)
    xi = reduced.project(h)
    stored = np.bincount(reduced.labels, model.storage_m3(h))
    np.testing.assert_allclose(reduced.storage_m3(xi), stored, rtol=1e-12)
    np.testing.assert_allclose(np.bincount(reduced.labels, model.storage_m3(reduced.lift(xi))),
                               stored, rtol=1e-12)
    np.testing.assert_allclose(reduced.project(reduced.lift(xi)), xi, rtol=1e-15)
    # Several states at once, column by column.
    both = reduced.project(np.column_stack([h, reduced.lift(xi)]))
    np.testing.assert_allclose(both, np.column_stack([xi, xi]), rtol=1e-13)
    # The cluster head lies between its nodes' heads.
    eta = reduced.head_of_cluster(xi)
    for j in range(reduced.r):
        members = h[reduced.labels == j]
        assert members.min() <= eta[j] <= members.max()


def test_heads_of_storage_inverts_the_clusters_storage(
        scenario_reduced: tuple[Scenario, ReducedModel]) -> None:
    _, reduced = scenario_reduced
    heads = -np.geomspace(0.05, 80.0, reduced.r * 3).reshape(reduced.r, 3)
    stored = reduced.storage_of_heads(heads)
    np.testing.assert_allclose(stored[:, 0], reduced.storage_m3(reduced.xi_of_heads(heads[:, 0])),
                               rtol=1e-12)
    found = reduced.heads_of_storage(stored, -100.0, -0.01)
    np.testing.assert_allclose(found, heads, rtol=1e-10)
    # An answer outside the bracket comes back at the bracket's nearer end.
    dry = reduced.storage_of_heads(np.full(reduced.r, -5.0))
    np.testing.assert_allclose(reduced.heads_of_storage(dry, -1.0, -0.5), -1.0)
    np.testing.assert_allclose(reduced.heads_of_storage(dry, -20.0, -10.0), -10.0)


def test_head_of_one_soil_cluster_has_the_volume_mean_theta(
        scenario_reduced: tuple[Scenario, ReducedModel]) -> None:
    """θ(η_j) + S_s η_j is the cluster's volume mean of θ + S_s h (so θ(η_j) is its volume-mean
    θ up to S_s times the head spread)."""
    scenario, reduced = scenario_reduced
    model = scenario.model
    ss = model.specific_storage_per_m
    h = _plant_heads(scenario, seed=3)
    eta = reduced.head_of_cluster(reduced.project(h))
    volumes = model.grid.volumes
    water = model.theta(h) + ss * h
    lifted = eta[reduced.labels]
    lifted_water = model.theta(lifted) + ss * lifted
    soil = model.soil.soil_index
    checked = 0
    for j in range(reduced.r):
        members = reduced.labels == j
        if np.unique(soil[members]).size == 1:
            mean = np.sum(volumes[members] * water[members]) / volumes[members].sum()
            assert lifted_water[members][0] == pytest.approx(mean, rel=1e-12)
            checked += 1
    assert checked > 0


def test_split_rings_is_deprecated_and_ignored(tmp_path: Path) -> None:
    with pytest.warns(DeprecationWarning, match="split_rings"):
        flagged = scenario_on_grid(1, tmp_path, extra_toml="[reduction]\nsplit_rings = false\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        plain = scenario_on_grid(1, tmp_path)
    assert flagged.reduction_settings().ring_layers == plain.reduction_settings().ring_layers
    assert plain.reduction_settings().ring_layers == (0, 1)


def test_scenario_snapshots_cover_the_operating_range(tmp_path: Path) -> None:
    scenario = scenario_on_grid(1, tmp_path)
    settings = scenario.reduction_settings()
    u_max = scenario.config.pivot.u_max_m_per_s
    inputs = np.array([case.u_m_per_s for case in settings.train_cases])
    assert inputs.shape == (2, scenario.grid.nr)
    # Every ring sees 0 … u_max across the cases, the two cases sum to u_max on every ring.
    np.testing.assert_allclose(inputs.sum(axis=0), u_max)
    assert inputs.min() == 0.0 and inputs.max() == pytest.approx(u_max)
    for case in settings.train_cases:
        assert case.input_off_days == pytest.approx(0.5 * case.days)
        assert case.tp_m_per_s == pytest.approx(np.mean(scenario.forcing.tp_m_per_s))
        assert case.tp_m_per_s > 0
    assert settings.quantity == "head" and settings.deep_key == "ring_layer"


@pytest.mark.slow
@pytest.mark.parametrize("number", [1, 2, 3])
def test_full_size_input_map_has_rank_nr(number: int, tmp_path: Path) -> None:
    scenario = scenario_on_grid(number, tmp_path, ntheta=None, extra_toml="")
    reduced = build_reduced_model(scenario)
    eta = reduced.head_of_cluster(reduced.project(scenario.h0_m))
    b = input_map(reduced, eta, *_forcing(scenario))
    assert np.linalg.matrix_rank(b, tol=1e-9 * np.abs(b).max()) == scenario.grid.nr
