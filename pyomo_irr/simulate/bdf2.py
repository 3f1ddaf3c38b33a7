"""The mixed-form variable-step BDF2 step of the simulator: the integrator's state
(:class:`State`), one step's formula (:class:`Formula`), the back values that define it
(:class:`History`), and the Newton solve with its local-error estimate (:func:`attempt`).

The default integrator is the mass-conservative mixed form (Celia et al. 1990) of the
variable-step BDF2 formula, started with implicit Euler,

.. math::

    W(y_{k+1}) - W(y_k) = c\\,\\Delta W_k + \\beta\\,\\Delta t\\,G(y_{k+1}),\\qquad
    \\omega = \\frac{\\Delta t}{\\Delta t_{k-1}},\\quad c = \\frac{\\omega^2}{1 + 2\\omega},\\quad
    \\beta = \\frac{1 + \\omega}{1 + 2\\omega}

(``c = 0``, ``β = 1`` for implicit Euler), with the stored water ``W = [V(θ(h) + Ss h), A p]``
and the fluxes ``G`` of :class:`~pyomo_irr.simulate.ponded.PondedField`, solved by Newton's
method with the analytic sparse Jacobian. Every flux entering or leaving the field is
accumulated with the same recursion, so the water balance closes to the Newton tolerance. The
step is controlled by a local-error estimate against an explicit predictor (½(y − y_pred)
after a restart, Milne's estimate against the quadratic predictor once three values exist).
The Newton matrix leaves out the weak azimuthal couplings, which makes it banded
(:class:`~pyomo_irr.simulate.banded.SectorBandedMatrix`); its factorisation is reused across
Newton iterations and steps while ``β Δt`` is unchanged and Newton converges fast, and is
refreshed when it does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.simulate.blocks import Block
from pyomo_irr.simulate.context import RunContext
from pyomo_irr.simulate.ponded import Inputs

FloatArray = NDArray[np.float64]

NEWTON_REFRESH_RATE = 0.1
"""Newton contraction rate above which the factorised matrix is refreshed."""


@dataclass
class State:
    """The integrator's state at the clocks' common time (the field's unknowns)."""

    y: FloatArray
    cumulative: FloatArray
    """Boundary volumes since the start, per unknown (m³, shape ``(7, unknowns)``)."""
    stored: FloatArray
    """``W(y)``, water stored per unknown (m³)."""
    ydot: FloatArray
    dt_s: FloatArray
    """Next step of every sector (s): a sector keeps its own step history."""

    def copy(self) -> State:
        """An independent copy (to redo an interval from)."""
        return State(self.y.copy(), self.cumulative.copy(), self.stored.copy(),
                     self.ydot.copy(), self.dt_s.copy())

    def restore(self, saved: State) -> None:
        """Go back to ``saved``, in place."""
        for name in ("y", "cumulative", "stored", "ydot", "dt_s"):
            getattr(self, name)[...] = getattr(saved, name)


@dataclass
class Formula:
    """One step of every unknown of a block from ``y_n`` in mixed form,
    ``W(y) − W(y_n) − carry_m3 − implicit_step_s · G(y) = 0``: implicit Euler
    (``carry = 0``, ``implicit_step = Δt``) or variable-step BDF2
    (``carry = ω²/(1+2ω) ΔW_{n−1}``, ``implicit_step = (1+ω)/(1+2ω) Δt``, ``ω = Δt/Δt_{n−1}``).
    """

    start_y: FloatArray
    """``y_n``: heads and ponded depths at the step's start (m)."""
    start_m3: FloatArray
    """``W(y_n)``: water stored per unknown at the step's start (m³)."""
    implicit_step_s: FloatArray
    carry_fraction: FloatArray
    carry_m3: FloatArray
    predicted: FloatArray
    """Explicit predictor: Newton's start and the reference of the error estimate."""
    error_coefficient: FloatArray
    """Local error ≈ coefficient × (y − predicted)."""


class History:
    """Back values of every group's variable-step BDF2 formula within one interval.

    A group's first step after the interval's start or an input change is implicit Euler
    (error ½(y − y_n − Δt ẏ)); the next uses BDF2 with the same estimate; from then on the
    predictor is the quadratic through the last three values and the error estimate Milne's
    ``Δt/(Δt + Δt_{n−1} + Δt_{n−2}) · (1+ω)/(1+2ω) · (y − predicted)``. Stored water changes and
    boundary volumes follow the same recursion, so the water balance stays exact; the lagged
    exchange, constant over the interval, is integrated exactly (BDF2 is exact for linear
    solutions), so it stays conservative between sectors.
    """

    def __init__(self, n_groups: int, state: State) -> None:
        self.count = np.zeros(n_groups, dtype=np.int64)
        self.step_1, self.step_2 = np.zeros(n_groups), np.zeros(n_groups)
        self.exponent = np.full(n_groups, 0.5)
        self.y_1, self.y_2 = state.y.copy(), state.y.copy()
        self.stored_change = np.zeros(state.y.size)
        self.volumes = np.zeros_like(state.cumulative)

    def formula(self, block: Block, state: State, step: FloatArray) -> Formula:
        """The formula of ``block``'s groups for the steps ``step`` (per interval group)."""
        members, unknowns, expand = block.members, block.system.unknowns, block.groups.expand
        count, s = self.count[members], step[members]
        h1, h2 = self.step_1[members], self.step_2[members]
        bdf2, quadratic = count >= 1, count >= 2
        omega = np.where(bdf2, s / np.where(bdf2, h1, 1.0), 0.0)
        carry = omega**2 / (1.0 + 2.0 * omega)
        beta = np.where(bdf2, (1.0 + omega) / (1.0 + 2.0 * omega), 1.0)
        self.exponent[members] = np.where(quadratic, 1.0 / 3.0, 0.5)
        milne = s / np.where(quadratic, s + h1 + h2, 1.0) * beta
        step_u, h1_u, h2_u = expand(s), expand(h1), expand(h2)
        y_n = state.y[unknowns]
        slope = state.ydot[unknowns]  # (y_n − y_{n−1}) / Δt_{n−1}
        linear = y_n + step_u * slope
        back_slope = (self.y_1[unknowns] - self.y_2[unknowns]) / np.where(h2_u > 0, h2_u, 1.0)
        curvature = (slope - back_slope) / np.where(h1_u + h2_u > 0, h1_u + h2_u, 1.0)
        predicted = np.where(expand(quadratic), linear + step_u * (step_u + h1_u) * curvature,
                             linear)
        carry_u = expand(carry)
        return Formula(y_n, state.stored[unknowns], expand(beta) * step_u, carry_u,
                       carry_u * self.stored_change[unknowns], predicted,
                       expand(np.where(quadratic, milne, 0.5)))

    def error_exponent(self) -> FloatArray:
        """``1/(p+1)`` of every group's last error estimate (p its order)."""
        return self.exponent

    def accept(self, block: Block, accepted: NDArray[np.bool_], step: FloatArray,
               y_old: FloatArray, stored_change: FloatArray, volumes: FloatArray) -> None:
        """Shift the back values of ``block``'s accepted groups (``y_old``: the values the
        step started from)."""
        here = accepted[block.members]
        groups = block.members[here]
        on = block.groups.expand(here)
        unknowns = block.system.unknowns[on]
        self.y_2[unknowns] = self.y_1[unknowns]
        self.y_1[unknowns] = y_old[on]
        self.step_2[groups] = self.step_1[groups]
        self.step_1[groups] = step[groups]
        self.count[groups] += 1
        self.stored_change[unknowns] = stored_change[on]
        self.volumes[:, unknowns] = volumes[:, on]

    def restart(self, groups: NDArray[np.int64]) -> None:
        """Start ``groups`` again with implicit Euler (their input changed)."""
        self.count[groups] = 0


def attempt(run: RunContext, block: Block, formula: Formula,
            inputs: Inputs) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray]:
    """One step of every group of ``block`` by ``formula`` (implicit Euler or BDF2) under
    ``inputs`` (on the block's unknowns).

    Solves the formula's equation by Newton's method from its predictor and returns ``y``,
    ``W(y)``, whether each group converged and each group's local-error norm.
    """
    settings, stats = run.settings, run.stats
    system, matrix, groups = block.system, block.matrix, block.groups
    rejected = np.zeros(groups.count, dtype=bool), np.full(groups.count, np.inf)
    y_pred, step_s = formula.predicted, formula.implicit_step_s

    y_new = y_pred.copy()
    w_new, w_prime = system.storage_and_derivative(y_new)
    converged = np.zeros(groups.count, dtype=bool)
    previous_norm = np.full(groups.count, np.inf)
    for _ in range(settings.max_newton_iterations):
        need_jac = not matrix.is_current(step_s)
        g, entries = system.fluxes(y_new, inputs, need_jac)
        stats.rhs_evaluations += 1
        residual = w_new - formula.start_m3 - formula.carry_m3 - step_s * g
        if entries is not None:
            stats.jacobian_evaluations += 1
            stats.factorizations += 1
            if not matrix.factor(w_prime, entries, step_s):
                return y_new, w_new, *rejected
        delta = matrix.solve(-residual)
        if not np.all(np.isfinite(delta)):
            matrix.lu = None
            return y_new, w_new, *rejected
        y_new += delta
        stats.newton_iterations += 1
        w_new, w_prime = system.storage_and_derivative(y_new)
        norm = groups.max(np.abs(delta) * w_prime / system.unit_volume)
        # Converged when the remaining error, estimated from the contraction rate
        # (Hairer & Wanner, IV.8), is below the tolerance; the first update must itself
        # be below it.
        rate = np.where(np.isfinite(previous_norm), norm / np.maximum(previous_norm, 1e-300),
                        1.0)
        converged |= norm * np.minimum(1.0, rate / np.maximum(1.0 - rate, 1e-12)) \
            < settings.newton_tol_theta
        if np.all(converged):
            break
        if np.max(rate[~converged]) > NEWTON_REFRESH_RATE:
            matrix.lu = None  # slow or diverging: a fresh Jacobian next time
        previous_norm = norm
    if matrix.lu is None:
        _, entries = system.fluxes(y_new, inputs, True)
        assert entries is not None  # asked for with jacobian=True
        stats.jacobian_evaluations += 1
        stats.factorizations += 1
        if not matrix.factor(w_prime, entries, step_s):
            return y_new, w_new, *rejected
    # Local error, the formula's coefficient × (y − y_pred), filtered through the Newton matrix
    # (Shampine 1980) so that stiff, quickly equilibrating components do not count.
    # A node passes if its head error is within (atol + rtol |h|) or its water-content
    # error within theta_tol: near saturation the head is ill-defined (C → 0) and only
    # the stored water matters.
    estimate = formula.error_coefficient * np.abs(matrix.solve(w_prime * (y_new - y_pred)))
    head_error = estimate / (settings.atol_m + settings.rtol * np.abs(y_new))
    water_error = estimate * w_prime / system.unit_volume / settings.theta_tol
    return y_new, w_new, converged, groups.max(np.minimum(head_error, water_error))
