"""The pivot delivers the requested depth per revolution to every sector of every ring."""

import numpy as np
import pytest

from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.pivot import IrrigationEvent, Pivot


@pytest.fixture
def pivot():
    return Pivot(CylindricalGrid(nr=3, ntheta=8, nz=2), revolution_s=8 * 3600.0)


def delivered_depth(pivot, events, t0, t1):
    """Integrate the piecewise-constant surface input exactly between its switch times."""
    times = np.concatenate([[t0], pivot.switch_times(events, t0, t1), [t1]])
    depth = np.zeros(pivot.grid.n_surface)
    for a, b in zip(times[:-1], times[1:], strict=True):
        depth += pivot.surface_input(0.5 * (a + b), events) * (b - a)
    return depth


def test_depth_per_revolution_is_rate_times_revolution(pivot):
    rates = (1e-7, 2e-7, 4e-7)
    event = IrrigationEvent(3600.0, 2 * pivot.revolution_s, rates)
    depth = delivered_depth(pivot, [event], 0.0, 3 * pivot.revolution_s)
    expected = np.repeat(np.asarray(rates) * 2 * pivot.revolution_s, pivot.grid.ntheta)
    np.testing.assert_allclose(depth, expected, rtol=1e-12)
    np.testing.assert_allclose(event.depth_m(), np.asarray(rates) * 2 * pivot.revolution_s)


def test_only_the_active_sector_is_watered(pivot):
    event = IrrigationEvent(0.0, pivot.revolution_s, (1e-7, 1e-7, 1e-7))
    t = 2.5 * pivot.sector_s
    u = pivot.surface_input(t, [event]).reshape(pivot.grid.nr, pivot.grid.ntheta)
    assert pivot.active_sector(t, event) == 2
    assert np.count_nonzero(u) == pivot.grid.nr
    np.testing.assert_allclose(u[:, 2], pivot.grid.ntheta * 1e-7)
    lower, upper = pivot.bounds(t, event, 4e-7)
    assert np.all(lower == 0) and np.count_nonzero(upper) == pivot.grid.nr
    assert pivot.active_sector(pivot.revolution_s + 1.0, event) is None


def test_switch_times_are_sector_boundaries(pivot):
    event = IrrigationEvent(100.0, pivot.revolution_s, (1e-7,) * 3)
    times = pivot.switch_times([event], 0.0, 1e6)
    np.testing.assert_allclose(times, 100.0 + pivot.sector_s * np.arange(pivot.grid.ntheta + 1))


def test_bad_events_are_rejected(pivot):
    with pytest.raises(InputError, match="duration"):
        IrrigationEvent(0.0, 0.0, (1e-7,) * 3)
    with pytest.raises(InputError, match="rate"):
        IrrigationEvent(0.0, 10.0, (-1e-7, 0.0, 0.0))
    with pytest.raises(InputError, match="sprinklers"):
        pivot.check_event(IrrigationEvent(0.0, 10.0, (1e-7,) * 2))
