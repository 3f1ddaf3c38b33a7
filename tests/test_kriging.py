"""Soil samples and kriging of van Genuchten parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pyomo_irr.errors import InputError
from pyomo_irr.kriging import (
    MIN_KRIGING_SAMPLES,
    PARAMETERS,
    VARIOGRAM_MODELS,
    KrigedSoil,
    krige_soil_parameters,
    load_soil_samples,
)
from pyomo_irr.soil import SOILS, VanGenuchten

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "soil_samples.csv"
FIELD_RADIUS_M = 50.0


@pytest.fixture(scope="module")
def samples() -> pd.DataFrame:
    return load_soil_samples(SAMPLES, field_radius_m=FIELD_RADIUS_M)


def field_points(spacing_m: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """A square grid of points inside the field."""
    axis = np.arange(-FIELD_RADIUS_M, FIELD_RADIUS_M + spacing_m, spacing_m)
    x, y = (a.ravel() for a in np.meshgrid(axis, axis))
    inside = np.hypot(x, y) <= FIELD_RADIUS_M
    return x[inside], y[inside]


def test_shipped_samples(samples: pd.DataFrame) -> None:
    assert len(samples) == 20
    assert set(samples["soil"]) == set(SOILS)
    assert (np.hypot(samples["x_m"], samples["y_m"]) <= FIELD_RADIUS_M).all()
    for _, row in samples.iterrows():
        reference = SOILS[row["soil"]]
        for name in PARAMETERS:
            assert row[name] == pytest.approx(getattr(reference, name))


def test_soil_column_alone_fills_parameters(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("x_m,y_m,depth_m,soil\n0,0,0.1,loam\n10,0,0.1,clay_loam\n")
    frame = load_soil_samples(path)
    assert frame.loc[1, "Ks"] == SOILS["clay_loam"].Ks
    assert frame.loc[0, "n"] == SOILS["loam"].n


def test_parameter_columns_alone(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("x_m,y_m,depth_m,Ks,theta_s,theta_r,alpha,n\n0,0,0.1,1e-6,0.4,0.05,2,1.4\n")
    frame = load_soil_samples(path)
    assert "soil" not in frame and frame.loc[0, "alpha"] == 2.0


@pytest.mark.parametrize("model", sorted(VARIOGRAM_MODELS))
def test_exact_at_samples(samples: pd.DataFrame, model: str) -> None:
    kriged = krige_soil_parameters(samples, samples["x_m"], samples["y_m"],
                                   variogram_model=model)
    for name in PARAMETERS:
        np.testing.assert_allclose(getattr(kriged, name), samples[name], rtol=1e-9)
        np.testing.assert_allclose(kriged.variance[name], 0.0, atol=1e-9)


@pytest.mark.parametrize("model", sorted(VARIOGRAM_MODELS))
def test_within_sample_range_inside_field(samples: pd.DataFrame, model: str) -> None:
    x, y = field_points()
    kriged = krige_soil_parameters(samples, x, y, variogram_model=model)
    for name in PARAMETERS:
        values = getattr(kriged, name)
        assert values.shape == x.shape
        assert values.min() >= samples[name].min() * (1 - 1e-12)
        assert values.max() <= samples[name].max() * (1 + 1e-12)
    assert (kriged.theta_r < kriged.theta_s).all() and (kriged.n > 1).all()
    assert all((v >= 0).all() for v in kriged.variance.values())


def test_field_is_non_uniform(samples: pd.DataFrame) -> None:
    x, y = field_points()
    ks = krige_soil_parameters(samples, x, y).Ks
    assert ks.max() / ks.min() > 4.0  # sandy clay loam vs clay loam


def test_variance_grows_away_from_samples(samples: pd.DataFrame) -> None:
    near = krige_soil_parameters(samples, [0.5], [0.0]).variance["Ks"][0]
    far = krige_soil_parameters(samples, [-48.0], [0.0]).variance["Ks"][0]
    assert 0.0 < near < far


def test_to_soil_list_and_sharing(samples: pd.DataFrame) -> None:
    x, y = field_points(spacing_m=10.0)
    kriged = krige_soil_parameters(samples, x, y)
    soils = kriged.to_soil_list()
    assert len(soils) == len(x) and all(isinstance(s, VanGenuchten) for s in soils)
    assert soils[0].Ks == pytest.approx(kriged.Ks[0])
    coarse = kriged.to_soil_list(significant_digits=1)
    assert len({id(s) for s in coarse}) < len({id(s) for s in soils})


def test_single_soil_is_constant(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("x_m,y_m,depth_m,soil\n0,0,0.1,loam\n10,0,0.1,loam\n0,10,0.1,loam\n")
    kriged = krige_soil_parameters(load_soil_samples(path), [3.0, -7.0], [1.0, 2.0])
    np.testing.assert_allclose(kriged.alpha, SOILS["loam"].alpha)
    np.testing.assert_allclose(kriged.variance["alpha"], 0.0)


def test_three_d_when_samples_at_several_depths(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    rows = ["x_m,y_m,depth_m,soil"]
    for depth, soil in ((0.05, "sandy_clay_loam"), (0.25, "clay_loam")):
        rows += [f"{x},{y},{depth},{soil}" for x, y in ((0, 0), (20, 0), (0, 20), (-20, -20))]
    path.write_text("\n".join(rows) + "\n")
    frame = load_soil_samples(path)
    with pytest.raises(InputError, match="depth_m"):
        krige_soil_parameters(frame, [0.0], [0.0])
    kriged = krige_soil_parameters(frame, frame["x_m"], frame["y_m"], frame["depth_m"])
    np.testing.assert_allclose(kriged.Ks, frame["Ks"], rtol=1e-9)
    top, bottom = krige_soil_parameters(frame, [5.0, 5.0], [5.0, 5.0], [0.06, 0.24]).Ks
    upper_ks, lower_ks = SOILS["sandy_clay_loam"].Ks, SOILS["clay_loam"].Ks
    assert abs(top - upper_ks) < abs(top - lower_ks)
    assert abs(bottom - lower_ks) < abs(bottom - upper_ks)


def test_unknown_variogram_model(samples: pd.DataFrame) -> None:
    with pytest.raises(InputError, match="variogram_model"):
        krige_soil_parameters(samples, [0.0], [0.0], variogram_model="gaussian")


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_random_samples_exact_and_bounded(seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = 8
    radius = FIELD_RADIUS_M * np.sqrt(rng.uniform(0.0, 1.0, count))
    angle = rng.uniform(0.0, 2 * np.pi, count)
    theta_s = rng.uniform(0.35, 0.5, count)
    frame = pd.DataFrame({
        "x_m": radius * np.cos(angle), "y_m": radius * np.sin(angle), "depth_m": 0.1,
        "Ks": 10 ** rng.uniform(-7, -5, count), "theta_s": theta_s,
        "theta_r": rng.uniform(0.0, 0.15, count), "alpha": rng.uniform(0.5, 10.0, count),
        "n": rng.uniform(1.05, 2.5, count),
    })
    at_samples = krige_soil_parameters(frame, frame["x_m"], frame["y_m"])
    x, y = field_points(spacing_m=12.5)
    inside = krige_soil_parameters(frame, x, y)
    for name in PARAMETERS:
        np.testing.assert_allclose(getattr(at_samples, name), frame[name], rtol=1e-8)
        values = getattr(inside, name)
        assert frame[name].min() * (1 - 1e-12) <= values.min()
        assert values.max() <= frame[name].max() * (1 + 1e-12)
    assert isinstance(inside, KrigedSoil) and (inside.theta_r < inside.theta_s).all()


def test_soil_classes_group_points_into_the_requested_number_of_soils(
    samples: pd.DataFrame,
) -> None:
    radius, angle = np.meshgrid(np.linspace(2.0, 48.0, 8), np.linspace(0, 2 * np.pi, 24,
                                                                        endpoint=False))
    x, y = (radius * np.cos(angle)).ravel(), (radius * np.sin(angle)).ravel()
    kriged = krige_soil_parameters(samples, x, y)
    soils = kriged.to_soil_classes(4)
    assert len(set(soils)) == 4
    ks = np.array([s.Ks for s in soils])
    assert ks.min() >= kriged.Ks.min() * (1 - 1e-9) and ks.max() <= kriged.Ks.max() * (1 + 1e-9)
    with pytest.raises(InputError, match="n_classes"):
        kriged.to_soil_classes(0)


@pytest.mark.parametrize("n_samples", range(1, MIN_KRIGING_SAMPLES))
def test_too_few_samples_to_krige(tmp_path: Path, n_samples: int) -> None:
    path = tmp_path / "s.csv"
    rows = ["0,0,0.1,loam", "10,0,0.1,clay_loam"][:n_samples]
    path.write_text("\n".join(["x_m,y_m,depth_m,soil", *rows]) + "\n")
    with pytest.raises(InputError) as info:
        krige_soil_parameters(load_soil_samples(path), [3.0], [1.0])
    assert info.value.source == str(path)
    assert f"{n_samples} soil sample(s); kriging needs at least 3" in str(info.value)


def test_soil_classes_no_more_than_distinct_kriged_soils(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    path.write_text("x_m,y_m,depth_m,soil\n0,0,0.1,loam\n10,0,0.1,loam\n0,10,0.1,loam\n")
    kriged = krige_soil_parameters(load_soil_samples(path), [3.0, -7.0, 5.0], [1.0, 2.0, 0.0])
    assert len(set(kriged.to_soil_classes(1))) == 1
    with pytest.raises(InputError) as info:
        kriged.to_soil_classes(2, source="scenario.toml [soil]")
    assert str(info.value) == ("scenario.toml [soil], column/parameter 'n_classes': 2 soil "
                               "classes asked, but the kriged field has 1 distinct soil(s); "
                               "must be between 1 and 1")
