"""Measured margins between a root-zone cluster's head and its driest node's stress.

The reduced model sees each cluster's head, the revolution-averaged input of its ring and an
immediate response; the field does not. A cluster's driest node lies below the cluster's head
(its *spread*), and where an irrigation starts it keeps drying until the arm has passed over
it and the water has soaked down to the root layer (its *fall*): on scenario 2's coarse patch,
0.08 m and 0.25–0.27 m of head, over the 9 h the first revolution and the infiltration take.
The model's dry-down prediction also drifts from the measured head (its *bias*, 0.05 m there).

:class:`MeasuredMargins` measures the three per output cluster ``q`` of the horizon model as
water contents, since a node loses about the same water before the water reaches it whatever
its head, while the head that water is worth grows as the soil dries. With ``y_q`` the
cluster's head, ``i`` its driest root-zone node now and ``θ_i`` that node's retention curve:

.. math::

    d^{spread}_q = \\theta_i(y_q) - \\theta_i(h_i), \\quad
    d^{fall}_q = \\max_{k\\in N_q}\\big(\\theta_k(h_k(t_e))
        - \\min_{t_e\\le t\\le t_e+D}\\theta_k(h_k(t))\\big), \\quad
    d^{bias}_q = \\theta_i(\\hat y_q) - \\theta_i(y_q),

each clipped at 0 (``N_q`` the cluster's root-zone nodes, ``t_e`` the last event's start,
``D`` its duration, ``ŷ_q`` the head the applied plan predicted for now). A deficit ``d`` is
held above the stress threshold ``A_lb`` as the head margin
``θ_i^{-1}(θ_i(A_lb) + d) − A_lb`` plus a safety of :data:`SAFETY_M`: ``σ_q`` for the
spread, at every point of the horizon, and ``μ_q`` for the three together, where its second
irrigation starts (:meth:`~pyomo_irr.scheduler.HorizonScheduler.solve`'s ``actual_margin_m``
and ``next_start_margin_m``), so that the driest node, not only the cluster's mean, stays
above the threshold, through the next event's first hours too. The margins are learned from
the field's own record, as offset-free MPC learns a disturbance: they grow where the field
dries faster than the model, and are the safety alone where the model is right.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.richards import RichardsModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: How close (s) a decision must come to the time a prediction was made for to use it.
PREDICTION_MATCH_S = 120.0
#: Added to every margin (m): the next event's fall, spread and bias are not exactly those
#: measured. On scenario 2, with margins in head terms, the driest node ended up to 2.2 cm
#: below the stress threshold without it, and 0.8 cm below in one event with 2 cm.
SAFETY_M = 0.03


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
    """

    def __init__(self, model: RichardsModel, output_nodes: Sequence[ArrayLike],
                 irrigation_s: float, threshold_m: float) -> None:
        self.model = model
        self.output_nodes = [np.asarray(nodes, dtype=np.int64) for nodes in output_nodes]
        if any(nodes.size == 0 for nodes in self.output_nodes):
            raise ValueError("every output cluster needs at least one root-zone node")
        self.irrigation_s = float(irrigation_s)
        self.threshold_m = float(threshold_m)
        self.fall_theta = np.zeros(len(self.output_nodes))
        self._predicted: tuple[float, FloatArray] | None = None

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
        deficit = (self.model.theta_at(output_heads_m, nodes)
                   - self.model.theta_at(heads_m[nodes], nodes))
        return nodes, np.maximum(deficit, 0.0)

    def everywhere_m(self, output_heads_m: ArrayLike, heads_m: FloatArray) -> FloatArray:
        """``σ_q`` (m, ≥ :data:`SAFETY_M`): the spread now, as a margin at the threshold."""
        nodes, spread = self._spread(np.asarray(output_heads_m, dtype=float), heads_m)
        return self._margin_m(nodes, spread)

    def next_start_m(self, t_s: float, output_heads_m: ArrayLike,
                     heads_m: FloatArray) -> FloatArray:
        """``μ_q`` (m, ≥ :data:`SAFETY_M`) at a decision at ``t_s``: spread now, the last
        event's fall and the bias of the prediction made for ``t_s`` (0 if none was)."""
        y = np.asarray(output_heads_m, dtype=float)
        nodes, deficit = self._spread(y, heads_m)
        deficit = deficit + self.fall_theta
        if self._predicted is not None and abs(self._predicted[0] - t_s) <= PREDICTION_MATCH_S:
            bias = (self.model.theta_at(self._predicted[1], nodes)
                    - self.model.theta_at(y, nodes))
            deficit = deficit + np.maximum(bias, 0.0)
        return self._margin_m(nodes, deficit)

    def predict(self, t_s: float, output_heads_m: ArrayLike) -> None:
        """Remember the output heads the applied plan predicts for the decision at ``t_s``."""
        self._predicted = (float(t_s), np.asarray(output_heads_m, dtype=float).copy())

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
        """The last fall and prediction (JSON data and arrays)."""
        predicted = None if self._predicted is None else {"t_s": self._predicted[0],
                                                          "heads_m": self._predicted[1]}
        return {"fall_theta": self.fall_theta.copy(), "predicted": predicted}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.fall_theta = np.asarray(state["fall_theta"], dtype=float).copy()
        predicted = state["predicted"]
        self._predicted = None if predicted is None else (
            float(predicted["t_s"]), np.asarray(predicted["heads_m"], dtype=float).copy())
