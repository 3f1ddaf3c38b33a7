"""Full-order simulation: water balance, ponding, agreement with scipy BDF."""

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, get_crop
from pyomo_irr.errors import InputError
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.pivot import IrrigationEvent, Pivot
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate import SimulationSettings, Trajectory, simulate

DAY = 86400.0
SmallField = tuple[RichardsModel, float, float]
ThinSlivers = tuple[RichardsModel, Forcing, list[IrrigationEvent]]


@pytest.fixture(scope="module")
def small_field(make_model: Callable[..., RichardsModel]) -> SmallField:
    """Loam under grass on 3 rings × 8 sectors × 6 layers, and grass's Tp and Ev (m/s) at
    4 mm/day ETo and full leaf area."""
    model = make_model(CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=8, nz=6))
    crop = get_crop("grass")
    tp, ev = crop.partition_et(4.0 * MM_PER_DAY_TO_M_PER_S, crop.lai_max)
    return model, float(tp), float(ev)


def pulses(n_events: int, every_days: float, rate: float = 4e-7, revolutions: int = 3,
           nr: int = 3) -> list[IrrigationEvent]:
    return [IrrigationEvent(k * every_days * DAY + 3600.0, revolutions * 8 * 3600.0, (rate,) * nr)
            for k in range(n_events)]


def test_water_balance_closes_over_30_days_with_pulses(small_field: SmallField) -> None:
    model, tp, ev = small_field
    forcing = Forcing.constant(30, rain_m_per_s=0.0, tp_m_per_s=tp, ev_m_per_s=ev)
    forcing = Forcing(np.where(np.arange(30) == 12, 10 * MM_PER_DAY_TO_M_PER_S, 0.0),
                      forcing.tp_m_per_s, forcing.ev_m_per_s)
    trajectory = simulate(model, -2.0, pulses(3, 10), forcing, 30 * DAY)
    balance = trajectory.water_balance()
    assert balance["relative_error"] < 1e-6
    area = model.grid.surface_area.sum()
    assert balance["irrigation"] == pytest.approx(3 * 4e-7 * 24 * 3600.0 * area, rel=1e-9)
    assert balance["rain"] == pytest.approx(10e-3 * area, rel=1e-9)
    assert balance["uptake"] > 0 and balance["evaporation"] > 0 and balance["drainage"] > 0


def test_forcing_totals_integrate_day_by_day() -> None:
    forcing = Forcing(np.zeros(3), np.array([1.0, 2.0, 4.0]) * 1e-8, np.zeros(3))
    # half of day 0, all of day 1, a quarter of day 2; beyond the last day it repeats
    assert forcing.total_m("tp_m_per_s", 0.5 * DAY, 2.25 * DAY) == pytest.approx(
        (0.5 * 1.0 + 2.0 + 0.25 * 4.0) * 1e-8 * DAY, rel=1e-12)
    assert forcing.total_m("tp_m_per_s", 2.5 * DAY, 4.0 * DAY) == pytest.approx(
        1.5 * 4e-8 * DAY, rel=1e-12)
    assert forcing.total_m("rain_m_per_s", 1.0, 0.0) == 0.0
    with pytest.raises(InputError, match="eto"):
        forcing.total_m("eto", 0.0, DAY)


def test_uptake_is_the_potential_transpiration_while_roots_are_unstressed(
        small_field: SmallField) -> None:
    model, tp, ev = small_field
    forcing = Forcing(np.zeros(3), tp * np.array([1.0, 0.5, 1.5]), ev * np.ones(3))
    trajectory = simulate(model, -1.0, [], forcing, 2.5 * DAY)
    assert model.crop.feddes_alpha(trajectory.heads_m, tp * 1.5).min() == 1.0
    area = model.grid.surface_area.sum()
    potential_m3 = forcing.total_m("tp_m_per_s", 0.0, 2.5 * DAY) * area
    assert trajectory.water_balance()["uptake"] == pytest.approx(potential_m3, rel=1e-6)


def test_arm_rate_ponds_and_the_water_infiltrates_later(small_field: SmallField) -> None:
    model, _, _ = small_field
    # 8 sectors: 3e-6 m/s averaged is 86 mm/h under the arm, loam's Ks is 10 mm/h.
    event = IrrigationEvent(0.0, 8 * 3600.0, (3e-6,) * 3)
    trajectory = simulate(model, -2.0, [event], Forcing.constant(2), 2 * DAY,
                          output_interval_s=600.0)
    assert trajectory.ponding_m.max() > 1e-4
    assert trajectory.final_ponding_m.max() < 1e-9
    assert trajectory.water_balance()["runoff"] == 0.0
    infiltrated = trajectory.cumulative_m3["infiltration"][-1]
    assert infiltrated == pytest.approx(trajectory.cumulative_m3["irrigation"][-1], rel=1e-6)


def test_runoff_beyond_the_maximum_ponding_depth(small_field: SmallField) -> None:
    model, _, _ = small_field
    event = IrrigationEvent(0.0, 8 * 3600.0, (3e-6,) * 3)
    trajectory = simulate(model, -0.3, [event], Forcing.constant(1), 0.5 * DAY,
                          max_ponding_m=1e-4)
    balance = trajectory.water_balance()
    assert balance["runoff"] > 0
    assert balance["relative_error"] < 1e-6


def test_mixed_bdf2_agrees_with_scipy_bdf(small_field: SmallField) -> None:
    model, tp, ev = small_field
    grid = model.grid
    forcing = Forcing.constant(2, tp_m_per_s=tp, ev_m_per_s=ev)
    event = [IrrigationEvent(0.0, 8 * 3600.0, (1e-7, 2e-7, 3e-7))]
    pivot = Pivot(grid)
    mixed = simulate(model, -2.0, event, forcing, 1.5 * DAY, pivot=pivot, rtol=1e-4,
                     atol_m=1e-4, theta_tol=1e-6)
    bdf = simulate(model, -2.0, event, forcing, 1.5 * DAY, pivot=pivot, method="scipy_bdf",
                   rtol=1e-6, atol_m=1e-8)
    root = grid.layer_nodes(1)
    # The mixed-form scheme against a tight scipy BDF: within 1 cm of head at the end.
    assert np.max(np.abs(mixed.heads_m[-1] - bdf.heads_m[-1])) < 1e-2
    assert np.max(np.abs(mixed.heads_m[:, root] - bdf.heads_m[:, root])) < 2e-2
    assert bdf.water_balance()["relative_error"] < 1e-5


def test_cvode_baseline_agrees_with_mixed_bdf2(small_field: SmallField) -> None:
    """SUNDIALS CVODE (the benchmark's other library baseline) on the same ODE."""
    pytest.importorskip("sksundae")
    model, tp, ev = small_field
    forcing = Forcing.constant(1, tp_m_per_s=tp, ev_m_per_s=ev)
    event = [IrrigationEvent(0.0, 3600.0, (1e-7, 2e-7, 3e-7))]
    mixed = simulate(model, -2.0, event, forcing, 2 * 3600.0, rtol=1e-4, atol_m=1e-4,
                     theta_tol=1e-6)
    cvode = simulate(model, -2.0, event, forcing, 2 * 3600.0, method="cvode", rtol=1e-6,
                     atol_m=1e-8)
    assert np.max(np.abs(mixed.heads_m - cvode.heads_m)) < 1e-2
    assert cvode.water_balance()["relative_error"] < 1e-4


def test_no_input_keeps_hydrostatic_column_at_rest(
        make_model: Callable[..., RichardsModel]) -> None:
    grid = CylindricalGrid(nr=2, ntheta=4, nz=5)
    model = make_model(grid, "clay_loam", None, "no_flux")
    h0 = -1.0 - grid.z
    trajectory = simulate(model, h0, [], Forcing.constant(3), 3 * DAY)
    np.testing.assert_allclose(trajectory.final_heads_m, h0, atol=1e-12)


def test_bad_arguments(small_field: SmallField) -> None:
    model, _, _ = small_field
    with pytest.raises(InputError, match="t_end_s"):
        simulate(model, -2.0, [], Forcing.constant(1), 0.0)
    with pytest.raises(InputError, match="h0"):
        simulate(model, np.nan, [], Forcing.constant(1), DAY)
    with pytest.raises(InputError, match="method"):
        simulate(model, -2.0, [], Forcing.constant(1), DAY, method="rk4")


def test_a_misspelt_setting_names_the_keyword_and_the_valid_names(small_field: SmallField) -> None:
    model, _, _ = small_field
    with pytest.raises(InputError, match=r"'rtl'.*did you mean 'rtol'.*valid names: method, rtol, "
                       r"atol_m") as error:
        simulate(model, -2.0, [], Forcing.constant(1), DAY, rtl=1e-4)
    assert error.value.column == "rtl"
    base = SimulationSettings(atol_m=1e-3)
    copy = base.with_overrides(rtol=1e-4)
    assert (copy.rtol, copy.atol_m, base.rtol) == (1e-4, 1e-3, 1e-2)


def test_whole_revolutions_give_every_sector_of_a_ring_the_same_water(
        make_model: Callable[..., RichardsModel]) -> None:
    """Uniform loam, closed bottom, no crop: after 3 revolutions and 3 days of redistribution
    every sector of a ring stores the same water. The sectors differ only through the lagged
    azimuthal exchange and the per-sector step sequences; measured spread with the default
    synchronisation (4 h) 3.4e-4 at ring 0 (the strongest azimuthal coupling; 1.4e-4 at 1 h),
    3.8e-5 at ring 1 and 1.4e-5 at ring 2, whatever the tolerances."""
    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=8, nz=6)
    model = make_model(grid, "loam", None, "no_flux")
    trajectory = simulate(model, -2.0, pulses(1, 10), Forcing.constant(4), 4 * DAY)
    per_sector = model.storage_m3(trajectory.final_heads_m).reshape(6, 3, 8).sum(axis=0)
    spread = np.ptp(per_sector, axis=1) / per_sector.mean(axis=1)
    assert np.all(spread < [5e-4, 6e-5, 3e-5])
    assert trajectory.water_balance()["relative_error"] < 1e-9


def test_multirate_agrees_with_the_global_scheme_at_tight_tolerance(
        small_field: SmallField) -> None:
    """Lagging the azimuthal exchange for an hour changes the heads by 3.5e-3 m (measured)."""
    model, tp, ev = small_field
    forcing = Forcing.constant(1, tp_m_per_s=tp, ev_m_per_s=ev)
    event = [IrrigationEvent(0.0, 8 * 3600.0, (4e-7,) * 3)]
    tight: dict[str, Any] = {"rtol": 1e-4, "atol_m": 1e-4, "theta_tol": 1e-6}
    multirate = simulate(model, -2.0, event, forcing, 0.5 * DAY, **tight)
    global_ = simulate(model, -2.0, event, forcing, 0.5 * DAY, multirate=False, **tight)
    assert np.max(np.abs(multirate.heads_m - global_.heads_m)) < 1e-2
    assert multirate.water_balance()["relative_error"] < 1e-9


def test_sectors_are_recorded_at_their_own_steps(small_field: SmallField) -> None:
    """With the clocks apart for a whole revolution, every output time is still recorded from
    each sector's own steps (not interpolated between synchronisation points): the hourly
    heads and storage follow the global scheme at all times."""
    model, tp, ev = small_field
    forcing = Forcing.constant(1, tp_m_per_s=tp, ev_m_per_s=ev)
    event = [IrrigationEvent(0.0, 8 * 3600.0, (4e-7,) * 3)]
    tight: dict[str, Any] = {"rtol": 1e-4, "atol_m": 1e-4, "theta_tol": 1e-6,
                             "output_interval_s": 1800.0}
    apart = simulate(model, -2.0, event, forcing, 8 * 3600.0, multirate_sync_s=8 * 3600.0,
                     **tight)
    global_ = simulate(model, -2.0, event, forcing, 8 * 3600.0, multirate=False, **tight)
    wetting = np.abs(global_.heads_m[1:] - global_.heads_m[:-1]).max()
    assert wetting > 0.5  # a front passes between outputs: interpolation would miss it
    # 3.3e-3 m measured (linear interpolation between the synchronisation points: 1.8 m)
    assert np.max(np.abs(apart.heads_m - global_.heads_m)) < 1e-2
    np.testing.assert_allclose(apart.storage_m3, global_.storage_m3, rtol=1e-5)
    for name in ("irrigation", "infiltration", "evaporation"):
        np.testing.assert_allclose(apart.cumulative_m3[name], global_.cumulative_m3[name],
                                   rtol=1e-3, atol=1e-6, err_msg=name)
    assert apart.water_balance()["relative_error"] < 1e-9


def test_lag_error_does_not_pile_up_over_a_season_of_events(
        make_model: Callable[..., RichardsModel]) -> None:
    """Ten 3-revolution events at arbitrary phases on a field with thin centre slivers
    (azimuthal/vertical coupling 1e-2 at ring 0, as at the centre of the default grid), drying
    between them: the multirate heads stay within 0.25 m of the global scheme's. With the
    synchronisation points counted from each event's start the arm stood at the same two
    sectors at every one, and the lag error piled up there (0.97 m measured, one sector at
    −3.12 m where the global scheme has −2.15 m; on the clock: 0.12 m)."""
    grid = CylindricalGrid(radius_m=5.0, depth_m=0.30, nr=2, ntheta=16, nz=6)
    model = make_model(grid, "loam", "grass")
    events = [IrrigationEvent(3600.0 + k * (3 * DAY + 5400.0), 3 * 8 * 3600.0, (2.2e-7,) * 2)
              for k in range(10)]
    end = events[-1].end_s + 2 * DAY
    forcing = Forcing.constant(int(end // DAY) + 1, tp_m_per_s=5 * MM_PER_DAY_TO_M_PER_S,
                               ev_m_per_s=1 * MM_PER_DAY_TO_M_PER_S)
    multirate = simulate(model, -2.0, events, forcing, end)
    global_ = simulate(model, -2.0, events, forcing, end, multirate=False)
    assert -2.5 < global_.final_heads_m.min() < -1.5  # dry enough for steep sector gradients
    assert np.max(np.abs(multirate.final_heads_m - global_.final_heads_m)) < 0.25
    assert multirate.water_balance()["relative_error"] < 1e-9


def test_fixed_steps_converge_at_second_order(small_field: SmallField) -> None:
    """With the step held fixed (tolerances that always pass), halving it divides the error of
    a smooth dry-down by about 4: the BDF2 formula is second order (implicit Euler: 2)."""
    model, tp, ev = small_field
    forcing = Forcing.constant(2, tp_m_per_s=tp, ev_m_per_s=ev)
    reference = simulate(model, -1.0, [], forcing, DAY, rtol=1e-9, atol_m=1e-9,
                         theta_tol=1e-11, newton_tol_theta=1e-13).final_heads_m
    errors = []
    for step in (7200.0, 3600.0, 1800.0):
        fixed = simulate(model, -1.0, [], forcing, DAY, initial_step_s=step, max_step_s=step,
                         rtol=1e3, atol_m=1e3, theta_tol=1e3, newton_tol_theta=1e-13)
        assert fixed.stats.steps == DAY / step
        errors.append(np.max(np.abs(fixed.final_heads_m - reference)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.5), (errors, ratios)  # 3.95 and 3.91 measured


@pytest.fixture(scope="module")
def thin_slivers(make_model: Callable[..., RichardsModel]) -> ThinSlivers:
    """A small field with thin centre slivers (azimuthal/vertical coupling 1e-2 at ring 0)
    under one revolution of the arm."""
    crop = get_crop("grass")
    tp, ev = crop.partition_et(4.0 * MM_PER_DAY_TO_M_PER_S, crop.lai_max)
    model = make_model(CylindricalGrid(radius_m=5.0, nr=2, ntheta=32, nz=12), "loam", "grass")
    forcing = Forcing.constant(1, tp_m_per_s=float(tp), ev_m_per_s=float(ev))
    return model, forcing, [IrrigationEvent(0.0, 8 * 3600.0, (4e-7, 4e-7))]


def assert_no_trace_of_redone_intervals(model: RichardsModel, run: Trajectory) -> None:
    """The stored water recorded at every output time is that of the recorded heads and
    ponding, irrigation only grows, and the water balance closes."""
    assert run.water_balance()["relative_error"] < 1e-9
    recorded = (np.array([model.storage_m3(heads).sum() for heads in run.heads_m])
                + run.ponding_m @ model.grid.surface_area)
    np.testing.assert_allclose(run.storage_m3, recorded, rtol=1e-3)
    assert np.all(np.diff(run.cumulative_m3["irrigation"]) >= 0)


def test_redone_intervals_leave_no_trace_in_the_outputs(thin_slivers: ThinSlivers) -> None:
    """Two hours with the clocks allowed the whole time apart: the lag-error control redoes
    intervals (7 measured) from a copy of the state and of the recorder's rows."""
    model, forcing, event = thin_slivers
    end = 2 * 3600.0
    run = simulate(model, -2.0, event, forcing, end, multirate_sync_s=end, lag_tol_theta=1e-2,
                   output_interval_s=600.0)
    assert run.stats.rejected_intervals > 0
    assert_no_trace_of_redone_intervals(model, run)


@pytest.mark.slow
def test_lag_error_control_bounds_the_centre_ring(thin_slivers: ThinSlivers) -> None:
    """The clocks allowed a whole revolution apart on the thin-sliver field: without control
    the lagged exchange is 0.6 m off at ring 0; the lag-error control redoes intervals
    shorter and the error falls with its tolerance."""
    model, forcing, event = thin_slivers
    end = 8 * 3600.0
    reference = simulate(model, -2.0, event, forcing, end, multirate=False, rtol=1e-3,
                         atol_m=1e-3, theta_tol=1e-5)
    errors, rejected = [], []
    for tolerance in (1e3, 1e-2, 2e-3):
        run = simulate(model, -2.0, event, forcing, end, multirate_sync_s=end,
                       lag_tol_theta=tolerance)
        errors.append(np.max(np.abs(run.heads_m - reference.heads_m)))
        rejected.append(run.stats.rejected_intervals)
        assert_no_trace_of_redone_intervals(model, run)
    assert rejected[0] == 0 and 0 < rejected[1] <= rejected[2]
    assert errors[0] > 1.5 * errors[1] > 1.5 * errors[2], errors  # 0.59, 0.29 m measured
