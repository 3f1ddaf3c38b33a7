"""Snapshots of the full model: the trajectories the clustering is fitted to (DESIGN §4, step 1).

:func:`simulate_snapshots` integrates the full model under constant revolution-averaged
inputs, optionally switched off for a dry-down (scipy BDF with its analytic Jacobian);
:func:`snapshots_from_trajectory` wraps any other trajectory; :func:`stack_snapshots` joins
several cases in time. :func:`simulate_reduced` integrates a reduced model the same way, so
that reduced and full runs compare (:func:`mean_squared_error_m2`). :func:`ring_to_surface`
spreads per-ring inputs to the surface nodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pyomo_irr.errors import InputError
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.integration import integrate_bdf
from pyomo_irr.reduction._types import FloatArray, IntArray
from pyomo_irr.reduction.protocols import ReducedDynamics, ReducedOrderModel
from pyomo_irr.richards import RichardsModel
from pyomo_irr.units import SECONDS_PER_DAY


# -- inputs ------------------------------------------------------------------------------------
def ring_to_surface(grid: CylindricalGrid, u_ring_m_per_s: ArrayLike) -> FloatArray:
    """Per-ring surface fluxes (m/s, length ``nr``) spread to every surface node of the ring.

    Parameters
    ----------
    grid : CylindricalGrid
    u_ring_m_per_s : array_like, shape (nr,) or scalar
        Water flux into the soil of each ring (revolution-averaged sprinkler rate + rain).

    Returns
    -------
    ndarray, shape (nr·nθ,)
        Flux of each surface node in state order.
    """
    u_ring = np.broadcast_to(np.asarray(u_ring_m_per_s, dtype=float), (grid.nr,))
    return u_ring[grid.ring[grid.surface_nodes]].copy()


# -- snapshots ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshots:
    """Head trajectories of the nodes, one column per snapshot.

    Attributes
    ----------
    times_s : ndarray, shape (N,)
        Snapshot times (s) within their case.
    heads_m : ndarray, shape (n, N)
        Pressure heads (m); row ``i`` is node ``i``'s trajectory.
    case : ndarray of int, shape (N,)
        Index of the simulation case each snapshot comes from (see :func:`stack_snapshots`).
    """

    times_s: FloatArray
    heads_m: FloatArray
    case: IntArray

    @property
    def n_snapshots(self) -> int:
        """Number of snapshots ``N``."""
        return self.times_s.size

    def matrix(self, model: RichardsModel, quantity: str = "head") -> FloatArray:
        """Snapshot matrix ``X`` (n × N) of a quantity of :data:`SNAPSHOT_QUANTITIES`."""
        if quantity not in SNAPSHOT_QUANTITIES:
            raise InputError(f"unknown quantity {quantity!r}; use one of "
                             f"{', '.join(SNAPSHOT_QUANTITIES)}", column="quantity")
        return SNAPSHOT_QUANTITIES[quantity](model, self.heads_m)


MIN_SUCTION_M = 1e-3
"""Suction below which ``"log_suction"`` is clamped (m): saturated nodes all map to log(1e-3)."""

SNAPSHOT_QUANTITIES: dict[str, Callable[[RichardsModel, FloatArray], FloatArray]] = {
    "head": lambda model, heads: heads,
    "theta": lambda model, heads: model.theta(heads.T).T,
    "log_suction": lambda model, heads: np.log(np.maximum(-heads, MIN_SUCTION_M)),
}
"""Quantities that can be clustered: ``"head"`` (m, the paper's choice), ``"theta"`` (water
content, m³/m³; thresholds then are in m³/m³ and much smaller) or ``"log_suction"``
(``ln(−h / 1 m)``, clamped at :data:`MIN_SUCTION_M`): equal relative head differences count
alike, so near-saturated surface nodes separate and dry deep nodes do not dominate the
distance (the best measured feature, docs/reduction.md)."""


def snapshots_from_trajectory(times_s: ArrayLike, heads_m: ArrayLike, case: int = 0) -> Snapshots:
    """Wrap any simulated trajectory (e.g. the pivot simulator's) as :class:`Snapshots`.

    Parameters
    ----------
    times_s : array_like, shape (N,)
        Times (s).
    heads_m : array_like, shape (n, N)
        Heads (m), one column per time (``solve_ivp``'s ``y`` layout).
    case : int, default=0
        Case index stored with every snapshot.
    """
    times = np.asarray(times_s, dtype=float).ravel()
    heads = np.asarray(heads_m, dtype=float)
    if heads.ndim != 2 or heads.shape[1] != times.size:
        raise InputError(f"heads_m must have shape (n, {times.size}), got {heads.shape}",
                         column="heads_m")
    if not np.isfinite(heads).all():
        raise InputError("heads_m contains non-finite values", column="heads_m")
    return Snapshots(times, heads, np.full(times.size, case, dtype=np.int64))


def stack_snapshots(cases: Sequence[Snapshots]) -> Snapshots:
    """Stack several cases (initial conditions, inputs) in time: ``X = [X_1 … X_k]``.

    The case index of the ``k``-th argument is ``k``.
    """
    if not cases:
        raise InputError("need at least one snapshot case", column="cases")
    return Snapshots(
        np.concatenate([c.times_s for c in cases]),
        np.concatenate([c.heads_m for c in cases], axis=1),
        np.concatenate([np.full(c.n_snapshots, k, dtype=np.int64) for k, c in enumerate(cases)]),
    )


def _integrate(
    fun: Callable[[float, FloatArray], FloatArray],
    jac: Callable[[float, FloatArray], Any],
    y0: FloatArray,
    times_s: FloatArray,
    rtol: float,
    atol: float,
) -> FloatArray:
    """``solve_ivp(BDF)`` over ``[0, times_s[-1]]``, states at ``times_s`` (columns).

    A failed integration, including a singular iteration matrix or a state that turned
    non-finite, raises :class:`~pyomo_irr.errors.SolverError`
    (:func:`~pyomo_irr.integration.integrate_bdf`).
    """
    return integrate_bdf(fun, (0.0, float(times_s[-1])), y0, t_eval=times_s, jac=jac,
                         rtol=rtol, atol=atol, what="BDF integration").y


def _integrate_switched(
    rhs: Callable[[FloatArray, ArrayLike], FloatArray],
    jac: Callable[[FloatArray, ArrayLike], Any],
    y0: FloatArray,
    times_s: FloatArray,
    u_surface: ArrayLike,
    input_off_s: float | None,
    rtol: float,
    atol: float,
) -> FloatArray:
    """States at ``times_s`` under ``u_surface`` until ``input_off_s``, no input after it.

    Two :func:`_integrate` runs joined at the switch (the second from the first's end state,
    its clock restarted at 0: the model is autonomous); ``input_off_s=None`` is one run under
    ``u_surface`` throughout.
    """
    def run(u: ArrayLike, y: FloatArray, times: FloatArray) -> FloatArray:
        return _integrate(lambda t, x: rhs(x, u), lambda t, x: jac(x, u), y, times, rtol, atol)

    if input_off_s is None or input_off_s >= times_s[-1]:
        return run(u_surface, y0, times_s)
    wet = run(u_surface, y0, np.append(times_s[times_s < input_off_s], input_off_s))
    dry = run(0.0, wet[:, -1], times_s[times_s >= input_off_s] - input_off_s)
    return np.concatenate([wet[:, :-1], dry], axis=1)


def _case_times(days: float, n_snapshots: int) -> FloatArray:
    """``n_snapshots`` equally spaced times (s) over ``days``, ``t = 0`` included."""
    if not (days > 0 and n_snapshots >= 2):
        raise InputError(f"need days > 0 and n_snapshots >= 2, got {days}, {n_snapshots}",
                         column="days")
    return np.linspace(0.0, days * SECONDS_PER_DAY, n_snapshots)


def simulate_snapshots(
    model: RichardsModel,
    h0_m: ArrayLike,
    u_surface_m_per_s: ArrayLike,
    days: float,
    n_snapshots: int = 61,
    tp_m_per_s: float = 0.0,
    ev_m_per_s: float = 0.0,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    input_off_days: float | None = None,
) -> Snapshots:
    """Snapshots of the full model under constant inputs (scipy BDF, analytic Jacobian).

    Constant revolution-averaged inputs are the scheduler's view of the pivot (DESIGN §3); a
    trajectory of the pivot simulator can be used instead through
    :func:`snapshots_from_trajectory`.

    Parameters
    ----------
    model : RichardsModel
    h0_m : float or array_like, shape (n,)
        Initial heads (m).
    u_surface_m_per_s : float or array_like, shape (nr·nθ,)
        Constant flux into each surface node (m/s); see :func:`ring_to_surface`.
    days : float
        Horizon (days).
    n_snapshots : int, default=61
        Equally spaced snapshots including ``t = 0``.
    tp_m_per_s, ev_m_per_s : float, default=0
        Constant potential transpiration and soil evaporation (m/s).
    rtol, atol : float
        Integrator tolerances (atol in m).
    input_off_days : float, optional
        The surface input stops at this time (days) and the soil dries down under the same
        Tp and EV for the rest of the horizon; default: input throughout.
    """
    times = _case_times(days, n_snapshots)
    h0 = np.broadcast_to(np.asarray(h0_m, dtype=float), (model.n,)).copy()
    heads = _integrate_switched(
        lambda h, u: model.rhs(h, u, tp_m_per_s, ev_m_per_s),
        lambda h, u: model.jacobian(h, u, tp_m_per_s, ev_m_per_s),
        h0, times, u_surface_m_per_s, _seconds(input_off_days), rtol, atol)
    return snapshots_from_trajectory(times, heads)


def _seconds(days: float | None) -> float | None:
    return None if days is None else days * SECONDS_PER_DAY


def simulate_reduced(
    reduced: ReducedDynamics,
    h0_m: ArrayLike,
    u_surface_m_per_s: ArrayLike,
    times_s: ArrayLike,
    tp_m_per_s: float = 0.0,
    ev_m_per_s: float = 0.0,
    rtol: float = 1e-6,
    atol: float = 1e-8,
    input_off_days: float | None = None,
) -> Snapshots:
    """Simulate a reduced model from the projected initial state; return lifted heads.

    ``reduced`` is any :class:`~pyomo_irr.reduction.protocols.ReducedDynamics`
    (:class:`~pyomo_irr.reduction.model.ReducedModel`, :class:`~pyomo_irr.pod.PODModel`):
    ``ξ(0) = project(h0)``, heads ``h̃(t) = lift(ξ(t))``; ``input_off_days`` as in
    :func:`simulate_snapshots`.
    """
    times = np.asarray(times_s, dtype=float)
    h0 = np.broadcast_to(np.asarray(h0_m, dtype=float), (reduced.full_model.n,))
    xi = _integrate_switched(
        lambda x, u: reduced.rhs(x, u, tp_m_per_s, ev_m_per_s),
        lambda x, u: reduced.jacobian(x, u, tp_m_per_s, ev_m_per_s),
        reduced.project(h0), times, u_surface_m_per_s, _seconds(input_off_days), rtol, atol)
    return snapshots_from_trajectory(times, reduced.lift(xi))


def simulate_reduced_forcing(
    reduced: ReducedOrderModel,
    heads0_m: ArrayLike,
    rates_m_per_s: ArrayLike,
    irrigation_s: float,
    forcing: Forcing,
    t0_s: float,
    times_s: ArrayLike,
    rtol: float = 1e-6,
    atol: float = 1e-8,
) -> FloatArray:
    """Cluster heads (m, shape (times, r)) of the reduced model under daily weather.

    From cluster heads ``heads0_m`` at ``t0_s`` on ``forcing``'s clock, each sprinkler at its
    revolution-averaged rate for ``irrigation_s``, then none; ``forcing``'s days piecewise
    constant, rain added to the rates (scipy BDF with the analytic Jacobian, one run per
    stretch of constant input). ``times_s`` (from ``t0_s``, ascending, ≥ 0) are the outputs.
    """
    times = np.asarray(times_s, dtype=float)
    end_s = float(times[-1])
    edges = np.unique(np.concatenate([[0.0, end_s], [min(irrigation_s, end_s)],
                                      forcing.day_boundaries(t0_s, t0_s + end_s) - t0_s]))
    rates = np.asarray(rates_m_per_s, dtype=float)
    grid = reduced.full_model.grid
    xi = reduced.xi_of_heads(np.asarray(heads0_m, dtype=float))
    out = np.empty((times.size, reduced.r))
    for start, stop in zip(edges[:-1], edges[1:], strict=True):
        rain, tp, ev = forcing.at(t0_s + start)
        u = ring_to_surface(grid, (rates if start < irrigation_s else 0.0) + rain)
        inside = (times >= start) & ((times < stop) | (stop == end_s))
        local = times[inside] - start
        if not local.size or local[-1] < stop - start:
            local = np.append(local, stop - start)  # the piece's end, the next one's start
        states = _integrate(partial(_piece_rhs, reduced.rhs, u, tp, ev),
                            partial(_piece_rhs, reduced.jacobian, u, tp, ev),
                            xi, local, rtol, atol)
        out[inside] = reduced.head_of_cluster(states[:, :int(inside.sum())]).T
        xi = states[:, -1]
    return out


def _piece_rhs(function: Callable[..., Any], u: FloatArray, tp: float, ev: float, t: float,
               xi: FloatArray) -> Any:
    """``function(ξ, u, tp, ev)`` (the reduced rhs or Jacobian) of one constant-input run."""
    return function(xi, u, tp, ev)


def mean_squared_error_m2(reference: Snapshots, approximation: Snapshots) -> float:
    """MSE of heads over all nodes and snapshots, ``mean((h − h̃)²)`` (m²)."""
    return float(np.mean((reference.heads_m - approximation.heads_m) ** 2))


def mean_squared_theta_error(model: RichardsModel, reference: Snapshots,
                             approximation: Snapshots) -> float:
    """MSE of water contents over all nodes and snapshots, ``mean((θ(h) − θ(h̃))²)``
    ((m³/m³)²): the error in stored water, which very dry nodes do not dominate."""
    theta = SNAPSHOT_QUANTITIES["theta"]
    return float(np.mean((theta(model, reference.heads_m)
                          - theta(model, approximation.heads_m)) ** 2))
