"""Weather loading, FAO-56 ETo through pyet, forecast and climatology."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pyomo_irr.errors import InputError
from pyomo_irr.io import atomic_write_csv, atomic_write_json, atomic_write_text
from pyomo_irr.weather import (
    BASE_COLUMNS,
    MM_PER_DAY_TO_M_PER_S,
    climatology,
    forecast,
    horizon_weather,
    load_weather,
    mm_per_day_to_m_per_s,
    wind_speed_at_2m,
)

CHAMPION = Path(__file__).resolve().parents[1] / "data" / "weather" / "champion_climate.csv"

# FAO-56 example 18 (Allen et al. 1998, ch. 4): Uccle (Brussels), 6 July, wind at 10 m.
UCCLE_LATITUDE_DEG = 50.0 + 48.0 / 60.0
UCCLE_ELEVATION_M = 100.0
UCCLE_ROW = {"tmin_c": 12.3, "tmax_c": 21.5, "rain_mm": 0.0, "rhmin": 63, "rhmax": 84,
             "wind_ms": 2.78, "sunshine_h": 9.25}
# FAO-56 example 17: Bangkok, April (monthly means; 15 April, J = 105), ea measured.
BANGKOK_LATITUDE_DEG = 13.0 + 44.0 / 60.0
BANGKOK_ELEVATION_M = 2.0
BANGKOK_ROW = {"tmin_c": 25.6, "tmax_c": 34.8, "rain_mm": 0.0, "ea_kpa": 2.85, "wind_ms": 2.0,
               "sunshine_h": 8.5}
# Example 17's monthly soil heat flux, eq. 43: G = 0.14 (T_April − T_March) = 0.14 (30.2 − 29.2).
BANGKOK_G_MJ = 0.14


def write_csv(path: Path, rows: list[dict], dates: list[str]) -> Path:
    pd.DataFrame(rows).assign(date=dates).set_index("date").to_csv(path)
    return path


def test_fao56_example18_uccle_through_loader(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "uccle.csv", [UCCLE_ROW], ["2001-07-06"])
    weather = load_weather(path, latitude_deg=UCCLE_LATITUDE_DEG, elevation_m=UCCLE_ELEVATION_M,
                           wind_height_m=10.0)
    assert weather.attrs["eto_method"] == "pyet.pm_fao56"
    assert weather["eto_mm"].iloc[0] == pytest.approx(3.9, abs=0.05)  # book: 3.9 mm/day


def test_wind_conversion_fao56_eq47() -> None:
    assert wind_speed_at_2m(2.78, 10.0) == pytest.approx(2.078, abs=0.002)  # example 18


def test_fao56_example18_with_measured_radiation_matches_sunshine(tmp_path: Path) -> None:
    # Example 18 computes Rs = 22.07 MJ m-2 day-1 from n = 9.25 h; giving it directly must agree.
    row = {k: v for k, v in UCCLE_ROW.items() if k != "sunshine_h"} | {"rs_mj": 22.07}
    path = write_csv(tmp_path / "uccle_rs.csv", [row], ["2001-07-06"])
    weather = load_weather(path, latitude_deg=UCCLE_LATITUDE_DEG, elevation_m=UCCLE_ELEVATION_M,
                           wind_height_m=10.0)
    assert weather["eto_mm"].iloc[0] == pytest.approx(3.9, abs=0.05)


def test_fao56_example17_bangkok_monthly_with_soil_heat_flux(tmp_path: Path) -> None:
    row = BANGKOK_ROW | {"soil_heat_flux_mj": BANGKOK_G_MJ}
    path = write_csv(tmp_path / "bangkok.csv", [row], ["2001-04-15"])
    weather = load_weather(path, latitude_deg=BANGKOK_LATITUDE_DEG,
                           elevation_m=BANGKOK_ELEVATION_M)
    assert weather["eto_mm"].iloc[0] == pytest.approx(5.72, abs=0.02)  # book: 5.72 mm/day


def test_fao56_example17_without_soil_heat_flux_uses_daily_g_zero(tmp_path: Path) -> None:
    # Without a soil_heat_flux_mj column G = 0 (daily form, eq. 42); the monthly G = 0.14 then
    # is missing from Rn − G, which raises ETo by 0.408 Δ G / (Δ + γ(1 + 0.34 u2)) ≈ 0.04 mm/day.
    path = write_csv(tmp_path / "bangkok.csv", [BANGKOK_ROW], ["2001-04-15"])
    weather = load_weather(path, latitude_deg=BANGKOK_LATITUDE_DEG,
                           elevation_m=BANGKOK_ELEVATION_M)
    assert 5.72 < weather["eto_mm"].iloc[0] < 5.72 + 0.06


@pytest.mark.parametrize(
    "humidity",
    [{"tdew_c": 14.8}, {"rh_mean": 73.5}, {"rhmin": 63, "rhmax": 84}],
    ids=["tdew", "rh_mean", "rhmin_rhmax"],
)
def test_every_humidity_input_gives_plausible_eto(tmp_path: Path, humidity: dict) -> None:
    row = {"tmin_c": 12.3, "tmax_c": 21.5, "rain_mm": 1.0, "wind_ms": 2.078,
           "sunshine_h": 9.25} | humidity
    path = write_csv(tmp_path / "w.csv", [row, row], ["2001-07-06", "2001-07-07"])
    weather = load_weather(path, latitude_deg=UCCLE_LATITUDE_DEG, elevation_m=UCCLE_ELEVATION_M)
    assert weather["eto_mm"].between(3.3, 4.5).all()
    assert set(humidity) <= set(weather.columns)


def test_eto_column_is_used_as_given(tmp_path: Path) -> None:
    rows = [{"tmin_c": 5.0, "tmax_c": 15.0, "rain_mm": 0.0, "eto_mm": 2.5, "wind_ms": 3.0}] * 3
    path = write_csv(tmp_path / "w.csv", rows, ["2020-02-28", "2020-02-29", "2020-03-01"])
    weather = load_weather(path)
    assert list(weather.columns) == [*BASE_COLUMNS, "wind_ms"]
    assert weather.index.name == "date" and weather.index.freq == "D"
    assert (weather["eto_mm"] == 2.5).all()
    assert weather.attrs == {"source": str(path), "eto_method": "file"}


def test_shipped_champion_file_loads_complete() -> None:
    weather = load_weather(CHAMPION)
    assert len(weather) == 13514
    assert weather.index[0] == pd.Timestamp("1982-01-01")
    assert weather.index[-1] == pd.Timestamp("2018-12-31")
    assert weather.index.freq == "D"
    assert not weather.isna().any().any()
    assert (weather["tmin_c"] <= weather["tmax_c"]).all()


def test_round_trip_through_atomic_writer(tmp_path: Path) -> None:
    weather = load_weather(CHAMPION).loc["2018"]
    path = atomic_write_csv(tmp_path / "copy.csv", weather, index=True, date_format="%Y-%m-%d")
    again = load_weather(path)
    pd.testing.assert_frame_equal(again, weather, check_freq=False)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_atomic_json_and_text(tmp_path: Path) -> None:
    path = atomic_write_json(tmp_path / "s.json", {"n": np.int64(3), "x": np.arange(2.0)})
    assert json.loads(path.read_text()) == {"n": 3, "x": [0.0, 1.0]}
    atomic_write_text(path, "replaced")
    assert path.read_text() == "replaced"
    with pytest.raises(ValueError):
        atomic_write_json(path, {"bad": float("nan")})
    assert path.read_text() == "replaced"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]


@pytest.fixture(scope="module")
def champion() -> pd.DataFrame:
    return load_weather(CHAMPION)


def test_forecast_without_noise_is_the_realised_weather(champion: pd.DataFrame) -> None:
    days = forecast(champion, "2018-05-01", days=7)
    assert len(days) == 7 and days.index[0] == pd.Timestamp("2018-05-01")
    pd.testing.assert_frame_equal(days, champion.loc["2018-05-01":"2018-05-07", list(BASE_COLUMNS)])


def test_forecast_noise_is_reproducible_and_has_stated_spread(champion: pd.DataFrame) -> None:
    first = forecast(champion, "1990-01-01", days=3000, noise_rel=0.2, seed=42)
    again = forecast(champion, "1990-01-01", days=3000, noise_rel=0.2, seed=42)
    other = forecast(champion, "1990-01-01", days=3000, noise_rel=0.2, seed=43)
    pd.testing.assert_frame_equal(first, again)
    assert not first["eto_mm"].equals(other["eto_mm"])
    truth = champion.loc[first.index]
    ratio = first["eto_mm"] / truth["eto_mm"]
    assert ratio.std() == pytest.approx(0.2, rel=0.1)
    assert (first[["eto_mm", "rain_mm"]] >= 0).all().all()
    pd.testing.assert_series_equal(first["tmax_c"], truth["tmax_c"])


def test_forecast_outside_data_raises(champion: pd.DataFrame) -> None:
    with pytest.raises(InputError, match="outside the weather data"):
        forecast(champion, "2018-12-28", days=7)


def test_climatology_uses_only_years_before_and_leap_days(champion: pd.DataFrame) -> None:
    clim = climatology(champion, before="2018-05-01")
    assert len(clim) == 366 and clim.index[59] == "02-29"
    may1 = champion[(champion.index.month == 5) & (champion.index.day == 1)]
    assert clim.loc["05-01", "eto_mm"] == pytest.approx(may1.loc[:"2017", "eto_mm"].mean())
    assert clim.loc["05-01", "n_years"] == 36  # 1982…2017
    assert clim.loc["02-29", "n_years"] == 9  # 1984, 1988, …, 2016


def test_climatology_without_leap_year_interpolates_feb29() -> None:
    dates = pd.date_range("2001-01-01", "2001-12-31", name="date", freq="D")
    values = np.arange(len(dates), dtype=float)
    weather = pd.DataFrame({name: values for name in BASE_COLUMNS}, index=dates)
    clim = climatology(weather, before="2002-01-01")
    assert clim.loc["02-29", "eto_mm"] == pytest.approx((58.0 + 59.0) / 2.0)
    assert clim.loc["02-29", "n_years"] == 0


def test_climatology_needs_a_full_year(champion: pd.DataFrame) -> None:
    with pytest.raises(InputError, match="full year"):
        climatology(champion, before="1982-06-01")


def test_horizon_weather_is_forecast_then_climatology(champion: pd.DataFrame) -> None:
    clim = climatology(champion, before="2018-05-01")
    horizon = horizon_weather(champion, "2018-07-01", 20, forecast_days=7, climate=clim)
    assert len(horizon) == 20 and horizon.index.freq == "D"
    assert horizon["is_forecast"].sum() == 7 and horizon["is_forecast"].iloc[:7].all()
    pd.testing.assert_frame_equal(
        horizon.iloc[:7][list(BASE_COLUMNS)], forecast(champion, "2018-07-01", 7),
        check_freq=False,
    )
    assert horizon.loc["2018-07-20", "eto_mm"] == pytest.approx(clim.loc["07-20", "eto_mm"])


def test_a_decision_inside_a_day_gets_the_forecast_of_the_days_after_it(
        champion: pd.DataFrame) -> None:
    """Seven days of forecast from 21:36 on 1 July reach into 8 July: eight days of the
    record, and the climatology from 9 July."""
    clim = climatology(champion, before="2018-05-01")
    horizon = horizon_weather(champion, "2018-07-01", 20, forecast_days=7, climate=clim,
                              start_offset_s=0.9 * 86400.0)
    assert horizon["is_forecast"].sum() == 8 and horizon["is_forecast"].iloc[:8].all()
    pd.testing.assert_frame_equal(horizon.iloc[:8][list(BASE_COLUMNS)],
                                  forecast(champion, "2018-07-01", 8), check_freq=False)
    assert champion.loc["2018-07-08", "eto_mm"] != pytest.approx(clim.loc["07-08", "eto_mm"])
    with pytest.raises(InputError, match="start_offset_s"):
        horizon_weather(champion, "2018-07-01", 20, start_offset_s=86400.0)


def test_horizon_shorter_than_forecast_is_all_forecast(champion: pd.DataFrame) -> None:
    horizon = horizon_weather(champion, "2018-07-01", 3, forecast_days=7)
    assert len(horizon) == 3 and horizon["is_forecast"].all()


def test_unit_constant() -> None:
    assert MM_PER_DAY_TO_M_PER_S == pytest.approx(1.0 / 86.4e6)
    assert mm_per_day_to_m_per_s(86.4) == pytest.approx(1e-6)


def test_swapped_dates_are_out_of_order_not_a_gap(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_text("date,tmin_c,tmax_c,rain_mm,eto_mm\n2018-05-01,5,20,0,3\n"
                    "2018-05-03,5,20,0,3\n2018-05-02,5,20,0,3\n2018-05-04,5,20,0,3\n")
    with pytest.raises(InputError) as info:
        load_weather(path)
    assert (info.value.row, info.value.column) == (3, "date")
    assert "2018-05-02 is earlier than 2018-05-03 on row 2; dates must increase" in str(info.value)
    assert "gap" not in str(info.value)


def test_atomic_writer_gives_new_files_the_umask_mode_and_keeps_an_existing_mode(
        tmp_path: Path) -> None:
    umask = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.txt", "one")
        assert path.stat().st_mode & 0o777 == 0o644
        path.chmod(0o600)
        atomic_write_text(path, "two")
        assert path.stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(umask)


def test_atomic_writer_error_names_the_destination(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError) as info:
        atomic_write_text(tmp_path / "missing_dir" / "a.txt", "x")
    assert info.value.filename == str(tmp_path / "missing_dir" / "a.txt")
