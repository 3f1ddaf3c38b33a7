"""Snapshots over the operating range: dry-down runs and the log-suction feature."""

from __future__ import annotations

import numpy as np
import pytest

from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction import (
    SNAPSHOT_QUANTITIES,
    ClusteringReducer,
    ReducedModel,
    ReductionCase,
    mean_squared_theta_error,
    ring_to_surface,
    simulate_reduced,
    simulate_snapshots,
    snapshots_from_trajectory,
    split_by_layer,
)
from pyomo_irr.richards import RichardsModel
from pyomo_irr.soil import SOILS

U_RING = [3e-7, 1e-7, 0.0]
TP, EV = 3e-8, 1e-8


@pytest.fixture(scope="module")
def model() -> RichardsModel:
    from pyomo_irr.crop import get_crop

    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=4, nz=4)
    return RichardsModel(grid, SOILS["loam"], crop=get_crop("grass"))


def test_dry_down_continues_from_the_wet_run(model: RichardsModel) -> None:
    u = ring_to_surface(model.grid, U_RING)
    switched = simulate_snapshots(model, -2.0, u, days=2.0, n_snapshots=9, tp_m_per_s=TP,
                                  ev_m_per_s=EV, input_off_days=1.0)
    wet = simulate_snapshots(model, -2.0, u, days=1.0, n_snapshots=5, tp_m_per_s=TP,
                             ev_m_per_s=EV)
    dry = simulate_snapshots(model, wet.heads_m[:, -1], 0.0, days=1.0, n_snapshots=5,
                             tp_m_per_s=TP, ev_m_per_s=EV)
    np.testing.assert_allclose(switched.times_s, np.linspace(0.0, 2 * 86400.0, 9))
    np.testing.assert_allclose(switched.heads_m, np.hstack([wet.heads_m, dry.heads_m[:, 1:]]),
                               rtol=1e-6, atol=1e-6)
    storage = np.array([model.storage_m3(h).sum() for h in switched.heads_m.T])
    # The wet ring gains water while watered, every node loses it in the dry-down.
    assert np.all(np.diff(storage[5:]) < 0)
    surface_ring0 = model.grid.surface_nodes[model.grid.ring[model.grid.surface_nodes] == 0]
    assert np.all(np.diff(switched.heads_m[surface_ring0[0], :5]) > 0)


def test_reduced_dry_down_tracks_the_full_model(model: RichardsModel) -> None:
    case = ReductionCase(h0_m=-2.0, u_m_per_s=tuple(U_RING), days=2.0, tp_m_per_s=TP,
                         ev_m_per_s=EV, input_off_days=1.0)
    full = case.simulate(model, 9)
    reduced = ReducedModel(model, split_by_layer(model.grid.ring, model.grid))
    lifted = simulate_reduced(reduced, -2.0, case.u_surface(model.grid), full.times_s, TP, EV,
                              input_off_days=1.0)
    # Uniform soil, uniform input per ring: one cluster per ring and layer is exact.
    np.testing.assert_allclose(lifted.heads_m, full.heads_m, atol=1e-4)
    with pytest.raises(InputError, match="input_off_days"):
        ReductionCase(days=2.0, input_off_days=2.0)


def test_log_suction_feature_is_log_of_the_suction(model: RichardsModel) -> None:
    snaps = simulate_snapshots(model, -2.0, ring_to_surface(model.grid, U_RING), days=1.0,
                               n_snapshots=5)
    np.testing.assert_allclose(snaps.matrix(model, "log_suction"), np.log(-snaps.heads_m))
    saturated = snaps.matrix(model, "head").copy()
    saturated[0] = 0.5
    assert ClusteringReducer(quantity="log_suction").quantity == "log_suction"
    assert np.all(SNAPSHOT_QUANTITIES["log_suction"](model, saturated)[0] == np.log(1e-3))


def test_theta_error_is_the_water_content_error(model: RichardsModel) -> None:
    times = np.array([0.0, 60.0])
    dry = snapshots_from_trajectory(times, np.full((model.n, 2), -2.0))
    wet = snapshots_from_trajectory(times, np.full((model.n, 2), 0.0))
    loam = SOILS["loam"]
    expected = (loam.theta_s - float(loam.theta(np.array(-2.0)))) ** 2
    assert mean_squared_theta_error(model, dry, wet) == pytest.approx(expected, rel=1e-12)
    assert mean_squared_theta_error(model, dry, dry) == 0.0


def test_reduced_model_under_daily_weather_sees_rain_on_its_day(model: RichardsModel) -> None:
    from pyomo_irr.forcing import Forcing
    from pyomo_irr.reduction import simulate_reduced_forcing

    reduced = ReducedModel(model, split_by_layer(model.grid.ring, model.grid))
    heads0 = np.full(reduced.r, -2.0)
    day = 86400.0
    times = np.linspace(0.0, 3 * day, 25)
    start = 0.4 * day  # the horizon starts 9.6 h into day 0 of the forcing
    dry = Forcing(np.zeros(4), np.full(4, TP), np.full(4, EV))
    rain = Forcing(np.array([0.0, 0.0, 20e-3 / day, 0.0]), dry.tp_m_per_s, dry.ev_m_per_s)
    without = simulate_reduced_forcing(reduced, heads0, U_RING, 0.5 * day, dry, start, times)
    with_rain = simulate_reduced_forcing(reduced, heads0, U_RING, 0.5 * day, rain, start, times)
    # Day 2 begins 1.6 days after the start: nothing of its rain is seen before.
    before = times <= 1.6 * day
    np.testing.assert_array_equal(with_rain[before], without[before])
    assert np.all(with_rain[~before][:, reduced.output_clusters([0])]
                  > without[~before][:, reduced.output_clusters([0])])
    # Under constant weather it is the reduced model's switched run (input off at 0.5 d).
    lifted = simulate_reduced(reduced, reduced.lift(reduced.xi_of_heads(heads0)),
                              ring_to_surface(model.grid, U_RING), times, TP, EV,
                              input_off_days=0.5)
    # (to the integrators' tolerance: the daily run restarts at every day boundary)
    np.testing.assert_allclose(reduced.lift(reduced.xi_of_heads(without.T)), lifted.heads_m,
                               atol=1e-4)
