"""Initialisation of the horizon NLP from a simulation of the reduced model (scipy BDF).

:func:`simulate` integrates the same reduced model, smooth Feddes α and weather blending as
the Pyomo model under given decisions, so at a solution the two differ only by the
collocation error; :func:`initialise` writes such a simulation into every variable of the
model (heads, yield loss, weather, derivatives and slacks) as a consistent start for IPOPT
(DESIGN §9: at more than a few states IPOPT needs a start from a simulation).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from pyomo_irr.errors import SolverError
from pyomo_irr.reduction import ring_to_surface
from pyomo_irr.scheduler.formulation import SEGMENTS, HorizonProblem
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S, SECONDS_PER_DAY

__all__ = ["horizon_rhs", "initialise", "simulate", "write_start"]

FloatArray = NDArray[np.float64]


def horizon_rhs(t_s: float, state: FloatArray, rates: FloatArray,
                problem: HorizonProblem) -> FloatArray:
    """``[dη/dt, dY/dt]`` of the reduced model with the model's smooth α and weather.

    .. math:: \\frac{dY}{dt} = \\frac{K_y}{t_{season}} \\sum_q w_q (1 - \\alpha_\\epsilon(y_q))

    ``rates``: revolution-averaged sprinkler rates (m/s, shape (nr,)); rain is added to them.
    """
    m, s = problem.model, problem.settings
    tp, ev, rain = problem.weather_m_per_s(t_s)
    grid = problem.reduced_model.full_model.grid
    heads = state[:-1]
    u_surface = ring_to_surface(grid, rates + rain)
    deta = problem.reduced_model.head_rhs(heads, u_surface, tp, ev, smooth=True, h3_m=m.h3_m,
                                          width_m=s.feddes_width_m)
    alpha = problem.crop.feddes_alpha_smooth(heads[m.outputs], m.h3_m, s.feddes_width_m)
    dy = problem.crop.ky / s.season_s * float(np.dot(m.output_weight, 1.0 - alpha))
    return np.append(deta, dy)


def simulate(problem: HorizonProblem, heads0: ArrayLike, rates_m_per_s: ArrayLike,
             next_rates_m_per_s: ArrayLike, dry_down_s: float,
             times_s: ArrayLike | None = None, rtol: float = 1e-8,
             atol: float = 1e-10) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Integrate the reduced model over the horizon (scipy BDF, one run per segment).

    Uses the weather held by the model's Params. See
    :meth:`~pyomo_irr.scheduler.HorizonScheduler.simulate` for the parameters.

    Raises
    ------
    SolverError
        The integration of a segment failed.
    """
    d = problem.settings.irrigation_s
    segments = [(0.0, d, np.asarray(rates_m_per_s, dtype=float)),
                (d, d + dry_down_s, np.zeros(problem.nr)),
                (d + dry_down_s, 2 * d + dry_down_s,
                 np.asarray(next_rates_m_per_s, dtype=float))]
    if times_s is None:
        times_s = problem.grid_times(dry_down_s)[0]
    times = np.asarray(times_s, dtype=float)
    state = np.append(np.asarray(heads0, dtype=float), 0.0)
    out = np.empty((times.size, state.size))
    for index, (start, end, rates) in enumerate(segments):
        last = index == len(segments) - 1
        inside = (times >= start) & ((times <= end) if last else (times < end))
        solution = solve_ivp(horizon_rhs, (start, end), state, method="BDF",
                             args=(rates, problem), dense_output=True, rtol=rtol, atol=atol)
        if solution.status != 0:
            raise SolverError(f"reduced-model integration failed: {solution.message}")
        if inside.any():
            out[inside] = solution.sol(times[inside]).T
        state = solution.y[:, -1]
    return times, out[:, :-1], out[:, -1]


def initialise(problem: HorizonProblem, heads0: FloatArray, rates: FloatArray,
               next_rates: FloatArray, dry_down_s: float) -> None:
    """Set every variable from a simulation under the guessed inputs (consistent start).

    Raises
    ------
    SolverError
        The simulation failed.
    """
    times, _, _ = problem.grid_times(dry_down_s)
    _, heads, yields = simulate(problem, heads0, rates, next_rates, dry_down_s, times)
    write_start(problem, heads, rates, next_rates, dry_down_s, yields)


def write_start(problem: HorizonProblem, heads: FloatArray, rates: FloatArray,
                next_rates: FloatArray, dry_down_s: float,
                yields: FloatArray | None = None) -> None:
    """Set every variable from heads on the collocation grid and the decisions.

    ``heads`` (m, shape (N, r)) on :meth:`HorizonProblem.grid_times` of ``dry_down_s``;
    heads are clipped to the head bounds, slacks set to the zone violation of the outputs,
    derivatives to ``Δ_k f`` at the given state; ``yields`` (shape (N,)) default to the
    trapezoidal integral of ``dY/dt`` at the given states.
    """
    m, s = problem.model, problem.settings
    m.v1.set_values(dict(enumerate(np.clip(rates / s.u_max_m_per_s, 0.0, 1.0))))
    m.v3.set_values(dict(enumerate(np.clip(next_rates / s.u_max_m_per_s, 0.0, 1.0))))
    m.T_days.set_value(dry_down_s / SECONDS_PER_DAY)
    times, segment, keys = problem.grid_times(dry_down_s)
    heads = np.clip(heads, *s.head_bounds_m)
    seg_rates = {1: rates, 2: np.zeros_like(rates), 3: next_rates}
    if yields is None:
        rate = np.array([horizon_rhs(float(t), np.append(h, 0.0), seg_rates[int(k)],
                                     problem)[-1] for t, h, k in zip(times, heads, segment,
                                                                     strict=True)])
        yields = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1])
                                                  * np.diff(times))])
    lower, upper = s.zone_m
    joins = {(1, 1.0): (2, 0.0), (2, 1.0): (3, 0.0)}
    for row, (k, tau) in enumerate(keys):
        targets = [(k, tau)] + ([joins[(k, tau)]] if (k, tau) in joins else [])
        for kk, tt in targets:
            b = m.seg[kk]
            for j in m.J:
                b.eta[tt, j].set_value(float(heads[row, j]))
            b.Y[tt].set_value(float(yields[row]))
    for k in SEGMENTS:
        b = m.seg[k]
        duration = dry_down_s if k == 2 else s.irrigation_s
        for tau in b.ode_points:
            t = float(problem.segment_times_s(k, [tau], dry_down_s)[0])
            tp, ev, rain = problem.weather_m_per_s(t)
            b.tp[tau].set_value(tp / MM_PER_DAY_TO_M_PER_S)
            b.ev[tau].set_value(ev / MM_PER_DAY_TO_M_PER_S)
            b.rain[tau].set_value(rain / MM_PER_DAY_TO_M_PER_S)
            state = np.append([b.eta[tau, j].value for j in m.J], b.Y[tau].value)
            rate = horizon_rhs(t, state, seg_rates[k], problem) * duration
            for j in m.J:
                b.deta[tau, j].set_value(float(rate[j]))
            b.dY[tau].set_value(float(rate[-1]))
        for tau, q in b.eps_lower:
            y = b.eta[tau, int(m.outputs[q])].value
            b.eps_lower[tau, q].set_value(max(0.0, lower - y))
            b.eps_upper[tau, q].set_value(max(0.0, y - upper))
