"""Re-solves that start from the previous solution (no simulation)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S
from pyomo_irr.forcing import Forcing
from pyomo_irr.scheduler import HorizonPlan, HorizonScheduler
from pyomo_irr.scheduler.policy import _SolutionPoint
from pyomo_irr.scheduler.warmstart import MULTIPLIER_KEYS, TRAJECTORY_KEYS, SolutionLayout

DAY_S = 86400.0
FORCING = Forcing.constant(40, tp_m_per_s=3.2 * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=0.6 * MM_PER_DAY_TO_M_PER_S)


@pytest.fixture(scope="module")
def scheduler(make_scheduler: Callable[..., HorizonScheduler]) -> HorizonScheduler:
    return make_scheduler()


def test_warm_start_agrees_with_a_cold_start_and_resumes(scheduler: HorizonScheduler
                                                            ) -> None:
    r = scheduler.reduced_model.r
    first = scheduler.solve(np.full(r, -1.5), FORCING, 0.0, start_s=0.0)
    assert first.success, first.status
    state = scheduler.warm_start_state()
    assert set(TRAJECTORY_KEYS) | set(MULTIPLIER_KEYS) <= set(state)
    # the next decision: after segment 1 and the planned dry-down, from the predicted heads
    elapsed_s = first.irrigation_s + first.dry_down_s
    heads = first.states_m[np.argmin(np.abs(first.times_s - elapsed_s))]
    t0_s = elapsed_s % DAY_S
    warm = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    assert warm.success, warm.status
    assert warm.solver_timing["attempts"][0]["shifted"]
    assert warm.solver_timing["attempts"][0]["multipliers"]
    scheduler.last_plan = None  # a cold start: simulation under the default guess
    cold = scheduler.solve(heads, FORCING, t0_s)
    assert cold.success and not cold.solver_timing["attempts"][0]["shifted"]
    assert abs(warm.dry_down_s - cold.dry_down_s) < 0.1 * DAY_S
    # the same problem again from a nearby state: a fraction of a cold start's iterations
    # (measured 10 against 43; the start shifted in time as a periodic schedule took 24)
    assert warm.iterations <= cold.iterations / 3, (warm.iterations, cold.iterations)
    # a resumed season restores the state as arrays and starts from the same point
    scheduler.restore_warm_start(state)
    resumed = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    assert resumed.solver_timing["attempts"][0]["multipliers"]
    assert resumed.iterations == warm.iterations
    assert resumed.dry_down_s == pytest.approx(warm.dry_down_s, rel=1e-9)
    # a state without multipliers (an older checkpoint) writes the primal start only
    scheduler.restore_warm_start({k: v for k, v in state.items() if k not in MULTIPLIER_KEYS})
    primal = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    attempt = primal.solver_timing["attempts"][0]
    assert attempt["shifted"] and not attempt["multipliers"]
    assert abs(primal.dry_down_s - warm.dry_down_s) < 0.1 * DAY_S


def test_a_far_drier_cluster_moves_the_warm_start_by_its_water(
        scheduler: HorizonScheduler) -> None:
    r = scheduler.reduced_model.r
    first = scheduler.solve(np.full(r, -1.5), FORCING, 0.0, start_s=0.0)
    assert first.success, first.status
    elapsed_s = first.irrigation_s + first.dry_down_s
    heads = first.states_m[np.argmin(np.abs(first.times_s - elapsed_s))].copy()
    # The bottom layer's clusters far drier than the plan predicted: tens of metres of head,
    # little water (scenario 1's bottom layer went from -13 to -53 m between two decisions).
    bottom = np.flatnonzero(np.isin(np.arange(r), np.arange(r)[-3:]))
    heads[bottom] = -60.0
    t0_s = elapsed_s % DAY_S
    warm = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    assert warm.success, warm.status
    assert warm.solver_timing["attempts"][0]["attempt"] == "warm start"
    scheduler.last_plan = None
    cold = scheduler.solve(heads, FORCING, t0_s)
    assert warm.iterations <= cold.iterations / 2, (warm.iterations, cold.iterations)


def test_attempts_share_the_iteration_budget(scheduler: HorizonScheduler) -> None:
    r = scheduler.reduced_model.r
    first = scheduler.solve(np.full(r, -1.5), FORCING, 0.0, start_s=0.0)
    assert first.success, first.status
    settings = scheduler.settings
    try:
        scheduler.settings = dataclasses.replace(settings, max_iterations=8,
                                                 warm_start_max_iterations=2)
        plan = scheduler.solve(np.full(r, -2.2), FORCING, 0.0, start_s=6 * 3600.0)
    finally:
        scheduler.settings = settings
    attempts = plan.solver_timing["attempts"]
    limits = {"warm start": 2, "cold start": 2, "dry-down start": 2, "adaptive barrier": 2}
    assert [a["attempt"] for a in attempts] == list(limits)[:len(attempts)]
    assert attempts[0]["shifted"]
    assert all(a["iterations"] <= limits[a["attempt"]] for a in attempts)
    assert plan.iterations <= 8


def test_the_last_attempt_takes_the_adaptive_barrier(
        scheduler: HorizonScheduler, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the cold start's monotone barrier stalls, the last attempt leaves it for IPOPT's
    adaptive update (and the looser tolerance); the cold start keeps the monotone one."""
    r = scheduler.reduced_model.r
    solve = scheduler._solver.solve
    options: list[dict[str, object]] = []

    def recording(model: object, **kwargs: Any) -> object:
        options.append(dict(kwargs["options"]))
        return solve(model, **kwargs)

    monkeypatch.setattr(scheduler._solver, "solve", recording)
    settings = scheduler.settings
    monkeypatch.setattr(scheduler, "settings", dataclasses.replace(settings, max_iterations=4))
    scheduler.last_plan = None
    plan = scheduler.solve(np.full(r, -2.2), FORCING, 0.0)
    assert [a["attempt"] for a in plan.solver_timing["attempts"]] == [
        "cold start", "dry-down start", "adaptive barrier"]
    *cold_starts, last = options
    assert all(cold.get("mu_strategy", "monotone") == "monotone" for cold in cold_starts)
    assert last["mu_strategy"] == "adaptive" and last["tol"] == settings.retry_tol


def test_the_layout_writes_the_solution_back(scheduler: HorizonScheduler) -> None:
    r = scheduler.reduced_model.r
    plan = scheduler.solve(np.full(r, -1.6), FORCING, 0.0, start_s=0.0)
    assert plan.success, plan.status
    model = scheduler.model
    layout = SolutionLayout.of(model)
    solved = layout.read(model)
    assert np.abs(solved["dual"]).max() > 0 and np.abs(solved["z_lower"]).max() > 0
    # the point the cold check puts back after another solve overwrote it
    point = _SolutionPoint.take(model)
    assert point.objective == pytest.approx(plan.objective)
    scheduler.last_plan = None
    assert scheduler.solve(np.full(r, -2.4), FORCING, 0.0).success
    point.restore()
    for key, values in layout.read(model).items():
        np.testing.assert_allclose(values, solved[key], rtol=1e-12, err_msg=key)
    for var in layout.variables:
        if not var.fixed and var.value is not None:
            var.set_value(0.0, skip_validation=True)
    model.dual.clear()
    layout.write(model, solved)
    np.testing.assert_allclose(layout.read(model)["primal"], solved["primal"], rtol=1e-12)
    np.testing.assert_allclose([model.dual[c] for c in layout.constraints], solved["dual"],
                               rtol=1e-12)
    np.testing.assert_allclose([model.ipopt_zL_in[v] for v in layout.variables],
                               solved["z_lower"], rtol=1e-12)


def test_a_short_warm_dry_down_is_checked_against_a_cold_start(
        scheduler: HorizonScheduler) -> None:
    r = scheduler.reduced_model.r
    first = scheduler.solve(np.full(r, -1.5), FORCING, 0.0, start_s=0.0)
    assert first.success, first.status
    state = scheduler.warm_start_state()
    elapsed_s = first.irrigation_s + first.dry_down_s
    heads = first.states_m[np.argmin(np.abs(first.times_s - elapsed_s))]
    t0_s = elapsed_s % DAY_S
    settings = scheduler.settings

    def solve(cold_check_below_s: float) -> HorizonPlan:
        scheduler.restore_warm_start(state)
        scheduler.settings = dataclasses.replace(settings,
                                                 cold_check_below_s=cold_check_below_s)
        return scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)

    try:
        warm = solve(0.0)  # the check off
        # every warm dry-down counts as short (the threshold just below T's upper bound)
        checked = solve(settings.t_ub_s - 1.0)
        # the default threshold, one day, is below this plan's dry-down: no check
        default = solve(settings.cold_check_below_s)
    finally:
        scheduler.settings = settings
    scheduler.last_plan = None
    cold = scheduler.solve(heads, FORCING, t0_s)
    assert warm.attempt == "warm start" and cold.attempt == "cold start"
    assert warm.dry_down_s > settings.cold_check_below_s
    for plan in (warm, default):
        assert [a["attempt"] for a in plan.solver_timing["attempts"]] == ["warm start"]
    assert [a["attempt"] for a in checked.solver_timing["attempts"]] == [
        "warm start", "cold check"]
    assert checked.iterations == warm.iterations + cold.iterations
    # the better of the two points is kept, whichever it is, with its rates and T
    best = min((warm, cold), key=lambda plan: plan.objective)
    assert checked.attempt == ("warm start" if best is warm else "cold check")
    assert checked.objective == pytest.approx(best.objective, rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(checked.rates_m_per_s, best.rates_m_per_s, rtol=1e-6,
                               atol=1e-15)
    assert checked.dry_down_s == pytest.approx(best.dry_down_s, rel=1e-6)

