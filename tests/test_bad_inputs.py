"""Every bad input raises InputError naming the file and the row/column or key."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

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


def expect(load: Callable[[Path], object], path: Path, *, row: int | None = None,
           column: str | None = None, text: str = "") -> InputError:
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


# --- the command line: every bad input exits 2 with one line and leaves the files alone --------

TINY_WEATHER = ["2018-05-01,5.0,20.0,0.0,3.0", "2018-05-02,6.0,21.0,1.5,3.2",
                "2018-05-03,7.0,22.0,0.0,3.4", "2018-05-04,7.0,22.0,0.0,3.4"]
SCHEDULE_HEADER = "event,start_day,duration_h,depth_mm_1,depth_mm_2,next_event_in_days"
SCHEDULE_ROWS = ["1,0,24,10,10,1.5", "2,1.5,8,5,5,"]
SEASON = ["season", "{d}/scenario.toml", "--out", "{d}/out/new", "--baseline", "mad", "-q"]
SIMULATE = ["simulate", "{d}/scenario.toml", "--out", "{d}/out/new", "--schedule",
            "{d}/schedule.csv"]
REDUCE = ["reduce", "{d}/scenario.toml", "--out", "{d}/out/new"]
SAMPLES = ('uniform = "loam"', 'samples = "soil.csv"')


@pytest.fixture
def tiny_project(tmp_path: Path, write_scenario: Callable[..., Path]) -> Path:
    """A 24-node, 2-day scenario with its weather, soil samples, a schedule and an output
    directory holding one earlier file, in ``tmp_path``."""
    root = tmp_path
    write_scenario(root, days=2, grid=(2, 4, 3), weather="weather.csv", dry=False,
                   extra_toml="[baseline]\nfixed_interval_days = 1.0\n")
    write(root / "weather.csv", WEATHER_HEADER, TINY_WEATHER)
    write(root / "soil.csv", SOIL_HEADER, SOIL_ROWS)
    write(root / "schedule.csv", SCHEDULE_HEADER, SCHEDULE_ROWS)
    (root / "out").mkdir()
    (root / "out" / "earlier.txt").write_text("an earlier result\n")
    return root


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its content (None for directories)."""
    return {str(p.relative_to(root)): None if p.is_dir() else p.read_bytes()
            for p in sorted(root.rglob("*"))}


def replaced(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def weather_rows(row: int, new: str) -> str:
    rows = list(TINY_WEATHER)
    rows[row - 1] = new
    return "\n".join([WEATHER_HEADER, *rows]) + "\n"


def soil_rows(rows: list[str], header: str = SOIL_HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def schedule_rows(*rows: str, header: str = SCHEDULE_HEADER) -> str:
    return "\n".join([header, *rows]) + "\n"


def config_edit(*pairs: tuple[str, str]) -> dict[str, object]:
    """Edits of scenario.toml: each (old, new) replaces the first ``old``."""
    return {"scenario.toml": list(pairs)}


#: id -> (edits of the project's files, argv, texts the one stderr line must contain).
#: An edit is a file's whole new text, a list of (old, new) replacements, or None to delete it.
CASES: dict[str, tuple[dict[str, object], list[str], list[str]]] = {
    # config
    "config-unknown-key": (config_edit(("radius_m = 50.0", "radius = 50.0")), SEASON,
                           ["scenario.toml [field]", "'radius'", "did you mean 'radius_m'"]),
    "config-zero-rings": (config_edit(("nr = 2", "nr = 0")), SEASON,
                          ["scenario.toml [field]", "'nr'", "0 is out of range; must be >= 1"]),
    "config-zero-sectors": (config_edit(("ntheta = 4", "ntheta = 0")), SIMULATE,
                            ["scenario.toml [field]", "'ntheta'"]),
    "config-fractional-count": (config_edit(("nz = 3", "nz = 2.5")), SEASON,
                                ["scenario.toml [field]", "'nz'", "an integer"]),
    "config-unknown-section": (config_edit(("[output]", "[outputs]")), SEASON,
                               ["scenario.toml", "[outputs]", "did you mean 'output'"]),
    "config-missing-section": (config_edit(("[crop]\nname = \"grass\"", "")), SEASON,
                               ["scenario.toml", "[crop]", "missing"]),
    "config-unknown-crop": (config_edit(('name = "grass"', 'name = "gras"')), SEASON,
                            ["scenario.toml [crop]", "'name'", "'gras'"]),
    "config-zero-season": (config_edit(("season_days = 2", "season_days = 0")), SEASON,
                           ["scenario.toml [weather]", "'season_days'", ">= 1 days"]),
    "config-zero-forecast": (config_edit(("season_days = 2", "season_days = 2\n"
                                          "forecast_days = 0")), SEASON,
                             ["scenario.toml [weather]", "'forecast_days'", ">= 1 days"]),
    "config-rate-in-wrong-unit": (config_edit(("[zone]", "[pivot]\nu_max_m_per_s = 4.0\n[zone]")),
                                  SEASON, ["scenario.toml [pivot]", "'u_max_m_per_s'",
                                           "4 m/s is out of range"]),
    "config-zero-max-rate": (config_edit(("[zone]", "[pivot]\nu_max_m_per_s = 0.0\n[zone]")),
                             SEASON, ["scenario.toml [pivot]", "'u_max_m_per_s'",
                                      "0 m/s is out of range; must be > 0 and"]),
    "config-min-above-max-rate": (config_edit(("[zone]", "[pivot]\nu_min_m_per_s = 5e-7\n"
                                               "[zone]")), SEASON,
                                  ["scenario.toml [pivot]", "'u_min_m_per_s'", "above"]),
    "config-calendar-shorter-than-irrigation": (
        config_edit(("fixed_interval_days = 1.0", "fixed_interval_days = 0.5")),
        SEASON, ["scenario.toml [baseline]", "'fixed_interval_days'", "overlap"]),
    "config-zero-check-interval": (config_edit(("[baseline]", "[baseline]\nmad_check_h = 0")),
                                   SEASON, ["scenario.toml [baseline]", "'mad_check_h'"]),
    "config-mad-fraction-above-one": (
        config_edit(("[baseline]", "[baseline]\nmad_fraction = 1.5")), SEASON,
        ["scenario.toml [baseline]", "'mad_fraction'", "<= 1"]),
    "config-zero-revolutions": (config_edit(("[zone]", "[horizon]\nirrigation_revolutions = 0\n"
                                             "[zone]")), SEASON,
                                ["scenario.toml [horizon]", "'irrigation_revolutions'"]),
    "config-dry-down-bounds-crossed": (config_edit(("[zone]", "[horizon]\nt_min_h = 500.0\n"
                                                    "[zone]")), SEASON,
                                       ["scenario.toml [horizon]", "'t_min_h'", "not below"]),
    "config-elements-length": (config_edit(("[zone]", "[horizon]\nelements = [4, 8]\n[zone]")),
                               SEASON, ["scenario.toml [horizon]", "'elements'", "3 elements"]),
    "config-root-layer-below-grid": (config_edit(("root_layers = [2]", "root_layers = [4]")),
                                     SEASON, ["scenario.toml [zone]", "'root_layers'", "1…3"]),
    "config-zone-inverted": (config_edit(("root_layers = [2]", "root_layers = [2]\n"
                                          "actual_m = [-0.25, -3.1]")), SEASON,
                             ["scenario.toml [zone]", "'actual_m'", "below upper"]),
    "config-positive-initial-head": (config_edit(("[zone]", "[initial]\nhead_m = 1.0\n[zone]")),
                                     SEASON, ["scenario.toml [initial]", "'head_m'", "<= 0 m"]),
    "config-zero-fallback-interval": (
        config_edit(("[zone]", "[closedloop]\nfallback_check_h = 0.0\n[zone]")), SEASON,
        ["scenario.toml [closedloop]", "'fallback_check_h'", "> 0 h"]),
    "config-negative-seed": (config_edit(("[zone]", "[closedloop]\nseed = -1\n[zone]")), SEASON,
                             ["scenario.toml [closedloop]", "'seed'", ">= 0"]),
    "config-sprinklers-not-rings": (config_edit(("[zone]", "[pivot]\nn_sprinklers = 3\n[zone]")),
                                    SEASON, ["scenario.toml [pivot]", "'n_sprinklers'", "nr = 2"]),
    "config-bool-as-number": (config_edit(("plots = false", "plots = 0")), SEASON,
                              ["scenario.toml [output]", "'plots'", "true or false"]),
    "config-uniform-and-samples": (config_edit(('uniform = "loam"', 'uniform = "loam"\n'
                                                'samples = "soil.csv"')), SEASON,
                                   ["scenario.toml [soil]", "'uniform'", "exactly one"]),
    "config-not-toml": (config_edit(("nr = 2", "nr = = 2")), SEASON,
                        ["scenario.toml", "not valid TOML"]),
    "config-weather-file-missing": ({"weather.csv": None}, SEASON,
                                    ["scenario.toml [weather]", "'file'", "weather.csv",
                                     "file not found"]),
    "config-weather-file-is-a-directory": (
        config_edit(('file = "weather.csv"', 'file = "out"')), SEASON,
        ["scenario.toml [weather]", "'file'", "is a directory, not a file"]),
    "config-missing": ({"scenario.toml": None}, SEASON, ["scenario.toml", "not found"]),
    "config-is-a-directory": ({}, ["info", "{d}/out"], ["out", "is a directory"]),
    "config-season-beyond-weather": (config_edit(("season_days = 2", "season_days = 9")), SEASON,
                                     ["weather.csv", "'season_start/season_days'",
                                      "not covered by the weather"]),
    # weather
    "weather-text-in-number": ({"weather.csv": weather_rows(2, "2018-05-02,6.0,warm,1.5,3.2")},
                               SEASON, ["weather.csv", "row 2", "'tmax_c'", "'warm'"]),
    "weather-nan": ({"weather.csv": weather_rows(3, "2018-05-03,7.0,22.0,NaN,3.4")}, SIMULATE,
                    ["weather.csv", "row 3", "'rain_mm'", "'NaN'"]),
    "weather-empty-cell": ({"weather.csv": weather_rows(2, "2018-05-02,,21.0,1.5,3.2")}, SEASON,
                           ["weather.csv", "row 2", "'tmin_c'", "empty cell"]),
    "weather-duplicated-date": ({"weather.csv": weather_rows(3, "2018-05-02,7.0,22.0,0.0,3.4")},
                                SEASON, ["weather.csv", "row 3", "'date'", "duplicated"]),
    "weather-gap": ({"weather.csv": weather_rows(4, "2018-05-06,7.0,22.0,0.0,3.4")}, SEASON,
                    ["weather.csv", "row 4", "'date'", "2 day(s) missing"]),
    "weather-swapped-dates": ({"weather.csv": "\n".join([WEATHER_HEADER, TINY_WEATHER[0],
                                                         TINY_WEATHER[2], TINY_WEATHER[1],
                                                         TINY_WEATHER[3]]) + "\n"}, SEASON,
                              ["weather.csv", "row 3", "'date'",
                               "2018-05-02 is earlier than 2018-05-03 on row 2"]),
    "weather-day-first-date": ({"weather.csv": weather_rows(1, "01/05/2018,5.0,20.0,0.0,3.0")},
                               SEASON, ["weather.csv", "row 1", "'date'", "YYYY-MM-DD"]),
    "weather-tmin-above-tmax": ({"weather.csv": weather_rows(2, "2018-05-02,25.0,21.0,1.5,3.2")},
                                SEASON, ["weather.csv", "row 2", "'tmin_c'", "above tmax_c"]),
    "weather-negative-rain": ({"weather.csv": weather_rows(1, "2018-05-01,5.0,20.0,-2.0,3.0")},
                              SEASON, ["weather.csv", "row 1", "'rain_mm'", ">= 0 mm/day"]),
    "weather-missing-column": ({"weather.csv": "date,tmin_c,tmax_c,eto_mm\n"
                                               "2018-05-01,5.0,20.0,3.0\n"}, SEASON,
                               ["weather.csv", "'rain_mm'", "columns found: date, tmin_c"]),
    "weather-misspelt-column": ({"weather.csv": "date,tmin_c,tmax_c,rain_mm,eto\n"
                                                "2018-05-01,5.0,20.0,0.0,3.0\n"}, SEASON,
                                ["weather.csv", "'eto'", "did you mean 'eto_mm'"]),
    "weather-blank-header-line": ({"weather.csv": "\n" + weather_rows(1, TINY_WEATHER[0])},
                                  SEASON, ["weather.csv", "header, is empty"]),
    "weather-empty-file": ({"weather.csv": ""}, SEASON, ["weather.csv", "file is empty"]),
    "weather-header-only": ({"weather.csv": WEATHER_HEADER + "\n"}, SEASON,
                            ["weather.csv", "no data rows"]),
    "weather-ragged-row": ({"weather.csv": weather_rows(2, "2018-05-02,6.0,21.0,1.5,3.2,9")},
                           SEASON, ["weather.csv", "malformed CSV at line 3"]),
    # soil samples
    "soil-one-sample": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(SOIL_ROWS[:1])},
                        SEASON, ["soil.csv", "1 soil sample(s); kriging needs at least 3"]),
    "soil-two-samples": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(SOIL_ROWS[:2])},
                         SIMULATE, ["soil.csv", "2 soil sample(s); kriging needs at least 3"]),
    "soil-more-classes-than-soils": (
        {"scenario.toml": [SAMPLES, ('samples = "soil.csv"', 'samples = "soil.csv"\n'
                                                             'n_classes = 50')]},
        SEASON, ["scenario.toml [soil]", "'n_classes'", "50 soil classes asked"]),
    "soil-negative-ks": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        [SOIL_ROWS[0], "20,0,0.15,clay_loam,-7e-7,0.41,0.095,1.9,1.31", SOIL_ROWS[2]])},
        SEASON, ["soil.csv", "row 2", "'Ks'", "> 0 m/s"]),
    "soil-theta-r-not-below-theta-s": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        [*SOIL_ROWS[:2], "0,20,0.15,sandy_clay_loam,3.6e-6,0.39,0.39,5.9,1.48"])},
        SEASON, ["soil.csv", "row 3", "'theta_r'", "below theta_s"]),
    "soil-unknown-name": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        [*SOIL_ROWS[:2], "0,20,0.15,peat,3.6388e-6,0.39,0.10,5.9,1.48"])},
        SEASON, ["soil.csv", "row 3", "'soil'", "'peat'"]),
    "soil-outside-field": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        [SOIL_ROWS[0], "45,30,0.15,clay_loam,7.2223e-7,0.41,0.095,1.9,1.31", SOIL_ROWS[2]])},
        SEASON, ["soil.csv", "row 2", "'x_m'", "outside the field radius 50 m"]),
    "soil-same-location": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        [*SOIL_ROWS, SOIL_ROWS[0]])}, SEASON, ["soil.csv", "row 4", "'x_m'", "same location"]),
    "soil-partial-parameters": ({"scenario.toml": [SAMPLES], "soil.csv": soil_rows(
        ["0,0,0.1,loam,1e-6", "9,0,0.1,loam,1e-6", "0,9,0.1,loam,1e-6"],
        header="x_m,y_m,depth_m,soil,Ks")}, SEASON, ["soil.csv", "'theta_s'", "all together"]),
    # schedules
    "schedule-text-in-interval": ({"schedule.csv": schedule_rows("1,0,24,10,10,soon")}, SIMULATE,
                                  ["schedule.csv", "row 1", "'next_event_in_days'", "'soon'"]),
    "schedule-negative-interval": ({"schedule.csv": schedule_rows("1,0,24,10,10,-1")}, SIMULATE,
                                   ["schedule.csv", "row 1", "'next_event_in_days'", ">= 0"]),
    "schedule-after-season": ({"schedule.csv": schedule_rows(SCHEDULE_ROWS[0], "2,5,24,10,10,")},
                              SIMULATE, ["schedule.csv", "row 2", "'start_day'",
                                         "the simulation ends on day 2"]),
    "schedule-after-shortened-season": ({}, [*SIMULATE, "--days", "1"],
                                        ["schedule.csv", "row 2", "'start_day'", "day 1"]),
    "schedule-rate-above-pivot-bound": ({"schedule.csv": schedule_rows("1,0,24,20000,10,")},
                                        SIMULATE, ["schedule.csv", "row 1", "'depth_mm_1'",
                                                   "u_max_m_per_s = 4e-07",
                                                   "at most 34.56 mm"]),
    "schedule-negative-depth": ({"schedule.csv": schedule_rows("1,0,24,10,-1,")}, SIMULATE,
                                ["schedule.csv", "row 1", "'depth_mm_2'", ">= 0 mm"]),
    "schedule-zero-duration": ({"schedule.csv": schedule_rows("1,0,0,10,10,")}, SIMULATE,
                               ["schedule.csv", "row 1", "'duration_h'", "> 0 h"]),
    "schedule-negative-start": ({"schedule.csv": schedule_rows("1,-1,24,10,10,")}, SIMULATE,
                                ["schedule.csv", "row 1", "'start_day'", ">= 0 days"]),
    "schedule-overlap": ({"schedule.csv": schedule_rows("1,0,24,10,10,", "2,0.5,8,5,5,")},
                         SIMULATE, ["schedule.csv", "row 2", "'start_day'", "previous one ends"]),
    "schedule-out-of-order": ({"schedule.csv": schedule_rows("1,1,8,10,10,", "2,0,8,5,5,")},
                              SIMULATE, ["schedule.csv", "row 2", "'start_day'",
                                         "in order of start_day"]),
    "schedule-event-number": ({"schedule.csv": schedule_rows("1,0,8,10,10,", "1.5,1,8,5,5,")},
                              SIMULATE, ["schedule.csv", "row 2", "'event'", "1.5"]),
    "schedule-missing-sprinkler": ({"schedule.csv": schedule_rows(
        "1,0,24,10", header="event,start_day,duration_h,depth_mm_1")}, SIMULATE,
        ["schedule.csv", "'depth_mm_2'", "missing"]),
    "schedule-nan-depth": ({"schedule.csv": schedule_rows("1,0,24,nan,10,")}, SIMULATE,
                           ["schedule.csv", "row 1", "'depth_mm_1'", "'nan'"]),
    "schedule-missing": ({"schedule.csv": None}, SIMULATE, ["schedule.csv", "file not found"]),
    "schedule-is-a-directory": ({}, [*SIMULATE[:-1], "{d}/out"],
                                ["out", "is a directory, not a file"]),
    # command-line arguments
    "args-zero-horizons": ({}, [*SEASON, "--max-horizons", "0"],
                           ["--max-horizons", "whole number >= 1, got 0"]),
    "args-negative-horizons": ({}, [*SEASON, "--max-horizons", "-3"],
                               ["--max-horizons", "got -3"]),
    "args-text-horizons": ({}, [*SEASON, "--max-horizons", "many"],
                           ["--max-horizons", "'many'"]),
    "args-zero-days": ({}, [*SEASON, "--days", "0"], ["--days", "got 0"]),
    "args-negative-days-simulate": ({}, [*SIMULATE, "--days", "-1"], ["--days", "got -1"]),
    "args-fractional-days": ({}, [*SIMULATE, "--days", "1.5"], ["--days", "'1.5'"]),
    "args-unknown-baseline": ({}, [*SEASON[:-3], "--baseline", "calendar"],
                              ["--baseline", "invalid choice: 'calendar'"]),
    "args-unknown-option": ({}, [*SEASON, "--frobnicate"], ["unrecognized", "--frobnicate"]),
    "args-missing-out": ({}, ["season", "{d}/scenario.toml"], ["--out", "required"]),
    "args-unknown-command": ({}, ["seasons", "{d}/scenario.toml"], ["invalid choice",
                                                                     "'seasons'"]),
    "args-resume-without-checkpoint": ({}, [*SEASON[:3], "{d}/out", "--baseline", "mad",
                                            "--resume"],
                                       ["checkpoint.npz", "no checkpoint to resume from"]),
    "args-resume-optimiser-without-checkpoint": ({}, [*SEASON[:3], "{d}/out", "--resume"],
                                                 ["checkpoint.npz", "no checkpoint"]),
    "args-resume-old-pickled-checkpoint": ({"out/checkpoint.pkl": "pickled"},
                                           [*SEASON[:3], "{d}/out", "--resume"],
                                           ["out/checkpoint.pkl", "old checkpoint format",
                                            "start anew without --resume"]),
    # output paths
    "out-empty-string": ({}, [*SEASON[:3], "", *SEASON[4:]], ["'--out'", "empty string"]),
    "out-blank-string-simulate": ({}, [*SIMULATE[:3], "  ", *SIMULATE[4:]],
                                  ["'--out'", "empty string"]),
    "out-is-a-file": ({}, [*SEASON[:3], "{d}/weather.csv", *SEASON[4:]],
                      ["weather.csv", "'--out'", "is a file, not a directory"]),
    "out-is-a-file-simulate": ({}, [*SIMULATE[:3], "{d}/out/earlier.txt", *SIMULATE[4:]],
                               ["earlier.txt", "'--out'", "is a file"]),
    "out-is-a-file-reduce": ({}, [*REDUCE[:3], "{d}/scenario.toml"],
                             ["scenario.toml", "'--out'", "is a file"]),
    "out-inside-a-file": ({}, [*SEASON[:3], "{d}/out/earlier.txt/new", *SEASON[4:]],
                          ["earlier.txt/new", "'--out'", "which is a file"]),
}


def run_case(tmp_path: Path, capsys: pytest.CaptureFixture[str], edits: dict[str, object],
             argv: list[str]) -> tuple[int, list[str]]:
    """Run ``cli.main`` on the tiny project in ``tmp_path`` with ``edits``; assert no file
    changed."""
    from pyomo_irr.cli import main

    for name, edit in edits.items():
        path = tmp_path / name
        if edit is None:
            path.unlink()
        elif isinstance(edit, str):
            path.write_text(edit)
        else:
            text = path.read_text()
            for old, new in edit:  # type: ignore[attr-defined]
                text = replaced(text, old, new)
            path.write_text(text)
    before = snapshot(tmp_path)
    capsys.readouterr()
    status = main([arg.format(d=tmp_path) for arg in argv])
    err = capsys.readouterr().err
    assert snapshot(tmp_path) == before, "files were created or changed"
    return status, err.splitlines()


def check_one_line(status: int, lines: list[str], needles: list[str]) -> None:
    assert status == 2
    assert len(lines) == 1, lines
    line = lines[0]
    assert "Traceback" not in line and "site-packages" not in line
    assert "  " not in line, line
    for needle in needles:
        assert needle in line, (needle, line)


def test_bad_input_suite_is_large_enough() -> None:
    assert len(CASES) >= 60


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_cli_bad_input_exits_2_with_one_line_and_no_files(
        tiny_project: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    edits, argv, needles = CASES[case]
    check_one_line(*run_case(tiny_project, capsys, edits, argv), needles)


@pytest.mark.parametrize("argv", [SEASON, SIMULATE, REDUCE], ids=["season", "simulate", "reduce"])
def test_cli_output_directory_not_writable(
        tiny_project: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        argv: list[str]) -> None:
    """A directory the user may not write (as os.access reports it; chmod does not stop root)."""
    import os

    real_access = os.access
    read_only = tiny_project / "out"

    def access(path: str | os.PathLike[str], mode: int, *args: Any, **kwargs: Any) -> bool:
        if Path(path) == read_only and mode & os.W_OK:
            return False
        return real_access(path, mode, *args, **kwargs)

    monkeypatch.setattr(os, "access", access)
    check_one_line(*run_case(tiny_project, capsys, {}, argv),
                   ["out/new", "'--out'", "cannot be written", "not writable"])


@pytest.mark.parametrize(("keywords", "column"), [
    ({"rtol": "x"}, "rtol"), ({"rtol": True}, "rtol"), ({"atol_m": float("nan")}, "atol_m"),
    ({"max_newton_iterations": 0}, "max_newton_iterations"),
    ({"max_newton_iterations": 2.5}, "max_newton_iterations"),
    ({"multirate": 1}, "multirate"), ({"max_ponding_m": "a"}, "max_ponding_m"),
    ({"max_ponding_m": -0.01}, "max_ponding_m"),
])
def test_simulation_settings_of_the_wrong_type_name_the_setting(keywords: dict[str, object],
                                                                column: str) -> None:
    from pyomo_irr.simulate import SimulationSettings

    with pytest.raises(InputError) as caught:
        SimulationSettings(**keywords)  # type: ignore[arg-type]
    assert caught.value.column == column
