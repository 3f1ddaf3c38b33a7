"""Initialisation of the horizon NLP from a simulation of the reduced model (scipy BDF).

:func:`simulate` integrates the same reduced model, smooth Feddes α and element-average
weather as the Pyomo model under given decisions, so at a solution the two differ only by the
collocation error; :func:`initialise` writes such a simulation into every variable of the
model (heads, yield loss, weather averages and slacks) as a consistent start for IPOPT
(DESIGN §9: at more than a few states IPOPT needs a start from a simulation).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyomo.environ as pyo
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.integration import integrate_bdf
from pyomo_irr.reduction import ring_to_surface
from pyomo_irr.scheduler.formulation import (
    SEGMENTS,
    WEATHER_NAMES,
    HorizonProblem,
    element_of_points,
    segment_block,
)
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S, SECONDS_PER_DAY

__all__ = ["dry_down_guess_s", "horizon_rhs", "initialise", "simulate", "write_start"]

FloatArray = NDArray[np.float64]


def horizon_rhs(state: FloatArray, rates: FloatArray, weather: FloatArray,
                problem: HorizonProblem) -> FloatArray:
    """``[dη/dt, dY/dt]`` of the reduced model with the model's smooth α.

    .. math:: \\frac{dY}{dt} = \\frac{K_y}{t_{season}} \\sum_q w_q (1 - \\alpha_\\epsilon(y_q))

    ``rates``: revolution-averaged sprinkler rates (m/s, shape (nr,)); ``weather``: ``tp, ev,
    rain`` (m/s), rain added to the rates.
    """
    m, s = problem.model, problem.settings
    tp, ev, rain = (float(w) for w in weather)
    grid = problem.reduced_model.full_model.grid
    heads = state[:-1]
    u_surface = ring_to_surface(grid, rates + rain)
    deta = problem.reduced_model.head_rhs(heads, u_surface, tp, ev, smooth=True, h3_m=m.h3_m,
                                          width_m=s.feddes_width_m)
    alpha = problem.crop.feddes_alpha_smooth(heads[m.outputs], m.h3_m, s.feddes_width_m)
    dy = problem.crop.ky / s.season_s * float(np.dot(m.output_weight, 1.0 - alpha))
    return np.append(deta, dy)


def _segment_rates(problem: HorizonProblem, rates: FloatArray,
                   next_rates: FloatArray) -> dict[int, FloatArray]:
    """Sprinkler rates (m/s) of each segment."""
    return {1: np.asarray(rates, dtype=float), 2: np.zeros(problem.nr),
            3: np.asarray(next_rates, dtype=float)}


def simulate(problem: HorizonProblem, heads0: ArrayLike, rates_m_per_s: ArrayLike,
             next_rates_m_per_s: ArrayLike, dry_down_s: float,
             times_s: ArrayLike | None = None, rtol: float = 1e-8,
             atol: float = 1e-10, member: int = 0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Integrate the reduced model over the horizon (scipy BDF, one run per finite element).

    Uses the element-average weather of the model's Params of weather member ``member``
    (model index, :meth:`~pyomo_irr.scheduler.formulation.HorizonProblem.element_forcing`).
    See :meth:`~pyomo_irr.scheduler.HorizonScheduler.simulate` for the parameters.

    Raises
    ------
    SolverError
        The integration of an element failed (:func:`~pyomo_irr.integration.integrate_bdf`),
        the message naming the segment, the element and its days.
    """
    seg_rates = _segment_rates(problem, np.asarray(rates_m_per_s, dtype=float),
                               np.asarray(next_rates_m_per_s, dtype=float))
    if times_s is None:
        times_s = problem.grid_times(dry_down_s)[0]
    times = np.asarray(times_s, dtype=float)
    state = np.append(np.asarray(heads0, dtype=float), 0.0)
    out = np.empty((times.size, state.size))
    out[times <= 0.0] = state
    for k, (bounds_s, weather) in problem.element_forcing(dry_down_s, member).items():
        for e in range(weather.shape[0]):
            start, end = float(bounds_s[e]), float(bounds_s[e + 1])
            inside = (times > start) & (times <= end)
            solution = integrate_bdf(
                lambda _, x, r=seg_rates[k], w=weather[e]: horizon_rhs(x, r, w, problem),
                (start, end), state, dense_output=True, rtol=rtol, atol=atol,
                what=f"the reduced-model integration of segment {k}, element {e + 1} "
                     f"(days {start / SECONDS_PER_DAY:.3f}-{end / SECONDS_PER_DAY:.3f})")
            if inside.any():
                out[inside] = solution.sol(times[inside]).T
            state = solution.y[:, -1]
    return times, out[:, :-1], out[:, -1]


def dry_down_guess_s(problem: HorizonProblem, heads0: ArrayLike, rates_m_per_s: ArrayLike,
                     step_s: float = 3600.0) -> float:
    """The dry-down ``T`` (s) after segment 1 at ``rates_m_per_s`` until the driest output
    first reaches the conservative lower limit, in the model's bounds on ``T``.

    The reduced model is integrated (:func:`simulate`) through segment 1 and the longest
    dry-down the model allows, under every weather member's forecast, and the output heads
    are read every ``step_s``; ``T`` is the earliest crossing over the members (the upper
    bound if none crosses, the lower bound if the driest output ends segment 1 below the
    limit). It is the dry-down a plan that irrigates at these rates would take: a start for
    the optimiser near the optimum's ``T``, where a fixed guess can be days off (a forecast of
    rain makes the longest dry-down optimal).

    Raises
    ------
    SolverError
        The integration failed.
    """
    m, s = problem.model, problem.settings
    rates = np.asarray(rates_m_per_s, dtype=float)
    longest_s = problem.clip_dry_down_s(s.t_ub_s)
    times = np.append(np.arange(0.0, s.irrigation_s + longest_s, step_s),
                      s.irrigation_s + longest_s)
    lower = s.zone_m[0]
    crossing_s = s.irrigation_s + longest_s
    for member in range(len(problem.members)):
        _, heads, _ = simulate(problem, heads0, rates, np.zeros_like(rates), longest_s, times,
                               member=member)
        dry = (times >= s.irrigation_s) & (heads[:, m.outputs].min(axis=1) <= lower)
        if dry.any():
            crossing_s = min(crossing_s, float(times[np.argmax(dry)]))
    return problem.clip_dry_down_s(crossing_s - s.irrigation_s)


def initialise(problem: HorizonProblem, heads0: FloatArray, rates: FloatArray,
               next_rates: FloatArray, dry_down_s: float) -> None:
    """Set every variable from a simulation under the guessed inputs (consistent start), each
    weather member's from a simulation under its own weather.

    Raises
    ------
    SolverError
        The simulation failed.
    """
    times, _, _ = problem.grid_times(dry_down_s)
    for member in range(len(problem.members)):
        _, heads, yields = simulate(problem, heads0, rates, next_rates, dry_down_s, times,
                                    member=member)
        write_start(problem, heads, rates, next_rates, dry_down_s, yields, member=member)


def write_start(problem: HorizonProblem, heads: FloatArray, rates: FloatArray,
                next_rates: FloatArray, dry_down_s: float,
                yields: FloatArray | None = None, member: int = 0) -> None:
    """Set every variable of weather member ``member`` (model index; the shared segment 1
    and ``v1`` too) from heads on the collocation grid and the decisions.

    ``heads`` (m, shape (N, r)) on :meth:`HorizonProblem.grid_times` of ``dry_down_s``;
    heads are clipped to the head bounds, slacks set to the zone violation of the outputs;
    ``yields`` (shape (N,)) default to the trapezoidal integral of ``dY/dt`` at the given
    states.
    """
    m, s = problem.model, problem.settings
    block = problem.members[member]

    def seg(k: int) -> Any:
        return segment_block(m, block, k)

    m.v1.set_values(dict(enumerate(np.clip(rates / s.u_max_m_per_s, 0.0, 1.0))))
    block.v3.set_values(dict(enumerate(np.clip(next_rates / s.u_max_m_per_s, 0.0, 1.0))))
    block.T_days.set_value(dry_down_s / SECONDS_PER_DAY)
    times, segment, keys = problem.grid_times(dry_down_s)
    heads = np.clip(heads, *s.head_bounds_m)
    seg_rates = _segment_rates(problem, rates, next_rates)
    forcing = problem.element_forcing(dry_down_s, member)
    for k in SEGMENTS[1:]:  # the element-average weather variables of segments 2 and 3
        for i, name in enumerate(WEATHER_NAMES):
            average = getattr(seg(k), f"{name}_avg")
            for e in average:
                average[e].set_value(float(forcing[k][1][e, i] / MM_PER_DAY_TO_M_PER_S))
    if yields is None:
        rate = np.empty(times.size)
        for row, (k, tau) in enumerate(keys):
            weather = forcing[k][1][element_of_points(seg(k).tau, [tau])[0]]
            rate[row] = horizon_rhs(np.append(heads[row], 0.0), seg_rates[k], weather,
                                    problem)[-1]
        yields = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1])
                                                  * np.diff(times))])
    lower, upper = s.zone_m
    joins = {(1, 1.0): (2, 0.0), (2, 1.0): (3, 0.0)}
    for row, (k, tau) in enumerate(keys):
        targets = [(k, tau)] + ([joins[(k, tau)]] if (k, tau) in joins else [])
        for kk, tt in targets:
            b = seg(kk)
            for j in m.J:
                b.eta[tt, j].set_value(float(heads[row, j]))
            b.Y[tt].set_value(float(yields[row]))
    for k in SEGMENTS:
        b = seg(k)
        for tau, q in b.eps_lower:
            y = b.eta[tau, int(m.outputs[q])].value
            b.eps_lower[tau, q].set_value(max(0.0, lower - y))
            b.eps_upper[tau, q].set_value(max(0.0, y - upper))
            b.eps_actual[tau, q].set_value(_closing_slack(b.zone_actual[tau, q],
                                                          b.eps_actual[tau, q]))


def _closing_slack(constraint: Any, slack: Any) -> float:
    """The least value of ``slack`` (entering ``constraint`` with coefficient ±1, as a slack
    does) that meets the constraint at the other variables' current values."""
    slack.set_value(0.0)
    body = pyo.value(constraint.body)
    below = pyo.value(constraint.lower) - body if constraint.has_lb() else 0.0
    above = body - pyo.value(constraint.upper) if constraint.has_ub() else 0.0
    return max(below, above, 0.0)
