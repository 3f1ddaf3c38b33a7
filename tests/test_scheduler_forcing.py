"""The horizon model's weather: element averages of the smooth cumulative daily forcing."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyomo.environ as pyo
import pytest

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S
from pyomo_irr.forcing import Forcing
from pyomo_irr.scheduler import HorizonScheduler, SchedulerSettings, element_averages

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE_MM = 0.5


def champion_rain_mm_per_day(first: str = "2018-05-18", days: int = 20) -> np.ndarray:
    """Daily rain of the wettest 20 days of Champion's 2018 record (73.9 mm on the first)."""
    weather = pd.read_csv(ROOT / "data" / "weather" / "champion_climate.csv",
                          parse_dates=["date"])
    start = weather.index[weather["date"] == pd.Timestamp(first)][0]
    return weather["rain_mm"].to_numpy(float)[start:start + days]


def exact_cumulative_mm(values: np.ndarray, t_days: np.ndarray) -> np.ndarray:
    """Integral from 0 of the daily step function (the last day repeats)."""
    t = np.asarray(t_days, dtype=float)[:, None]
    days = np.arange(values.size)
    inside = np.clip(t - days, 0.0, 1.0)
    inside[:, -1] = np.maximum(t[:, 0] - days[-1], 0.0)
    return inside @ values


def test_element_averages_give_exact_totals_for_every_duration() -> None:
    rain = champion_rain_mm_per_day()
    width_days = SchedulerSettings().weather_width_s / 86400.0
    worst = 0.0
    for start in (0.0, 0.37):
        for dry_days in np.linspace(8.5, 11.5, 121):
            bounds = start + 1.0 + np.linspace(0.0, dry_days, 9)  # 8 elements after a day
            totals = element_averages(rain, bounds, width_days) * np.diff(bounds)
            exact = np.diff(exact_cumulative_mm(rain, bounds))
            worst = max(worst, float(np.max(np.abs(totals - exact))))
    assert worst < TOLERANCE_MM
    assert worst > 0.05  # boundaries on a day change see the ramp's error, ε/2 × the jump


def model_average(b: Any, name: str, e: int) -> float:
    """Element ``e``'s average ``name`` (mm/day) in the model at its current ``T``: the Param
    of segment 1, else the value the variable's defining equality holds it to."""
    average = getattr(b, f"{name}_avg")[e]
    if not hasattr(average, "fixed"):  # a Param, not a variable
        return float(pyo.value(average))
    definition = getattr(b, f"{name}_avg_definition")[e]

    def residual(value: float) -> float:
        average.set_value(value)
        return float(pyo.value(definition.body) - pyo.value(definition.upper))

    at_zero, at_one = residual(0.0), residual(1.0)
    return -at_zero / (at_one - at_zero)


@pytest.fixture(scope="module")
def rainy(make_scheduler: Callable[..., HorizonScheduler]) -> HorizonScheduler:
    return make_scheduler(grid=(2, 2, 3), elements=(2, 8, 2))


def test_model_weather_matches_the_daily_totals_at_T_9_10_11_days(
        rainy: HorizonScheduler) -> None:
    rain = champion_rain_mm_per_day()
    forcing = Forcing(rain * MM_PER_DAY_TO_M_PER_S, np.full(rain.size, 3e-8),
                      np.full(rain.size, 1e-8))
    m = rainy.model
    t0_s = 0.25 * 86400.0
    rainy._set_data(np.full(rainy.reduced_model.r, -1.5), forcing, t0_s)
    seen = []
    for dry_days in (9.0, 10.0, 11.0):
        m.T_days.set_value(dry_days)
        problem = rainy._problem
        numpy_twin = problem.element_forcing(dry_days * 86400.0)
        total_mm = 0.0
        for k in (1, 2, 3):
            b = m.seg[k]
            bounds_s, rates = numpy_twin[k]
            model_mm_per_day = np.array([model_average(b, "rain", e) for e in b.E])
            np.testing.assert_allclose(model_mm_per_day * MM_PER_DAY_TO_M_PER_S, rates[:, 2],
                                       rtol=1e-12, atol=1e-15)
            bounds_days = (t0_s + bounds_s) / 86400.0
            exact = np.diff(exact_cumulative_mm(rain, bounds_days))
            np.testing.assert_allclose(model_mm_per_day * np.diff(bounds_days), exact,
                                       atol=TOLERANCE_MM)
            total_mm += float(model_mm_per_day @ np.diff(bounds_days))
        seen.append(total_mm)
    # the horizon sees all the rain of its span: more with every day of T
    horizon_days = 0.25 + 2.0 + np.array([9.0, 10.0, 11.0])
    exact_total = exact_cumulative_mm(rain, horizon_days) - exact_cumulative_mm(
        rain, np.array([0.25]))
    np.testing.assert_allclose(seen, exact_total, atol=TOLERANCE_MM)
    assert seen[0] <= seen[1] <= seen[2]
