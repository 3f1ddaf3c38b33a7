"""Time integration of the full-order field model under the pivot and the weather.

:func:`simulate` integrates the soil heads ``h`` (one per node) together with the ponded depth
``p`` (one per surface node) and returns a :class:`Trajectory`; water that the arm supplies
faster than the soil takes it ponds and infiltrates after the arm has passed (DESIGN §9).
Every flux entering or leaving the field is accumulated with the integrator's own recursion,
so the water balance closes to the Newton tolerance (``Trajectory.water_balance()``).

The package, one concept per module (docs/simulator.md gives the equations):

- :mod:`~pyomo_irr.simulate.api` — :func:`simulate`, the entry point;
- :mod:`~pyomo_irr.simulate.settings` — :class:`SimulationSettings`, :data:`METHODS`;
- :mod:`~pyomo_irr.simulate.results` — :class:`Trajectory`, :class:`SolverStats`,
  :data:`FLUX_NAMES`;
- :mod:`~pyomo_irr.simulate.context` — the run context every integrator takes;
- :mod:`~pyomo_irr.simulate.ponded` — the soil + surface-store system ``G(y)``, ``W(y)``;
- :mod:`~pyomo_irr.simulate.banded` — the banded Newton matrix;
- :mod:`~pyomo_irr.simulate.recorder` — outputs recorded at every sector's own steps;
- :mod:`~pyomo_irr.simulate.blocks` — sets of unknowns solved together;
- :mod:`~pyomo_irr.simulate.bdf2` — the mixed-form variable-step BDF2 step (``method="bdf2"``);
- :mod:`~pyomo_irr.simulate.multirate` — the BDF2 driver: sector multirate with the lagged
  azimuthal exchange and its error control;
- :mod:`~pyomo_irr.simulate.baselines` — scipy BDF and CVODE (``method="scipy_bdf"``,
  ``"cvode"``), the benchmark's baselines.
"""

from pyomo_irr.simulate.api import simulate
from pyomo_irr.simulate.bdf2 import NEWTON_REFRESH_RATE
from pyomo_irr.simulate.blocks import BLOCK_CACHE_SIZE
from pyomo_irr.simulate.multirate import MAX_STEP_GROWTH, MIN_LAG_WINDOW_S, MULTIRATE_PONDING_M
from pyomo_irr.simulate.ponded import SMOOTH_MIN_FRACTION
from pyomo_irr.simulate.results import FLUX_NAMES, SolverStats, Trajectory
from pyomo_irr.simulate.settings import METHODS, SimulationSettings

__all__ = [
    "BLOCK_CACHE_SIZE",
    "FLUX_NAMES",
    "MAX_STEP_GROWTH",
    "METHODS",
    "MIN_LAG_WINDOW_S",
    "MULTIRATE_PONDING_M",
    "NEWTON_REFRESH_RATE",
    "SMOOTH_MIN_FRACTION",
    "SimulationSettings",
    "SolverStats",
    "Trajectory",
    "simulate",
]
