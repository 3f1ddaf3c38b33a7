"""Tests of the three-segment horizon scheduler (DESIGN §5) on a 12-cluster reduced model."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pyomo_irr import integration, solvers
from pyomo_irr.config import load_config
from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, get_crop
from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.forcing import Forcing
from pyomo_irr.reduction import ReducedModel
from pyomo_irr.richards import RichardsModel
from pyomo_irr.scheduler import (
    HorizonPlan,
    HorizonScheduler,
    SchedulerSettings,
    build_horizon_model,
    initialisation,
    policy,
)
from pyomo_irr.scheduler.formulation import model_crop
from pyomo_irr.soil import get_soil

ROOT = Path(__file__).resolve().parents[1]
#: Collocation error of Radau IIA, 2 points, (3, 6, 3) elements against scipy BDF (rtol 1e-8)
#: over a ~4-day dry-down (measured 0.017 m with (4, 8, 4)); the test allows 0.04 m.
COLLOCATION_TOL_M = 0.04


@pytest.fixture(scope="module")
def scheduler(make_scheduler: Callable[..., HorizonScheduler]) -> HorizonScheduler:
    """Uniform loam, 3 rings × 4 sectors × 4 layers, one cluster per (ring, layer): r = 12."""
    return make_scheduler()


@pytest.fixture
def fresh(scheduler: HorizonScheduler) -> Iterator[HorizonScheduler]:
    """The shared scheduler with default settings and no warm start, restored afterwards."""
    settings = scheduler.settings
    scheduler.last_plan = None
    yield scheduler
    scheduler.settings = settings
    scheduler.last_plan = None


FORCING = Forcing.constant(30, tp_m_per_s=3.2 * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=0.6 * MM_PER_DAY_TO_M_PER_S)


def heads(scheduler: HorizonScheduler, value: float) -> np.ndarray:
    return np.full(scheduler.reduced_model.r, value)


@dataclasses.dataclass(frozen=True)
class BasePlan:
    """The cold-started plan from −1.5 m under :data:`FORCING` at t0 = 0 with the default
    settings, and the scipy simulation of the reduced model under its decisions."""

    plan: HorizonPlan
    simulated_m: np.ndarray
    yields: np.ndarray


@pytest.fixture(scope="module")
def base(scheduler: HorizonScheduler) -> BasePlan:
    """:class:`BasePlan`, solved once for the module (simulated right after its solve, while
    the model holds its weather)."""
    scheduler.last_plan = None
    plan = scheduler.solve(heads(scheduler, -1.5), FORCING, 0.0)
    _, simulated, yields = scheduler.simulate(heads(scheduler, -1.5), plan.rates_m_per_s,
                                              plan.next_rates_m_per_s, plan.dry_down_s,
                                              plan.times_s)
    scheduler.last_plan = None
    return BasePlan(plan, simulated, yields)


def test_plan_matches_scipy_and_T_is_interior(fresh: HorizonScheduler, base: BasePlan) -> None:
    plan, simulated, yields = base.plan, base.simulated_m, base.yields
    assert plan.success, plan.status
    s = fresh.settings
    assert s.t_lb_s * 1.01 < plan.dry_down_s < 0.99 * s.t_ub_s
    assert (plan.binding["constraint"] == "lower").any()
    assert np.max(np.abs(simulated - plan.states_m)) < COLLOCATION_TOL_M
    assert yields[-1] == pytest.approx(plan.yield_deficiency, rel=0.05)
    np.testing.assert_allclose(plan.depth_mm, plan.rates_m_per_s * s.irrigation_s * 1e3)
    assert set(plan.duals["constraint"]) == {"zone_lower", "zone_upper", "initial"}
    # rings of equal width: annulus areas 1 : 3 : 5, the field pi R^2
    np.testing.assert_allclose(plan.ring_area_m2, np.pi * (50.0 / 3) ** 2 * np.array([1, 3, 5]))
    assert plan.field_depth_mm == pytest.approx(np.dot([1, 3, 5], plan.depth_mm) / 9)
    assert plan.mean_sprinkler_depth_mm == pytest.approx(np.mean(plan.depth_mm))
    centre_only = dataclasses.replace(plan, depth_mm=np.array([9.0, 0.0, 0.0]))
    assert centre_only.mean_sprinkler_depth_mm == pytest.approx(3.0)
    assert centre_only.field_depth_mm == pytest.approx(1.0)  # 9 mm on 1/9 of the field
    outer_only = dataclasses.replace(plan, depth_mm=np.array([0.0, 0.0, 9.0]))
    assert outer_only.field_depth_mm == pytest.approx(5.0)
    assert not hasattr(plan, "total_water_mm")


def test_a_plan_simulates_under_the_weather_it_is_given(fresh: HorizonScheduler,
                                                       base: BasePlan) -> None:
    """``simulate(forcing=…)`` writes the weather first, as a solve does: under no ET the
    heads end wetter than under :data:`FORCING`, and :data:`FORCING` again gives the base
    plan's simulation."""
    plan, h0 = base.plan, heads(fresh, -1.5)
    decisions = (plan.rates_m_per_s, plan.next_rates_m_per_s, plan.dry_down_s, plan.times_s)
    still = Forcing.constant(30, tp_m_per_s=0.0, ev_m_per_s=0.0)
    _, wet, _ = fresh.simulate(h0, *decisions, forcing=still)
    assert wet[-1].min() > base.simulated_m[-1].max() + 0.1
    _, again, _ = fresh.simulate(h0, *decisions, forcing=FORCING)
    np.testing.assert_allclose(again, base.simulated_m, atol=1e-9)
    with pytest.raises(InputError, match="t0_s"):
        fresh.simulate(h0, *decisions, forcing=FORCING, t0_s=-1.0)


def test_plan_reports_the_lowest_head_of_each_ring(base: BasePlan) -> None:
    plan = base.plan
    # one cluster per ring and layer: every output cluster lies in one ring, each ring has one
    np.testing.assert_array_equal(np.sort(plan.output_ring), [0, 1, 2])
    lowest = plan.ring_min_head_m
    for q, ring in enumerate(plan.output_ring):
        assert lowest[ring] == plan.outputs_m[:, q].min()
    spanning = dataclasses.replace(plan, output_ring=np.array([-1, 1, 2]))
    assert np.isnan(spanning.ring_min_head_m[0])


def test_duals_are_objective_sensitivities_and_resolve_reuses_build(
        fresh: HorizonScheduler, base: BasePlan) -> None:
    h0 = heads(fresh, -1.5)
    fresh.last_plan = base.plan  # as right after its solve: the next solve starts warm
    assert base.plan.success and len(base.plan.solver_timing["attempts"]) == 1
    builds = solvers.compiled_nlp_cache.builds
    other = Forcing.constant(30, tp_m_per_s=3.0 * MM_PER_DAY_TO_M_PER_S,
                             ev_m_per_s=0.5 * MM_PER_DAY_TO_M_PER_S,
                             rain_m_per_s=0.2 * MM_PER_DAY_TO_M_PER_S)
    again = fresh.solve(h0 + 0.05, other, 5 * 3600.0)
    assert again.success and len(again.solver_timing["attempts"]) == 1
    assert again.solver_timing["attempts"][0]["reused_build"]
    # new data only: no derivative build, no new nlpsol
    assert solvers.compiled_nlp_cache.builds == builds

    lower = base.plan.duals[base.plan.duals["constraint"] == "zone_lower"]["value"]
    binding = base.plan.binding[base.plan.binding["constraint"] == "lower"]
    assert len(binding) and (binding["dual"] > 0).all()  # d f*/d V_lb > 0 (DESIGN §7)
    delta = 0.005
    lo, up = fresh.settings.zone_m
    fresh.settings = dataclasses.replace(fresh.settings, zone_m=(lo + delta, up))
    fresh.last_plan = None
    moved = fresh.solve(h0, FORCING, 0.0)
    assert moved.success
    assert (moved.objective - base.plan.objective) / delta == pytest.approx(lower.sum(),
                                                                            rel=0.1)


def test_water_weight_lowers_water(fresh: HorizonScheduler, base: BasePlan) -> None:
    h0 = heads(fresh, -1.5)
    cheap = base.plan
    fresh.settings = dataclasses.replace(fresh.settings, weight_water=3.0)
    fresh.last_plan = None
    dear = fresh.solve(h0, FORCING)
    assert cheap.success and dear.success
    assert dear.depth_mm.sum() < cheap.depth_mm.sum() - 0.5


@pytest.mark.slow
def test_lower_weight_lowers_lower_slack(fresh: HorizonScheduler) -> None:
    h0 = heads(fresh, -3.5)  # starts below the zone: the slack is needed at first
    fresh.settings = dataclasses.replace(fresh.settings, weight_lower=1.0)
    soft = fresh.solve(h0, FORCING)
    fresh.settings = dataclasses.replace(fresh.settings, weight_lower=1e4)
    fresh.last_plan = None
    hard = fresh.solve(h0, FORCING)
    assert soft.success and hard.success
    assert hard.slacks["lower_slack"].sum() < 0.8 * soft.slacks["lower_slack"].sum()


def test_unmeetable_zone_solves_with_slack(fresh: HorizonScheduler) -> None:
    fresh.settings = dataclasses.replace(fresh.settings, zone_m=(-0.3, -0.2))
    plan = fresh.solve(heads(fresh, -2.0), FORCING)
    assert plan.success, plan.status
    assert not plan.zone_met
    assert plan.max_lower_slack_m > 0.1
    assert "zone not met" in plan.status


@pytest.mark.slow
def test_failed_solve_is_reported(fresh: HorizonScheduler) -> None:
    fresh.settings = dataclasses.replace(fresh.settings, solver_options={"max_iter": 1})
    plan = fresh.solve(heads(fresh, -1.5), FORCING)
    assert not plan.success
    assert "Maximum_Iterations_Exceeded" in plan.status
    assert len(plan.solver_timing["attempts"]) == 2  # no warm state: cold, adaptive
    assert fresh.last_plan is None


def test_inputs_are_validated(fresh: HorizonScheduler) -> None:
    with pytest.raises(InputError, match="heads0"):
        fresh.solve(np.full(3, -1.0), FORCING)
    with pytest.raises(InputError, match="heads0"):
        fresh.solve(heads(fresh, 0.5), FORCING)
    with pytest.raises(InputError, match="elements"):
        fresh.settings = dataclasses.replace(fresh.settings, elements=(2, 2, 2))
    with pytest.raises(InputError, match="t_lb_s"):
        SchedulerSettings(t_lb_s=10.0, t_ub_s=5.0)


def test_settings_from_scenario_config() -> None:
    settings = SchedulerSettings.from_config(load_config(ROOT / "runs" / "scenario1.toml"))
    assert settings.zone_m == (-2.8, -1.0) and settings.report_zone_m == (-3.1, -0.25)
    assert settings.irrigation_s == 3 * 8 * 3600.0
    assert settings.output_layers == (1,)
    assert settings.t_ub_s == 16 * 86400.0
    assert (settings.weight_lower, settings.weight_upper) == (100.0, 1.0)


def test_fixed_decisions_are_held_and_the_plan_returned(fresh: HorizonScheduler,
                                                        base: BasePlan) -> None:
    free = base.plan
    fresh.last_plan = free  # as right after its solve: the held solve starts warm
    assert free.success, free.status
    u_max = fresh.settings.u_max_m_per_s
    held = fresh.solve(heads(fresh, -1.5), FORCING, 0.0,
                       fix_rates_m_per_s=np.full(3, u_max),
                       fix_next_rates_m_per_s=free.next_rates_m_per_s,
                       fix_dry_down_s=free.dry_down_s)
    assert held.success, held.status
    np.testing.assert_allclose(held.rates_m_per_s, u_max, rtol=1e-6)
    assert held.dry_down_s == pytest.approx(free.dry_down_s, rel=1e-6)
    assert held.objective >= free.objective - 1e-9  # the free optimum is at least as good


def test_dry_down_bound_holds_for_one_solve(fresh: HorizonScheduler, base: BasePlan) -> None:
    free = base.plan
    assert free.dry_down_s > 2 * 86400.0, "the free plan must dry down longer than the bound"
    bound_s = 1.5 * 86400.0
    bounded = fresh.solve(heads(fresh, -1.5), FORCING, 0.0, max_dry_down_s=bound_s)
    assert bounded.success, bounded.status
    assert bounded.dry_down_s <= bound_s * (1 + 1e-6)
    assert bounded.objective >= free.objective - 1e-9  # a tighter bound cannot do better
    assert fresh.model.T_days.ub == fresh.settings.t_ub_s / 86400.0  # bound restored
    with pytest.raises(InputError, match="max_dry_down_s"):
        fresh.solve(heads(fresh, -1.5), FORCING, 0.0, max_dry_down_s=60.0)
    with pytest.raises(InputError, match="held T"):  # lower than the T it holds
        fresh.solve(heads(fresh, -1.5), FORCING, 0.0, fix_dry_down_s=2 * bound_s,
                    max_dry_down_s=bound_s)
    assert fresh.model.T_days.lb == fresh.settings.t_lb_s / 86400.0  # bounds restored


class _InterruptedSolver:
    """A solver whose ``solve`` is interrupted by the user (Ctrl-C), counting its calls."""

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, *args: object, **kwargs: object) -> None:
        self.calls += 1
        raise KeyboardInterrupt


def test_interrupted_solve_propagates_without_retry(
        fresh: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    solver = _InterruptedSolver()
    monkeypatch.setattr(fresh, "_solver", solver)
    with pytest.raises(KeyboardInterrupt):
        fresh.solve(heads(fresh, -1.5), FORCING, 0.0, fix_dry_down_s=2 * 86400.0)
    assert solver.calls == 1
    assert fresh.last_plan is None
    assert fresh.model.T_days.ub == fresh.settings.t_ub_s / 86400.0  # bounds restored


def test_interrupted_initialisation_propagates_without_retry(
        fresh: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def interrupted(*args: object, **kwargs: object) -> None:
        calls.append(args)
        raise KeyboardInterrupt

    monkeypatch.setattr(integration, "solve_ivp", interrupted)
    solver = _InterruptedSolver()
    monkeypatch.setattr(fresh, "_solver", solver)
    with pytest.raises(KeyboardInterrupt):
        fresh.solve(heads(fresh, -1.5), FORCING, 0.0)
    assert len(calls) == 1 and solver.calls == 0


def test_the_dry_down_guess_is_where_the_simulated_root_zone_reaches_the_limit(
        fresh: HorizonScheduler) -> None:
    """``T`` of the dry-down start: on a scipy simulation of the same reduced model the
    driest output crosses the conservative lower limit in the hour that ends at ``T``; a
    forecast of rain above ET gives the longest dry-down, a zone below the limit the
    shortest."""
    s, problem = fresh.settings, fresh._problem
    outputs = fresh.model.outputs
    lower = s.zone_m[0]
    rates = np.full(problem.nr, 0.5 * s.u_max_m_per_s)
    h0 = heads(fresh, -1.5)
    fresh._set_data(h0, FORCING, 0.0)
    guess_s = initialisation.dry_down_guess_s(problem, h0, rates)
    assert s.t_lb_s < guess_s < s.t_ub_s
    times = s.irrigation_s + guess_s - np.array([3600.0, 0.0])
    _, simulated, _ = fresh.simulate(h0, rates, np.zeros_like(rates), s.t_ub_s, times)
    before, at = simulated[:, outputs].min(axis=1)
    assert before > lower >= at
    wet = Forcing.constant(30, tp_m_per_s=3.2 * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=0.6 * MM_PER_DAY_TO_M_PER_S,
                           rain_m_per_s=8.0 * MM_PER_DAY_TO_M_PER_S)
    fresh._set_data(h0, wet, 0.0)
    assert initialisation.dry_down_guess_s(problem, h0, rates) == pytest.approx(s.t_ub_s)
    dry = heads(fresh, lower - 0.5)
    fresh._set_data(dry, FORCING, 0.0)
    assert initialisation.dry_down_guess_s(problem, dry, 0.0 * rates) == pytest.approx(
        s.t_lb_s)


def test_a_failed_cold_start_is_retried_from_both_starts(
        fresh: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    """A cold start that converges is the plan; one that stops (here at one iteration) is
    followed by both retries, the dry-down start (``T`` from the simulated dry-down) and the
    adaptive barrier, and the converged point of the lower objective is the plan."""
    h0 = heads(fresh, -1.5)
    cold = fresh.solve(h0, FORCING, 0.0)
    assert [a["attempt"] for a in cold.solver_timing["attempts"]] == ["cold start"]
    limits = fresh._limits
    monkeypatch.setattr(fresh, "_limits", lambda attempt: (1, 60.0) if attempt == "cold start"
                        else limits(attempt))
    guesses: list[float] = []
    guess = policy.dry_down_guess_s

    def recording_guess(*args: Any) -> float:
        guesses.append(guess(*args))
        return guesses[-1]

    monkeypatch.setattr(policy, "dry_down_guess_s", recording_guess)
    fresh.last_plan = None
    plan = fresh.solve(h0, FORCING, 0.0)
    attempts = plan.solver_timing["attempts"]
    assert [a["attempt"] for a in attempts] == ["cold start", "dry-down start",
                                                "adaptive barrier"]
    assert len(guesses) == 1 and fresh.settings.t_lb_s < guesses[0] < fresh.settings.t_ub_s
    converged = [a for a in attempts[1:] if a["status"] == "Solve_Succeeded"]
    assert plan.success and converged
    best = min(converged, key=lambda a: a["objective"])
    assert plan.attempt == best["attempt"]
    assert plan.objective == pytest.approx(best["objective"], rel=1e-12)
    assert plan.objective == pytest.approx(cold.objective, rel=1e-4, abs=1e-7)
    assert plan.dry_down_s == pytest.approx(cold.dry_down_s, rel=1e-3)
    # a held T leaves nothing for the dry-down start to guess: the adaptive barrier alone
    fresh.last_plan = None
    held = fresh.solve(h0, FORCING, 0.0, fix_dry_down_s=cold.dry_down_s)
    assert [a["attempt"] for a in held.solver_timing["attempts"]] == [
        "cold start", "adaptive barrier"]


def test_failed_initialisation_is_retried_and_reported(
        fresh: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    def failing(*args: object, **kwargs: object) -> None:
        raise SolverError("reduced-model integration failed: step size too small")

    monkeypatch.setattr(integration, "solve_ivp", failing)
    plan = fresh.solve(heads(fresh, -1.5), FORCING, 0.0)
    assert not plan.success
    assert [a["attempt"] for a in plan.solver_timing["attempts"]] == [
        "cold start", "dry-down start", "adaptive barrier"]
    assert all("initialisation failed" in a["status"] for a in plan.solver_timing["attempts"])


def test_a_right_hand_side_that_turns_nan_fails_the_attempts_not_the_season(
        fresh: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    """scipy's BDF meets NaN in its finite-difference Jacobian and raises a ValueError; the
    start's simulation turns it into a SolverError naming the element, so each attempt fails
    and the plan says so instead of the exception ending the season."""
    def nan_rhs(state: np.ndarray, *args: object) -> np.ndarray:
        return np.full_like(state, np.nan)

    monkeypatch.setattr(initialisation, "horizon_rhs", nan_rhs)
    plan = fresh.solve(heads(fresh, -1.5), FORCING, 0.0)
    assert not plan.success
    statuses = [a["status"] for a in plan.solver_timing["attempts"]]
    assert len(statuses) == 3
    assert all("segment 1, element 1 (days 0.000-" in status and "not finite" in status
               for status in statuses)


def test_crop_must_be_the_reduced_models(scheduler: HorizonScheduler) -> None:
    reduced, settings = scheduler.reduced_model, scheduler.settings
    own = reduced.full_model.crop
    assert scheduler.crop is own
    with pytest.raises(InputError, match="'crop'.*'lettuce'"):
        HorizonScheduler(reduced, get_crop("lettuce"), settings)
    with pytest.raises(InputError, match="'crop'.*other parameters"):
        build_horizon_model(reduced, dataclasses.replace(own, ky=2.0), settings)
    bare = ReducedModel(RichardsModel(reduced.full_model.grid, get_soil("loam")), reduced.labels)
    with pytest.raises(InputError, match="'crop'.*no crop"):
        HorizonScheduler(bare, None, settings)
    assert model_crop(reduced, None) is own
    assert model_crop(reduced, dataclasses.replace(own)) is own  # an equal crop is that crop


def test_actual_margins_hold_for_one_solve(fresh: HorizonScheduler, base: BasePlan) -> None:
    free = base.plan
    end2 = np.flatnonzero(free.segment == 2)[-1]
    lowest = free.outputs_m[1:].min(axis=0)
    actual_lower = fresh.settings.report_zone_m[0]
    # Where the second irrigation starts: a floor above where the free plan lets the
    # outputs dry to, so the second irrigation comes sooner.
    start = np.full(lowest.size, float(free.outputs_m[end2].min()) - actual_lower + 0.2)
    held = fresh.solve(heads(fresh, -1.5), FORCING, 0.0, next_start_margin_m=start)
    assert held.success, held.status
    end2 = np.flatnonzero(held.segment == 2)[-1]
    assert held.outputs_m[end2].min() >= actual_lower + start[0] - 1e-4
    assert held.dry_down_s < free.dry_down_s
    assert held.objective >= free.objective - 1e-9
    # Everywhere (and so at the next start too): the lowest output rises to its floor.
    everywhere = lowest - actual_lower + 0.1
    raised = fresh.solve(heads(fresh, -1.5), FORCING, 0.0, actual_margin_m=everywhere)
    assert raised.success, raised.status
    assert np.all(raised.outputs_m[1:] >= actual_lower + everywhere - 1e-4)
    # A drift per day of dry-down: the longer T, the higher the floor at the next start.
    drift = np.full(lowest.size, 0.1)
    drifting = fresh.solve(heads(fresh, -1.5), FORCING, 0.0, next_start_margin_m=start,
                           next_start_drift_m_per_day=drift)
    assert drifting.success, drifting.status
    end2 = np.flatnonzero(drifting.segment == 2)[-1]
    floor = actual_lower + start[0] + drift[0] * drifting.dry_down_s / 86400.0
    assert drifting.outputs_m[end2].min() >= floor - 1e-4
    assert drifting.dry_down_s < held.dry_down_s
    again = fresh.solve(heads(fresh, -1.5), FORCING, 0.0)  # margins hold for one solve
    assert again.dry_down_s == pytest.approx(free.dry_down_s, rel=1e-4)
    for name in ("actual_margin_m", "next_start_margin_m", "next_start_drift_m_per_day"):
        with pytest.raises(InputError, match=name):
            fresh.solve(heads(fresh, -1.5), FORCING, 0.0, **{name: -start})
        with pytest.raises(InputError, match=name):
            fresh.solve(heads(fresh, -1.5), FORCING, 0.0, **{name: start[:-1]})
