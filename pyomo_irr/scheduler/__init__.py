"""Receding-horizon irrigation scheduler: the three-segment Pyomo collocation model (DESIGN §5).

One horizon: irrigate (rates per sprinkler decided), dry-down (free duration ``T``), next
irrigation; built once in Pyomo with pyomo.dae collocation and re-solved with IPOPT for each
new state and forecast. The package holds one concept per module:

- :mod:`~pyomo_irr.scheduler.settings` — :class:`SchedulerSettings` (and which fields shape
  the model);
- :mod:`~pyomo_irr.scheduler.cumulative` — element averages of the smooth cumulative daily
  weather (:func:`element_averages`);
- :mod:`~pyomo_irr.scheduler.formulation` — the NLP (:func:`build_horizon_model`, the
  formulation and its references) and :class:`~pyomo_irr.scheduler.formulation.HorizonProblem`,
  the built model with its context;
- :mod:`~pyomo_irr.scheduler.initialisation` — scipy BDF simulation of the reduced model that
  initialises the NLP;
- :mod:`~pyomo_irr.scheduler.plan` — :class:`HorizonPlan`, read from the solved model;
- :mod:`~pyomo_irr.scheduler.policy` — :class:`HorizonScheduler`: data, initialisation, solve
  and retries.

Usage::

    settings = SchedulerSettings.from_config(config)
    scheduler = HorizonScheduler(reduced_model, crop, settings)  # crop of the full model
    plan = scheduler.solve(heads0, forcing, t0_s)
"""

from pyomo_irr.scheduler.cumulative import element_averages
from pyomo_irr.scheduler.formulation import SEGMENTS as SEGMENTS
from pyomo_irr.scheduler.formulation import build_horizon_model
from pyomo_irr.scheduler.plan import HorizonPlan
from pyomo_irr.scheduler.policy import RETRY_MU_INIT as RETRY_MU_INIT
from pyomo_irr.scheduler.policy import HorizonScheduler
from pyomo_irr.scheduler.settings import COLLOCATION_SCHEMES as COLLOCATION_SCHEMES
from pyomo_irr.scheduler.settings import DEFAULT_SOLVER_OPTIONS, SchedulerSettings

# The module constants (imported "as" themselves) stay importable from here, as they were
# before the package; __all__ is the public contract.
__all__ = [
    "DEFAULT_SOLVER_OPTIONS",
    "HorizonPlan",
    "HorizonScheduler",
    "SchedulerSettings",
    "build_horizon_model",
    "element_averages",
]
