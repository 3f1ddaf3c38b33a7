"""The default integrator's driver (``method="bdf2"``): mixed-form BDF2 over synchronisation
intervals, every sector on its own clock while the pivot waters or water stands
(:class:`MixedBdf2`, :func:`mixed_bdf2`).

**Sector multirate** (``multirate=True``, default). While the pivot waters or water stands,
only the sector under the arm and those it has just left need small steps. Between
synchronisation points (the multiples of ``multirate_sync_s`` around events, day boundaries,
event starts and ends) the azimuthal exchange ``E(h)`` of every node is evaluated once, at
the interval's start, and held constant: the columns of the sectors decouple, and because the
lagged exchange is the same face flux with opposite signs on the two sides, it conserves water
exactly. Every sector then steps on its own clock, with its own step-size history, error test
and input breakpoints (the arm's arrival and departure); the sectors still stepping are solved
together in one vectorised Newton iteration per round, on the columns of just those sectors (a
:class:`~pyomo_irr.richards.Subdomain`), with the banded matrix, which is now the exact
Jacobian. The lag changes a node's balance by ``∫(E(h(t)) − E(h(t0))) dt``; the azimuthal
transmissibility is ``Δz²/(r Δθ)²`` of the vertical one (1e-2 at the centre ring of the default
grid, 1e-4 at the outer one), so the error is confined to the centre ring (docs/simulator.md);
after every interval it is estimated per node as ``½|E(t1) − E(t0)| L / V`` and an interval
beyond ``lag_tol_theta`` is redone shorter (:meth:`MixedBdf2.multirate_interval`).
Intervals without irrigation or ponding use one global step and run on to the next day
boundary or event start (the regular points only serve the lagged exchange). Every sector is
recorded at its own steps: an output time is filled in for a sector's unknowns (and its
share of the cumulative volumes and stored water) when its clock passes it, interpolating
linearly inside that step.

The step ratio is kept below 2 (BDF2 is zero-stable below 1 + √2), and the formula restarts
with implicit Euler at every pivot sector switch, day boundary and synchronisation point, so
no input is smeared.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.errors import SolverError
from pyomo_irr.simulate.bdf2 import History, State, attempt
from pyomo_irr.simulate.blocks import Blocks
from pyomo_irr.simulate.context import RunContext
from pyomo_irr.simulate.ponded import Inputs
from pyomo_irr.simulate.recorder import Sample
from pyomo_irr.simulate.results import FLUX_NAMES
from pyomo_irr.units import SECONDS_PER_DAY

FloatArray = NDArray[np.float64]

MULTIRATE_PONDING_M = 1e-6
"""Ponded depth (m) above which an interval without irrigation is still stepped multirate."""
MAX_STEP_GROWTH = 2.0
"""Largest ratio of consecutive steps (variable-step BDF2 is zero-stable below 1 + √2)."""
MIN_LAG_WINDOW_S = 60.0
"""Shortest multirate interval the lag-error control will cut to (s)."""


def mixed_bdf2(run: RunContext, y0: FloatArray) -> None:
    """Integrate ``run`` from the field's unknowns ``y0`` with :class:`MixedBdf2`."""
    MixedBdf2(run, y0).integrate()


def sync_points(run: RunContext) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Times at which every sector's clock meets: the run's ends, day boundaries, event
    starts and ends, and the multiples of ``multirate_sync_s`` on the simulation clock from an
    event's start until a day after its end (where the azimuthal exchange is re-evaluated);
    and which of them are only those regular points.

    The regular points keep to the clock, not to the event: counted from each event's start,
    they would find the arm at the same sectors in every revolution of every event (with the
    default half revolution, at the arm's step from the last sector to the first and halfway
    round), and the lag error, each time in the same direction, would pile up there over a
    season (1.3 m of head in the centre ring's deepest layer after 75 days of scenario 3,
    against 0.4 m on the clock; docs/simulator.md)."""
    t0, t1 = run.breakpoints[0], run.breakpoints[-1]
    fixed = np.concatenate([run.breakpoints[[0, -1]], run.forcing.day_boundaries(t0, t1)]
                           + [np.array([e.start_s, e.end_s]) for e in run.events])
    sync_s = run.settings.multirate_sync_s
    regular = np.concatenate([np.zeros(0)] + [
        np.arange(np.ceil(e.start_s / sync_s) * sync_s, e.end_s + SECONDS_PER_DAY, sync_s)
        for e in run.events])
    points = np.unique(np.concatenate([fixed, regular]))
    points = points[(points >= t0) & (points <= t1)]
    return points, ~np.isin(points, fixed)


class MixedBdf2:
    """Mixed-form BDF2 of one run over synchronisation intervals, multirate where the pivot or
    ponding makes some sectors fast (module docstring).

    Holds the run, the blocks of unknowns it solves and the state at the clocks' common time;
    records the initial state on construction.
    """

    def __init__(self, run: RunContext, y0: FloatArray) -> None:
        self.run = run
        system = run.system
        stored = system.storage(y0)
        self.state = State(y0.copy(), np.zeros((len(FLUX_NAMES), y0.size)), stored,
                           np.zeros_like(y0),
                           np.full(system.model.grid.ntheta, run.settings.initial_step_s))
        start = Sample(np.full(y0.size, run.breakpoints[0]), y0, self.state.cumulative, stored)
        run.recorder.record(np.arange(y0.size), start, start)
        self.blocks = Blocks(system)

    def integrate(self) -> None:
        """Integrate from the first breakpoint to the last."""
        run, state, n = self.run, self.state, self.run.system.n
        sync, regular = sync_points(run)
        window = run.settings.multirate_sync_s  # length of the next multirate interval
        t0, k = sync[0], 1  # sync[k] is the next synchronisation point after t0
        while k < sync.size:
            _, irrigation = run.interval_inputs(t0, sync[k])
            multirate = run.settings.multirate and bool(
                np.any(irrigation > 0) or np.any(state.y[n:] > MULTIRATE_PONDING_M))
            if not multirate:
                # One global stretch to the next fixed point: the regular points only
                # re-evaluate the lagged exchange of the multirate scheme.
                end = k
                while end < sync.size - 1 and regular[end]:
                    end += 1
                self.advance(t0, sync[end], None)
                t0, k = sync[end], end + 1
                continue
            t1, window = self.multirate_interval(t0, min(sync[k], t0 + window))
            t0 = t1
            k += int(t1 >= sync[k])

    def multirate_interval(self, t0: float, t1: float) -> tuple[float, float]:
        """One multirate interval from ``t0``, at most to ``t1``, under lag-error control.

        The lag error of node ``i`` is estimated as ``½|E_i(t1) − E_i(t0)| L / V_i`` (the
        trapezoid against the constant exchange). Beyond ``lag_tol_theta`` the interval is
        redone shorter, ``L·max(0.2, 0.9/√err)`` (the error grows as L²), from a copy of the
        state and of the recorder's rows. Returns the interval's end and the length proposed
        for the next one.
        """
        run, state = self.run, self.state
        field = self.blocks.field.system
        volumes = field.model.grid.volumes
        lagged = field.azimuthal_exchange(state.y)
        while True:
            saved = state.copy(), run.recorder.rows(t0, t1)
            self.advance(t0, t1, lagged)
            change = np.abs(field.azimuthal_exchange(state.y) - lagged)
            error = float(np.max(0.5 * change * (t1 - t0) / volumes)) / run.settings.lag_tol_theta
            factor = 0.9 / np.sqrt(max(error, 1e-10))
            if error <= 1.0 or t1 - t0 <= MIN_LAG_WINDOW_S:
                return t1, min(run.settings.multirate_sync_s, (t1 - t0) * min(2.0, factor))
            run.stats.rejected_intervals += 1
            state.restore(saved[0])
            run.recorder.restore(saved[1])
            t1 = t0 + max(MIN_LAG_WINDOW_S, (t1 - t0) * max(0.2, factor))

    def advance(self, t0: float, t1: float, lagged: FloatArray | None) -> None:
        """Advance the state from ``t0`` to ``t1``: the whole field on one clock, or every
        sector on its own with the azimuthal exchange held at ``lagged`` (m³/s per node).

        The irrigation between consecutive input breakpoints holds until the next. A group
        stops at the times where its own input changes. In the multirate scheme the azimuthal
        exchange is lagged (evaluated at the start, held constant), so the sectors are
        independent and each accepts or rejects its own steps; the sectors still stepping are
        solved together in one vectorised Newton iteration per round.
        """
        run, state, blocks, settings = self.run, self.state, self.blocks, self.run.settings
        times, irrigation = run.interval_inputs(t0, t1)
        rain, tp, ev = run.forcing.at(0.5 * (t0 + t1))
        grid = blocks.field.system.model.grid
        multirate = lagged is not None
        n_groups, n_seg = (grid.ntheta if multirate else 1), times.size - 1
        surface_group = (grid.sector[grid.surface_nodes] if multirate
                         else np.zeros(grid.n_surface, dtype=np.int64))
        surface_index = np.arange(grid.n_surface)
        # Own breakpoints: next_index[k, g] is the first k' > k at which group g's input changes.
        changed = np.zeros((n_seg + 1, n_groups), dtype=bool)
        changed[n_seg] = True
        for k in range(1, n_seg):
            changed[k, np.unique(surface_group[irrigation[k] != irrigation[k - 1]])] = True
        next_index = np.empty((n_seg, n_groups), dtype=np.int64)
        following = np.full(n_groups, n_seg)
        for k in range(n_seg - 1, -1, -1):
            next_index[k] = following
            following = np.where(changed[k], k, following)
        dt = (state.dt_s if multirate else np.array([state.dt_s.min()])).copy()
        t = np.full(n_groups, times[0])
        segment = np.zeros(n_groups, dtype=np.int64)
        every = np.arange(n_groups)
        self._start_inputs(surface_group, dt, every, irrigation[0] + rain)
        blocks.refresh()
        history = History(n_groups, state)
        while True:
            active = t < times[-1]
            if not np.any(active):
                break
            target = times[next_index[segment, every]]
            remaining = target - t
            step = np.where(active, np.minimum(np.minimum(dt, remaining), settings.max_step_s),
                            0.0)
            snap = active & (remaining - step < 1e-3 * step)
            step = np.where(snap, remaining, step)
            block = blocks.columns(np.flatnonzero(active)) if multirate else blocks.field
            sub, members, unknowns = block.system, block.members, block.system.unknowns
            inputs = Inputs(irrigation[segment[surface_group], surface_index][sub.surface],
                            rain, tp, ev, None if lagged is None else lagged[sub.subdomain.nodes])
            formula = history.formula(block, state, step)
            y_old, w_old = formula.start_y, formula.start_m3
            y_new, w_new, converged_here, error_here = attempt(run, block, formula, inputs)
            converged = np.zeros(n_groups, dtype=bool)
            converged[members] = converged_here
            error = np.full(n_groups, np.inf)
            error[members] = error_here
            accepted = active & converged & ((error <= 1.0) | (step <= 1e-3))
            failed = active & ~converged
            run.stats.rejected_steps += int(np.sum(active & ~accepted))
            if np.any(failed & (step < 4e-6)):
                raise SolverError(f"the BDF2 step failed at t = {t[failed].min():.1f} s: Newton "
                                  "does not converge even with a 1e-6 s step")
            dt = np.where(failed, step / 4.0, dt)
            shrink = active & converged & ~accepted
            factor = 0.9 * np.maximum(error, 1e-10) ** -history.error_exponent()
            dt = np.where(shrink, step * np.maximum(0.2, factor), dt)
            if not np.any(accepted):
                continue
            on_unknowns = block.groups.expand(accepted[members])
            step_taken = block.groups.expand(np.where(accepted, step, 0.0)[members])
            y_acc = np.where(on_unknowns, y_new, y_old)
            w_acc = np.where(on_unknowns, w_new, w_old)
            cumulative_old = state.cumulative[:, unknowns]
            volumes = np.where(on_unknowns, formula.carry_fraction * history.volumes[:, unknowns]
                               + sub.step_volumes(y_acc, inputs,
                                                  formula.implicit_step_s * on_unknowns), 0.0)
            cumulative_new = cumulative_old + volumes
            state.cumulative[:, unknowns] = cumulative_new
            history.accept(block, accepted, step, y_old, w_acc - w_old, volumes)
            state.ydot[unknowns] = np.where(on_unknowns,
                                            (y_acc - y_old) / np.maximum(step_taken, 1e-300),
                                            state.ydot[unknowns])
            state.y[unknowns], state.stored[unknowns] = y_acc, w_acc
            t_new = np.where(accepted, np.where(snap, target, t + step), t)
            if run.recorder.due(float(np.min(t[accepted])), float(np.max(t_new[accepted]))):
                on = np.flatnonzero(on_unknowns)
                run.recorder.record(
                    unknowns[on],
                    Sample(block.groups.expand(t[members])[on], y_old[on],
                           cumulative_old[:, on], w_old[on]),
                    Sample(block.groups.expand(t_new[members])[on], y_acc[on],
                           cumulative_new[:, on], w_acc[on]))
            t = t_new
            run.stats.steps += int(np.sum(accepted))
            growth = np.minimum(MAX_STEP_GROWTH, factor)
            # Keep the step (and the factorisation) unless it can grow by a useful factor.
            dt = np.where(accepted, np.where(growth > 1.5, step * growth, step), dt)
            crossed = np.flatnonzero(accepted & snap & (t < times[-1]))
            if crossed.size:
                history.restart(crossed)
                segment[crossed] = next_index[segment[crossed], crossed]
                self._start_inputs(surface_group, dt, crossed,
                                   irrigation[segment[surface_group], surface_index] + rain)
                block.matrix.lu = None  # the fluxes changed: refresh the Newton matrix
        state.ydot[grid.n:] = 0.0
        state.dt_s = dt if multirate else np.full(state.dt_s.size, dt[0])

    def _start_inputs(self, surface_group: NDArray[np.int64], dt: FloatArray,
                      started: NDArray[np.int64], supply: FloatArray) -> None:
        """New inputs for the groups ``started`` (``surface_group``: the group of every
        surface node): forget their ponding rate and, where water is supplied, start again
        from at most ``initial_step_s``."""
        state = self.state
        mine = np.isin(surface_group, started)
        n = state.y.size - surface_group.size
        state.ydot[n:][mine] = 0.0
        wet = np.unique(surface_group[mine & (supply > 0)])
        dt[wet] = np.minimum(dt[wet], self.run.settings.initial_step_s)
