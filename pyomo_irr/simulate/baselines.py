"""Library integrators of the simulator's ODE, the benchmark's baselines: scipy's
``solve_ivp(BDF)`` (``method="scipy_bdf"``) and SUNDIALS CVODE through scikit-sundae
(``method="cvode"``) on ``dy/dt = G(y)/W'(y)``, restarted at every input change, with a
finite-difference Jacobian grouped by the known sparsity (:func:`library_ode`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.integration import integrate_bdf
from pyomo_irr.simulate.context import RunContext
from pyomo_irr.simulate.ponded import Inputs, PondedField
from pyomo_irr.simulate.recorder import Sample
from pyomo_irr.simulate.results import FLUX_NAMES, SolverStats

FloatArray = NDArray[np.float64]
Rhs = Callable[[float, FloatArray], FloatArray]


@dataclass(frozen=True)
class Segment:
    """One input segment for a library integrator: ``dz/dt = rhs(t, z)`` from ``z0`` at
    ``t0_s`` to ``t1_s``, the states wanted at ``out_times_s`` (inside the segment), and the
    sparsity of the Jacobian for its finite differences."""

    rhs: Rhs
    t0_s: float
    t1_s: float
    z0: FloatArray
    out_times_s: FloatArray
    sparsity: sp.csr_matrix


def scipy_bdf_segment(run: RunContext,
                      segment: Segment) -> tuple[list[FloatArray], FloatArray]:
    """``solve_ivp(BDF)`` over one input segment: the states at its output times and at its
    end."""
    settings, stats = run.settings, run.stats
    t0, t1 = segment.t0_s, segment.t1_s
    sol = integrate_bdf(segment.rhs, (t0, t1), segment.z0, rtol=settings.rtol,
                        atol=settings.atol_m, jac_sparsity=segment.sparsity,
                        first_step=min(settings.initial_step_s, t1 - t0),
                        max_step=settings.max_step_s, dense_output=True,
                        what=f"BDF between {t0} and {t1} s")
    stats.steps += sol.t.size - 1
    stats.jacobian_evaluations += sol.njev
    stats.factorizations += sol.nlu
    return [sol.sol(t) for t in segment.out_times_s], sol.y[:, -1]


def cvode_segment(run: RunContext, segment: Segment) -> tuple[list[FloatArray], FloatArray]:
    """SUNDIALS CVODE (BDF, orders 1–5) through scikit-sundae over one input segment, with its
    sparse direct solver and the sparsity-grouped finite-difference Jacobian."""
    try:
        from sksundae.cvode import CVODE
    except ImportError:  # pragma: no cover - the test extra installs it
        raise InputError("method 'cvode' needs scikit-sundae: pip install scikit-sundae",
                         column="method") from None
    settings, rhs = run.settings, segment.rhs
    t0, t1, out_times = segment.t0_s, segment.t1_s, segment.out_times_s

    def fill(t: float, z: FloatArray, zdot: FloatArray) -> None:
        zdot[:] = rhs(t, z)

    solver = CVODE(fill, method="BDF", rtol=settings.rtol, atol=settings.atol_m,
                   linsolver="sparse", sparsity=segment.sparsity, max_num_steps=100_000,
                   first_step=min(settings.initial_step_s, t1 - t0),
                   max_step=settings.max_step_s)
    times = np.unique(np.concatenate([[t0], out_times, [t1]]))
    result = solver.solve(times, segment.z0)
    if not result.success:
        raise SolverError(f"CVODE failed between {t0} and {t1} s: {result.message}")
    run.stats.jacobian_evaluations += int(result.njev)
    at = np.searchsorted(result.t, out_times)  # with two times, result.t are its own steps
    return [result.y[k].copy() for k in at], result.y[-1].copy()


SEGMENT_SOLVERS: dict[str, Callable[[RunContext, Segment],
                                    tuple[list[FloatArray], FloatArray]]] = {
    "scipy_bdf": scipy_bdf_segment,
    "cvode": cvode_segment,
}
"""The library integrator of each baseline method."""


def _sparsity(system: PondedField) -> sp.csr_matrix:
    """Sparsity of the Jacobian of ``[G/W', cumulative flux rates]`` by ``[y, volumes]``."""
    m, n_flux = system.n + system.ns, len(FLUX_NAMES)
    base = system.model.jacobian_sparsity()
    ps = np.arange(system.n, m)
    coupling = sp.csr_matrix((np.ones(4 * system.ns),
                              (np.concatenate([system.top, system.top, ps, ps]),
                               np.concatenate([system.top, ps, system.top, ps]))), shape=(m, m))
    return sp.bmat([[sp.bmat([[base, None], [None, sp.identity(system.ns)]]) + coupling, None],
                    [sp.csr_matrix(np.ones((n_flux, m))), sp.csr_matrix((n_flux, n_flux))]],
                   format="csr")


def _rhs(system: PondedField, inputs: Inputs, stats: SolverStats) -> Rhs:
    """``[G(y)/W'(y), the field's boundary flux rates]`` under ``inputs`` (m/s, m³/s)."""
    m = system.n + system.ns
    unit_step = np.ones(m)

    def rhs(_t: float, z: FloatArray) -> FloatArray:
        y = z[:m]
        g, _ = system.fluxes(y, inputs, jacobian=False)
        stats.rhs_evaluations += 1
        rates = system.step_volumes(y, inputs, unit_step).sum(axis=1)
        return np.concatenate([g / system.storage_and_derivative(y)[1], rates])

    return rhs


def library_ode(run: RunContext, y0: FloatArray) -> None:
    """scipy BDF or SUNDIALS CVODE (``run.settings.method``) on ``dy/dt = G(y)/W'(y)`` with
    the cumulative fluxes as extra states, from the field's unknowns ``y0``, restarted at
    every input change, the Jacobian by finite differences grouped by its sparsity."""
    system, recorder, breakpoints = run.system, run.recorder, run.breakpoints
    m = y0.size
    n_flux = len(FLUX_NAMES)
    sparsity = _sparsity(system)
    solve_segment = SEGMENT_SOLVERS[run.settings.method]
    state = np.concatenate([y0, np.zeros(n_flux)])
    every = np.arange(m)

    def record(t_out: float, z: FloatArray) -> None:
        # These integrate the field totals; they are the first unknown's share.
        shares = np.zeros((n_flux, m))
        shares[:, 0] = z[m:]
        sample = Sample(np.full(m, t_out), z[:m], shares, system.storage(z[:m]))
        recorder.record(every, sample, sample)

    record(breakpoints[0], state)
    for seg_start, seg_end in zip(breakpoints[:-1], breakpoints[1:], strict=True):
        rhs = _rhs(system, run.segment_inputs(0.5 * (seg_start + seg_end)), run.stats)
        inside = recorder.out_times[(recorder.out_times > seg_start)
                                    & (recorder.out_times <= seg_end)]
        outputs, state = solve_segment(run, Segment(rhs, seg_start, seg_end, state, inside,
                                                    sparsity))
        for t_out, z in zip(inside, outputs, strict=True):
            record(t_out, z)
