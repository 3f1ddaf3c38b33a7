"""Weather blending of the horizon model: daily values joined by smooth (tanh) steps.

Weather in segments 2 and 3 depends on ``T`` through the absolute time :math:`t`. Daily values
:math:`v_d` are blended smoothly,

.. math::

    v(t) = \\sum_d v_d\\,\\big(S_d(t) - S_{d+1}(t)\\big), \\qquad
    S_d(t) = \\tfrac12\\Big(1 + \\tanh\\frac{t - t_d}{2\\,w}\\Big),\\; S_0 \\equiv 1,\\;
    S_{n} \\equiv 0,

with :math:`t_d` the start of day ``d`` and ``w`` the width (logistic steps written with tanh,
which cannot overflow); the window weights sum to one. Daily values are floored at
:data:`WEATHER_FLOOR_MM_PER_DAY` so that no coefficient is exactly zero (a zero coefficient is
dropped by the NL writer and would change the structure). The same functions build the Pyomo
expressions (``tanh = pyo.tanh``) and their numpy twin :func:`smooth_daily`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S

__all__ = ["CLOCK_OFFSET_DAYS", "STEP_SHIFT_DAYS", "WEATHER_FLOOR_MM_PER_DAY",
           "floored_mm_per_day", "logistic_steps", "smooth_daily", "window_sum"]

FloatArray = NDArray[np.float64]

WEATHER_FLOOR_MM_PER_DAY = 1e-9
"""Floor of daily weather values (mm/day) so that no coefficient of the NLP is exactly zero."""
CLOCK_OFFSET_DAYS = 1.0
"""Offset of the model's weather clock (days), so that the clock Param is never 0."""
STEP_SHIFT_DAYS = 1e-7
"""The weather steps sit this long (8.6 ms) after midnight, so that no step argument has a
constant part of exactly 0 (which the NL writer would drop) when the horizon starts at
midnight."""


def logistic_steps(t_days: Any, n_days: int, width_days: float, tanh: Callable[[Any], Any],
                   origin_days: float = 0.0) -> list[Any]:
    """Smooth steps ``S_1 … S_{n−1}`` at the day starts ``origin + d``, ``d = 1 … n−1``.

    ``S_d = ½ (1 + tanh((t − d − origin) / (2 w)))``; ``t_days`` is a number, an array or a
    Pyomo expression, matched by ``tanh``.
    """
    return [0.5 * (1.0 + tanh((t_days - d - origin_days) / (2.0 * width_days)))
            for d in range(1, n_days)]


def window_sum(values: Sequence[Any] | NDArray[Any], steps: Sequence[Any]) -> Any:
    """``Σ_d v_d (S_d − S_{d+1})`` with ``S_0 = 1`` and ``S_n = 0``."""
    bounded = [1.0, *steps, 0.0]
    return sum(v * (bounded[d] - bounded[d + 1]) for d, v in enumerate(values))


def smooth_daily(values: ArrayLike, t_days: ArrayLike, width_days: float) -> FloatArray:
    """Smooth interpolation of daily values, the numpy twin of the model's weather.

    .. math:: v(t) = \\sum_d v_d\\,(S_d(t) - S_{d+1}(t)),\\quad
              S_d = \\tfrac12\\big(1 + \\tanh\\tfrac{t - d - \\delta}{2w}\\big),\\
              S_0 = 1,\\ S_n = 0

    (:math:`\\delta` = :data:`STEP_SHIFT_DAYS`).

    Parameters
    ----------
    values : array_like, shape (n,)
        Value of each day ``d`` covering ``[d, d + 1)`` days.
    t_days : array_like
        Times (days, same origin).
    width_days : float
        Width ``w`` of the logistic steps (days).
    """
    values = np.asarray(values, dtype=float)
    t = np.asarray(t_days, dtype=float)
    steps = logistic_steps(t, values.size, width_days, np.tanh, STEP_SHIFT_DAYS)
    return np.asarray(window_sum(values, steps))


def floored_mm_per_day(values_m_per_s: ArrayLike) -> FloatArray:
    """Daily values (m/s) in mm/day, floored at :data:`WEATHER_FLOOR_MM_PER_DAY`."""
    return np.maximum(np.asarray(values_m_per_s) / MM_PER_DAY_TO_M_PER_S,
                      WEATHER_FLOOR_MM_PER_DAY)
