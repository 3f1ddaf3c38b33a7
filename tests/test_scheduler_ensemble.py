"""Tests of the weather-ensemble horizon model (``[weather] ensemble_members``, DESIGN §7).

One shared segment 1 (rates ``v1``), then per member its own segments 2 and 3, ``T`` and
segment-3 rates; a 12-cluster reduced model as in ``test_scheduler.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyomo.environ as pyo
import pytest
from pyomo.core.expr.visitor import identify_variables

from pyomo_irr.closedloop import (
    RecedingHorizonController,
    check_member_years,
    member_forecast_biases,
    run_season,
)
from pyomo_irr.config import load_config
from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S
from pyomo_irr.errors import InputError
from pyomo_irr.forcing import Forcing
from pyomo_irr.outputs import write_season
from pyomo_irr.scenario import build_scenario
from pyomo_irr.scheduler import HorizonPlan, HorizonScheduler, SchedulerSettings
from pyomo_irr.weather import horizon_weather, load_weather, past_year_weather

CHAMPION = Path(__file__).resolve().parents[1] / "data" / "weather" / "champion_climate.csv"
TP_MM_PER_DAY, EV_MM_PER_DAY = 3.2, 0.6
#: The deterministic forcing of test_scheduler.py.
FORCING = Forcing.constant(30, tp_m_per_s=TP_MM_PER_DAY * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=EV_MM_PER_DAY * MM_PER_DAY_TO_M_PER_S)


def drier_after(day: int, factor: float) -> Forcing:
    """:data:`FORCING` with the transpiration multiplied by ``factor`` from ``day`` on."""
    tp = np.full(30, TP_MM_PER_DAY * MM_PER_DAY_TO_M_PER_S)
    tp[day:] *= factor
    return Forcing(np.zeros(30), tp, np.full(30, EV_MM_PER_DAY * MM_PER_DAY_TO_M_PER_S))


@pytest.fixture(scope="module")
def deterministic(make_scheduler: Callable[..., HorizonScheduler]) -> HorizonPlan:
    """The deterministic plan from −1.5 m under :data:`FORCING`."""
    scheduler = make_scheduler()
    return scheduler.solve(np.full(scheduler.reduced_model.r, -1.5), FORCING, 0.0)


@pytest.fixture(scope="module")
def pair(make_scheduler: Callable[..., HorizonScheduler]) -> HorizonScheduler:
    """A two-member ensemble scheduler."""
    return make_scheduler(ensemble_members=2)


def test_one_segment_1_and_its_rates_are_shared_by_every_member(pair: HorizonScheduler
                                                                  ) -> None:
    m = pair.model
    assert [k for k in m.seg] == [1, 2, 3] and [i for i in m.member] == [1]
    member = m.member[1]
    assert [k for k in member.seg] == [2, 3]
    assert member.component("v1") is None and isinstance(member.v3, pyo.Var)
    assert member.T_days is not m.T_days
    # The member's segment 2 starts where the shared segment 1 ends.
    last = m.seg[1].tau.last()
    for j in m.J:
        names = {v.name for v in identify_variables(member.continuity[2, j].body)}
        assert names == {member.seg[2].eta[0.0, j].name, m.seg[1].eta[last, j].name}
    # v1 drives the shared segment only; each member's v3 only its own segment 3.
    v3_users = {c.parent_block().name for c in m.component_data_objects(pyo.Constraint)
                if any(v is member.v3[0] for v in identify_variables(c.body))}
    assert v3_users == {"member[1].seg[3]"}


def test_members_with_other_weather_share_v1_but_not_t(pair: HorizonScheduler) -> None:
    pair.last_plan = None
    heads0 = np.full(pair.reduced_model.r, -1.5)
    plan = pair.solve(heads0, [FORCING, drier_after(2, 2.5)], 0.0)
    assert plan.success, plan.status
    wet_t, dry_t = plan.dry_down_s_members
    assert dry_t < wet_t - 3600.0  # the drier member plans to irrigate sooner
    assert plan.dry_down_s == dry_t and plan.member == 2  # the cautious member decides
    m = pair.model
    rates = np.array([pyo.value(m.v1[s]) for s in m.S]) * pair.settings.u_max_m_per_s
    np.testing.assert_allclose(plan.rates_m_per_s, np.clip(rates, 0.0, None))
    last = m.seg[1].tau.last()
    for member in (m, m.member[1]):
        ends = [pyo.value(m.seg[1].eta[last, j]) for j in m.J]
        starts = [pyo.value(member.seg[2].eta[0.0, j]) for j in m.J]
        np.testing.assert_allclose(starts, ends, atol=1e-8)


def test_an_ensemble_re_solve_starts_from_every_members_previous_solution(
        pair: HorizonScheduler) -> None:
    """The warm start writes each member's own previous ``T`` and trajectory (its heads moved
    to the measured state), and the re-solve from a nearby state converges on it in a
    fraction of a cold start's iterations."""
    pair.last_plan = None
    forcings = [FORCING, drier_after(2, 2.5)]
    first = pair.solve(np.full(pair.reduced_model.r, -1.5), forcings, 0.0, start_s=0.0)
    assert first.success, first.status
    elapsed_s = first.irrigation_s + first.dry_down_s
    heads = first.states_m[np.argmin(np.abs(first.times_s - elapsed_s))]
    warm = pair.solve(heads, forcings, 0.0, start_s=elapsed_s)
    attempt = warm.solver_timing["attempts"][0]
    assert attempt["attempt"] == "warm start" and attempt["multipliers"]
    assert warm.success and len(warm.solver_timing["attempts"]) == 1, warm.status
    pair.last_plan = None
    cold = pair.solve(heads, forcings, 0.0)
    assert cold.success, cold.status
    assert warm.iterations <= cold.iterations / 2, (warm.iterations, cold.iterations)
    np.testing.assert_allclose(warm.dry_down_s_members, cold.dry_down_s_members, atol=0.1 * 86400)


def test_one_member_with_the_deterministic_forecast_is_the_deterministic_plan(
        make_scheduler: Callable[..., HorizonScheduler], deterministic: HorizonPlan,
        pair: HorizonScheduler) -> None:
    one = make_scheduler(ensemble_members=1)
    assert one.model.component("member") is None
    heads0 = np.full(one.reduced_model.r, -1.5)
    plan = one.solve(heads0, FORCING, 0.0)
    np.testing.assert_allclose(plan.rates_m_per_s, deterministic.rates_m_per_s, rtol=0,
                               atol=1e-12)
    assert plan.dry_down_s == pytest.approx(deterministic.dry_down_s, abs=1e-6)
    assert plan.objective == pytest.approx(deterministic.objective, abs=1e-12)
    # Two members both given the deterministic forecast: the same optimum.
    pair.last_plan = None
    twin = pair.solve(heads0, [FORCING, FORCING], 0.0)
    u_max = pair.settings.u_max_m_per_s
    np.testing.assert_allclose(twin.rates_m_per_s, deterministic.rates_m_per_s,
                               atol=1e-4 * u_max)
    np.testing.assert_allclose(twin.dry_down_s_members, deterministic.dry_down_s, rtol=1e-4)
    assert twin.objective == pytest.approx(deterministic.objective, rel=1e-4)


def test_duals_name_their_member(pair: HorizonScheduler, deterministic: HorizonPlan) -> None:
    assert set(deterministic.duals["member"]) == {-1, 0}
    pair.last_plan = None
    plan = pair.solve(np.full(pair.reduced_model.r, -1.5), [FORCING, drier_after(2, 2.5)])
    duals = plan.duals
    assert set(duals["member"]) == {-1, 1, 2}
    assert set(duals.loc[duals["constraint"] == "initial", "member"]) == {-1}
    zone = duals[duals["constraint"] == "zone_lower"]
    shared = zone[zone["member"] == -1]
    assert shared["time_s"].max() <= pair.settings.irrigation_s + 1e-6
    # Each member's zone rows lie on its own time grid: up to D + T_k + D.
    for k, dry_down_s in zip((1, 2), plan.dry_down_s_members, strict=True):
        end = zone.loc[zone["member"] == k, "time_s"].max()
        assert end == pytest.approx(2 * pair.settings.irrigation_s + dry_down_s)
    assert len(zone[zone["member"] == 1]) == len(zone[zone["member"] == 2])


@pytest.mark.parametrize("value", ["-1", "1.5", "\"two\""])
def test_bad_ensemble_members_is_an_input_error(tmp_path: Path,
                                                coarse_config: Callable[..., Path],
                                                value: str) -> None:
    path = coarse_config(tmp_path)
    path.write_text(path.read_text().replace("[weather]\n",
                                             f"[weather]\nensemble_members = {value}\n"))
    with pytest.raises(InputError, match="ensemble_members"):
        load_config(path)
    with pytest.raises(InputError, match="ensemble_members"):
        SchedulerSettings(ensemble_members=-1)


def test_member_weather_is_the_record_of_the_same_days_k_years_before() -> None:
    weather = load_weather(CHAMPION)
    start, n_days, forecast_days = pd.Timestamp("2018-05-10"), 20, 7
    for k in (1, 3):
        member = horizon_weather(weather, start, n_days, forecast_days, member=k)
        columns = list(member.columns.drop("is_forecast"))
        realised = weather.loc[start:start + pd.Timedelta(days=forecast_days - 1), columns]
        np.testing.assert_array_equal(member[columns].iloc[:forecast_days].to_numpy(float),
                                      realised.to_numpy(float))
        first = pd.Timestamp(f"{2018 - k}-05-17")
        past = weather.loc[first:first + pd.Timedelta(days=n_days - forecast_days - 1), columns]
        np.testing.assert_array_equal(member[columns].iloc[forecast_days:].to_numpy(float),
                                      past.to_numpy(float))
        assert list(member.index) == list(pd.date_range(start, periods=n_days))
    # Members of one ensemble share the (noisy) forecast days when given one seed.
    one, two = (horizon_weather(weather, start, n_days, forecast_days, noise_rel=0.3,
                                seed=11, member=k) for k in (1, 2))
    pd.testing.assert_frame_equal(one.iloc[:forecast_days], two.iloc[:forecast_days])
    assert not one.iloc[forecast_days:].equals(two.iloc[forecast_days:])


def test_a_biased_member_sees_the_forecast_days_drier_or_wetter() -> None:
    weather = load_weather(CHAMPION)
    start, n_days, forecast_days = pd.Timestamp("2018-05-10"), 20, 7
    forecast = horizon_weather(weather, start, n_days, forecast_days, noise_rel=0.3, seed=11,
                               member=2)
    days, tail = slice(0, forecast_days), slice(forecast_days, None)
    assert forecast["rain_mm"].iloc[days].sum() > 0
    for bias in (0.25, -0.25):
        member = horizon_weather(weather, start, n_days, forecast_days, noise_rel=0.3,
                                 seed=11, member=2, forecast_bias_rel=bias)
        pd.testing.assert_frame_equal(member.iloc[tail], forecast.iloc[tail])
        for name in ("tmin_c", "tmax_c", "is_forecast"):
            pd.testing.assert_series_equal(member[name], forecast[name])
        np.testing.assert_allclose(member["eto_mm"].iloc[days],
                                   (1 + bias) * forecast["eto_mm"].iloc[days], rtol=1e-12)
        np.testing.assert_allclose(member["rain_mm"].iloc[days],
                                   (1 - bias) * forecast["rain_mm"].iloc[days], rtol=1e-12)
    unbiased = horizon_weather(weather, start, n_days, forecast_days, noise_rel=0.3, seed=11,
                               member=2, forecast_bias_rel=0.0)
    pd.testing.assert_frame_equal(unbiased, forecast)
    with pytest.raises(InputError, match="member_forecast_spread_rel"):
        horizon_weather(weather, start, n_days, forecast_days, forecast_bias_rel=1.5)


@pytest.mark.parametrize(("members", "biases"), [
    (0, [0.0]), (1, [0.0]), (2, [0.0, 0.3]), (3, [0.0, 0.3, -0.3]),
    (5, [0.0, 0.3, 0.1, -0.1, -0.3])])
def test_member_biases_run_from_the_driest_to_the_wettest(members: int,
                                                          biases: list[float]) -> None:
    np.testing.assert_allclose(member_forecast_biases(members, 0.3), biases, atol=1e-15)


def test_every_member_takes_one_forecast_and_its_own_bias() -> None:
    calls: list[tuple[int, int, float]] = []

    def horizon_forcing(t_s: float, member: int, seed: int,
                        forecast_bias_rel: float) -> tuple[str, float]:
        calls.append((member, seed, forecast_bias_rel))
        return f"member {member}", 0.25

    config = SimpleNamespace(weather=SimpleNamespace(member_forecast_spread_rel=0.2))
    controller = SimpleNamespace(rng=np.random.default_rng(3),
                                 settings=SchedulerSettings(ensemble_members=3),
                                 scenario=SimpleNamespace(config=config),
                                 horizon_forcing=horizon_forcing)
    forcings, offset_s = RecedingHorizonController.ensemble_forcing(
        controller, 0.0)  # type: ignore[arg-type]
    assert forcings == ["member 1", "member 2", "member 3"] and offset_s == 0.25
    assert [(member, bias) for member, _, bias in calls] == [(1, 0.0), (2, 0.2), (3, -0.2)]
    assert len({seed for _, seed, _ in calls}) == 1


@pytest.mark.parametrize("members", [0, 1])
def test_a_spread_without_members_to_spread_is_an_input_error(
        tmp_path: Path, coarse_config: Callable[..., Path], members: int) -> None:
    path = coarse_config(tmp_path, days=3)
    path.write_text(path.read_text().replace(
        "[weather]\n", f"[weather]\nensemble_members = {members}\n"
                       "member_forecast_spread_rel = 0.2\n"))
    with pytest.raises(InputError, match="member_forecast_spread_rel") as error:
        load_config(path)
    assert f"ensemble_members = {members}" in str(error.value)


def test_a_record_without_the_members_years_is_an_input_error() -> None:
    weather = load_weather(CHAMPION)  # 1982 … 2018
    dates = pd.date_range("2018-05-01", periods=10)
    assert len(past_year_weather(weather, dates, 36)) == 10
    with pytest.raises(InputError, match="ensemble_members") as error:
        past_year_weather(weather, dates, 37)
    assert "1981-05-01" in str(error.value)


@pytest.mark.slow
def test_short_closed_loop_with_two_members(tmp_path: Path,
                                            coarse_config: Callable[..., Path]) -> None:
    from pyomo_irr.reduction import build_reduced_model

    path = coarse_config(tmp_path, days=3)
    path.write_text(path.read_text().replace(
        "[weather]\n", "[weather]\nensemble_members = 2\nmember_forecast_spread_rel = 0.3\n"))
    scenario = build_scenario(load_config(path))
    check_member_years(scenario, 2, 19)
    controller = RecedingHorizonController(scenario, build_reduced_model(scenario))
    assert controller.settings.ensemble_members == 2
    result = run_season(scenario, controller, progress=False)
    assert result.complete and result.summary["solver_failures"] == 0
    assert result.summary["ensemble_members"] == 2
    assert result.summary["hours_below_lower_zone"] == 0.0
    assert {"dry_down_days_member_1", "dry_down_days_member_2"} <= set(result.horizons)
    write_season(tmp_path / "out", scenario, result, plots=False)
    duals = pd.read_csv(tmp_path / "out" / "duals.csv")
    assert set(duals["member"]) == {-1, 1, 2}
    # the second member is the driest: 1.3 times the first's ETo on the forecast days
    (first, second), _ = controller.ensemble_forcing(0.0)
    days = slice(0, scenario.config.weather.forecast_days)
    np.testing.assert_allclose(second.tp_m_per_s[days], 1.3 * first.tp_m_per_s[days],
                               rtol=1e-9)
