"""Warm start of a re-solve: the previous solution shifted by the time elapsed since its start.

The previous plan is read as a periodic schedule: it irrigates for ``D`` from its start (rates
:math:`u^{(1)}`) and again every :math:`P = D + T` after (rates :math:`u^{(3)}`); its
predicted heads :math:`x(s)` are known on :math:`[0, P + D]`. A new horizon that starts
:math:`\\Delta` later sees, at its time :math:`t`, the previous time :math:`s = t + \\Delta`,
mapped beyond the previous horizon to the same phase of the cycle,

.. math::

    \\phi(s) = \\begin{cases} s & s \\le P + D \\\\
        P + c & c = (s - P) \\bmod P \\le D \\ \\text{(irrigation: segment 3)} \\\\
        c & \\text{otherwise (dry-down: segment 2)} \\end{cases}

Decisions: segment 1 takes the rates of the previous cycle's phase at its midpoint (0 in a
dry-down), ``T`` runs to the next irrigation of the periodic schedule, segment 3 takes
:math:`u^{(3)}`. Heads are interpolated linearly on the previous grid at :math:`\\phi(t +
\\Delta)`, plus the difference between the measured initial heads and the prediction, fading
linearly over the first cycle. Everything the start depends on is in :func:`warm_state` as
plain arrays, so a season resumed from a checkpoint starts each solve from the same point.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.scheduler.formulation import HorizonProblem
from pyomo_irr.scheduler.initialisation import write_start
from pyomo_irr.scheduler.plan import HorizonPlan

__all__ = ["TRAJECTORY_KEYS", "shifted_start", "warm_state"]

FloatArray = NDArray[np.float64]

TRAJECTORY_KEYS = ("start_s", "times_s", "states_m", "next_rates_m_per_s")
"""Warm-state entries, beside ``rates_m_per_s`` and ``dry_down_s``, that a shifted start
needs; a state without them (an older checkpoint) starts from a simulation instead."""


def warm_state(plan: HorizonPlan, start_s: float | None) -> dict[str, FloatArray]:
    """What the next solve's warm start needs from ``plan``, as arrays.

    ``rates_m_per_s``, ``dry_down_s`` and, when the plan's start on the season's clock
    ``start_s`` (s) is known, :data:`TRAJECTORY_KEYS`.
    """
    state = {"rates_m_per_s": np.array(plan.rates_m_per_s, dtype=float),
             "dry_down_s": np.array(plan.dry_down_s, dtype=float)}
    if start_s is not None:
        state.update(start_s=np.array(start_s, dtype=float),
                     times_s=np.array(plan.times_s, dtype=float),
                     states_m=np.array(plan.states_m, dtype=float),
                     next_rates_m_per_s=np.array(plan.next_rates_m_per_s, dtype=float))
    return state


def _phase(s: FloatArray, irrigation_s: float, period_s: float) -> FloatArray:
    """:math:`\\phi(s)` of the module notes."""
    cycle = np.mod(s - period_s, period_s)
    beyond = np.where(cycle <= irrigation_s, period_s + cycle, cycle)
    return np.where(s <= period_s + irrigation_s, s, beyond)


def shifted_start(problem: HorizonProblem, state: Mapping[str, FloatArray], start_s: float,
                  heads0: FloatArray) -> bool:
    """Write the previous solution shifted to ``start_s`` into the model (module notes).

    Returns False (and writes nothing) when ``state`` lacks :data:`TRAJECTORY_KEYS` or
    ``start_s`` is before the previous start.
    """
    if any(key not in state for key in TRAJECTORY_KEYS):
        return False
    elapsed_s = start_s - float(state["start_s"])
    if elapsed_s < 0:
        return False
    s = problem.settings
    d = s.irrigation_s
    period = d + float(state["dry_down_s"])
    rates = np.asarray(state["rates_m_per_s"], dtype=float)
    next_rates = np.asarray(state["next_rates_m_per_s"], dtype=float)
    middle = float(_phase(np.array(elapsed_s + 0.5 * d), d, period))
    first = rates if middle <= d else next_rates if middle >= period else \
        np.full_like(rates, s.u_min_m_per_s)
    cycles = np.floor((elapsed_s + 0.5 * d) / period) + 1
    dry_down_s = float(np.clip(cycles * period - elapsed_s - d, s.t_lb_s, s.t_ub_s))
    times = problem.grid_times(dry_down_s)[0]
    previous_times = np.asarray(state["times_s"], dtype=float)
    previous = np.asarray(state["states_m"], dtype=float)
    mapped = _phase(times + elapsed_s, d, period)
    heads = np.column_stack([np.interp(mapped, previous_times, column)
                             for column in previous.T])
    fade = np.clip(1.0 - times / (d + dry_down_s), 0.0, 1.0)
    heads += np.outer(fade, heads0 - heads[0])
    write_start(problem, heads, first, next_rates, dry_down_s)
    return True
