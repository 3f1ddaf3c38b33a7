"""NL → CasADi → IPOPT bridge, registered as ``SolverFactory("cyipopt_nl")``.

There is no ``ipopt`` executable here and Pyomo's own cyipopt interface needs PyNumero's ASL
library, which is not available. This package builds the same service from parts that are:

1. Pyomo's NL writer (:class:`pyomo.repn.plugins.nl_writer.NLWriter`, no symbolic labels, no
   linear presolve, so every active constraint is written and keeps a dual) writes the model.
2. :mod:`~pyomo_irr.solvers.nl` lifts every number in the NL expression graph (constants,
   linear coefficients: that is where mutable Params and fixed Vars end up) into a parameter
   vector ``p``; what is left is the *structure* of the NLP and its hash is the cache key.
   Bounds and initial values are read from the NL file as data.
3. :mod:`~pyomo_irr.solvers.compiled` imports the lifted text with CasADi and builds
   :math:`f`, :math:`\\nabla f`, :math:`g`, the sparse Jacobian of :math:`g` and the lower
   triangle of the Hessian of the Lagrangian (SX or MX graph), cached by structure.
4. :mod:`~pyomo_irr.solvers.backends` runs IPOPT, either the cyipopt-wheels build through
   :class:`cyipopt.Problem` or CasADi's bundled build through :func:`casadi.nlpsol`.
5. :mod:`~pyomo_irr.solvers.solution` maps the solution back through the writer's variable and
   constraint order (scaling and eliminated variables included) in Pyomo's ipopt sign
   convention (``dual = ∂f*/∂b``); :mod:`~pyomo_irr.solvers.statuses` classifies IPOPT's
   status; :mod:`~pyomo_irr.solvers.plugin` is the Pyomo plugin
   (:class:`~pyomo_irr.solvers.plugin.CyIpoptNLSolver`) with its options ``CONFIG``;
   :mod:`~pyomo_irr.solvers.persistent` the persistent one,
   ``SolverFactory("cyipopt_nl_persistent")``, which compiles a model once and re-solves it
   from its current data without writing NL again.

Re-solving a model whose structure did not change (only Param values, fixed-variable values,
bounds or initial values changed) reuses the compiled functions: the NL file is written again
(cheap) but nothing is differentiated again.

References
----------
.. [1] D. M. Gay, "Writing .nl files", Sandia National Laboratories, SAND2005-7907P, 2005.
.. [2] A. Wächter and L. T. Biegler, "On the implementation of an interior-point filter
   line-search algorithm for large-scale nonlinear programming", Math. Program. 106 (2006)
   25–57.
.. [3] J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings and M. Diehl, "CasADi: a software
   framework for nonlinear optimization and optimal control", Math. Prog. Comp. 11 (2019) 1–36.
"""

from pyomo_irr.solvers.backends import BACKENDS, IpoptBackend
from pyomo_irr.solvers.compiled import (
    DEFAULT_CACHE_ENTRIES,
    SX_MAX_EXPRESSION_LINES,
    CompiledNLPCache,
    compiled_nlp_cache,
)
from pyomo_irr.solvers.persistent import CyIpoptNLPersistentSolver
from pyomo_irr.solvers.plugin import CONFIG, TEE_PRINT_LEVEL, CyIpoptNLSolver
from pyomo_irr.solvers.solution import NLPSolution
from pyomo_irr.solvers.statuses import (
    ERROR_STATUS,
    IPOPT_RETURN_STATUS,
    LOADABLE_STATUSES,
    STATUS_TABLE,
)

__all__ = [
    "BACKENDS",
    "CONFIG",
    "DEFAULT_CACHE_ENTRIES",
    "ERROR_STATUS",
    "IPOPT_RETURN_STATUS",
    "LOADABLE_STATUSES",
    "STATUS_TABLE",
    "SX_MAX_EXPRESSION_LINES",
    "TEE_PRINT_LEVEL",
    "CompiledNLPCache",
    "CyIpoptNLPersistentSolver",
    "CyIpoptNLSolver",
    "IpoptBackend",
    "NLPSolution",
    "compiled_nlp_cache",
]
