"""Weather of the horizon model: element averages of a smooth cumulative daily forcing.

Daily values :math:`v_d` (mm/day, day ``d`` covering :math:`[d, d + 1)` days of the forcing
window, the last day repeating) have the exact cumulative forcing
:math:`F(t) = v_0 t + \\sum_{d \\ge 1} (v_d - v_{d-1}) \\max(t - d, 0)` (mm). The model uses its
smooth (C∞) twin, each ramp replaced by an algebraic one that cannot overflow,

.. math::

    \\tilde F(t) = v_0\\, t + \\sum_{d=1}^{n-1} (v_d - v_{d-1})\\, R(t - d), \\qquad
    R(x) = \\tfrac12\\big(x + \\sqrt{x^2 + \\epsilon^2}\\big),

which differs from :math:`F` by at most :math:`\\tfrac{\\epsilon}{2}\\sum_d |v_d - v_{d-1}|`
near a day boundary and by :math:`O(\\epsilon^2 / |t - d|)` away from it. Each finite element
:math:`[t_a, t_b]` of the collocation grid receives the average rate

.. math:: \\bar v = \\frac{\\tilde F(t_b) - \\tilde F(t_a)}{t_b - t_a},

so the element receives the total of the daily values over its time span (to the ramp error
above) for every dry-down duration ``T``: the boundaries of segments 2 and 3 are affine in
``T`` and :math:`\\tilde F` is smooth in them. The same functions build the Pyomo expressions
(``sqrt = pyo.sqrt``) and the numpy twin :func:`element_averages` used by the simulation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["cumulative", "element_averages", "ramps"]

FloatArray = NDArray[np.float64]


def ramps(t_days: Any, n_days: int, width_days: float, sqrt: Callable[[Any], Any]) -> list[Any]:
    """Smooth ramps :math:`R(t - d)`, ``d = 1 … n − 1`` (days); ``t_days`` a number, array or
    Pyomo expression, matched by ``sqrt``."""
    return [0.5 * ((t_days - d) + sqrt((t_days - d) ** 2 + width_days ** 2))
            for d in range(1, n_days)]


def cumulative(values: Sequence[Any] | NDArray[Any], t_days: Any,
               ramp_terms: Sequence[Any]) -> Any:
    """:math:`\\tilde F(t)` (mm) from daily ``values`` (mm/day) and :func:`ramps` at ``t``."""
    return values[0] * t_days + sum((values[d] - values[d - 1]) * ramp_terms[d - 1]
                                    for d in range(1, len(values)))


def element_averages(values: ArrayLike, boundaries_days: ArrayLike,
                     width_days: float) -> FloatArray:
    """Average rate over each element between successive ``boundaries_days`` (mm/day).

    Parameters
    ----------
    values : array_like, shape (n,)
        Daily values (mm/day), day ``d`` covering ``[d, d + 1)``.
    boundaries_days : array_like, shape (N + 1,)
        Increasing element boundaries (days, same origin).
    width_days : float
        Ramp width :math:`\\epsilon` (days).
    """
    v = np.asarray(values, dtype=float)
    t = np.asarray(boundaries_days, dtype=float)
    total = np.asarray(cumulative(v, t, ramps(t, v.size, width_days, np.sqrt)), dtype=float)
    return np.diff(total) / np.diff(t)
