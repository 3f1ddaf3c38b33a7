"""Measured margins that keep a root-zone cluster's driest node above the stress threshold.

The reduced model sees each cluster's head, the revolution-averaged input of its ring and an
immediate response; the field does not. A cluster's driest node lies below the cluster's head
(its *spread*), and where an irrigation starts it keeps drying until the arm has passed over
it and the water has soaked down to the root layer (its *fall*): on scenario 2's coarse patch,
0.08 m and 0.25–0.27 m of head, over the 9 h the first revolution and the infiltration take.
The model's prediction also drifts from the measured head over a dry-down (its *drift*, 0.05 m
there over 3.4 days; 0.4 m in six days of scenario 3's top layer, which evaporation dries
faster than the model).

:class:`MeasuredMargins` measures the three per output cluster ``q`` of the horizon model as
water contents, since a node loses about the same water before the water reaches it whatever
its head, while the head that water is worth grows as the soil dries. With ``y_q`` the
cluster's head, ``i`` its driest root-zone node now and ``θ_i`` that node's retention curve:

.. math::

    d^{spread}_q = \\theta_i(y_q) - \\theta_i(h_i), \\quad
    d^{fall}_q = \\max_{k\\in N_q}\\big(\\theta_k(h_k(t_e))
        - \\min_{t_e\\le t\\le t_e+D}\\theta_k(h_k(t))\\big), \\quad
    r_q = \\frac{\\theta_i(\\hat y_q) - \\theta_i(y_q)}{t - t_p},

each clipped at 0 (``h_i`` raised by the expected low of the measurement noise over ``N_q``,
:func:`expected_low_of_noise`, so that noise does not count as spread; ``N_q`` the cluster's
root-zone nodes, ``t_e`` the last event's start, ``D`` its duration, ``ŷ_q`` the head the plan
check predicted at ``t_p`` for now: ``r_q`` is the water per day the model's prediction lost
against the field). A deficit ``d`` is held
above the stress threshold ``A_lb`` as the head margin ``θ_i^{-1}(θ_i(A_lb) + d) − A_lb``
plus a safety of :data:`SAFETY_M`: ``σ_q`` for the spread, at every point of the horizon, and,
where its second irrigation starts, ``μ_q + γ_q T`` for the spread, the fall and the drift
``r_q (D + T)`` over the ``D + T`` from now to that start
(:meth:`~pyomo_irr.scheduler.HorizonScheduler.solve`'s ``actual_margin_m``,
``next_start_margin_m`` and ``next_start_drift_m_per_day``; ``γ_q`` is the secant of the head
margin over one day's drift), so that the driest node, not only the cluster's mean, stays
above the threshold, through the next event's first hours too. The margins are learned from
the field's own record, as offset-free MPC learns a disturbance: they grow where the field
dries faster than the model, and are the safety alone where the model is right.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import norm

from pyomo_irr.richards import RichardsModel
from pyomo_irr.units import SECONDS_PER_DAY

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: How close (s) a decision must come to the time a prediction was made for to use it.
PREDICTION_MATCH_S = 120.0
#: Added to every margin (m): the next event's fall, spread and drift are not exactly those
#: measured. On scenario 2, with margins in head terms, the driest node ended up to 2.2 cm
#: below the stress threshold without it, and 0.8 cm below in one event with 2 cm.
SAFETY_M = 0.03


def expected_low_of_noise(k: int, noise_m: float) -> float:
    """How far (m) the lowest of ``k`` heads with independent Gaussian noise of standard
    deviation ``noise_m`` lies below the lowest true head, in expectation, when the heads are
    alike: ``noise_m`` times the expected maximum of ``k`` standard normals (Blom's
    approximation ``Φ⁻¹((k − 0.375)/(k + 0.25))``; 0 for one head)."""
    if k < 2 or noise_m <= 0:
        return 0.0
    return float(noise_m * norm.ppf((k - 0.375) / (k + 0.25)))


def expected_lows_of_noise(output_nodes: Sequence[ArrayLike], noise_m: float) -> FloatArray:
    """:func:`expected_low_of_noise` of each output cluster's nodes (m), in output order."""
    return np.array([expected_low_of_noise(np.size(nodes), noise_m) for nodes in output_nodes])


class MeasuredMargins:
    """Per-output margins above the stress threshold, measured on the field.

    Parameters
    ----------
    model : RichardsModel
        The field's model: each node's retention curve.
    output_nodes : sequence of int arrays
        Root-zone nodes (state indices) of each output cluster, in output order.
    irrigation_s : float
        Duration of an irrigation (s): the window after its start in which the fall is read.
    threshold_m : float
        The stress threshold ``A_lb`` (m), the actual zone's lower limit.
    noise_m : float, default=0
        Standard deviation of the measurement noise on each head (m): the lowest of ``k``
        noisy heads lies, in expectation, :func:`expected_low_of_noise` below the driest
        node's true head, which the spread does not count.
    """

    def __init__(self, model: RichardsModel, output_nodes: Sequence[ArrayLike],
                 irrigation_s: float, threshold_m: float, noise_m: float = 0.0) -> None:
        self.model = model
        self.output_nodes = [np.asarray(nodes, dtype=np.int64) for nodes in output_nodes]
        if any(nodes.size == 0 for nodes in self.output_nodes):
            raise ValueError("every output cluster needs at least one root-zone node")
        self.irrigation_s = float(irrigation_s)
        self.threshold_m = float(threshold_m)
        self.noise_low_m = expected_lows_of_noise(self.output_nodes, noise_m)
        self.fall_theta = np.zeros(len(self.output_nodes))
        self.drift_theta_per_day = np.zeros(len(self.output_nodes))
        self._predicted: tuple[float, FloatArray, float] | None = None

    def driest_nodes(self, heads_m: FloatArray) -> IntArray:
        """State index of each output's driest root-zone node."""
        return np.array([nodes[np.argmin(heads_m[nodes])] for nodes in self.output_nodes])

    def _margin_m(self, nodes: IntArray, deficit: FloatArray) -> FloatArray:
        """Head margin above the threshold that holds ``deficit`` (m³/m³) at ``nodes``."""
        at_threshold = self.model.theta_at(np.full(nodes.size, self.threshold_m), nodes)
        floor = self.model.head_of_theta(at_threshold + np.maximum(deficit, 0.0), nodes)
        return np.maximum(floor - self.threshold_m, 0.0) + SAFETY_M

    def _spread(self, output_heads_m: FloatArray, heads_m: FloatArray
                ) -> tuple[IntArray, FloatArray]:
        nodes = self.driest_nodes(heads_m)
        driest = np.minimum(heads_m[nodes] + self.noise_low_m, output_heads_m)
        deficit = (self.model.theta_at(output_heads_m, nodes)
                   - self.model.theta_at(driest, nodes))
        return nodes, np.maximum(deficit, 0.0)

    def everywhere_m(self, output_heads_m: ArrayLike, heads_m: FloatArray) -> FloatArray:
        """``σ_q`` (m, ≥ :data:`SAFETY_M`): the spread now, as a margin at the threshold."""
        nodes, spread = self._spread(np.asarray(output_heads_m, dtype=float), heads_m)
        return self._margin_m(nodes, spread)

    def next_start_m(self, t_s: float, output_heads_m: ArrayLike, heads_m: FloatArray
                     ) -> tuple[FloatArray, FloatArray]:
        """``μ_q`` (m, ≥ :data:`SAFETY_M`) and ``γ_q`` (m/day, ≥ 0) at a decision at ``t_s``:
        the spread now, the last event's fall and the drift over the next irrigation, and
        the head margin each day of dry-down adds. The drift rate is learned here from the
        prediction made for ``t_s``; without one the last rate holds."""
        y = np.asarray(output_heads_m, dtype=float)
        nodes, deficit = self._spread(y, heads_m)
        if self._predicted is not None and abs(self._predicted[0] - t_s) <= PREDICTION_MATCH_S:
            _, predicted, elapsed_s = self._predicted
            lost = self.model.theta_at(predicted, nodes) - self.model.theta_at(y, nodes)
            self.drift_theta_per_day = np.maximum(lost, 0.0) * SECONDS_PER_DAY / elapsed_s
        deficit = deficit + self.fall_theta + self.drift_theta_per_day * (
            self.irrigation_s / SECONDS_PER_DAY)
        margin = self._margin_m(nodes, deficit)
        per_day = self._margin_m(nodes, deficit + self.drift_theta_per_day) - margin
        return margin, np.maximum(per_day, 0.0)

    def predict(self, t_s: float, output_heads_m: ArrayLike, elapsed_s: float) -> None:
        """Remember the output heads the plan check predicts for the decision at ``t_s``,
        ``elapsed_s`` after the decision that predicts them."""
        if not elapsed_s > 0:
            raise ValueError(f"a prediction needs elapsed_s > 0, got {elapsed_s}")
        self._predicted = (float(t_s), np.asarray(output_heads_m, dtype=float).copy(),
                           float(elapsed_s))

    def observe(self, times_s: ArrayLike, heads_m: FloatArray, event_start_s: float) -> None:
        """Read each output's fall over the first ``irrigation_s`` of the event starting at
        ``event_start_s`` from the field's record (``heads_m`` (T, n)); a record without that
        window leaves the last fall."""
        times = np.asarray(times_s, dtype=float)
        window = (times >= event_start_s) & (times <= event_start_s + self.irrigation_s)
        if not window.any():
            return
        record = np.asarray(heads_m)[window]
        falls = []
        for nodes in self.output_nodes:
            theta = self.model.theta_at(record[:, nodes], nodes)
            falls.append(float(np.max(theta[0] - theta.min(axis=0))))
        self.fall_theta = np.maximum(np.array(falls), 0.0)

    def state(self) -> dict[str, Any]:
        """The last fall, drift rate and prediction (JSON data and arrays)."""
        predicted = None if self._predicted is None else {
            "t_s": self._predicted[0], "heads_m": self._predicted[1],
            "elapsed_s": self._predicted[2]}
        return {"fall_theta": self.fall_theta.copy(),
                "drift_theta_per_day": self.drift_theta_per_day.copy(), "predicted": predicted}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.fall_theta = np.asarray(state["fall_theta"], dtype=float).copy()
        self.drift_theta_per_day = np.asarray(state["drift_theta_per_day"], dtype=float).copy()
        predicted = state["predicted"]
        self._predicted = None if predicted is None else (
            float(predicted["t_s"]), np.asarray(predicted["heads_m"], dtype=float).copy(),
            float(predicted["elapsed_s"]))
