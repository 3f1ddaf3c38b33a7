"""Every bad input raises InputError naming the file and the row/column or key."""

from __future__ import annotations

from pathlib import Path

import pytest

from pyomo_irr.config import load_config
from pyomo_irr.errors import InputError
from pyomo_irr.kriging import load_soil_samples
from pyomo_irr.weather import load_weather

WEATHER_HEADER = "date,tmin_c,tmax_c,rain_mm,eto_mm"
WEATHER_ROWS = ["2018-05-01,5.0,20.0,0.0,3.0", "2018-05-02,6.0,21.0,1.5,3.2",
                "2018-05-03,7.0,22.0,0.0,3.4"]
SOIL_HEADER = "x_m,y_m,depth_m,soil,Ks,theta_s,theta_r,alpha,n"
SOIL_ROWS = ["0,0,0.15,loam,2.889e-6,0.43,0.078,3.6,1.56",
             "20,0,0.15,clay_loam,7.2223e-7,0.41,0.095,1.9,1.31",
             "0,20,0.15,sandy_clay_loam,3.6388e-6,0.39,0.10,5.9,1.48"]
CONFIG = """
[field]
radius_m = 50.0
[soil]
uniform = "loam"
[crop]
name = "grass"
[weather]
file = "weather.csv"
season_start = "2018-05-01"
"""


def write(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def weather_with(tmp_path: Path, row: int, new: str, header: str = WEATHER_HEADER) -> Path:
    """A weather file with data row ``row`` (1-based) replaced by ``new``."""
    rows = list(WEATHER_ROWS)
    rows[row - 1] = new
    return write(tmp_path / "weather.csv", header, rows)


def soil_with(tmp_path: Path, row: int, new: str) -> Path:
    rows = list(SOIL_ROWS)
    rows[row - 1] = new
    return write(tmp_path / "soil.csv", SOIL_HEADER, rows)


def config_with(tmp_path: Path, old: str = "", new: str = "") -> Path:
    write(tmp_path / "weather.csv", WEATHER_HEADER, WEATHER_ROWS)
    path = tmp_path / "scenario.toml"
    path.write_text(CONFIG.replace(old, new, 1) if old else CONFIG)
    return path


def expect(load, path: Path, *, row: int | None = None, column: str | None = None,
           text: str = "") -> InputError:
    """Assert ``load(path)`` raises InputError naming ``path``, ``row``, ``column`` and ``text``."""
    with pytest.raises(InputError) as info:
        load(path)
    message = str(info.value)
    assert str(path) in message
    if row is not None:
        assert f"row {row}" in message and info.value.row == row
    if column is not None:
        assert f"'{column}'" in message and info.value.column == column
    assert text in message
    return info.value


# --- weather CSV -------------------------------------------------------------------------------


def test_weather_missing_column(tmp_path: Path) -> None:
    path = write(tmp_path / "w.csv", "date,tmin_c,tmax_c,eto_mm",
                 ["2018-05-01,5.0,20.0,3.0"])
    expect(load_weather, path, column="rain_mm", text="missing")


def test_weather_text_in_numeric_column(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 2, "2018-05-02,6.0,warm,1.5,3.2")
    expect(load_weather, path, row=2, column="tmax_c", text="'warm'")


def test_weather_nan(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 3, "2018-05-03,7.0,22.0,NaN,3.4")
    expect(load_weather, path, row=3, column="rain_mm", text="'NaN'")


def test_weather_empty_cell(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 2, "2018-05-02,,21.0,1.5,3.2")
    expect(load_weather, path, row=2, column="tmin_c", text="empty cell")


def test_weather_duplicated_date(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 3, "2018-05-02,7.0,22.0,0.0,3.4")
    expect(load_weather, path, row=3, column="date", text="duplicated")


def test_weather_gap_in_dates(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 3, "2018-05-05,7.0,22.0,0.0,3.4")
    expect(load_weather, path, row=3, column="date", text="2 day(s) missing")


def test_weather_unparsable_date(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 1, "01/05/2018,5.0,20.0,0.0,3.0")
    expect(load_weather, path, row=1, column="date", text="'01/05/2018'")


def test_weather_tmin_above_tmax(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 2, "2018-05-02,25.0,21.0,1.5,3.2")
    expect(load_weather, path, row=2, column="tmin_c", text="above tmax_c")


def test_weather_negative_rain(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 1, "2018-05-01,5.0,20.0,-2.0,3.0")
    expect(load_weather, path, row=1, column="rain_mm", text="-2")


def test_weather_relative_humidity_above_100(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 2, "2018-05-02,6.0,21.0,1.5,3.2,104",
                        header=WEATHER_HEADER + ",rh_mean")
    path.write_text(path.read_text().replace("3.0\n", "3.0,70\n").replace("3.4\n", "3.4,80\n"))
    expect(load_weather, path, row=2, column="rh_mean", text="<= 100")


def test_weather_negative_wind(tmp_path: Path) -> None:
    rows = [row + ",2.0" for row in WEATHER_ROWS]
    rows[1] = WEATHER_ROWS[1] + ",-0.5"
    path = write(tmp_path / "w.csv", WEATHER_HEADER + ",wind_ms", rows)
    expect(load_weather, path, row=2, column="wind_ms", text=">= 0")


def test_weather_misspelt_column_suggests(tmp_path: Path) -> None:
    rows = [row + ",70" for row in WEATHER_ROWS]
    path = write(tmp_path / "w.csv", WEATHER_HEADER + ",rh_man", rows)
    expect(load_weather, path, column="rh_man", text="did you mean 'rh_mean'")


def test_weather_eto_not_computable_without_latitude(tmp_path: Path) -> None:
    rows = ["2018-05-01,5.0,20.0,0.0,70,2.0,20.0"]
    path = write(tmp_path / "w.csv", "date,tmin_c,tmax_c,rain_mm,rh_mean,wind_ms,rs_mj", rows)
    expect(lambda p: load_weather(p, elevation_m=100.0), path, column="latitude_deg")


def test_weather_eto_not_computable_without_radiation(tmp_path: Path) -> None:
    path = write(tmp_path / "w.csv", "date,tmin_c,tmax_c,rain_mm,rh_mean,wind_ms",
                 ["2018-05-01,5.0,20.0,0.0,70,2.0"])
    expect(lambda p: load_weather(p, latitude_deg=40.0, elevation_m=100.0), path,
           text="rs_mj or sunshine_h")


def test_weather_file_missing(tmp_path: Path) -> None:
    expect(load_weather, tmp_path / "nowhere.csv", text="file not found")


def test_malformed_csv_ragged_row(tmp_path: Path) -> None:
    path = weather_with(tmp_path, 2, "2018-05-02,6.0,21.0,1.5,3.2,9,9")
    expect(load_weather, path, text="malformed CSV at line 3")


def test_malformed_csv_binary_junk(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_bytes(b"date,tmin_c\n\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    expect(load_weather, path, text="line 2")


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "w.csv"
    path.write_text("")
    expect(load_weather, path, text="empty")


def test_header_only_file(tmp_path: Path) -> None:
    path = write(tmp_path / "w.csv", WEATHER_HEADER, [])
    expect(load_weather, path, text="no data rows")


def test_duplicated_column(tmp_path: Path) -> None:
    path = write(tmp_path / "w.csv", WEATHER_HEADER + ",rain_mm",
                 [row + ",0" for row in WEATHER_ROWS])
    expect(load_weather, path, column="rain_mm", text="twice")


# --- soil samples ------------------------------------------------------------------------------


def test_soil_negative_ks(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 2, "20,0,0.15,clay_loam,-7e-7,0.41,0.095,1.9,1.31")
    expect(load_soil_samples, path, row=2, column="Ks", text="> 0")


def test_soil_theta_r_not_below_theta_s(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 3, "0,20,0.15,sandy_clay_loam,3.6e-6,0.39,0.39,5.9,1.48")
    expect(load_soil_samples, path, row=3, column="theta_r", text="below theta_s")


def test_soil_n_not_above_one(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 1, "0,0,0.15,loam,2.889e-6,0.43,0.078,3.6,0.9")
    expect(load_soil_samples, path, row=1, column="n", text="> 1")


def test_soil_alpha_not_positive(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 1, "0,0,0.15,loam,2.889e-6,0.43,0.078,0,1.56")
    expect(load_soil_samples, path, row=1, column="alpha", text="> 0")


def test_soil_sample_outside_field(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 2, "45,30,0.15,clay_loam,7.2223e-7,0.41,0.095,1.9,1.31")
    expect(lambda p: load_soil_samples(p, field_radius_m=50.0), path, row=2, column="x_m",
           text="outside the field radius 50 m")


def test_soil_unknown_name(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 3, "0,20,0.15,peat,3.6388e-6,0.39,0.10,5.9,1.48")
    expect(load_soil_samples, path, row=3, column="soil", text="'peat'")


def test_soil_duplicate_location(tmp_path: Path) -> None:
    path = soil_with(tmp_path, 3, "0,0,0.15,loam,2.889e-6,0.43,0.078,3.6,1.56")
    expect(load_soil_samples, path, row=3, column="x_m", text="same location")


def test_soil_partial_parameter_columns(tmp_path: Path) -> None:
    path = write(tmp_path / "soil.csv", "x_m,y_m,depth_m,soil,Ks", ["0,0,0.1,loam,1e-6"])
    expect(load_soil_samples, path, column="theta_s", text="all together")


# --- config ------------------------------------------------------------------------------------


def test_config_unknown_key(tmp_path: Path) -> None:
    path = config_with(tmp_path, "radius_m = 50.0", "radius = 50.0")
    expect(load_config, path, column="radius", text="did you mean 'radius_m'")


def test_config_wrong_unit_range(tmp_path: Path) -> None:
    path = config_with(tmp_path, "[field]", "[pivot]\nu_max_m_per_s = 4.0\n[field]")
    expect(load_config, path, column="u_max_m_per_s", text="m/s is out of range")


def test_config_wrong_type(tmp_path: Path) -> None:
    path = config_with(tmp_path, "radius_m = 50.0", 'radius_m = "fifty"')
    expect(load_config, path, column="radius_m", text="must be a number")


def test_config_file_missing(tmp_path: Path) -> None:
    expect(load_config, tmp_path / "missing.toml", text="config file not found")


def test_config_weather_file_missing(tmp_path: Path) -> None:
    path = config_with(tmp_path, 'file = "weather.csv"', 'file = "no_such_weather.csv"')
    error = expect(load_config, path, column="file", text="no_such_weather.csv")
    assert "[weather]" in str(error)


def test_config_conservative_zone_outside_actual(tmp_path: Path) -> None:
    path = config_with(tmp_path, "[field]",
                       "[zone]\nactual_m = [-3.1, -0.25]\nconservative_m = [-3.5, -1.0]\n[field]")
    expect(load_config, path, column="conservative_m", text="not inside the actual zone")


def test_config_root_layer_out_of_range(tmp_path: Path) -> None:
    path = config_with(tmp_path, "radius_m = 50.0", "nz = 3\n[zone]\nroot_layers = [4]")
    expect(load_config, path, column="root_layers", text="outside 1…3")
