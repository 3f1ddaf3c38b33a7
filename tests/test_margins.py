"""Tests of the measured margins (spread, fall, bias) of :mod:`pyomo_irr.margins`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.margins import SAFETY_M, MeasuredMargins, expected_low_of_noise
from pyomo_irr.richards import RichardsModel
from pyomo_irr.soil import get_soil

HOUR = 3600.0
THRESHOLD_M = -3.1
LOAM = get_soil("loam")


@pytest.fixture(scope="module")
def margins_of_two_outputs(small_grid: CylindricalGrid,
                           make_model: Callable[..., RichardsModel]
                           ) -> Callable[[], MeasuredMargins]:
    """Uniform loam; output 0 holds nodes 0 and 1, output 1 node 2; irrigations last 24 h."""
    model = make_model(small_grid, "loam")
    return lambda: MeasuredMargins(model, [np.array([0, 1]), np.array([2])], 24 * HOUR,
                                   THRESHOLD_M)


def heads_of(*values: float) -> np.ndarray:
    """Heads of the small grid's 96 nodes: ``values`` on the first nodes, −1 m elsewhere."""
    heads = np.full(96, -1.0)
    heads[:len(values)] = values
    return heads


def margin_of(deficit: float) -> float:
    """The head above the threshold that holds ``deficit`` of loam's water, plus the safety."""
    floor = LOAM.theta(THRESHOLD_M) + deficit
    heads = -np.logspace(-3, 2, 200001)
    return float(np.interp(floor, LOAM.theta(heads)[::-1], heads[::-1])) - THRESHOLD_M + SAFETY_M


def test_spread_is_the_water_the_driest_node_lacks_held_at_the_threshold(
        margins_of_two_outputs: Callable[[], MeasuredMargins]) -> None:
    margins = margins_of_two_outputs()
    heads = heads_of(-2.0, -2.3, -1.0)
    spread = float(LOAM.theta(-2.1) - LOAM.theta(-2.3))
    np.testing.assert_allclose(margins.everywhere_m([-2.1, -1.0], heads),
                               [margin_of(spread), SAFETY_M], rtol=1e-4)
    # The same water is worth more head at the drier threshold than where it was measured.
    assert margins.everywhere_m([-2.1, -1.0], heads)[0] > 0.2 + SAFETY_M
    # A cluster head below its driest node (a measurement quirk) gives the safety alone.
    np.testing.assert_allclose(margins.everywhere_m([-2.5, -1.2], heads), SAFETY_M)
    # Nothing learned yet: the next start's margin is the spread's, with no drift.
    start, drift = margins.next_start_m(0.0, [-2.1, -1.0], heads)
    np.testing.assert_allclose(start, margins.everywhere_m([-2.1, -1.0], heads))
    np.testing.assert_array_equal(drift, [0.0, 0.0])


def test_fall_is_the_water_a_node_loses_within_the_event(
        margins_of_two_outputs: Callable[[], MeasuredMargins]) -> None:
    margins = margins_of_two_outputs()
    times = np.arange(0.0, 40.0) * HOUR
    start = 2 * HOUR
    # node 1 dries 0.3 m in the first 9 h of the event, then recovers; node 2 only rises
    node1 = np.where(times < start, -2.0,
                     -2.0 - 0.3 * np.minimum(times - start, 9 * HOUR) / (9 * HOUR))
    node1 = np.where(times > start + 9 * HOUR, -2.3 + 0.1 * (times - start - 9 * HOUR) / HOUR,
                     node1)
    record = np.tile(heads_of(-1.0), (times.size, 1))
    record[:, 1] = node1
    record[:, 2] = -1.0 + 1e-3 * times / HOUR
    record[int((start + 30 * HOUR) / HOUR), 1] = -5.0  # after the event's 24 h: not counted
    margins.observe(times, record, start)
    lost = float(LOAM.theta(-2.0) - LOAM.theta(-2.3))
    np.testing.assert_allclose(margins.fall_theta, [lost, 0.0], atol=1e-12)
    heads = heads_of(-1.0, -1.0, -1.0)
    np.testing.assert_allclose(margins.next_start_m(0.0, [-1.0, -1.0], heads)[0],
                               [margin_of(lost), SAFETY_M], rtol=1e-4)
    margins.observe(times, record, 100 * HOUR)  # no record of that event: the last fall stays
    np.testing.assert_allclose(margins.fall_theta, [lost, 0.0], atol=1e-12)


def test_drift_is_learned_at_the_predicted_time_and_state_round_trips(
        margins_of_two_outputs: Callable[[], MeasuredMargins]) -> None:
    margins = margins_of_two_outputs()
    heads = heads_of(-2.0, -2.0, -1.0)
    y = [-2.0, -1.0]
    # Two days ago the check expected output 0 wetter than it is, output 1 drier.
    margins.predict(5 * HOUR, [-1.9, -1.2], elapsed_s=48 * HOUR)
    per_day = float(LOAM.theta(-1.9) - LOAM.theta(-2.0)) / 2.0
    start, drift = margins.next_start_m(5 * HOUR, y, heads)
    np.testing.assert_allclose(margins.drift_theta_per_day, [per_day, 0.0])
    # The next irrigation (1 day) drifts before the dry-down starts; each day of it adds more.
    np.testing.assert_allclose(start, [margin_of(per_day), SAFETY_M], rtol=1e-4)
    np.testing.assert_allclose(drift, [margin_of(2 * per_day) - margin_of(per_day), 0.0],
                               rtol=1e-3, atol=1e-9)
    # No prediction for another time: the learned rate holds.
    np.testing.assert_allclose(margins.next_start_m(9 * HOUR, y, heads)[0], start)
    with pytest.raises(ValueError, match="elapsed_s"):
        margins.predict(5 * HOUR, y, elapsed_s=0.0)
    margins.fall_theta = np.array([0.01, 0.002])
    margins.predict(30 * HOUR, [-1.95, -1.0], elapsed_s=24 * HOUR)
    copy = margins_of_two_outputs()
    copy.restore(margins.state())
    for t_s in (30 * HOUR, 40 * HOUR):
        for mine, theirs in zip(copy.next_start_m(t_s, y, heads),
                                margins.next_start_m(t_s, y, heads), strict=True):
            np.testing.assert_array_equal(mine, theirs)


def test_every_output_needs_a_root_node(small_grid: CylindricalGrid,
                                        make_model: Callable[..., RichardsModel]) -> None:
    with pytest.raises(ValueError, match="root-zone node"):
        MeasuredMargins(make_model(small_grid, "loam"), [np.array([0]), np.array([], dtype=int)],
                        3600.0, THRESHOLD_M)


def test_noise_low_is_the_expected_minimum_of_noisy_heads() -> None:
    rng = np.random.default_rng(3)
    for k in (4, 16, 64):
        sampled = -rng.normal(0.0, 0.01, (20000, k)).min(axis=1).mean()
        assert expected_low_of_noise(k, 0.01) == pytest.approx(sampled, rel=0.03)
    assert expected_low_of_noise(1, 0.01) == 0.0
    assert expected_low_of_noise(64, 0.0) == 0.0


def test_noise_does_not_count_as_spread(small_grid: CylindricalGrid,
                                        make_model: Callable[..., RichardsModel]) -> None:
    model = make_model(small_grid, "loam")
    nodes = np.arange(64)
    quiet = MeasuredMargins(model, [nodes], 24 * HOUR, THRESHOLD_M)
    noisy = MeasuredMargins(model, [nodes], 24 * HOUR, THRESHOLD_M, noise_m=0.01)
    rng = np.random.default_rng(5)
    heads = np.full(96, -2.0)
    heads[:64] += rng.normal(0.0, 0.01, 64)  # alike heads, measured with 1 cm of noise
    assert quiet.everywhere_m([-2.0], heads)[0] > SAFETY_M + 0.02  # reads the noise as spread
    assert noisy.everywhere_m([-2.0], heads)[0] < SAFETY_M + 0.01
