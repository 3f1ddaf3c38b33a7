"""Crop: Feddes reduction, FAO-56 Kc curve, ET partition and FAO-33 yield."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pyomo.environ as pyo
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, Crop, get_crop
from pyomo_irr.errors import InputError

MM_DAY = 1e-3 / 86400.0  # m/s per mm/day, written out independently


_GRASS = get_crop("grass")


@pytest.fixture(scope="module")
def grass() -> Crop:
    return get_crop("grass")


def test_crops_load() -> None:
    grass, lettuce = get_crop("grass"), get_crop("lettuce")
    # Feddes grass (Wesseling et al. 1991): −10, −25, −200, −800, −8000 cm.
    assert (grass.feddes_h1_m, grass.feddes_h2_m, grass.feddes_h3_high_m,
            grass.feddes_h3_low_m, grass.feddes_h4_m) == (-0.10, -0.25, -2.0, -8.0, -80.0)
    # FAO-56 Table 12 lettuce Kc and Table 11 stage lengths.
    assert (lettuce.kc_ini, lettuce.kc_mid, lettuce.kc_end) == (0.70, 1.00, 0.95)
    assert lettuce.stage_days == (20, 30, 15, 10)
    assert MM_PER_DAY_TO_M_PER_S == pytest.approx(MM_DAY, rel=1e-15)


def test_unknown_crop_raises() -> None:
    with pytest.raises(InputError, match="grass"):
        get_crop("maize_xyz")


def test_feddes_alpha_thresholds(grass: Crop) -> None:
    tp = 5.0 * MM_DAY  # at Tp_high, h3 = h3_high = −2 m
    h = np.array([0.0, -0.05, -0.10, -0.175, -0.25, -1.0, -2.0, -41.0, -80.0, -100.0])
    expected = np.array([0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(grass.feddes_alpha(h, tp), expected, atol=1e-12)
    # Quarter points of the ramps.
    assert float(grass.feddes_alpha(-0.1375, tp)) == pytest.approx(0.25)
    assert float(grass.feddes_alpha(-2.0 - 0.75 * 78.0, tp)) == pytest.approx(0.25)


def test_feddes_derivative_is_slope(grass: Crop) -> None:
    tp = 5.0 * MM_DAY
    _, d = grass.feddes_alpha_and_derivative(np.array([-0.2, -1.0, -10.0, -90.0, 0.5]), tp)
    np.testing.assert_allclose(d, [-1 / 0.15, 0.0, 1 / 78.0, 0.0, 0.0], rtol=1e-12)


def test_h3_interpolation(grass: Crop) -> None:
    # h3 = h3_low (−8 m) at Tp <= 1 mm/d, h3_high (−2 m) at Tp >= 5 mm/d, linear in between.
    tp_mm = np.array([0.0, 1.0, 2.0, 3.0, 5.0, 7.0])
    np.testing.assert_allclose(grass.h3(tp_mm * MM_DAY), [-8.0, -8.0, -6.5, -5.0, -2.0, -2.0],
                               rtol=1e-12)
    # At Tp = 3 mm/d (h3 = −5 m) α is 1 at −4.9 m and (−40 + 80)/75 at −40 m.
    assert float(grass.feddes_alpha(-4.9, 3.0 * MM_DAY)) == 1.0
    assert float(grass.feddes_alpha(-40.0, 3.0 * MM_DAY)) == pytest.approx(40.0 / 75.0)


def _smooth_error_bound(crop: Crop, h: np.ndarray, h3: float, width: float) -> np.ndarray:
    """Tail bound of the sqrt-smoothed clip.

    With g(y) = sqrt(y² + w²) − |y| ∈ (0, w²/(2|y|)], the smooth clip of a ramp of length L
    differs from the exact one by at most w_h²/(4 d L) at head distance d from its nearer kink
    (w_h the width in m); α is a product of two clips in [0, 1], so the errors add.
    """
    bound = np.zeros_like(h)
    for top, bottom in ((crop.feddes_h1_m, crop.feddes_h2_m), (h3, crop.feddes_h4_m)):
        d = np.minimum(np.abs(h - top), np.abs(h - bottom))
        bound += width**2 / (4.0 * d * (top - bottom))
    return bound


def _far_from_kinks(crop: Crop, h: np.ndarray, h3: float, width: float) -> np.ndarray:
    kinks = np.array([crop.feddes_h1_m, crop.feddes_h2_m, h3, crop.feddes_h4_m])
    return np.min(np.abs(h[:, None] - kinks[None, :]), axis=1) >= 5.0 * width


@pytest.mark.parametrize("name", ["grass", "lettuce"])
def test_smooth_alpha_close_to_exact(name: str) -> None:
    crop = get_crop(name)
    width = 0.02
    h3 = crop.feddes_h3_high_m
    h = -np.concatenate([np.linspace(-0.5, 5.0, 2001), np.linspace(5.0, 120.0, 2001)])
    keep = _far_from_kinks(crop, h, h3, width)
    h = h[keep]
    tp = crop.feddes_tp_high_mm_per_day * MM_DAY
    error = np.abs(crop.feddes_alpha_smooth(h, h3, width) - crop.feddes_alpha(h, tp))
    assert np.all(error <= _smooth_error_bound(crop, h, h3, width) * (1 + 1e-9) + 1e-15)
    # 1e-3 holds wherever the short (0.15 m) wet ramp's tails have decayed: 1 m or more below
    # h2 (plateau, dry ramp, below wilting). Within ~1 m of the wet ramp, including ponded
    # heads h > h1, it does not: at 5 widths the tail is ≈ 4e-3 … 7e-3 (bound above).
    dry_side = h < crop.feddes_h2_m - 1.0
    assert dry_side.sum() > 1000
    assert np.max(error[dry_side]) < 1e-3


def test_smooth_alpha_error_decays_like_bound(grass: Crop) -> None:
    # The tail is algebraic: at 5 widths (0.1 m) below h2 the error is about
    # w²/(4·0.1·0.15) − w²/(4·0.25·0.15) ≈ 4e-3; it is attained to within 20 %.
    h3, width = grass.feddes_h3_high_m, 0.02
    err = 1.0 - float(grass.feddes_alpha_smooth(-0.35, h3, width))
    expected = width**2 / (4 * 0.15) * (1 / 0.1 - 1 / 0.25)
    assert err == pytest.approx(expected, rel=0.2)


@settings(max_examples=300, deadline=None)
@given(h=st.floats(min_value=-1e4, max_value=10.0, allow_nan=False),
       width=st.floats(min_value=1e-4, max_value=0.5),
       h3=st.floats(min_value=-8.0, max_value=-2.0))
def test_smooth_alpha_in_unit_interval(h: float, width: float, h3: float) -> None:
    alpha = float(_GRASS.feddes_alpha_smooth(h, h3, width))
    # [0, 1] up to round-off: far below h4 the clip ½(√(x²+w²) − √((x−1)²+w²) + 1) cancels
    # and can come out at −7e-15 (found by hypothesis at h = −9279 m, w = 1e-4 m).
    assert -1e-12 <= alpha <= 1.0 + 1e-12


def test_pyomo_smooth_alpha_equals_numpy(grass: Crop) -> None:
    m = pyo.ConcreteModel()
    m.h = pyo.Var(initialize=-1.0)
    expr = grass.pyomo_feddes_alpha(m.h, -3.0, 0.02)
    for h in np.concatenate([-np.logspace(-3, 2.2, 80), [0.0, 0.3]]):
        m.h.set_value(float(h))
        assert pyo.value(expr) == pytest.approx(
            float(grass.feddes_alpha_smooth(h, -3.0, 0.02)), rel=1e-12, abs=1e-300)


def test_kc_curve(grass: Crop) -> None:
    lettuce = get_crop("lettuce")
    # Stages 20 / 30 / 15 / 10 days: initial [0, 20], development [20, 50], mid [50, 65],
    # late [65, 75] (FAO-56 Fig. 25).
    days = np.array([0.0, 10.0, 20.0, 35.0, 50.0, 57.5, 65.0, 70.0, 75.0, 90.0])
    expected = [0.70, 0.70, 0.70, 0.85, 1.00, 1.00, 1.00, 0.975, 0.95, 0.95]
    np.testing.assert_allclose(lettuce.kc(days), expected, rtol=1e-12)
    np.testing.assert_allclose(grass.kc([0.0, 10.0, 20.0, 30.0, 200.0]),
                               [0.90, 0.90, 0.925, 0.95, 0.95], rtol=1e-12)


def test_lai_curve() -> None:
    lettuce = get_crop("lettuce")
    np.testing.assert_allclose(lettuce.lai([0.0, 20.0, 35.0, 50.0, 70.0]),
                               [0.3, 0.3, 1.65, 3.0, 3.0], rtol=1e-12)


def test_et_partition(grass: Crop) -> None:
    etp = np.array([0.0, 2.0, 5.0]) * MM_DAY
    lai = np.array([0.0, 1.0, 2.88])
    tp, ev = grass.partition_et(etp, lai)
    np.testing.assert_allclose(ev, etp * np.exp(-0.623 * lai), rtol=1e-14)
    np.testing.assert_allclose(tp + ev, etp, rtol=1e-14)
    assert ev[1] == pytest.approx(2.0 * MM_DAY * 0.536370, rel=1e-5)  # exp(−0.623) = 0.53637
    assert tp[0] == 0.0 and ev[0] == 0.0


def test_yield_deficiency(grass: Crop) -> None:
    alpha = np.array([1.0, 0.5, 0.8, 0.0, 1.0, 0.9])
    dt = 3600.0
    loss = grass.yield_deficiency(alpha, np.full(alpha.size, dt), alpha.size * dt)
    assert loss == pytest.approx(1.1 * np.mean(1.0 - alpha), rel=1e-14)
    assert loss == pytest.approx(1.1 * 1.8 / 6.0, rel=1e-14)
    assert grass.yield_deficiency(np.ones(4), np.full(4, dt), 4 * dt) == 0.0


@pytest.mark.parametrize(
    "override",
    [{"feddes_h2_m": -0.05}, {"feddes_h3_high_m": -0.2}, {"feddes_h4_m": -5.0},
     {"feddes_h3_low_m": -1.0}, {"feddes_h1_m": 0.5}],
)
def test_bad_feddes_order_raises(grass: Crop, override: dict) -> None:
    values = dict(asdict(grass), **override)
    with pytest.raises(InputError, match="Feddes"):
        Crop(**values)
    with pytest.raises(InputError):
        get_crop("grass", **override)


def test_bad_root_depth_raises(grass: Crop) -> None:
    with pytest.raises(InputError, match="root_depth_m"):
        Crop(**dict(asdict(grass), root_depth_m=0.0))
    assert math.isclose(grass.root_depth_m, 0.30)
