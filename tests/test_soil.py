"""Van Genuchten–Mualem soil functions against known values and independent derivatives."""

from __future__ import annotations

import math

import numpy as np
import pyomo.environ as pyo
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pyomo_irr.errors import InputError
from pyomo_irr.soil import SOILS, VanGenuchten, get_soil, head_of_saturation

SOIL_NAMES = ["loam", "sandy_clay_loam", "clay_loam"]
H_GRID = -np.logspace(-3, 2, 60)  # −1e-3 … −100 m, log-spaced
VALID = {"theta_r": 0.078, "theta_s": 0.43, "alpha": 3.6, "n": 1.56, "Ks": 2.889e-6}

# DESIGN §2 reference table: Ks (m/s), θs, θr, α (1/m), n.
REFERENCE = {
    "loam": (2.889e-6, 0.43, 0.078, 3.6, 1.56),
    "sandy_clay_loam": (3.6388e-6, 0.39, 0.10, 5.9, 1.48),
    "clay_loam": (7.2223e-7, 0.41, 0.095, 1.9, 1.31),
}


def central_difference(f, h: np.ndarray) -> np.ndarray:
    """Central difference with a step relative to |h| (h < 0 stays negative)."""
    step = 1e-5 * np.abs(h)
    return (f(h + step) - f(h - step)) / (2.0 * step)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_reference_parameters_match_design_table(name: str) -> None:
    ks, theta_s, theta_r, alpha, n = REFERENCE[name]
    soil = SOILS[name]
    assert (soil.Ks, soil.theta_s, soil.theta_r, soil.alpha, soil.n) == (
        ks, theta_s, theta_r, alpha, n)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_saturation_values(name: str) -> None:
    soil = SOILS[name]
    assert float(soil.theta(0.0)) == pytest.approx(soil.theta_s, rel=1e-15)
    assert float(soil.conductivity(0.0)) == soil.Ks
    assert float(soil.theta(0.5)) == pytest.approx(soil.theta_s, rel=1e-15)
    assert float(soil.conductivity(0.5)) == soil.Ks
    assert float(soil.capacity(0.0)) == 0.0
    # Slightly unsaturated heads approach the saturated values continuously.
    assert float(soil.theta(-1e-9)) == pytest.approx(soil.theta_s, rel=1e-9)
    # Mualem K falls steeply just below saturation when n < 2 (1 − (α|h|)^(nm) term).
    assert float(soil.conductivity(-1e-9)) == pytest.approx(soil.Ks, rel=1e-2)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_dry_limit(name: str) -> None:
    """θ → θr like Δθ (α|h|)^(1−n) as h → −∞ (Se = (1 + a)^(−m) with a ≫ 1, mn = n − 1)."""
    soil = SOILS[name]
    theta = float(soil.theta(-1e8))
    assert theta > soil.theta_r
    assert theta - soil.theta_r < 1e-2 * (soil.theta_s - soil.theta_r)
    asymptote = (soil.theta_s - soil.theta_r) * (soil.alpha * 1e8) ** (1.0 - soil.n)
    assert theta - soil.theta_r == pytest.approx(asymptote, rel=1e-6)
    assert 0.0 <= float(soil.conductivity(-1e8)) < 1e-12 * soil.Ks


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_conductivity_monotone_increasing(name: str) -> None:
    soil = SOILS[name]
    h = -np.logspace(4, -4, 400)  # increasing heads from −1e4 m to −1e-4 m
    k = soil.conductivity(h)
    assert np.all(np.diff(k) > 0)
    assert np.all(np.diff(soil.theta(h)) > 0)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_capacity_is_derivative_of_theta(name: str) -> None:
    soil = SOILS[name]
    expected = central_difference(soil.theta, H_GRID)
    np.testing.assert_allclose(soil.capacity(H_GRID), expected, rtol=1e-6)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_conductivity_derivative(name: str) -> None:
    soil = SOILS[name]
    _, dk = soil.conductivity_and_derivative(H_GRID)
    expected = central_difference(soil.conductivity, H_GRID)
    np.testing.assert_allclose(dk, expected, rtol=1e-6)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_capacity_derivative(name: str) -> None:
    soil = SOILS[name]
    _, dc = soil.capacity_and_derivative(H_GRID)
    expected = central_difference(soil.capacity, H_GRID)
    np.testing.assert_allclose(dc, expected, rtol=1e-6)


@pytest.mark.parametrize("name", SOIL_NAMES)
def test_pyomo_expressions_match_numpy(name: str) -> None:
    soil = SOILS[name]
    model = pyo.ConcreteModel()
    model.h = pyo.Var(initialize=-1.0)
    theta_expr = soil.pyomo_theta(model.h)
    cap_expr = soil.pyomo_capacity(model.h)
    k_expr = soil.pyomo_conductivity(model.h)
    for h in H_GRID:
        model.h.set_value(float(h))
        for expr, reference in ((theta_expr, soil.theta(h)), (cap_expr, soil.capacity(h)),
                                (k_expr, soil.conductivity(h))):
            assert pyo.value(expr) == pytest.approx(float(reference), rel=1e-12)
        # The same functions evaluated on a plain float.
        assert pyo.value(soil.pyomo_conductivity(float(h))) == pytest.approx(
            float(soil.conductivity(h)), rel=1e-12)
        assert pyo.value(soil.pyomo_theta(float(h))) == pytest.approx(
            float(soil.theta(h)), rel=1e-12)


def test_loam_at_minus_one_metre_by_hand() -> None:
    """Closed-form van Genuchten (1980) eqs. for loam at h = −1 m, re-derived with ``math``.

    m = 1 − 1/n, a = (α|h|)^n, Se = (1 + a)^(−m), θ = θr + (θs − θr) Se,
    K = Ks √Se [1 − (1 − Se^(1/m))^m]² (Mualem l = 0.5).
    """
    theta_r, theta_s, alpha, n, ks = 0.078, 0.43, 3.6, 1.56, 2.889e-6
    m = 1.0 - 1.0 / n
    se = (1.0 + (alpha * 1.0) ** n) ** (-m)
    theta = theta_r + (theta_s - theta_r) * se
    k = ks * math.sqrt(se) * (1.0 - (1.0 - se ** (1.0 / m)) ** m) ** 2
    # By hand: 3.6^1.56 = exp(1.56 ln 3.6) = 7.376, m = 0.35897,
    # Se = 8.376^(−0.35897) = 0.46628, θ = 0.078 + 0.352·0.46628 = 0.24213.
    assert se == pytest.approx(0.46628, rel=1e-4)
    soil = SOILS["loam"]
    assert float(soil.theta(-1.0)) == pytest.approx(theta, rel=1e-12)
    assert float(soil.conductivity(-1.0)) == pytest.approx(k, rel=1e-10)
    assert float(soil.theta(-1.0)) == pytest.approx(0.24213, rel=1e-4)


@pytest.mark.parametrize(
    ("parameter", "value"),
    [("Ks", -1e-6), ("Ks", 0.0), ("theta_r", 0.5), ("n", 1.0), ("n", 0.8), ("alpha", 0.0),
     ("alpha", -1.0), ("Ks", float("nan")), ("alpha", float("nan")), ("theta_s", float("nan")),
     ("n", float("inf"))],
)
def test_invalid_parameters_raise(parameter: str, value: float) -> None:
    values = dict(VALID, **{parameter: value})
    with pytest.raises(InputError, match=parameter) as info:
        VanGenuchten(**values)
    assert info.value.column == parameter


def test_theta_r_not_below_theta_s_raises() -> None:
    with pytest.raises(InputError, match="theta"):
        VanGenuchten(**dict(VALID, theta_r=0.43, theta_s=0.43))


def test_unknown_soil_lists_known_ones() -> None:
    with pytest.raises(InputError) as info:
        get_soil("peat")
    message = str(info.value)
    assert "peat" in message
    for name in SOIL_NAMES:
        assert name in message


def test_get_soil_returns_reference() -> None:
    assert get_soil("clay_loam") is SOILS["clay_loam"]


@settings(max_examples=200, deadline=None)
@given(
    h=st.floats(min_value=-1e6, max_value=10.0, allow_nan=False),
    theta_r=st.floats(min_value=0.0, max_value=0.3),
    dtheta=st.floats(min_value=0.01, max_value=0.6),
    alpha=st.floats(min_value=0.1, max_value=20.0),
    n=st.floats(min_value=1.05, max_value=4.0),
    ks=st.floats(min_value=1e-9, max_value=1e-3),
)
def test_bounds_property(h, theta_r, dtheta, alpha, n, ks) -> None:
    soil = VanGenuchten(theta_r=theta_r, theta_s=min(theta_r + dtheta, 1.0), alpha=alpha, n=n,
                        Ks=ks)
    theta = float(soil.theta(h))
    k = float(soil.conductivity(h))
    assert soil.theta_r <= theta <= soil.theta_s
    assert 0.0 <= k <= soil.Ks
    assert float(soil.capacity(h)) >= 0.0


@pytest.mark.parametrize("name", sorted(SOILS))
def test_head_of_saturation_inverts_effective_saturation(name: str) -> None:
    soil = get_soil(name)
    h = -np.logspace(-3, 3, 61)
    se = soil.effective_saturation(h)
    np.testing.assert_allclose(head_of_saturation(se, soil.alpha, soil.n), h, rtol=1e-9)
    # at and beyond the ends: saturation gives 0 m, a vanishing saturation a finite dry head
    assert head_of_saturation(1.0, soil.alpha, soil.n) == 0.0
    assert head_of_saturation(1.5, soil.alpha, soil.n) == 0.0
    assert np.isfinite(head_of_saturation(0.0, soil.alpha, soil.n))
