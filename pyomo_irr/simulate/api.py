"""The simulator's entry point, :func:`simulate`: validates the run, assembles its
:class:`~pyomo_irr.simulate.context.RunContext` and hands it to the integrator of the chosen
method."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.forcing import Forcing
from pyomo_irr.pivot import IrrigationEvent, Pivot
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate.baselines import library_ode
from pyomo_irr.simulate.context import RunContext
from pyomo_irr.simulate.multirate import mixed_bdf2
from pyomo_irr.simulate.ponded import PondedField
from pyomo_irr.simulate.recorder import Recorder
from pyomo_irr.simulate.results import FLUX_NAMES, SolverStats, Trajectory
from pyomo_irr.simulate.settings import SimulationSettings

FloatArray = NDArray[np.float64]

INTEGRATORS: dict[str, Callable[[RunContext, FloatArray], None]] = {
    "bdf2": mixed_bdf2,
    "scipy_bdf": library_ode,
    "cvode": library_ode,
}
"""The integrator of every method of :data:`~pyomo_irr.simulate.settings.METHODS`: each fills
the run's recorder and stats from the field's initial unknowns."""


def simulate(
    model: RichardsModel,
    h0: ArrayLike,
    events: Sequence[IrrigationEvent],
    forcing: Forcing,
    t_end_s: float,
    *,
    pivot: Pivot | None = None,
    settings: SimulationSettings | None = None,
    t_start_s: float = 0.0,
    ponding0_m: ArrayLike | None = None,
    **overrides: object,
) -> Trajectory:
    """Integrate the field from ``t_start_s`` to ``t_end_s``.

    Parameters
    ----------
    model : RichardsModel
    h0 : float or array of shape (n,)
        Initial heads (m).
    events : sequence of IrrigationEvent
        Pivot runs (revolution-averaged rates per ring); rain comes from ``forcing``.
    forcing : Forcing
        Daily rain, potential transpiration and evaporation; day 0 starts at time 0.
    t_end_s : float
    pivot : Pivot, optional
        Defaults to ``Pivot(model.grid)`` (8 h per revolution).
    settings : SimulationSettings, optional
        Keyword ``overrides`` replace fields of it (``simulate(..., rtol=1e-4)``); an unknown
        keyword raises :class:`~pyomo_irr.errors.InputError` naming it and the valid ones.
    ponding0_m : array of shape (n_surface,), optional
        Initial ponded depths (m), default 0.

    Returns
    -------
    Trajectory
        Heads and ponded depths every ``output_interval_s`` (and at ``t_end_s``), cumulative
        fluxes, storage and solver statistics.
    """
    settings = (settings or SimulationSettings()).with_overrides(**overrides)
    pivot = pivot or Pivot(model.grid)
    for event in events:
        pivot.check_event(event)
    if not t_end_s > t_start_s:
        raise InputError(f"t_end_s ({t_end_s}) must be after t_start_s ({t_start_s})",
                         column="t_end_s")
    h0 = np.broadcast_to(np.asarray(h0, dtype=float), (model.n,)).copy()
    if not np.all(np.isfinite(h0)):
        raise InputError("initial heads must be finite", column="h0")
    p0 = (np.zeros(model.grid.n_surface) if ponding0_m is None
          else np.broadcast_to(np.asarray(ponding0_m, float), (model.grid.n_surface,)).copy())
    breakpoints = np.unique(np.concatenate([
        [t_start_s],
        pivot.switch_times(events, t_start_s, t_end_s),
        forcing.day_boundaries(t_start_s, t_end_s),
        [t_end_s],
    ]))
    out_times = np.unique(np.concatenate([
        np.arange(t_start_s, t_end_s, settings.output_interval_s), [t_end_s]]))
    run = RunContext(system=PondedField(model, settings), events=events, pivot=pivot,
                     forcing=forcing, settings=settings, breakpoints=breakpoints,
                     recorder=Recorder(out_times, model.n + model.grid.n_surface),
                     stats=SolverStats())
    wall0 = time.perf_counter()
    INTEGRATORS[settings.method](run, np.concatenate([h0, p0]))
    run.stats.wall_s = time.perf_counter() - wall0
    values = run.recorder.values
    if np.any(np.isnan(values)):
        raise SolverError("internal error: some output times were not recorded")
    n = model.n
    return Trajectory(
        times_s=out_times,
        heads_m=values[:, :n],
        ponding_m=values[:, n:],
        cumulative_m3={name: run.recorder.cumulative[:, k] for k, name in enumerate(FLUX_NAMES)},
        storage_m3=run.recorder.storage,
        stats=run.stats,
    )
