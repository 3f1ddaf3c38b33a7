"""Closed-loop seasons on a coarse field: files, resume, baselines, CLI behaviour."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from pyomo_irr.cli import main
from pyomo_irr.closedloop import (
    CHECKPOINT_NAME,
    Decision,
    FixedCalendarController,
    MadController,
    SeasonResult,
    load_checkpoint,
    run_season,
)
from pyomo_irr.config import load_config
from pyomo_irr.outputs import write_season
from pyomo_irr.reduction import ReducedModel, simulate_reduced_forcing
from pyomo_irr.scenario import Scenario, build_scenario
from pyomo_irr.schedule import depth_columns, load_schedule
from pyomo_irr.scheduler import HorizonPlan

SUMMARY_KEYS = {"n_events", "total_water_mm", "yield_deficiency", "min_root_head_m",
                "max_root_head_m", "hours_below_lower_zone", "mass_balance_rel_error",
                "transpiration_mm", "potential_transpiration_mm", "evaporation_mm",
                "rain_mm", "storage_change_mm", "drainage_mm", "solver_failures", "wall_s"}


def assert_water_balance_closes(summary: Mapping[str, Any]) -> None:
    """The summary's terms close the field's water balance (mm over the field)."""
    gains = summary["water_in_season_mm"] + summary["rain_mm"]
    losses = sum(summary[k] for k in ("transpiration_mm", "evaporation_mm", "drainage_mm",
                                      "runoff_mm"))
    assert summary["storage_change_mm"] == pytest.approx(gains - losses, abs=1e-6)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory, coarse_config: Callable[..., Path]
             ) -> Scenario:
    return build_scenario(load_config(coarse_config(tmp_path_factory.mktemp("cfg"))))


@pytest.fixture(scope="module")
def fixed_season(scenario: Scenario) -> SeasonResult:
    """The 9-day fixed-calendar season (events on days 0, 3 and 6)."""
    return run_season(scenario, FixedCalendarController(scenario), progress=False)


@pytest.fixture(scope="module")
def mad_season(scenario: Scenario) -> SeasonResult:
    """The 9-day MAD season, run without checkpoints."""
    return run_season(scenario, MadController(scenario), progress=False)


def test_fixed_calendar_season_writes_every_file(scenario: Scenario, fixed_season: SeasonResult,
                                                 tmp_path: Path) -> None:
    result = fixed_season
    assert result.complete and result.summary["n_events"] == 3
    write_season(tmp_path, scenario, result, plots=True)
    for name in ("schedule.csv", "trajectory.csv", "duals.csv", "horizons.csv", "summary.json",
                 "run.json", "root_heads.png", "schedule.png", "cumulative_water.png"):
        assert (tmp_path / name).is_file(), name
    schedule = pd.read_csv(tmp_path / "schedule.csv")
    assert list(schedule.columns) == ["event", "start_day", "duration_h",
                                      *depth_columns(3), "next_event_in_days"]
    np.testing.assert_allclose(schedule["start_day"], [0.0, 3.0, 6.0])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["mass_balance_rel_error"] < 1e-6
    # nine whole days of potential transpiration, and no more uptake than that
    assert summary["potential_transpiration_mm"] == pytest.approx(
        scenario.forcing.tp_m_per_s[:9].sum() * 86400.0 * 1e3, rel=1e-9)
    assert 0 < summary["transpiration_mm"] <= summary["potential_transpiration_mm"] + 1e-9
    assert summary["water_in_season_mm"] == pytest.approx(summary["total_water_mm"], rel=1e-9)
    assert_water_balance_closes(summary)
    trajectory = pd.read_csv(tmp_path / "trajectory.csv")
    assert trajectory["time_day"].iloc[-1] == pytest.approx(9.0)
    assert trajectory["time_day"].is_monotonic_increasing
    assert trajectory.shape[1] == 4 + 3 * 8  # time, min/mean/max, one column per layer-2 node


def test_schedule_csv_round_trips_through_the_loader(scenario: Scenario,
                                                     fixed_season: SeasonResult,
                                                     tmp_path: Path) -> None:
    result = fixed_season
    write_season(tmp_path, scenario, result, plots=False)
    events = load_schedule(tmp_path / "schedule.csv", 3)
    assert len(events) == len(result.events) == 3
    for read, written in zip(events, result.events, strict=True):
        assert read.start_s == pytest.approx(written.start_s)
        np.testing.assert_allclose(read.rate_m_per_s, written.rate_m_per_s, rtol=1e-5)


def test_interrupted_season_resumes_to_an_identical_schedule(scenario: Scenario,
                                                             mad_season: SeasonResult,
                                                             tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    parts = tmp_path / "parts"
    whole.mkdir()
    parts.mkdir()
    write_season(whole, scenario, mad_season, plots=False)
    first = run_season(scenario, MadController(scenario), checkpoint_dir=parts, max_horizons=2,
                       progress=False)
    assert not first.complete
    stale = parts / f".{CHECKPOINT_NAME}.x1y2z3.tmp"  # as a write killed mid-way leaves it
    stale.write_bytes(b"half")
    rest = run_season(scenario, MadController(scenario), checkpoint_dir=parts, resume=True,
                      progress=False)
    assert not stale.exists()
    write_season(parts, scenario, rest, plots=False)
    assert rest.complete
    assert (whole / "schedule.csv").read_bytes() == (parts / "schedule.csv").read_bytes()
    assert (whole / "trajectory.csv").read_bytes() == (parts / "trajectory.csv").read_bytes()


@pytest.mark.parametrize("season", ["fixed_season", "mad_season"], ids=["fixed", "mad"])
def test_every_baselines_schedule_replays_through_simulate(
        scenario: Scenario, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        request: pytest.FixtureRequest, season: str) -> None:
    result = request.getfixturevalue(season)
    season_dir = tmp_path / "season"
    write_season(season_dir, scenario, result, plots=False)
    assert main(["simulate", str(scenario.config.source_path), "--out", str(tmp_path / "sim"),
                 "--schedule", str(season_dir / "schedule.csv"), "--no-plots"]) == 0
    assert capsys.readouterr().err == ""
    balance = json.loads((tmp_path / "sim" / "water_balance.json").read_text())
    ring_area = np.bincount(scenario.grid.ring[scenario.grid.surface_nodes],
                            scenario.grid.surface_area)
    applied_m3 = sum(float(np.dot(e.depth_m(), ring_area)) for e in result.events)
    assert balance["irrigation_m3"] == pytest.approx(applied_m3, rel=1e-5)


@pytest.mark.slow
def test_noisy_measurements_resume_identically(scenario: Scenario, tmp_path: Path) -> None:
    from dataclasses import replace

    from pyomo_irr.scenario import build_scenario

    config = scenario.config
    noisy = build_scenario(replace(config, closedloop=replace(config.closedloop,
                                                              measurement_noise_m=0.3)))
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    whole.mkdir()
    parts.mkdir()
    write_season(whole, noisy, run_season(noisy, MadController(noisy), progress=False),
                 plots=False)
    run_season(noisy, MadController(noisy), checkpoint_dir=parts, max_horizons=3, progress=False)
    write_season(parts, noisy, run_season(noisy, MadController(noisy), checkpoint_dir=parts,
                                          resume=True, progress=False), plots=False)
    for name in ("schedule.csv", "trajectory.csv", "horizons.csv"):
        assert (whole / name).read_bytes() == (parts / name).read_bytes(), name


class _StatefulMad(MadController):
    """MAD with a state of nested arrays and JSON data, as later controllers will have."""

    name = "mad"

    def __init__(self, scenario: Scenario, tag: float) -> None:
        super().__init__(scenario)
        self.saved = {"rng": np.random.default_rng(int(tag)).bit_generator.state,
                      "warm_start": {"rates_m_per_s": np.full(3, tag),
                                     "dry_down_s": np.array(tag * 3600.0)},
                      "ensemble": {"heads_m": np.arange(6.0).reshape(2, 3) * tag,
                                   "members": 2, "label": "weather members"}}
        self.restored: Mapping[str, Any] = {}

    def state(self) -> dict[str, Any]:
        return self.saved

    def restore(self, state: Mapping[str, Any]) -> None:
        self.restored = state


def test_checkpoint_keeps_nested_controller_arrays_and_data(scenario: Scenario,
                                                            tmp_path: Path) -> None:
    writer = _StatefulMad(scenario, tag=7.0)
    run_season(scenario, writer, checkpoint_dir=tmp_path, max_horizons=1, progress=False)
    reader = _StatefulMad(scenario, tag=1.0)
    state = load_checkpoint(tmp_path / CHECKPOINT_NAME, scenario, reader)
    assert state.horizon == 1 and state.t_s > 0
    restored = reader.restored
    assert restored["rng"] == writer.saved["rng"]
    np.testing.assert_array_equal(restored["warm_start"]["rates_m_per_s"], np.full(3, 7.0))
    assert restored["warm_start"]["dry_down_s"].shape == ()
    assert float(restored["warm_start"]["dry_down_s"]) == 7.0 * 3600.0
    np.testing.assert_array_equal(restored["ensemble"]["heads_m"],
                                  np.arange(6.0).reshape(2, 3) * 7.0)
    assert restored["ensemble"]["members"] == 2
    assert restored["ensemble"]["label"] == "weather members"


def test_written_files_are_readable_by_others_as_the_umask_allows(scenario: Scenario,
                                                                  tmp_path: Path) -> None:
    import os

    umask = os.umask(0o022)
    try:
        result = run_season(scenario, FixedCalendarController(scenario), progress=False,
                            checkpoint_dir=tmp_path, max_horizons=1)
        write_season(tmp_path, scenario, result, plots=False)
    finally:
        os.umask(umask)
    written = sorted(tmp_path.iterdir())
    assert {CHECKPOINT_NAME, "schedule.csv", "summary.json"} <= {p.name for p in written}
    for path in written:
        assert path.stat().st_mode & 0o777 == 0o644, path.name


def test_mad_trigger_irrigates_when_the_root_zone_is_depleted(mad_season: SeasonResult) -> None:
    assert mad_season.summary["n_events"] >= 1
    assert mad_season.summary["hours_below_lower_zone"] == 0.0


def test_resume_without_checkpoint_is_an_input_error(scenario: Scenario, tmp_path: Path) -> None:
    from pyomo_irr.errors import InputError

    with pytest.raises(InputError, match="checkpoint"):
        run_season(scenario, FixedCalendarController(scenario), checkpoint_dir=tmp_path,
                   resume=True, progress=False)


def test_cli_baseline_season_and_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             coarse_config: Callable[..., Path]) -> None:
    config = coarse_config(tmp_path, days=4)
    out = tmp_path / "out"
    assert main(["season", str(config), "--out", str(out), "--baseline", "fixed", "-q",
                 "--no-plots"]) == 0
    assert (out / "summary.json").is_file()
    assert "events" in capsys.readouterr().out


@pytest.mark.parametrize("text, needle", [
    ("[field]\nnr = 0\n", "nr"),
    ("[fild]\n", "fild"),
])
def test_cli_bad_config_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              text: str, needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["season", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]


def test_cli_missing_schedule_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           coarse_config: Callable[..., Path]) -> None:
    config = coarse_config(tmp_path, days=2)
    assert main(["simulate", str(config), "--out", str(tmp_path / "o"),
                 "--schedule", str(tmp_path / "none.csv")]) == 2
    assert "none.csv" in capsys.readouterr().err


@pytest.fixture(scope="module")
def mpc_scenario(tmp_path_factory: pytest.TempPathFactory, coarse_config: Callable[..., Path]
                 ) -> Scenario:
    return build_scenario(load_config(coarse_config(tmp_path_factory.mktemp("mpc"), days=6)))


@pytest.fixture(scope="module")
def reduced(mpc_scenario: Scenario) -> ReducedModel:
    from pyomo_irr.reduction import build_reduced_model

    return build_reduced_model(mpc_scenario)


@pytest.mark.slow
def test_optimiser_season_keeps_the_root_zone_in_the_actual_zone(
        mpc_scenario: Scenario, reduced: ReducedModel, tmp_path: Path) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController

    result = run_season(mpc_scenario, RecedingHorizonController(mpc_scenario, reduced),
                        progress=False)
    summary = result.summary
    assert result.complete and summary["solver_failures"] == 0
    assert summary["n_events"] >= 1
    assert summary["hours_below_lower_zone"] == 0.0
    assert summary["min_root_head_m"] > mpc_scenario.config.zone.actual_m[0]
    assert summary["mass_balance_rel_error"] < 1e-6
    assert len(result.duals) > 0 and set(result.duals.columns) >= {"constraint", "value"}
    horizons = result.horizons
    assert {"replanned", "max_lower_slack_m", "max_upper_slack_m"} <= set(horizons)
    assert (horizons["max_lower_slack_m"] <= mpc_scenario.scheduler_settings().zone_tol_m).all()
    write_season(tmp_path, mpc_scenario, result, plots=False)
    duals = pd.read_csv(tmp_path / "duals.csv")
    assert len(duals) == len(result.duals)
    replay = load_schedule(tmp_path / "schedule.csv", mpc_scenario.grid.nr,
                           season_days=mpc_scenario.config.weather.season_days,
                           u_max_m_per_s=mpc_scenario.config.pivot.u_max_m_per_s)
    assert len(replay) == summary["n_events"]


@pytest.mark.slow
def test_injected_solver_failure_is_survived_and_counted(mpc_scenario: Scenario,
                                                         reduced: ReducedModel) -> None:
    from dataclasses import replace

    from pyomo_irr.closedloop import RecedingHorizonController

    controller = RecedingHorizonController(mpc_scenario, reduced)
    solve = controller.scheduler.solve
    calls = []

    def fail_second(*args: Any, **kwargs: Any) -> HorizonPlan:
        plan = solve(*args, **kwargs)
        calls.append(plan)
        return replace(plan, success=False, status="injected") if len(calls) == 2 else plan

    controller.scheduler.solve = fail_second  # type: ignore[method-assign]
    result = run_season(mpc_scenario, controller, progress=False)
    assert result.complete
    assert result.summary["solver_failures"] == 1 and result.summary["fallbacks"] == 1
    assert result.horizons["fallback"].sum() == 1
    # The safe rule refilled the root zone (an irrigation at the failed decision).
    fallback = result.horizons[result.horizons["fallback"]].iloc[0]
    assert fallback["irrigated"]


def test_optimiser_state_round_trips_through_the_checkpoint(
        mpc_scenario: Scenario, reduced: ReducedModel, tmp_path: Path) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController, _LoopState, save_checkpoint

    controller = RecedingHorizonController(mpc_scenario, reduced)
    warm = {"rates_m_per_s": np.linspace(1e-7, 3e-7, mpc_scenario.grid.nr),
            "dry_down_s": np.array(2.5 * 86400.0)}
    controller.scheduler.restore_warm_start(warm)
    controller.rng.standard_normal(5)  # the forecast-noise generator has moved on
    state = _LoopState(3600.0, mpc_scenario.h0_m.copy(), np.zeros(mpc_scenario.grid.n_surface))
    save_checkpoint(tmp_path / CHECKPOINT_NAME, mpc_scenario, controller, state)
    expected_rng = controller.rng.bit_generator.state
    controller.scheduler.restore_warm_start({})
    controller.rng = np.random.default_rng(99)
    load_checkpoint(tmp_path / CHECKPOINT_NAME, mpc_scenario, controller)
    assert controller.rng.bit_generator.state == expected_rng
    restored = controller.scheduler.warm_start_state()
    assert set(restored) == set(warm)
    for key, value in warm.items():
        np.testing.assert_array_equal(restored[key], value)


@pytest.mark.slow
def test_interrupted_optimiser_season_resumes_identically(
        mpc_scenario: Scenario, reduced: ReducedModel, tmp_path: Path) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController

    whole, parts = tmp_path / "whole", tmp_path / "parts"
    whole.mkdir()
    parts.mkdir()
    full = run_season(mpc_scenario, RecedingHorizonController(mpc_scenario, reduced),
                      checkpoint_dir=whole, progress=False)
    write_season(whole, mpc_scenario, full, plots=False)
    run_season(mpc_scenario, RecedingHorizonController(mpc_scenario, reduced),
               checkpoint_dir=parts, max_horizons=2, progress=False)
    rest = run_season(mpc_scenario, RecedingHorizonController(mpc_scenario, reduced),
                      checkpoint_dir=parts, resume=True, progress=False)
    write_season(parts, mpc_scenario, rest, plots=False)
    assert (whole / "schedule.csv").read_bytes() == (parts / "schedule.csv").read_bytes()


@pytest.mark.slow
def test_cli_reduce_writes_the_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    coarse_config: Callable[..., Path]) -> None:
    config = coarse_config(tmp_path, days=2, extra_toml="[reduction]\nsnapshot_days = 1.0\n")
    out = tmp_path / "red"
    assert main(["reduce", str(config), "--out", str(out)]) == 0
    sweep = pd.read_csv(out / "mse_sweep.csv")
    assert {"threshold", "order"} <= set(sweep.columns)
    assert sweep["order"].is_monotonic_decreasing
    assert json.loads((out / "reduction.json").read_text())["order"] >= 1


def test_plan_check_brings_the_next_decision_forward_before_stress(
        mpc_scenario: Scenario, reduced: ReducedModel) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController

    controller = RecedingHorizonController(mpc_scenario, reduced)
    decision = controller.decide(0.0, mpc_scenario.h0_m)  # writes the horizon's weather
    plan = decision.plan
    assert plan.success
    assert decision.irrigation_s + decision.wait_s <= controller.forecast_s  # within the forecast
    no_water = np.zeros(mpc_scenario.grid.nr)
    wet = np.full(reduced.r, -1.2)
    day = 86400.0
    forcing, offset_s = controller.horizon_forcing(0.0)
    weather = ([forcing], offset_s)
    # From wet soil a one-day dry-down stays in the zone: the wait stands.
    assert controller.checked_wait_s(wet, no_water, plan, day, weather) == day
    # Just above the actual zone, a ten-day dry-down without water would reach stress: the
    # next decision comes when the root zone leaves the conservative zone, here at once, so
    # after the shortest wait.
    dry = np.full(reduced.r, -3.0)
    assert (controller.checked_wait_s(dry, no_water, plan, 10 * day, weather)
            == controller.fallback_wait_s)
    # In between, the wait ends at the predicted crossing of the conservative lower limit.
    mid = np.full(reduced.r, -1.6)
    wait = controller.checked_wait_s(mid, no_water, plan, 10 * day, weather)
    assert controller.fallback_wait_s < wait < 10 * day
    times = np.linspace(0.0, plan.irrigation_s + wait, 50)
    heads = simulate_reduced_forcing(reduced, mid, no_water, plan.irrigation_s, forcing,
                                     offset_s, times)
    lowest = heads[:, controller.outputs].min(axis=1)
    assert lowest[-1] == pytest.approx(mpc_scenario.config.zone.conservative_m[0], abs=0.05)


def test_a_decision_inside_a_day_asks_for_the_forecast_from_its_own_time(
        mpc_scenario: Scenario, reduced: ReducedModel, monkeypatch: pytest.MonkeyPatch) -> None:
    """The forecast days are counted from the decision, not from its day's start
    (``horizon_weather``'s ``start_offset_s``), so the next decision, ``forecast_days``
    later, is still inside them."""
    import pyomo_irr.closedloop as closedloop

    controller = closedloop.RecedingHorizonController(mpc_scenario, reduced)
    asked: list[tuple[pd.Timestamp, float]] = []
    horizon_weather = closedloop.horizon_weather

    def recording(weather: pd.DataFrame, start: pd.Timestamp, *args: Any,
                  **kwargs: Any) -> pd.DataFrame:
        asked.append((start, kwargs["start_offset_s"]))
        return horizon_weather(weather, start, *args, **kwargs)

    monkeypatch.setattr(closedloop, "horizon_weather", recording)
    day = 86400.0
    _, offset_s = controller.horizon_forcing(2.75 * day)
    assert offset_s == pytest.approx(0.75 * day)
    assert asked == [(mpc_scenario.season_start + pd.Timedelta(days=2), offset_s)]


def test_a_plan_the_check_rejects_is_replanned_with_T_bounded(
        mpc_scenario: Scenario, reduced: ReducedModel, monkeypatch: pytest.MonkeyPatch) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController

    controller = RecedingHorizonController(mpc_scenario, reduced)
    scheduler = controller.scheduler
    bounds: list[float | None] = []
    solve = scheduler.solve

    def recorded_solve(*args: Any, **kwargs: Any) -> Any:
        bounds.append(kwargs.get("max_dry_down_s"))
        plans.append(solve(*args, **kwargs))
        return plans[-1]

    plans: list[Any] = []
    crossing_s = 0.5 * 86400.0
    monkeypatch.setattr(scheduler, "solve", recorded_solve)
    # The check predicts stress half a day after the first plan's irrigation, not after the
    # re-plan's.
    check = controller._check

    def injected_check(*args: Any) -> tuple[float | None, np.ndarray, np.ndarray]:
        _, times, outputs = check(*args)
        return (crossing_s if len(plans) == 1 else None), times, outputs

    monkeypatch.setattr(controller, "_check", injected_check)
    decision = controller.decide(0.0, mpc_scenario.h0_m)
    assert bounds == [None, crossing_s]
    assert all(plan.success for plan in plans)
    assert decision.replanned and decision.plan_corrected
    assert decision.plan.dry_down_s <= crossing_s * (1 + 1e-6)
    assert decision.plan.dry_down_s == plans[1].dry_down_s
    assert decision.plan.iterations == plans[0].iterations + plans[1].iterations
    assert scheduler.last_plan is plans[1]  # the next horizon starts from the applied plan


def test_the_optimiser_learns_its_margins_from_the_field(
        mpc_scenario: Scenario, reduced: ReducedModel) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController
    from pyomo_irr.margins import SAFETY_M

    controller = RecedingHorizonController(mpc_scenario, reduced)
    assert controller.margins is not None  # on by default
    decisions: list[Decision] = []
    result = run_season(mpc_scenario, controller, max_horizons=2, progress=False,
                        on_decision=lambda _, decision: decisions.append(decision))
    first, second = decisions
    # At the first decision nothing is learned yet and a uniform start has no spread.
    np.testing.assert_allclose(first.zone_margin_m, SAFETY_M, atol=1e-9)
    np.testing.assert_allclose(first.start_margin_m, SAFETY_M, atol=1e-9)
    # The first event's record: the driest root node of some cluster fell after it started.
    fall = controller.margins.fall_theta
    assert fall.max() > 0
    assert np.all(second.start_margin_m >= second.zone_margin_m - 1e-12)
    assert np.all(second.start_margin_m[fall > 1e-6] > second.zone_margin_m[fall > 1e-6])
    # The plan holds each output above the stress threshold by its margin everywhere, and by
    # the larger one where its second irrigation starts.
    plan = second.plan
    lower = mpc_scenario.config.zone.actual_m[0]
    end2 = np.flatnonzero(plan.segment == 2)[-1]
    assert np.all(plan.outputs_m[1:] >= lower + second.zone_margin_m - 1e-4)
    floor = (lower + second.start_margin_m
             + second.start_drift_m_per_day * plan.dry_down_s / 86400.0)
    assert np.all(plan.outputs_m[end2] >= floor - 1e-4)
    for column, name in (("max_zone_margin_m", "zone_margin_m"),
                         ("max_start_margin_m", "start_margin_m"),
                         ("max_start_drift_m_per_day", "start_drift_m_per_day")):
        np.testing.assert_allclose(result.horizons[column],
                                   [getattr(d, name).max() for d in decisions])
    # Each row names the start its plan came from: none to shift at first, then the first plan.
    assert list(result.horizons["attempt"]) == [d.plan.attempt for d in decisions]
    assert result.horizons["attempt"].iloc[0] == "cold start"


def test_the_safe_rule_refills_the_root_zone(mpc_scenario: Scenario,
                                             reduced: ReducedModel) -> None:
    from pyomo_irr.closedloop import RecedingHorizonController

    controller = RecedingHorizonController(mpc_scenario, reduced)
    n = mpc_scenario.model.n
    mad = MadController(mpc_scenario)
    # Whatever the depletion, the MAD rule's refill to the conservative zone's upper head.
    for head_m in (-1.5, -3.0):
        rates = controller._safe_rates(np.full(n, head_m))
        assert rates is not None
        np.testing.assert_allclose(rates, mad.refill_rates(np.full(n, head_m)))
    drier, wetter = controller._safe_rates(np.full(n, -3.0)), controller._safe_rates(
        np.full(n, -1.5))
    assert drier is not None and wetter is not None
    assert np.all(drier >= wetter) and wetter.min() > 0  # the drier the field, the more water
    # At the upper head there is nothing to refill: no irrigation.
    upper = mpc_scenario.config.zone.conservative_m[1]
    assert controller._safe_rates(np.full(n, upper)) is None


class _InterruptingCalendar(FixedCalendarController):
    """The calendar, but every wait is cut six hours after its irrigation ends."""

    def interrupt_s(self, t_s: float, decision: Decision, times_s: np.ndarray,
                    measured_m: np.ndarray) -> float | None:
        cut = t_s + decision.irrigation_s + 6 * 3600.0
        return cut if cut < times_s[-1] else None


def test_the_loop_decides_again_where_the_controller_cuts_the_wait(scenario: Scenario
                                                                   ) -> None:
    result = run_season(scenario, _InterruptingCalendar(scenario), progress=False)
    starts_h = [event.start_s / 3600.0 for event in result.events]
    # Irrigate 24 h, decide again 6 h later (not after the calendar's 3-day interval).
    assert starts_h[:3] == pytest.approx([0.0, 30.0, 60.0])
    assert result.horizons["interrupted"].iloc[:3].all()
    assert result.summary["mass_balance_rel_error"] < 1e-6
    assert result.complete


def test_the_optimiser_decides_again_when_the_field_falls_behind_its_plan(
        mpc_scenario: Scenario, reduced: ReducedModel) -> None:
    from dataclasses import replace

    from pyomo_irr.closedloop import RecedingHorizonController

    controller = RecedingHorizonController(mpc_scenario, reduced)
    decision = controller.decide(0.0, mpc_scenario.h0_m)
    assert decision.predicted_outputs_m is not None
    elapsed_s = decision.irrigation_s + decision.wait_s
    times = np.arange(0.0, elapsed_s + 1.0, 3600.0)
    wet = np.zeros((times.size, mpc_scenario.model.n))  # saturated: never behind
    dry_from_s = decision.irrigation_s + 0.5 * decision.wait_s  # the dry-down's middle
    behind = wet.copy()
    behind[times >= dry_from_s, controller.output_nodes[0][0]] = -20.0
    assert controller.interrupt_s(0.0, decision, times, wet) is None  # off by default
    controller.decide_when_behind = True
    assert controller.interrupt_s(0.0, decision, times, wet) is None
    # A field that keeps to the plan (every node at its cluster's prediction) never calls.
    on_plan = wet.copy()
    for q, nodes in enumerate(controller.output_nodes):
        on_plan[:, nodes] = np.interp(times, decision.predicted_times_s,
                                      decision.predicted_outputs_m[:, q])[:, None]
    assert controller.interrupt_s(0.0, decision, times, on_plan) is None
    # The first output of the dry-down where one node is far short of the prediction.
    assert controller.interrupt_s(0.0, decision, times, behind) == times[times >= dry_from_s][0]
    # Not while the pivot irrigates, and not at the record's end (a decision is due there).
    during = wet.copy()
    during[times <= decision.irrigation_s, controller.output_nodes[0][0]] = -20.0
    during[-1, controller.output_nodes[0][0]] = -20.0
    assert controller.interrupt_s(0.0, decision, times, during) is None
    # Only a node below the conservative zone counts.
    conservative = controller.lower_conservative
    controller.lower_conservative = -25.0
    assert controller.interrupt_s(0.0, decision, times, behind) is None
    controller.lower_conservative = conservative
    # A failed solve's decision has no prediction to fall behind.
    assert controller.interrupt_s(0.0, replace(decision, predicted_outputs_m=None), times,
                                  behind) is None


def test_water_in_season_leaves_out_what_falls_after_the_end(
        tmp_path: Path, coarse_config: Callable[..., Path]) -> None:
    # Two-day events every three days in a 7-day season: the third (day 6) is cut in half by
    # the season's end, so the field receives 2.5 of the three events' depth, and the
    # balance closes on that.
    config = coarse_config(tmp_path, days=7, extra_toml="[horizon]\nirrigation_revolutions = 6\n")
    scenario = build_scenario(load_config(config))
    result = run_season(scenario, FixedCalendarController(scenario), progress=False)
    summary = result.summary
    assert summary["n_events"] == 3
    grid = scenario.grid
    ring_area = np.bincount(grid.ring[grid.surface_nodes], grid.surface_area, minlength=grid.nr)
    scheduled_mm = sum(float(np.dot(e.depth_m(), ring_area)) for e in result.events) \
        / grid.surface_area.sum() * 1e3
    assert summary["total_water_mm"] == pytest.approx(scheduled_mm, rel=1e-9)
    assert summary["water_in_season_mm"] == pytest.approx(scheduled_mm * 2.5 / 3, rel=1e-6)
    assert_water_balance_closes(summary)
