"""NL → CasADi → IPOPT bridge, registered as ``SolverFactory("cyipopt_nl")``.

There is no ``ipopt`` executable here and Pyomo's own cyipopt interface needs PyNumero's ASL
library, which is not available. This module builds the same service from parts that are:

1. Pyomo's NL writer (:class:`pyomo.repn.plugins.nl_writer.NLWriter`, no symbolic labels, no
   linear presolve, so every active constraint is written and keeps a dual) writes the model.
2. Every number in the NL expression graph (constants, linear coefficients: that is where mutable
   Params and fixed Vars end up) is lifted into a parameter vector ``p``; what is left is the
   *structure* of the NLP and its hash is the cache key. Bounds and initial values are read
   from the NL file as data.
3. CasADi's :meth:`casadi.NlpBuilder.import_nl` reads the lifted NL text from a temporary
   directory (always removed); from it CasADi functions for :math:`f`, :math:`\\nabla f`,
   :math:`g`, the sparse Jacobian of :math:`g` and the lower triangle of the Hessian of the
   Lagrangian are built (SX or MX graph).
   Only the nonlinear parts are differentiated; the linear parts' coefficient matrix is added.
4. IPOPT solves, either the cyipopt-wheels build through :class:`cyipopt.Problem` or CasADi's
   bundled build through :func:`casadi.nlpsol` (given the same derivative functions through
   its ``grad_f``/``jac_g``/``hess_lag`` options), and the solution is mapped back through
   the writer's variable and constraint order (scaling and eliminated variables included).

Re-solving a model whose structure did not change (only Param values, fixed-variable values,
bounds or initial values changed) reuses the compiled functions: the NL file is written again
(cheap) but nothing is differentiated again.

Sign convention (the one Pyomo's ``ipopt`` shows, set by IPOPT's AMPL driver
``AmplTNLP::finalize_solution`` and passed through unchanged by Pyomo's SOL reader
``pyomo.contrib.solver.solvers.asl_sol_reader``): every multiplier is the derivative of the
optimal objective value with respect to the bound it belongs to,

.. math::

    \\mathrm{dual}_i = \\frac{\\partial f^*}{\\partial b_i}, \\qquad
    z^L_j = \\frac{\\partial f^*}{\\partial x^L_j}, \\qquad
    z^U_j = \\frac{\\partial f^*}{\\partial x^U_j},

with :math:`b_i` the active bound of constraint :math:`i`. In terms of IPOPT's own multipliers
(:math:`\\lambda`, :math:`z_L \\ge 0`, :math:`z_U \\ge 0` of
:math:`\\min \\sigma f` with :math:`\\sigma = +1` to minimise and :math:`-1` to maximise):
``dual = -σ λ``, ``ipopt_zL_out = σ z_L``, ``ipopt_zU_out = -σ z_U``. So when minimising an
active ``≥`` constraint has a positive dual, an active ``≤`` one a negative dual,
``ipopt_zL_out ≥ 0`` and ``ipopt_zU_out ≤ 0``; maximising flips all three signs.

References
----------
.. [1] D. M. Gay, "Writing .nl files", Sandia National Laboratories, SAND2005-7907P, 2005.
.. [2] A. Wächter and L. T. Biegler, "On the implementation of an interior-point filter
   line-search algorithm for large-scale nonlinear programming", Math. Program. 106 (2006)
   25–57.
.. [3] J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings and M. Diehl, "CasADi: a software
   framework for nonlinear optimization and optimal control", Math. Prog. Comp. 11 (2019) 1–36.
.. [4] IPOPT, ``src/Apps/AmplSolver/AmplTNLP.cpp`` (sign of the multipliers written to the
   SOL file).
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import tempfile
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import casadi
import numpy as np
from pyomo.common.collections import Bunch
from pyomo.core.base.objective import Objective, maximize, minimize
from pyomo.core.base.suffix import Suffix
from pyomo.core.expr import value as pyomo_value
from pyomo.opt import (
    SolutionStatus,
    SolverFactory,
    SolverResults,
    SolverStatus,
    TerminationCondition,
)
from pyomo.repn.plugins.nl_writer import NLWriter

from pyomo_irr.errors import InputError, SolverError

logger = logging.getLogger(__name__)

#: Number of compiled NLP structures kept by :data:`compiled_nlp_cache`.
DEFAULT_CACHE_ENTRIES = 4

#: Above this many lines of NL expression graph the derivatives are built on an MX graph
#: (less memory, slower evaluation) instead of SX, when ``ad_graph="auto"``.
SX_MAX_EXPRESSION_LINES = 2_000_000

#: IPOPT's ``print_level`` used with ``tee=True`` when the caller did not set one.
TEE_PRINT_LEVEL = 5

#: Options of this bridge (not passed to IPOPT), with their defaults and allowed values.
BRIDGE_OPTIONS = {
    "backend": ("casadi", ("casadi", "cyipopt")),
    "ad_graph": ("auto", ("auto", "SX", "MX")),
    "raise_on_failure": (False, (False, True)),
}

#: IPOPT's ApplicationReturnStatus: integer code (cyipopt's ``info["status"]``) → name (what
#: ``casadi.nlpsol`` reports as ``return_status``).
IPOPT_RETURN_STATUS = {
    0: "Solve_Succeeded",
    1: "Solved_To_Acceptable_Level",
    2: "Infeasible_Problem_Detected",
    3: "Search_Direction_Becomes_Too_Small",
    4: "Diverging_Iterates",
    5: "User_Requested_Stop",
    6: "Feasible_Point_Found",
    -1: "Maximum_Iterations_Exceeded",
    -2: "Restoration_Failed",
    -3: "Error_In_Step_Computation",
    -4: "Maximum_CpuTime_Exceeded",
    -5: "Maximum_WallTime_Exceeded",
    -10: "Not_Enough_Degrees_Of_Freedom",
    -11: "Invalid_Problem_Definition",
    -12: "Invalid_Option",
    -13: "Invalid_Number_Detected",
    -100: "Unrecoverable_Exception",
    -101: "NonIpopt_Exception_Thrown",
    -102: "Insufficient_Memory",
    -199: "Internal_Error",
}

#: IPOPT status name → (termination condition, solver status, solution status), following
#: the classes Pyomo's SOL reader (``pyomo.opt.plugins.sol``) gives IPOPT's AMPL result codes;
#: CPU/wall time limits are reported as ``maxTimeLimit`` rather than lumped with iterations.
STATUS_TABLE = {
    "Solve_Succeeded": (
        TerminationCondition.optimal, SolverStatus.ok, SolutionStatus.optimal),
    "Solved_To_Acceptable_Level": (
        TerminationCondition.optimal, SolverStatus.ok, SolutionStatus.optimal),
    "Feasible_Point_Found": (
        TerminationCondition.feasible, SolverStatus.ok, SolutionStatus.feasible),
    "Infeasible_Problem_Detected": (
        TerminationCondition.infeasible, SolverStatus.warning, SolutionStatus.infeasible),
    "Diverging_Iterates": (
        TerminationCondition.unbounded, SolverStatus.warning, SolutionStatus.unbounded),
    "Maximum_Iterations_Exceeded": (
        TerminationCondition.maxIterations, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "Maximum_CpuTime_Exceeded": (
        TerminationCondition.maxTimeLimit, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "Maximum_WallTime_Exceeded": (
        TerminationCondition.maxTimeLimit, SolverStatus.warning, SolutionStatus.stoppedByLimit),
    "User_Requested_Stop": (
        TerminationCondition.userInterrupt, SolverStatus.aborted, SolutionStatus.stoppedByLimit),
    "Invalid_Problem_Definition": (
        TerminationCondition.invalidProblem, SolverStatus.error, SolutionStatus.error),
    "Not_Enough_Degrees_Of_Freedom": (
        TerminationCondition.invalidProblem, SolverStatus.error, SolutionStatus.error),
}
#: Any status not in :data:`STATUS_TABLE` (restoration failure, tiny step, invalid number, …).
ERROR_STATUS = (TerminationCondition.error, SolverStatus.error, SolutionStatus.error)

#: Solver statuses whose (possibly non-optimal) point is loaded into the model, as Pyomo's
#: ``ModelSolutions.load_from`` does (it warns for ``warning``).
LOADABLE_STATUSES = (SolverStatus.ok, SolverStatus.warning)

#: NL operator codes by number of operands (Gay [1] table 8); others take one.
_NL_BINARY_OPERATORS = frozenset({0, 1, 2, 3, 4, 5, 6, 20, 21, 22, 23, 24, 28, 29, 30, 48, 55,
                                  56, 57, 58, 73})
_NL_NARY_OPERATORS = frozenset({11, 12, 54, 59, 60, 61, 70, 71, 74})
_NL_TERNARY_OPERATORS = frozenset({35, 65, 72})
_NL_POWER = "o5"

#: NL bound-type code → (has lower, has upper), Gay [1] table 17 (4: lower = upper).
_NL_BOUND_TYPES = {0: (True, True), 1: (False, True), 2: (True, False), 3: (False, False),
                   4: (True, True)}


# --------------------------------------------------------------------------------------------
# NL text → structure + data
# --------------------------------------------------------------------------------------------
@dataclass
class _LiftedNL:
    """An NL file split into its structure (for CasADi) and its data (numbers).

    ``parameters`` holds, in this order, the lifted expression constants, the linear
    coefficients of the constraints (``jacobian_rows``/``jacobian_cols`` pattern) and those of
    the objective (``gradient_cols`` pattern).
    """

    casadi_text: str
    structure_key: str
    n_variables: int
    n_constraints: int
    n_lifted: int
    n_expression_lines: int
    maximise: bool
    parameters: np.ndarray
    jacobian_rows: np.ndarray
    jacobian_cols: np.ndarray
    gradient_cols: np.ndarray
    x_lower: np.ndarray
    x_upper: np.ndarray
    g_lower: np.ndarray
    g_upper: np.ndarray
    x_initial: np.ndarray


def _read_bounds(lines, start, count):
    """Parse ``count`` NL bound lines (segments ``r``/``b``) into lower and upper arrays."""
    lower = np.full(count, -np.inf)
    upper = np.full(count, np.inf)
    for index, line in enumerate(lines[start:start + count]):
        tokens = line.split()
        kind = int(tokens[0])
        if kind not in _NL_BOUND_TYPES:
            raise InputError(f"unsupported NL bound type {kind} (complementarity?)")
        has_lower, has_upper = _NL_BOUND_TYPES[kind]
        if kind == 4:
            lower[index] = upper[index] = float(tokens[1])
        else:
            if has_lower:
                lower[index] = float(tokens[1])
            if has_upper:
                upper[index] = float(tokens[-1])
    return lower, upper


def _read_pairs(lines, start, count):
    """Parse ``count`` NL lines of ``index value`` into an int and a float array."""
    if count == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    pairs = np.array(" ".join(lines[start:start + count]).split(), dtype=float).reshape(-1, 2)
    return pairs[:, 0].astype(np.int64), pairs[:, 1]


def _subtree_end(lines, start):
    """Index of the line after the NL expression (prefix notation) that begins at ``start``."""
    pending = 1
    position = start
    while pending:
        line = lines[position]
        position += 1
        pending -= 1
        if line[:1] == "o":
            code = int(line[1:])
            if code in _NL_NARY_OPERATORS:
                pending += int(lines[position])
                position += 1
            elif code in _NL_BINARY_OPERATORS:
                pending += 2
            elif code in _NL_TERNARY_OPERATORS:
                pending += 3
            else:
                pending += 1
    return position


def _lift_nl(nl_text):
    """Split NL text into a structure (every data number replaced by a parameter) and data.

    Each numeric constant ``n<value>`` of the expression segments ``C``/``O``/``V`` becomes a
    reference ``v<n_var + k>`` to an extra NL variable that is treated as parameter ``p[k]``,
    except numeric exponents of ``pow``, which stay in the structure (CasADi then keeps
    ``x**2`` as a square instead of a general power);
    the linear terms of defined variables (``V``) are rewritten as a sum of products
    ``p[k] * v`` and the linear parts of constraints and objective (``J``/``G``) are kept aside
    as (pattern, coefficient) and added to the CasADi graph by :func:`_build_symbolic`. Bounds
    (``r``, ``b``) and initial values (``x``) become arrays; duals (``d``), suffixes (``S``)
    and the Jacobian column counts (``k``) are dropped (they are read from the model).

    Parameters
    ----------
    nl_text : str
        An NL file in text format as written by Pyomo's NL writer without symbolic labels.

    Returns
    -------
    _LiftedNL
    """
    lines = nl_text.split("\n")
    header = lines[:10]
    n_var, n_con = (int(token) for token in header[1].split()[:2])
    v_headers = [line for line in lines[10:] if line[:1] == "V"]
    n_linear_in_defined = sum(int(line.split()[1]) for line in v_headers)
    exponent_lines = set()
    for index, line in enumerate(lines):
        if line == _NL_POWER:
            exponent_start = _subtree_end(lines, index + 1)
            if lines[exponent_start][:1] == "n":
                exponent_lines.add(exponent_start)
    n_constants = sum(1 for line in lines[10:] if line[:1] == "n")
    n_lifted = n_constants - len(exponent_lines) + n_linear_in_defined
    shift = n_lifted

    def reference(index):
        return f"v{index if index < n_var else index + shift}"

    out = [header[0], " ".join([str(n_var + n_lifted)] + header[1].split()[1:5])]
    out.extend(header[2:10])
    lifted = []
    jac_rows, jac_cols, jac_coefs = [], [], []
    grad_cols, grad_coefs = [], []
    x_lower = np.full(n_var, -np.inf)
    x_upper = np.full(n_var, np.inf)
    g_lower = np.full(n_con, -np.inf)
    g_upper = np.full(n_con, np.inf)
    x_initial = np.zeros(n_var)
    maximise = False
    n_expression_lines = 0
    position = 10
    n_lines = len(lines)
    while position < n_lines:
        line = lines[position]
        key = line[:1]
        position += 1
        if key == "n" and position - 1 in exponent_lines:
            out.append(line)
            n_expression_lines += 1
        elif key == "n":
            out.append(f"v{n_var + len(lifted)}")
            lifted.append(float(line[1:]))
            n_expression_lines += 1
        elif key == "v":
            out.append(reference(int(line[1:])))
            n_expression_lines += 1
        elif key in ("o", "h") or key.isdigit():
            out.append(line)
            n_expression_lines += 1
        elif key == "C":
            out.append(line)
        elif key == "O":
            out.append(line)
            maximise = line.split()[1] != "0"
        elif key == "V":
            index, n_terms, kind = (int(token) for token in line[1:].split())
            out.append(f"V{index + shift} 0 {kind}")
            if n_terms:
                out.extend(("o54", str(n_terms + 1)))
                for term in lines[position:position + n_terms]:
                    column, coefficient = term.split()
                    out.extend(("o2", f"v{n_var + len(lifted)}", reference(int(column))))
                    lifted.append(float(coefficient))
                position += n_terms
        elif key in ("J", "G"):
            index, n_terms = (int(token) for token in line[1:].split())
            columns, coefficients = _read_pairs(lines, position, n_terms)
            position += n_terms
            if key == "J":
                jac_rows.append(np.full(n_terms, index, dtype=np.int64))
                jac_cols.append(columns)
                jac_coefs.append(coefficients)
            else:
                grad_cols.append(columns)
                grad_coefs.append(coefficients)
        elif key == "r":
            g_lower, g_upper = _read_bounds(lines, position, n_con)
            position += n_con
        elif key == "b":
            x_lower, x_upper = _read_bounds(lines, position, n_var)
            position += n_var
        elif key == "x":
            count = int(line[1:])
            columns, values = _read_pairs(lines, position, count)
            x_initial[columns] = values
            position += count
        elif key in ("d", "k"):
            position += int(line[1:])
        elif key == "S":
            position += int(line.split()[1])
        elif key == "":
            continue
        else:
            raise InputError(
                f"NL segment '{key}' (external functions or logical constraints) is not "
                "supported by cyipopt_nl"
            )
    def joined(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    jacobian_rows = joined(jac_rows, np.int64)
    jacobian_cols = joined(jac_cols, np.int64)
    gradient_cols = joined(grad_cols, np.int64)
    casadi_text = "\n".join(out) + "\n"
    digest = hashlib.sha1(casadi_text.encode())
    for pattern in (jacobian_rows, jacobian_cols, gradient_cols):
        digest.update(pattern.tobytes())
        digest.update(b"|")
    return _LiftedNL(
        casadi_text=casadi_text,
        structure_key=digest.hexdigest(),
        n_variables=n_var,
        n_constraints=n_con,
        n_lifted=n_lifted,
        n_expression_lines=n_expression_lines,
        maximise=maximise,
        parameters=np.concatenate(
            [np.asarray(lifted, dtype=float), joined(jac_coefs, float), joined(grad_coefs, float)]
        ),
        jacobian_rows=jacobian_rows,
        jacobian_cols=jacobian_cols,
        gradient_cols=gradient_cols,
        x_lower=x_lower,
        x_upper=x_upper,
        g_lower=g_lower,
        g_upper=g_upper,
        x_initial=x_initial,
    )


# --------------------------------------------------------------------------------------------
# Compiled NLP (CasADi graphs and functions), cached by structure
# --------------------------------------------------------------------------------------------
@dataclass
class _CompiledNLP:
    """Symbolic NLP ``min f(x; p) s.t. g(x; p)`` and the derivative functions built from it.

    ``f`` is the objective in minimisation form (negated when the model maximises), as in
    CasADi's NL importer; ``f = f_nonlinear + linear_gradient·x`` and
    ``g = g_nonlinear + linear_jacobian·x``. ``derivatives`` (see :func:`_build_derivatives`)
    and the casadi backend's ``nlpsol_by_options`` are built on first use.
    """

    x: object
    p: object
    f: object
    g: object
    f_nonlinear: object
    g_nonlinear: object
    linear_jacobian: object
    linear_gradient: object
    n_variables: int
    n_constraints: int
    derivatives: dict | None = None
    nlpsol_by_options: dict = field(default_factory=dict)


def _build_symbolic(lifted, graph):
    """Import the lifted NL text with CasADi and build ``f(x; p)`` and ``g(x; p)``.

    Parameters
    ----------
    lifted : _LiftedNL
        Structure and data of the NL file.
    graph : {"SX", "MX"}
        CasADi expression type of the graphs that are differentiated.

    Returns
    -------
    _CompiledNLP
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
    x = symbol_type.sym("x", n_var)
    p = symbol_type.sym("p", n_lifted + n_jac + n_grad)
    f_nonlinear, g_nonlinear = imported(x, p[:n_lifted])
    # Linear parts (J/G segments): the pattern is structure, the coefficients are parameters;
    # their derivatives are the coefficient matrix itself and are added after differentiation.
    sign = -1.0 if lifted.maximise else 1.0
    linear_jacobian = _sparse_parameter_matrix(
        n_con, n_var, lifted.jacobian_rows, lifted.jacobian_cols)(p[n_lifted:n_lifted + n_jac])
    linear_gradient = sign * _sparse_parameter_matrix(
        n_var, 1, lifted.gradient_cols, np.zeros(n_grad, dtype=np.int64))(p[n_lifted + n_jac:])
    return _CompiledNLP(
        x=x, p=p,
        f=f_nonlinear + casadi.dot(linear_gradient, x),
        g=g_nonlinear + casadi.mtimes(linear_jacobian, x),
        f_nonlinear=f_nonlinear, g_nonlinear=g_nonlinear,
        linear_jacobian=linear_jacobian, linear_gradient=linear_gradient,
        n_variables=n_var, n_constraints=n_con,
    )


def _sparse_parameter_matrix(n_rows, n_cols, rows, cols):
    """CasADi function mapping coefficients (in the given entry order) to a sparse matrix."""
    coefficients = casadi.SX.sym("a", rows.size)
    sparsity = casadi.Sparsity.triplet(n_rows, n_cols, rows.tolist(), cols.tolist())
    column_major = np.lexsort((rows, cols)).tolist()  # CasADi stores nonzeros by column
    matrix = casadi.SX(sparsity, coefficients[column_major] if rows.size else coefficients)
    return casadi.Function("linear_part", [coefficients], [matrix])


def _build_derivatives(nlp):
    r"""Gradient, Jacobian and Hessian of the Lagrangian, and the functions both backends use.

    Only the nonlinear parts are differentiated symbolically; the linear parts add their
    coefficient matrix to the Jacobian and gradient and nothing to the Hessian

    .. math::

        \nabla^2_{xx} L = \sigma \nabla^2 f_\mathrm{nl}
        + \sum_i \lambda_i \nabla^2 g_{\mathrm{nl},i}.

    Returns
    -------
    dict
        ``cyipopt``: functions with outputs as nonzero vectors plus the sparsity triplets;
        ``nlpsol``: the ``grad_f``, ``jac_g`` and ``hess_lag`` options of
        :func:`casadi.nlpsol`.
    """
    x, p = nlp.x, nlp.p
    symbol_type = type(x)
    multipliers = symbol_type.sym("lam", nlp.n_constraints)
    objective_factor = symbol_type.sym("sigma")
    jacobian = casadi.jacobian(nlp.g_nonlinear, x) + nlp.linear_jacobian
    gradient = casadi.densify(casadi.gradient(nlp.f_nonlinear, x) + nlp.linear_gradient)
    lagrangian = objective_factor * nlp.f_nonlinear + casadi.dot(multipliers, nlp.g_nonlinear)
    hessian = casadi.tril(casadi.hessian(lagrangian, x)[0])
    jac_rows, jac_cols = jacobian.sparsity().get_triplet()
    hess_rows, hess_cols = hessian.sparsity().get_triplet()
    empty = symbol_type(0, 1)
    cyipopt_functions = {
        "f": casadi.Function("f", [x, p], [nlp.f]),
        "grad_f": casadi.Function("grad_f", [x, p], [gradient]),
        "g": casadi.Function("g", [x, p], [nlp.g]),
        "jac_g": casadi.Function("jac_g_nz", [x, p], [jacobian.nz[:] if jac_rows else empty]),
        "hess": casadi.Function(
            "hess_lag", [x, p, objective_factor, multipliers],
            [hessian.nz[:] if hess_rows else empty],
        ),
        "jac_structure": (np.asarray(jac_rows, dtype=int), np.asarray(jac_cols, dtype=int)),
        "hess_structure": (np.asarray(hess_rows, dtype=int), np.asarray(hess_cols, dtype=int)),
    }
    nlpsol_functions = {
        "grad_f": casadi.Function("nlp_grad_f", [x, p], [nlp.f, gradient]),
        "jac_g": casadi.Function("nlp_jac_g", [x, p], [nlp.g, jacobian]),
        "hess_lag": casadi.Function(
            "nlp_hess_l", [x, p, objective_factor, multipliers], [hessian.T]),
    }
    return {"cyipopt": cyipopt_functions, "nlpsol": nlpsol_functions}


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

    def __init__(self, max_entries=DEFAULT_CACHE_ENTRIES):
        self.max_entries = max_entries
        self.builds = 0
        self._entries = OrderedDict()

    def get(self, key, graph):
        """Return the cached NLP for ``(key, graph)`` or ``None``."""
        entry = self._entries.get((key, graph))
        if entry is not None:
            self._entries.move_to_end((key, graph))
        return entry

    def put(self, key, graph, nlp):
        """Store ``nlp``, dropping the least recently used entry beyond ``max_entries``."""
        self._entries[(key, graph)] = nlp
        self._entries.move_to_end((key, graph))
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)

    def clear(self):
        """Forget every compiled NLP (the build counter is kept)."""
        self._entries.clear()

    def __len__(self):
        return len(self._entries)


#: The cache used by every :class:`CyIpoptNLSolver`.
compiled_nlp_cache = CompiledNLPCache()


# --------------------------------------------------------------------------------------------
# IPOPT backends; all speak IPOPT's own multiplier convention (λ, z_L ≥ 0, z_U ≥ 0)
# --------------------------------------------------------------------------------------------
@dataclass
class _IpoptOutcome:
    """What one IPOPT run returned, in IPOPT's convention for ``min f`` (scaled space)."""

    x: np.ndarray
    lam_g: np.ndarray
    z_lower: np.ndarray
    z_upper: np.ndarray
    objective: float
    status_name: str
    iterations: int
    build_s: float
    ipopt_s: float


class _BufferedFunction:
    """Evaluate a one-output CasADi function into a preallocated NumPy array, without copies.

    Calling a :class:`casadi.Function` with NumPy arguments converts every argument to a
    ``DM`` (tens of ms for a long parameter vector); the buffer interface reads the arrays in
    place, which is what keeps the cyipopt callbacks cheap.
    """

    def __init__(self, function, constant_arguments):
        self._buffer, self._evaluate = function.buffer()
        self._arguments = dict(constant_arguments)  # keeps the arrays alive
        for index, array in self._arguments.items():
            self._buffer.set_arg(index, memoryview(array))
        self.output = np.zeros(function.nnz_out(0))
        self._buffer.set_res(0, memoryview(self.output))

    def __call__(self, *varying_arguments):
        for index, array in varying_arguments:
            array = np.ascontiguousarray(array, dtype=float)
            self._arguments[index] = array
            self._buffer.set_arg(index, memoryview(array))
        self._evaluate()
        return self.output


class _CyipoptProblem:
    """cyipopt callback object evaluating compiled CasADi functions at fixed parameters."""

    def __init__(self, callbacks, parameters):
        constant = {1: np.ascontiguousarray(parameters, dtype=float)}
        self._f, self._grad_f, self._g, self._jac_g, self._hess = (
            _BufferedFunction(callbacks[name], constant)
            for name in ("f", "grad_f", "g", "jac_g", "hess"))
        self._jac_structure = callbacks["jac_structure"]
        self._hess_structure = callbacks["hess_structure"]
        self.iterations = 0

    def objective(self, x):
        return float(self._f((0, x))[0])

    def gradient(self, x):
        return self._grad_f((0, x))

    def constraints(self, x):
        return self._g((0, x))

    def jacobian(self, x):
        return self._jac_g((0, x))

    def jacobianstructure(self):
        return self._jac_structure

    def hessian(self, x, lagrange, obj_factor):
        return self._hess((0, x), (2, np.array([obj_factor])), (3, lagrange))

    def hessianstructure(self):
        return self._hess_structure

    def intermediate(self, alg_mod, iter_count, *_progress):
        self.iterations = int(iter_count)
        return True


def _ensure_derivatives(nlp, cache):
    """Build ``nlp.derivatives`` if missing; return the time it took (s)."""
    if nlp.derivatives is not None:
        return 0.0
    tic = time.perf_counter()
    nlp.derivatives = _build_derivatives(nlp)
    cache.builds += 1
    return time.perf_counter() - tic


def _solve_cyipopt(nlp, data, start, ipopt_options, cache):
    """Solve with cyipopt-wheels' IPOPT through :class:`cyipopt.Problem`."""
    import cyipopt

    build_s = _ensure_derivatives(nlp, cache)
    callbacks = _CyipoptProblem(nlp.derivatives["cyipopt"], data.parameters)
    problem = cyipopt.Problem(
        n=nlp.n_variables, m=nlp.n_constraints, problem_obj=callbacks,
        lb=data.x_lower, ub=data.x_upper, cl=data.g_lower, cu=data.g_upper,
    )
    for name, value in ipopt_options.items():
        try:
            problem.add_option(name, value)
        except TypeError as error:
            raise InputError(f"IPOPT rejected option {name}={value!r}", column=name) from error
    tic = time.perf_counter()
    x, info = problem.solve(start["x"], lagrange=start["lam_g"], zl=start["z_lower"],
                            zu=start["z_upper"])
    ipopt_s = time.perf_counter() - tic
    return _IpoptOutcome(
        x=np.asarray(x), lam_g=np.asarray(info["mult_g"]),
        z_lower=np.asarray(info["mult_x_L"]), z_upper=np.asarray(info["mult_x_U"]),
        objective=float(info["obj_val"]),
        status_name=IPOPT_RETURN_STATUS.get(int(info["status"]), "Internal_Error"),
        iterations=callbacks.iterations, build_s=build_s, ipopt_s=ipopt_s,
    )


def _solve_casadi(nlp, data, start, ipopt_options, cache):
    """Solve with CasADi's bundled IPOPT through :func:`casadi.nlpsol`."""
    options_key = tuple(sorted((name, str(value)) for name, value in ipopt_options.items()))
    solver = nlp.nlpsol_by_options.get(options_key)
    build_s = _ensure_derivatives(nlp, cache)
    if solver is None:
        tic = time.perf_counter()
        quiet = ipopt_options.get("print_level", 0) == 0
        try:
            solver = casadi.nlpsol(
                "cyipopt_nl", "ipopt", {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g},
                {"ipopt": dict(ipopt_options), "print_time": not quiet, "error_on_fail": False,
                 "calc_lam_p": False, **nlp.derivatives["nlpsol"]},
            )
        except RuntimeError as error:
            reasons = [line for line in str(error).splitlines() if "IPOPT option" in line]
            if not reasons:
                raise
            raise InputError(f"IPOPT rejected an option ({reasons[0].split(': ', 1)[-1]})",
                             column="options") from error
        nlp.nlpsol_by_options[options_key] = solver
        build_s += time.perf_counter() - tic
        cache.builds += 1
    tic = time.perf_counter()
    solution = solver(
        x0=start["x"], p=data.parameters, lbx=data.x_lower, ubx=data.x_upper,
        lbg=data.g_lower, ubg=data.g_upper, lam_g0=start["lam_g"],
        lam_x0=start["z_upper"] - start["z_lower"],
    )
    ipopt_s = time.perf_counter() - tic
    stats = solver.stats()
    lam_x = solution["lam_x"].full().ravel()
    return _IpoptOutcome(
        x=solution["x"].full().ravel(), lam_g=solution["lam_g"].full().ravel(),
        z_lower=np.maximum(-lam_x, 0.0), z_upper=np.maximum(lam_x, 0.0),
        objective=float(solution["f"]), status_name=stats.get("return_status", "Internal_Error"),
        iterations=int(stats.get("iter_count", 0)), build_s=build_s, ipopt_s=ipopt_s,
    )


#: ``backend`` option value → function running that IPOPT build.
BACKENDS = {"cyipopt": _solve_cyipopt, "casadi": _solve_casadi}


# --------------------------------------------------------------------------------------------
# Solution in Pyomo's convention
# --------------------------------------------------------------------------------------------
@dataclass
class NLPSolution:
    """Primal and dual values of one solve, unscaled and in Pyomo's ipopt sign convention.

    Attributes
    ----------
    variables, constraints : list
        Pyomo ``VarData`` and ``ConstraintData`` in NL order.
    eliminated_vars : list of (VarData, expression)
        Variables the NL writer eliminated, evaluated after the others are loaded.
    primal : numpy.ndarray, shape (n,)
        Variable values.
    duals : numpy.ndarray, shape (m,)
        :math:`\\partial f^* / \\partial b_i` for each constraint.
    z_lower, z_upper : numpy.ndarray, shape (n,)
        :math:`\\partial f^* / \\partial x^L_j` (``ipopt_zL_out``) and
        :math:`\\partial f^* / \\partial x^U_j` (``ipopt_zU_out``).
    """

    variables: list
    constraints: list
    eliminated_vars: list
    primal: np.ndarray
    duals: np.ndarray
    z_lower: np.ndarray
    z_upper: np.ndarray

    def load_into(self, model):
        """Set variable values and fill the model's import suffixes that exist.

        Parameters
        ----------
        model : pyomo.core.base.block.BlockData
            The model that was solved; suffixes ``dual``, ``ipopt_zL_out`` and
            ``ipopt_zU_out`` are filled when they exist with import enabled.
        """
        for var, value in zip(self.variables, self.primal.tolist(), strict=True):
            var.set_value(value, skip_validation=True)
        for var, expression in self.eliminated_vars:
            var.set_value(float(pyomo_value(expression)), skip_validation=True)
        for name, components, values in (
            ("dual", self.constraints, self.duals),
            ("ipopt_zL_out", self.variables, self.z_lower),
            ("ipopt_zU_out", self.variables, self.z_upper),
        ):
            suffix = _suffix(model, name)
            if suffix is not None and suffix.import_enabled():
                suffix.update(zip(components, values.tolist(), strict=True))


def _suffix(model, name):
    """The model's top-level :class:`~pyomo.core.base.suffix.Suffix` called ``name``."""
    component = model.component(name)
    return component if isinstance(component, Suffix) else None


def _scales(info, n_var, n_con):
    """Variable, constraint and objective scaling factors of the NL writer (1 if unscaled)."""
    if info.scaling is None:
        return np.ones(n_var), np.ones(n_con), 1.0
    objective_scale = info.scaling.objectives[0] if info.scaling.objectives else 1.0
    return (np.asarray(info.scaling.variables, dtype=float),
            np.asarray(info.scaling.constraints, dtype=float), float(objective_scale))


def _starting_point(model, info, lifted, scales, warm_start_duals):
    """Initial primal (from the NL file) and, if asked, multipliers from the model's suffixes.

    Multipliers are converted from Pyomo's convention (see module docstring) to IPOPT's.
    """
    var_scale, con_scale, obj_scale = scales
    sign = -1.0 if lifted.maximise else 1.0
    n_var, n_con = lifted.n_variables, lifted.n_constraints
    start = {"x": lifted.x_initial.copy(), "lam_g": np.zeros(n_con),
             "z_lower": np.zeros(n_var), "z_upper": np.zeros(n_var)}
    if not warm_start_duals:
        return start
    sources = (("dual", "lam_g", info.constraints, -sign * obj_scale / con_scale),
               ("ipopt_zL_in", "z_lower", info.variables, sign * obj_scale / var_scale),
               ("ipopt_zU_in", "z_upper", info.variables, -sign * obj_scale / var_scale))
    for suffix_name, key, components, factor in sources:
        suffix = _suffix(model, suffix_name)
        if suffix is not None and len(suffix):
            values = np.array([suffix.get(component, 0.0) or 0.0 for component in components])
            start[key] = values * factor
    start["z_lower"] = np.maximum(start["z_lower"], 0.0)
    start["z_upper"] = np.maximum(start["z_upper"], 0.0)
    return start


def _to_pyomo_solution(outcome, info, lifted, scales):
    """Unscale the IPOPT outcome and convert multipliers to Pyomo's sign convention."""
    var_scale, con_scale, obj_scale = scales
    sign = -1.0 if lifted.maximise else 1.0
    return NLPSolution(
        variables=list(info.variables),
        constraints=list(info.constraints),
        eliminated_vars=list(info.eliminated_vars),
        primal=outcome.x / var_scale,
        duals=-sign * outcome.lam_g * con_scale / obj_scale,
        z_lower=sign * outcome.z_lower * var_scale / obj_scale,
        z_upper=-sign * outcome.z_upper * var_scale / obj_scale,
    )


# --------------------------------------------------------------------------------------------
# The Pyomo solver plugin
# --------------------------------------------------------------------------------------------
@SolverFactory.register(
    "cyipopt_nl",
    doc="IPOPT (cyipopt-wheels or CasADi's build) on Pyomo's NL file with CasADi derivatives, "
    "compiled once per model structure (pyomo_irr)",
)
class CyIpoptNLSolver:
    """Pyomo solver ``cyipopt_nl``: NL writer → CasADi derivatives → IPOPT.

    Use it as Pyomo's ``ipopt``::

        opt = SolverFactory("cyipopt_nl", backend="casadi")
        opt.options["tol"] = 1e-8
        results = opt.solve(model, tee=False)
        model.dual[model.some_constraint]

    Parameters
    ----------
    backend : {"casadi", "cyipopt"}, default="casadi"
        IPOPT build: CasADi's bundled IPOPT via ``casadi.nlpsol`` or cyipopt-wheels' via
        ``cyipopt.Problem``. Both evaluate the same CasADi graph.
    ad_graph : {"auto", "SX", "MX"}, default="auto"
        CasADi expression type that is differentiated: SX (scalar graph, fastest evaluation)
        up to :data:`SX_MAX_EXPRESSION_LINES` lines of NL expression, MX above.
    raise_on_failure : bool, default=False
        Raise :class:`pyomo_irr.errors.SolverError` (without loading anything) when the
        termination condition is not optimal, instead of reporting it in the results.
    options : dict, optional
        IPOPT options (``tol``, ``max_iter``, ``print_level``, ``mu_strategy``,
        ``linear_solver``, ``max_cpu_time``, ``warm_start_init_point``, …); the three
        options above may also be given here.

    Notes
    -----
    *Caching.* The compiled functions are stored in :data:`compiled_nlp_cache` under the hash
    of the NL structure: the NL text with every expression constant and linear coefficient
    lifted out, plus the sparsity pattern of the linear parts. Anything that changes only
    numbers — mutable Param values, values of fixed Vars, variable and constraint bounds,
    initial values — reuses them. Adding/removing components, fixing or unfixing a variable,
    activating a constraint, or a data value that makes the NL writer drop a term (a
    coefficient that becomes exactly 0) changes the structure and triggers a rebuild. With
    the casadi backend the IPOPT options are part of the ``nlpsol`` object, so a change of
    options constructs a new one (the derivative functions are reused).

    *Failures.* A non-optimal solve never raises unless ``raise_on_failure``. With
    ``load_solutions=True`` the point IPOPT stopped at is loaded for statuses ``ok`` and
    ``warning`` (infeasible, iteration or time limit), with a logged warning for the latter,
    as Pyomo's ``ModelSolutions.load_from`` does; nothing is loaded for ``error`` statuses.

    *Warm start.* The primal start is the variables' current values. With the IPOPT option
    ``warm_start_init_point="yes"`` the multipliers start from the model's ``dual``,
    ``ipopt_zL_in`` and ``ipopt_zU_in`` suffixes when they exist (any direction; values in
    Pyomo's sign convention).

    *Results.* A :class:`pyomo.opt.SolverResults` with ``solver.status``,
    ``solver.termination_condition``, ``solver.message`` (IPOPT's status name),
    ``solver.iterations``, ``solver.objective_value`` (model sense),
    ``solver.wallclock_time`` (whole call, s), ``solver.backend``, and the dict
    ``solver.timing`` (also ``results.timing``) with ``nl_write_s`` (Pyomo NL writer),
    ``nl_lift_s`` (splitting structure/data), ``ad_build_s`` (CasADi import and derivative
    build, 0 when reused), ``ipopt_s`` (IPOPT including callbacks), ``load_s``, ``total_s`` and
    ``reused_build`` (bool); ``problem.sense``, ``problem.upper_bound`` (minimise) or
    ``problem.lower_bound`` (maximise) hold the objective of a loadable point;
    ``results.solution_status`` is the :class:`~pyomo.opt.SolutionStatus` and
    ``results.nlp_solution`` the values (:class:`NLPSolution`).
    """

    name = "cyipopt_nl"

    def __init__(self, backend=None, ad_graph=None, raise_on_failure=None, options=None,
                 **unused):
        if unused:
            raise InputError(f"unknown keyword(s) {sorted(unused)} for SolverFactory"
                             "('cyipopt_nl')", column=sorted(unused)[0])
        self.options = Bunch()
        self.options.update(options or {})
        for option, value in (("backend", backend), ("ad_graph", ad_graph),
                              ("raise_on_failure", raise_on_failure)):
            if value is not None:
                self.options[option] = value
        self.cache = compiled_nlp_cache

    # -- legacy solver interface -------------------------------------------------------------
    def available(self, exception_flag=True):
        """True: both IPOPT builds ship as Python wheels."""
        return True

    def license_is_valid(self):
        """True (open-source solver)."""
        return True

    def warm_start_capable(self):
        """True: the current variable values are the primal start."""
        return True

    def version(self):
        """Version of cyipopt-wheels' IPOPT as a tuple, e.g. ``(3, 14, 11)``."""
        import cyipopt

        return tuple(cyipopt.IPOPT_VERSION)

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        return False

    @property
    def build_count(self):
        """Derivative builds so far in the shared cache (see :class:`CompiledNLPCache`)."""
        return self.cache.builds

    # -- solve -------------------------------------------------------------------------------
    def _split_options(self, options, overrides):
        """Merge instance and per-call options; return (bridge settings, IPOPT options)."""
        merged = dict(self.options)
        merged.update(options or {})
        merged.update({key: value for key, value in overrides.items() if value is not None})
        settings = {}
        for option, (default, allowed) in BRIDGE_OPTIONS.items():
            value = merged.pop(option, default)
            if value not in allowed:
                raise InputError(f"{option}={value!r} is not one of {allowed}", column=option)
            settings[option] = value
        return settings, merged

    def solve(self, model, tee=False, load_solutions=True, options=None, backend=None,
              ad_graph=None, raise_on_failure=None, **unused):
        """Solve ``model`` and return a :class:`pyomo.opt.SolverResults`.

        Parameters
        ----------
        model : pyomo.core.base.block.BlockData
            A concrete model with at most one active objective; pyomo.dae sets must be
            discretised.
        tee : bool, default=False
            Stream IPOPT's log (``print_level`` 5 unless set); otherwise quiet.
        load_solutions : bool, default=True
            Load the point into the model (see the class notes for non-optimal results).
        options : dict, optional
            IPOPT and bridge options for this call only, over ``self.options``.
        backend, ad_graph, raise_on_failure : optional
            Per-call overrides of the constructor parameters.

        Returns
        -------
        pyomo.opt.SolverResults
            See the class notes for the fields.

        Raises
        ------
        pyomo_irr.errors.InputError
            An unknown keyword or option value, or a model the bridge cannot express (no free
            variable, several objectives, external functions).
        pyomo_irr.errors.SolverError
            Only with ``raise_on_failure=True`` and a non-optimal termination.
        """
        if unused:
            raise InputError(f"unknown keyword(s) {sorted(unused)} for cyipopt_nl.solve",
                             column=sorted(unused)[0])
        tic_total = time.perf_counter()
        settings, ipopt_options = self._split_options(
            options, {"backend": backend, "ad_graph": ad_graph,
                      "raise_on_failure": raise_on_failure})
        ipopt_options.setdefault("print_level", TEE_PRINT_LEVEL if tee else 0)
        if not tee:
            ipopt_options.setdefault("sb", "yes")
        if len(list(model.component_data_objects(Objective, active=True))) > 1:
            raise InputError("cyipopt_nl solves one objective; deactivate the others",
                             column="objective")

        tic = time.perf_counter()
        stream = io.StringIO()
        info = NLWriter().write(model, stream, symbolic_solver_labels=False,
                                linear_presolve=False)
        nl_write_s = time.perf_counter() - tic
        if not info.variables:
            raise InputError("no free variable appears in the active constraints or objective")
        tic = time.perf_counter()
        lifted = _lift_nl(stream.getvalue())
        del stream
        nl_lift_s = time.perf_counter() - tic

        graph = settings["ad_graph"]
        if graph == "auto":
            graph = "SX" if lifted.n_expression_lines <= SX_MAX_EXPRESSION_LINES else "MX"
        nlp = self.cache.get(lifted.structure_key, graph)
        reused_build = nlp is not None
        symbolic_s = 0.0
        if nlp is None:
            tic = time.perf_counter()
            nlp = _build_symbolic(lifted, graph)
            symbolic_s = time.perf_counter() - tic
            self.cache.builds += 1
            self.cache.put(lifted.structure_key, graph, nlp)

        scales = _scales(info, lifted.n_variables, lifted.n_constraints)
        warm_start_duals = str(ipopt_options.get("warm_start_init_point", "no")) == "yes"
        start = _starting_point(model, info, lifted, scales, warm_start_duals)
        outcome = BACKENDS[settings["backend"]](nlp, lifted, start, ipopt_options, self.cache)
        reused_build = reused_build and outcome.build_s == 0.0

        solution = _to_pyomo_solution(outcome, info, lifted, scales)
        termination, solver_status, solution_status = STATUS_TABLE.get(
            outcome.status_name, ERROR_STATUS)
        if settings["raise_on_failure"] and termination != TerminationCondition.optimal:
            raise SolverError(
                f"cyipopt_nl ({settings['backend']}): IPOPT stopped with "
                f"{outcome.status_name} after {outcome.iterations} iterations"
            )
        tic = time.perf_counter()
        if load_solutions:
            if solver_status in LOADABLE_STATUSES:
                if solver_status == SolverStatus.warning:
                    logger.warning(
                        "Loading a SolverResults object with a warning status into "
                        "model.name=%r; termination condition: %s (IPOPT: %s)",
                        model.name, termination, outcome.status_name)
                solution.load_into(model)
            else:
                logger.warning(
                    "cyipopt_nl: IPOPT stopped with %s; nothing loaded into model %r",
                    outcome.status_name, model.name)
        load_s = time.perf_counter() - tic

        objective = -outcome.objective if lifted.maximise else outcome.objective
        objective /= scales[2]
        timing = {
            "nl_write_s": nl_write_s,
            "nl_lift_s": nl_lift_s,
            "ad_build_s": symbolic_s + outcome.build_s,
            "ipopt_s": outcome.ipopt_s,
            "load_s": load_s,
            "total_s": time.perf_counter() - tic_total,
            "reused_build": reused_build,
        }
        return self._results(model, lifted, outcome, solution, objective, timing, settings,
                             (termination, solver_status, solution_status))

    def _results(self, model, lifted, outcome, solution, objective, timing, settings,
                 statuses):
        """Assemble the :class:`~pyomo.opt.SolverResults` of one solve."""
        termination, solver_status, solution_status = statuses
        results = SolverResults()
        results.problem.name = model.name
        results.problem.number_of_variables = lifted.n_variables
        results.problem.number_of_constraints = lifted.n_constraints
        results.problem.number_of_objectives = 1
        results.problem.sense = maximize if lifted.maximise else minimize
        if solver_status in LOADABLE_STATUSES:
            if lifted.maximise:
                results.problem.lower_bound = objective
            else:
                results.problem.upper_bound = objective
        results.solver.name = f"cyipopt_nl ({settings['backend']})"
        results.solver.backend = settings["backend"]
        results.solver.status = solver_status
        results.solver.termination_condition = termination
        results.solver.message = outcome.status_name
        results.solver.iterations = outcome.iterations
        results.solver.objective_value = objective
        results.solver.wallclock_time = timing["total_s"]
        results.solver.timing = timing
        results.timing = timing
        results.solution_status = solution_status
        results.nlp_solution = solution
        return results
