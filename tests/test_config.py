"""Scenario configuration loading and validation."""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Callable
from pathlib import Path

import pytest

from pyomo_irr.config import (
    FieldConfig,
    PivotConfig,
    ScenarioConfig,
    WeightsConfig,
    load_config,
    schema_table,
)
from pyomo_irr.errors import InputError

DATA = Path(__file__).resolve().parents[1] / "data"

FULL = """
[field]
radius_m = 50.0
depth_m = 0.30
nr = 5
ntheta = 64
nz = 6

[soil]
samples = "data/soil_samples.csv"
variogram_model = "spherical"

[crop]
name = "grass"
root_depth_m = 0.2

[weather]
file = "data/weather/champion_climate.csv"
season_start = "2018-05-01"
season_days = 100
constant_eto_mm_per_day = 5.0
no_rain = true
forecast_days = 7
forecast_noise_rel = 0.1
latitude_deg = 40.6
elevation_m = 1000.0

[initial]
head_m = -2.0

[pivot]
revolution_h = 8.0
n_sprinklers = 5
u_min_m_per_s = 0.0
u_max_m_per_s = 4e-7

[zone]
root_layers = [2, 3]
actual_m = [-3.1, -0.25]
conservative_m = [-2.8, -1.0]

[weights]
yield = 1.0
water = 1.0
time = 1.0
lower = 100.0
upper = 1.0

[horizon]
irrigation_revolutions = 3
t_min_h = 0.5
t_max_days = 16
elements = [4, 8, 4]
collocation_points = 2
scheme = "radau"

[reduction]
distance_threshold = 1.5
snapshot_head_m = -4.0
snapshot_u_m_per_s = 2e-6
snapshot_days = 20
cluster_quantity = "head"

[simulation]
rtol = 1e-6
atol_m = 1e-6
max_ponding_m = 0.02
specific_storage_per_m = 1e-5

[output]
plots = false
"""

MINIMAL = """
[field]
[soil]
uniform = "loam"
[crop]
name = "grass"
[weather]
file = "{weather}"
season_start = 2018-05-01
"""


def write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture
def project(tmp_path: Path) -> Path:
    """A copy of the data directory layout next to the config file."""
    (tmp_path / "data" / "weather").mkdir(parents=True)
    for relative in ("soil_samples.csv", "weather/champion_climate.csv"):
        (tmp_path / "data" / relative).write_bytes((DATA / relative).read_bytes())
    return tmp_path


def test_full_config_loads(project: Path) -> None:
    cfg = load_config(write(project, FULL))
    assert isinstance(cfg, ScenarioConfig)
    assert cfg.source_path == project / "scenario.toml"
    assert cfg.soil.samples == project / "data" / "soil_samples.csv"
    assert cfg.weather.file == project / "data" / "weather" / "champion_climate.csv"
    assert cfg.weather.season_start == dt.date(2018, 5, 1)
    assert cfg.weather.constant_eto_mm_per_day == 5.0 and cfg.weather.no_rain is True
    assert cfg.zone.root_layers == (2, 3) and cfg.horizon.elements == (4, 8, 4)
    assert cfg.weights.yield_ == 1.0 and cfg.output.plots is False
    assert cfg.crop.root_depth_m == 0.2 and cfg.pivot.n_sprinklers == 5
    assert isinstance(cfg.horizon.t_max_days, float)  # TOML integer 16 accepted as a number


def test_minimal_config_takes_defaults(tmp_path: Path) -> None:
    weather = DATA / "weather" / "champion_climate.csv"
    cfg = load_config(write(tmp_path, MINIMAL.format(weather=weather)))
    assert cfg.field == FieldConfig()
    assert cfg.soil.uniform == "loam" and cfg.soil.samples is None
    assert cfg.weather.season_days == 100 and cfg.weather.forecast_days == 7
    assert cfg.pivot.u_max_m_per_s == 4e-7 and cfg.pivot.revolution_h == 8.0
    assert cfg.zone.actual_m == (-3.1, -0.25) and cfg.zone.conservative_m == (-2.8, -1.0)
    assert cfg.weights == WeightsConfig()
    assert cfg.horizon.scheme == "radau" and cfg.reduction.distance_threshold == 30.0
    assert cfg.simulation.specific_storage_per_m == 1e-5 and cfg.initial.head_m == -2.0


def test_config_is_frozen_and_replace_copies(project: Path) -> None:
    cfg = load_config(write(project, FULL))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.pivot.u_max_m_per_s = 1.0  # type: ignore[misc]
    changed = dataclasses.replace(cfg, pivot=dataclasses.replace(cfg.pivot, u_max_m_per_s=1e-7))
    assert changed.pivot.u_max_m_per_s == 1e-7 and cfg.pivot.u_max_m_per_s == 4e-7


def test_docs_generated_from_declarations() -> None:
    table = schema_table()
    for section in ("field", "soil", "crop", "weather", "initial", "pivot", "zone", "weights",
                    "horizon", "reduction", "simulation", "output"):
        assert f"| [{section}] |" in table
    assert "| [weights] | `yield` |" in table
    assert "u_max_m_per_s : float, default=4e-07" in (PivotConfig.__doc__ or "")


@pytest.mark.parametrize(
    ("old", "new", "key", "message"),
    [
        ('uniform = "loam"', 'uniform = "loam"\nsamples = "x.csv"', "samples", "file not found"),
        ("[soil]\nuniform", "[soil]\nvariogram_model = 'linear'\n#", "uniform", "exactly one"),
        ("[field]", "[field]\nnr = 4\n[pivot]\nn_sprinklers = 5", "n_sprinklers", "one sprinkler"),
        ("[field]", "[pivot]\nu_min_m_per_s = 5e-7\n[field]", "u_min_m_per_s", "above"),
        ("[field]", "[horizon]\nt_min_h = 48.0\nt_max_days = 1.0\n[field]", "t_min_h", "below"),
        ("[field]", "[zone]\nroot_layers = [7]\n[field]", "root_layers", "outside 1…6"),
        ("[field]", "[zone]\nroot_layers = [2, 2]\n[field]", "root_layers", "repeats"),
        ("[field]", "[zone]\nactual_m = [-0.25, -3.1]\n[field]", "actual_m", "below"),
        ("[field]", "[field]\nnr = 5.5", "nr", "integer"),
        ("[field]", "[output]\nplots = 1\n[field]", "plots", "true or false"),
        ("[field]", "[horizon]\nelements = [4, 8]\n[field]", "elements", "3 elements"),
        ("[field]", "[horizon]\nscheme = 'radua'\n[field]", "scheme", "did you mean 'radau'"),
        ("[field]", "[reduction]\ncluster_quantity = 'hed'\n[field]", "cluster_quantity",
         "did you mean 'head'"),
        ("season_start = 2018-05-01", "season_start = '2018-13-01'", "season_start", "date"),
        ('name = "grass"', 'name = "wheat"', "name", "unknown value 'wheat'"),
        ("[field]", "[weights]\nyield = -1.0\n[field]", "yield", ">= 0"),
        ("season_start = 2018-05-01", "season_start = 2018-05-01\nforecast_days = 0",
         "forecast_days", "0 days is out of range; must be >= 1 days"),
        ("[field]", "[baseline]\nfixed_interval_days = 0.5\n[field]", "fixed_interval_days",
         "shorter than one irrigation"),
        ("[field]", "[pivot]\nu_max_m_per_s = 0.0\n[field]", "u_max_m_per_s", "must be > 0 and"),
        ("[field]", "[field]\nnr = 0", "nr", "0 is out of range; must be >= 1"),
    ],
)
def test_invalid_values(tmp_path: Path, old: str, new: str, key: str, message: str) -> None:
    text = MINIMAL.format(weather=DATA / "weather" / "champion_climate.csv")
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_config(path)
    assert str(path) in str(info.value)
    assert info.value.column == key
    assert message in str(info.value)


def test_unknown_section_suggests(tmp_path: Path) -> None:
    text = MINIMAL.format(weather=DATA / "weather" / "champion_climate.csv") + "\n[pivt]\n"
    with pytest.raises(InputError, match=r"unknown section \[pivt\] \(did you mean 'pivot'\?\)"):
        load_config(write(tmp_path, text))


def test_missing_required_section(tmp_path: Path) -> None:
    text = MINIMAL.format(weather=DATA / "weather" / "champion_climate.csv").replace("[crop]",
                                                                                     "[initial]")
    text = text.replace('name = "grass"', "")
    with pytest.raises(InputError, match=r"required section \[crop\]"):
        load_config(write(tmp_path, text))


def test_missing_required_key(tmp_path: Path) -> None:
    text = MINIMAL.format(weather=DATA / "weather" / "champion_climate.csv")
    with pytest.raises(InputError, match="required key") as info:
        load_config(write(tmp_path, text.replace("season_start = 2018-05-01", "")))
    assert info.value.column == "season_start"


def test_toml_syntax_error(tmp_path: Path) -> None:
    path = write(tmp_path, "[field]\nradius_m = = 3\n")
    with pytest.raises(InputError, match="not valid TOML.*line 2"):
        load_config(path)


def test_docs_schema_table_is_current() -> None:
    docs = (Path(__file__).resolve().parents[1] / "docs" / "inputs.md").read_text()
    assert schema_table() in docs, "regenerate the table in docs/inputs.md from schema_table()"


def test_reduction_deep_key_reaches_the_reduction_settings(
        tmp_path: Path, write_scenario: Callable[..., Path]) -> None:
    from pyomo_irr.scenario import build_scenario

    path = write_scenario(tmp_path, days=2, extra_toml='[reduction]\ndeep_key = "layer"\n')
    assert build_scenario(load_config(path)).reduction_settings().deep_key == "layer"
    bad = write_scenario(tmp_path, name="bad.toml", days=2,
                         extra_toml='[reduction]\ndeep_key = "sector"\n')
    with pytest.raises(InputError) as caught:
        load_config(bad)
    assert caught.value.column == "deep_key"


@pytest.mark.parametrize("value, message", [
    ("true", "must be a string, got True; allowed: root, surface, all, none"),
    ('"every"', "unknown value 'every'"),
])
def test_soil_key_names_its_allowed_values(
        tmp_path: Path, write_scenario: Callable[..., Path], value: str, message: str) -> None:
    """``soil_key`` was a bool; an old ``true`` is told what the key takes now."""
    bad = write_scenario(tmp_path, days=2, extra_toml=f"[reduction]\nsoil_key = {value}\n")
    with pytest.raises(InputError, match=message) as caught:
        load_config(bad)
    assert caught.value.column == "soil_key"
