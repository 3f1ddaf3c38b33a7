"""The compiled NLP: CasADi graphs of ``f(x; p)``, ``g(x; p)``, their derivatives, and the cache.

CasADi's :meth:`casadi.NlpBuilder.import_nl` reads the lifted NL text of
:mod:`pyomo_irr.solvers.nl` from a temporary directory (always removed); the lifted constants
are extra NL variables that become ``p``. From it CasADi functions for :math:`f`,
:math:`\\nabla f`, :math:`g`, the sparse Jacobian of :math:`g` and the lower triangle of the
Hessian of the Lagrangian are built (SX or MX graph). Only the nonlinear parts are
differentiated; the linear parts' coefficient matrix is added. The result is stored under the
structure key in :data:`compiled_nlp_cache`, shared by every solver object.

References
----------
.. [1] J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings and M. Diehl, "CasADi: a software
   framework for nonlinear optimization and optimal control", Math. Prog. Comp. 11 (2019) 1–36.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import casadi
import numpy as np

from pyomo_irr.errors import SolverError
from pyomo_irr.solvers.nl import IntArray, LiftedNL

#: Number of compiled NLP structures kept by :data:`compiled_nlp_cache`.
DEFAULT_CACHE_ENTRIES = 4

#: Above this many lines of NL expression graph the derivatives are built on an MX graph
#: instead of SX, when ``ad_graph="auto"``. SX needs about 1 GB per million lines (scenario 2's
#: 54-state horizon, 2.7 million lines: 2.4 GB, 50 s); its MX build ran out of memory at 14 GB,
#: so MX is only the fallback for graphs too large for SX.
SX_MAX_EXPRESSION_LINES = 12_000_000

#: A CasADi symbolic expression (``casadi.SX`` or ``casadi.MX``).
Symbolic = Any


@dataclass
class CyipoptFunctions:
    """Callbacks of the cyipopt backend: outputs as nonzero vectors, and their sparsity."""

    f: casadi.Function
    grad_f: casadi.Function
    g: casadi.Function
    jac_g: casadi.Function
    hess: casadi.Function
    jac_structure: tuple[IntArray, IntArray]
    hess_structure: tuple[IntArray, IntArray]


@dataclass
class Derivatives:
    """Derivative functions of one compiled NLP, in the forms both backends take.

    ``nlpsol`` holds the ``grad_f``, ``jac_g`` and ``hess_lag`` options of
    :func:`casadi.nlpsol`; ``problem`` is its problem: an MX function of ``(x, p)`` that calls
    the compiled ``f`` and ``g`` (:func:`nlpsol_problem`).
    """

    cyipopt: CyipoptFunctions
    nlpsol: dict[str, casadi.Function]
    problem: casadi.Function


@dataclass
class CompiledNLP:
    """Symbolic NLP ``min f(x; p) s.t. g(x; p)`` and the derivative functions built from it.

    ``f`` is the objective in minimisation form (negated when the model maximises), as in
    CasADi's NL importer; ``f = f_nonlinear + linear_gradient·x`` and
    ``g = g_nonlinear + linear_jacobian·x``. ``derivatives`` (see :func:`build_derivatives`)
    and the casadi backend's ``nlpsol_by_options`` (IPOPT options → ``casadi.nlpsol``
    object) are built on first use.
    """

    x: Symbolic
    p: Symbolic
    f: Symbolic
    g: Symbolic
    f_nonlinear: Symbolic
    g_nonlinear: Symbolic
    linear_jacobian: Symbolic
    linear_gradient: Symbolic
    n_variables: int
    n_constraints: int
    derivatives: Derivatives | None = None
    nlpsol_by_options: dict[tuple[tuple[str, str], ...], casadi.Function] = field(
        default_factory=dict)


def build_symbolic(lifted: LiftedNL, graph: str) -> CompiledNLP:
    """Import the lifted NL text with CasADi and build ``f(x; p)`` and ``g(x; p)``.

    Parameters
    ----------
    lifted : LiftedNL
        Structure and data of the NL file.
    graph : {"SX", "MX"}
        CasADi expression type of the graphs that are differentiated.

    Returns
    -------
    CompiledNLP
    """
    n_var, n_con, n_lifted = lifted.n_variables, lifted.n_constraints, lifted.n_lifted
    builder = casadi.NlpBuilder()
    with tempfile.TemporaryDirectory(prefix="cyipopt_nl_") as directory:
        path = os.path.join(directory, "model.nl")
        with open(path, "w") as stream:
            stream.write(lifted.casadi_text)
        builder.import_nl(path, {})
    symbols = builder.x
    x_import = casadi.vertcat(*symbols[:n_var])
    p_import = casadi.vertcat(*symbols[n_var:]) if n_lifted else casadi.MX(0, 1)
    g_import = casadi.vertcat(*builder.g) if n_con else casadi.MX(0, 1)
    # Without an objective the importer leaves f empty: a feasibility problem, f = 0.
    f_import = builder.f if builder.f.shape == (1, 1) else casadi.MX.zeros(1, 1)
    imported = casadi.Function("nl", [x_import, p_import], [f_import, g_import])
    symbol_type = casadi.SX if graph == "SX" else casadi.MX
    if graph == "SX":
        imported = imported.expand()
    n_jac, n_grad = lifted.jacobian_rows.size, lifted.gradient_cols.size
    x: Symbolic = symbol_type.sym("x", n_var)
    p: Symbolic = symbol_type.sym("p", n_lifted + n_jac + n_grad)
    f_nonlinear, g_nonlinear = imported(x, p[:n_lifted])
    # Linear parts (J/G segments): the pattern is structure, the coefficients are parameters;
    # their derivatives are the coefficient matrix itself and are added after differentiation.
    sign = -1.0 if lifted.maximise else 1.0
    linear_jacobian = _sparse_parameter_matrix(
        n_con, n_var, lifted.jacobian_rows, lifted.jacobian_cols)(p[n_lifted:n_lifted + n_jac])
    linear_gradient = sign * _sparse_parameter_matrix(
        n_var, 1, lifted.gradient_cols, np.zeros(n_grad, dtype=np.int64))(p[n_lifted + n_jac:])
    return CompiledNLP(
        x=x, p=p,
        f=f_nonlinear + casadi.dot(linear_gradient, x),
        g=g_nonlinear + casadi.mtimes(linear_jacobian, x),
        f_nonlinear=f_nonlinear, g_nonlinear=g_nonlinear,
        linear_jacobian=linear_jacobian, linear_gradient=linear_gradient,
        n_variables=n_var, n_constraints=n_con,
    )


def _sparse_parameter_matrix(n_rows: int, n_cols: int, rows: IntArray,
                             cols: IntArray) -> casadi.Function:
    """CasADi function mapping coefficients (in the given entry order) to a sparse matrix."""
    coefficients = casadi.SX.sym("a", rows.size)
    sparsity = casadi.Sparsity.triplet(n_rows, n_cols, rows.tolist(), cols.tolist())
    column_major = np.lexsort((rows, cols)).tolist()  # CasADi stores nonzeros by column
    matrix = casadi.SX(sparsity, coefficients[column_major] if rows.size else coefficients)
    return casadi.Function("linear_part", [coefficients], [matrix])


def build_derivatives(nlp: CompiledNLP) -> Derivatives:
    r"""Gradient, Jacobian and Hessian of the Lagrangian, and the functions both backends use.

    Only the nonlinear parts are differentiated symbolically; the linear parts add their
    coefficient matrix to the Jacobian and gradient and nothing to the Hessian

    .. math::

        \nabla^2_{xx} L = \sigma \nabla^2 f_\mathrm{nl}
        + \sum_i \lambda_i \nabla^2 g_{\mathrm{nl},i}.

    Returns
    -------
    Derivatives
    """
    x, p = nlp.x, nlp.p
    symbol_type = type(x)
    multipliers = symbol_type.sym("lam", nlp.n_constraints)
    objective_factor = symbol_type.sym("sigma")
    jacobian: Symbolic = casadi.jacobian(nlp.g_nonlinear, x) + nlp.linear_jacobian
    gradient: Symbolic = casadi.densify(casadi.gradient(nlp.f_nonlinear, x) + nlp.linear_gradient)
    lagrangian = objective_factor * nlp.f_nonlinear + casadi.dot(multipliers, nlp.g_nonlinear)
    hessian: Symbolic = casadi.tril(casadi.hessian(lagrangian, x)[0])
    jac_rows, jac_cols = jacobian.sparsity().get_triplet()
    hess_rows, hess_cols = hessian.sparsity().get_triplet()
    empty = symbol_type(0, 1)
    cyipopt_functions = CyipoptFunctions(
        f=casadi.Function("f", [x, p], [nlp.f]),
        grad_f=casadi.Function("grad_f", [x, p], [gradient]),
        g=casadi.Function("g", [x, p], [nlp.g]),
        jac_g=casadi.Function("jac_g_nz", [x, p], [jacobian.nz[:] if jac_rows else empty]),
        hess=casadi.Function(
            "hess_lag", [x, p, objective_factor, multipliers],
            [hessian.nz[:] if hess_rows else empty],
        ),
        jac_structure=(np.asarray(jac_rows, dtype=int), np.asarray(jac_cols, dtype=int)),
        hess_structure=(np.asarray(hess_rows, dtype=int), np.asarray(hess_cols, dtype=int)),
    )
    nlpsol_functions = {
        "grad_f": casadi.Function("nlp_grad_f", [x, p], [nlp.f, gradient]),
        "jac_g": casadi.Function("nlp_jac_g", [x, p], [nlp.g, jacobian]),
        "hess_lag": casadi.Function(
            "nlp_hess_l", [x, p, objective_factor, multipliers], [hessian.T]),
    }
    return Derivatives(cyipopt=cyipopt_functions, nlpsol=nlpsol_functions,
                       problem=nlpsol_problem(cyipopt_functions.f, cyipopt_functions.g))


def nlpsol_problem(f: casadi.Function, g: casadi.Function) -> casadi.Function:
    """The problem ``casadi.nlpsol`` takes: ``(x, p) → (f, g)`` as an MX function of two calls.

    ``nlpsol`` makes its own objective and constraint functions from the problem it is given
    (``Function.factory``). From SX expressions that means sorting the whole graph again
    (scenario 2's horizon: 2.4 M instructions, about 1 s); from this function, two call nodes.
    So each new set of IPOPT options, which needs a new ``nlpsol``, builds nothing, and
    ``nlp_f`` calls ``f`` alone.
    """
    x = casadi.MX.sym("x", f.size1_in(0))
    p = casadi.MX.sym("p", f.size1_in(1))
    return casadi.Function("nlp", [x, p], [f(x, p), g(x, p)], ["x", "p"], ["f", "g"])


class CompiledNLPCache:
    """Least-recently-used store of compiled NLPs keyed by structural fingerprint.

    Shared by every ``cyipopt_nl`` solver object, so that a loop creating a new solver for each
    solve still reuses the derivative functions.

    Parameters
    ----------
    max_entries : int, default=DEFAULT_CACHE_ENTRIES
        Structures kept; the least recently used one is dropped beyond that.

    Attributes
    ----------
    builds : int
        Number of derivative builds so far (symbolic import, cyipopt callbacks and
        ``casadi.nlpsol`` constructions each count one). A re-solve after a data-only change
        leaves it unchanged.
    """

    def __init__(self, max_entries: int = DEFAULT_CACHE_ENTRIES) -> None:
        self.max_entries = max_entries
        self.builds = 0
        self._entries: OrderedDict[tuple[str, str], CompiledNLP] = OrderedDict()

    def get(self, key: str, graph: str) -> CompiledNLP | None:
        """Return the cached NLP for ``(key, graph)`` or ``None``."""
        entry = self._entries.get((key, graph))
        if entry is not None:
            self._entries.move_to_end((key, graph))
        return entry

    def put(self, key: str, graph: str, nlp: CompiledNLP) -> None:
        """Store ``nlp``, dropping the least recently used entry beyond ``max_entries``."""
        self._entries[(key, graph)] = nlp
        self._entries.move_to_end((key, graph))
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        """Forget every compiled NLP (the build counter is kept)."""
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)

    def compiled(self, lifted: LiftedNL, graph: str) -> tuple[CompiledNLP, float]:
        """The cached NLP of ``lifted``'s structure, built (and counted) if missing.

        Returns
        -------
        nlp : CompiledNLP
        build_s : float
            Time of the symbolic build (s), 0 when the NLP was cached.
        """
        nlp = self.get(lifted.structure_key, graph)
        if nlp is not None:
            return nlp, 0.0
        tic = time.perf_counter()
        nlp = build_symbolic(lifted, graph)
        build_s = time.perf_counter() - tic
        self.builds += 1
        self.put(lifted.structure_key, graph, nlp)
        return nlp, build_s

    def derivatives(self, nlp: CompiledNLP) -> tuple[Derivatives, float]:
        """``nlp.derivatives``, built (and counted) if missing; and the build time (s)."""
        if nlp.derivatives is not None:
            return nlp.derivatives, 0.0
        tic = time.perf_counter()
        try:
            nlp.derivatives = build_derivatives(nlp)
        except (MemoryError, RuntimeError) as error:
            if not isinstance(error, MemoryError) and "bad_alloc" not in str(error):
                raise
            graph = type(nlp.x).__name__
            other = " or ad_graph='SX'" if graph == "MX" else ""
            raise SolverError(
                f"out of memory building the derivatives of a {nlp.n_variables}-variable, "
                f"{nlp.n_constraints}-constraint NLP on CasADi's {graph} graph; a smaller "
                f"model (fewer reduced states or finite elements){other} may fit") from error
        self.builds += 1
        return nlp.derivatives, time.perf_counter() - tic


#: The cache used by every :class:`~pyomo_irr.solvers.plugin.CyIpoptNLSolver`.
compiled_nlp_cache = CompiledNLPCache()


def choose_graph(ad_graph: str, lifted: LiftedNL) -> str:
    """The CasADi graph for the option ``ad_graph`` ("auto": SX up to
    :data:`SX_MAX_EXPRESSION_LINES` lines of NL expression, MX above)."""
    if ad_graph != "auto":
        return ad_graph
    return "SX" if lifted.n_expression_lines <= SX_MAX_EXPRESSION_LINES else "MX"
