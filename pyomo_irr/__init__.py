"""pyomo_irr: knowledge-based optimal irrigation scheduling of a centre-pivot field.

Importing the package registers ``SolverFactory("cyipopt_nl")`` with Pyomo.
"""

from pyomo_irr.errors import InputError, SolverError

__version__ = "0.1.0"

__all__ = ["InputError", "SolverError", "__version__"]
