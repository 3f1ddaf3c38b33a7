"""What every integrator of one simulation shares (:class:`RunContext`): the field's system,
the pivot, its events and the weather, the settings, the input breakpoints, the recorder and
the work counters."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.forcing import Forcing
from pyomo_irr.pivot import IrrigationEvent, Pivot
from pyomo_irr.simulate.ponded import Inputs, PondedField
from pyomo_irr.simulate.recorder import Recorder
from pyomo_irr.simulate.results import SolverStats
from pyomo_irr.simulate.settings import SimulationSettings

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RunContext:
    """One simulation's fixed data and its outputs.

    Attributes
    ----------
    system : PondedField
        The whole field's soil + surface-store system.
    events : sequence of IrrigationEvent
    pivot : Pivot
    forcing : Forcing
    settings : SimulationSettings
    breakpoints : ndarray
        Every time at which an input changes (pivot switches, day boundaries) and the run's
        start and end (s, increasing).
    recorder : Recorder
        Filled in by the integrator.
    stats : SolverStats
        Counted up by the integrator.
    """

    system: PondedField
    events: Sequence[IrrigationEvent]
    pivot: Pivot
    forcing: Forcing
    settings: SimulationSettings
    breakpoints: FloatArray
    recorder: Recorder
    stats: SolverStats

    def segment_inputs(self, t_mid_s: float) -> Inputs:
        """The whole field's inputs inside the input segment that holds ``t_mid_s``."""
        rain, tp, ev = self.forcing.at(t_mid_s)
        return Inputs(self.pivot.surface_input(t_mid_s, self.events), rain, tp, ev)

    def interval_inputs(self, t0_s: float, t1_s: float) -> tuple[FloatArray, FloatArray]:
        """The input breakpoints in ``[t0, t1]`` and the irrigation of every surface node (m/s)
        between consecutive ones."""
        inside = self.breakpoints[(self.breakpoints > t0_s) & (self.breakpoints < t1_s)]
        times = np.concatenate([[t0_s], inside, [t1_s]])
        irrigation = np.array([self.pivot.surface_input(0.5 * (a + b), self.events)
                               for a, b in zip(times[:-1], times[1:], strict=True)])
        return times, irrigation
