"""pyomo_irr: knowledge-based optimal irrigation scheduling of a centre-pivot field.

Importing the package registers ``SolverFactory("cyipopt_nl")`` with Pyomo.
"""

__version__ = "0.1.0"

from pyomo_irr import solvers as _solvers  # noqa: E402,F401  (registers "cyipopt_nl")
from pyomo_irr.errors import InputError, SolverError  # noqa: E402
from pyomo_irr.kriging import load_soil_samples  # noqa: E402
from pyomo_irr.weather import load_weather  # noqa: E402

__all__ = ["InputError", "SolverError", "__version__", "load_soil_samples", "load_weather"]
