"""NL text → structure + data: the lifting that makes compiled derivatives reusable.

Every number of the NL expression graph (the ``n…`` constants of the ``C``/``O``/``V``
segments, the linear coefficients of defined variables and of the ``J``/``G`` segments) is
moved into a parameter vector ``p``; what is left is the *structure* of the NLP, whose hash is
the cache key of :mod:`pyomo_irr.solvers.compiled`. Each NL segment, identified by the first
character of its line, is read by one handler of :data:`SEGMENT_HANDLERS`.

References
----------
.. [1] D. M. Gay, "Writing .nl files", Sandia National Laboratories, SAND2005-7907P, 2005.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from pyomo_irr.errors import InputError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: NL operator codes by number of operands (Gay [1] table 8); others take one.
_NL_BINARY_OPERATORS = frozenset({0, 1, 2, 3, 4, 5, 6, 20, 21, 22, 23, 24, 28, 29, 30, 48, 55,
                                  56, 57, 58, 73})
_NL_NARY_OPERATORS = frozenset({11, 12, 54, 59, 60, 61, 70, 71, 74})
_NL_TERNARY_OPERATORS = frozenset({35, 65, 72})
_NL_POWER = "o5"

#: NL bound-type code → (has lower, has upper), Gay [1] table 17 (4: lower = upper).
_NL_BOUND_TYPES = {0: (True, True), 1: (False, True), 2: (True, False), 3: (False, False),
                   4: (True, True)}

#: Lines of the NL header (Gay [1] section 2).
_NL_HEADER_LINES = 10


@dataclass
class LiftedNL:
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
    parameters: FloatArray
    jacobian_rows: IntArray
    jacobian_cols: IntArray
    gradient_cols: IntArray
    x_lower: FloatArray
    x_upper: FloatArray
    g_lower: FloatArray
    g_upper: FloatArray
    x_initial: FloatArray


def _read_bounds(lines: list[str], start: int, count: int) -> tuple[FloatArray, FloatArray]:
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


def _read_pairs(lines: list[str], start: int, count: int) -> tuple[IntArray, FloatArray]:
    """Parse ``count`` NL lines of ``index value`` into an int and a float array."""
    if count == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    pairs = np.array(" ".join(lines[start:start + count]).split(), dtype=float).reshape(-1, 2)
    return pairs[:, 0].astype(np.int64), pairs[:, 1]


def _subtree_end(lines: list[str], start: int) -> int:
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


def _joined(parts: Sequence[npt.NDArray[Any]], dtype: type) -> npt.NDArray[Any]:
    """Concatenate ``parts`` as ``dtype`` (an empty array if there are none)."""
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)


@dataclass
class _Lifter:
    """State of one pass over an NL file: the lines, the read position and what was read.

    ``shift`` is the number of lifted parameters: they become NL variables
    ``v<n_var>…v<n_var + shift − 1>``, so defined variables (``V`` segments, numbered after
    the variables) move up by ``shift``.
    """

    lines: list[str]
    n_var: int
    n_con: int
    shift: int
    exponent_lines: set[int]
    position: int = _NL_HEADER_LINES
    out: list[str] = field(default_factory=list)
    lifted: list[float] = field(default_factory=list)
    jac_rows: list[IntArray] = field(default_factory=list)
    jac_cols: list[IntArray] = field(default_factory=list)
    jac_coefs: list[FloatArray] = field(default_factory=list)
    grad_cols: list[IntArray] = field(default_factory=list)
    grad_coefs: list[FloatArray] = field(default_factory=list)
    maximise: bool = False
    n_expression_lines: int = 0

    def __post_init__(self) -> None:
        self.x_lower = np.full(self.n_var, -np.inf)
        self.x_upper = np.full(self.n_var, np.inf)
        self.g_lower = np.full(self.n_con, -np.inf)
        self.g_upper = np.full(self.n_con, np.inf)
        self.x_initial = np.zeros(self.n_var)

    def reference(self, index: int) -> str:
        """NL reference to variable ``index`` of the input file in the lifted file."""
        return f"v{index if index < self.n_var else index + self.shift}"

    def parameter(self, value: float) -> str:
        """Lift ``value`` into the next parameter; return the NL reference that replaces it."""
        reference = f"v{self.n_var + len(self.lifted)}"
        self.lifted.append(value)
        return reference


def _lift_constant(lifter: _Lifter, line: str) -> None:
    """``n<value>``: a parameter, except the numeric exponent of a ``pow`` (kept)."""
    if lifter.position - 1 in lifter.exponent_lines:
        lifter.out.append(line)
    else:
        lifter.out.append(lifter.parameter(float(line[1:])))
    lifter.n_expression_lines += 1


def _shift_variable(lifter: _Lifter, line: str) -> None:
    """``v<index>``: a variable reference (defined variables move up by the lifted count)."""
    lifter.out.append(lifter.reference(int(line[1:])))
    lifter.n_expression_lines += 1


def _copy_expression_line(lifter: _Lifter, line: str) -> None:
    """Operator ``o…``, string ``h…`` or operand count: structure, copied unchanged."""
    lifter.out.append(line)
    lifter.n_expression_lines += 1


def _copy_line(lifter: _Lifter, line: str) -> None:
    """Segment header copied unchanged (``C``: constraint body follows)."""
    lifter.out.append(line)


def _objective_header(lifter: _Lifter, line: str) -> None:
    """``O<index> <sense>``: copied; sense 1 means maximise."""
    lifter.out.append(line)
    lifter.maximise = line.split()[1] != "0"


def _defined_variable(lifter: _Lifter, line: str) -> None:
    """``V<index> <n linear> <kind>``: its linear terms become ``Σ p_k · v`` (lifted)."""
    index, n_terms, kind = (int(token) for token in line[1:].split())
    lifter.out.append(f"V{index + lifter.shift} 0 {kind}")
    if n_terms:
        lifter.out.extend(("o54", str(n_terms + 1)))
        start = lifter.position
        for term in lifter.lines[start:start + n_terms]:
            column, coefficient = term.split()
            lifter.out.extend(
                ("o2", lifter.parameter(float(coefficient)), lifter.reference(int(column))))
        lifter.position += n_terms


def _linear_terms(lifter: _Lifter, line: str) -> tuple[int, IntArray, FloatArray]:
    """Header ``J``/``G<index> <count>`` and its ``column coefficient`` lines."""
    index, n_terms = (int(token) for token in line[1:].split())
    columns, coefficients = _read_pairs(lifter.lines, lifter.position, n_terms)
    lifter.position += n_terms
    return index, columns, coefficients


def _constraint_linear_part(lifter: _Lifter, line: str) -> None:
    """``J``: linear part of one constraint, kept aside as (pattern, coefficients)."""
    index, columns, coefficients = _linear_terms(lifter, line)
    lifter.jac_rows.append(np.full(columns.size, index, dtype=np.int64))
    lifter.jac_cols.append(columns)
    lifter.jac_coefs.append(coefficients)


def _objective_linear_part(lifter: _Lifter, line: str) -> None:
    """``G``: linear part of the objective, kept aside as (pattern, coefficients)."""
    _, columns, coefficients = _linear_terms(lifter, line)
    lifter.grad_cols.append(columns)
    lifter.grad_coefs.append(coefficients)


def _constraint_bounds(lifter: _Lifter, line: str) -> None:
    """``r``: constraint bounds (data)."""
    lifter.g_lower, lifter.g_upper = _read_bounds(lifter.lines, lifter.position, lifter.n_con)
    lifter.position += lifter.n_con


def _variable_bounds(lifter: _Lifter, line: str) -> None:
    """``b``: variable bounds (data)."""
    lifter.x_lower, lifter.x_upper = _read_bounds(lifter.lines, lifter.position, lifter.n_var)
    lifter.position += lifter.n_var


def _initial_primal(lifter: _Lifter, line: str) -> None:
    """``x<count>``: initial values of the variables (data)."""
    count = int(line[1:])
    columns, values = _read_pairs(lifter.lines, lifter.position, count)
    lifter.x_initial[columns] = values
    lifter.position += count


def _skip_counted(lifter: _Lifter, line: str) -> None:
    """``d<count>`` (initial duals) or ``k<count>`` (Jacobian column counts): dropped."""
    lifter.position += int(line[1:])


def _skip_suffix(lifter: _Lifter, line: str) -> None:
    """``S<kind> <count> <name>``: suffix values, dropped (read from the model)."""
    lifter.position += int(line.split()[1])


def _skip_blank(lifter: _Lifter, line: str) -> None:
    """Empty line (the end of the text): nothing."""


#: First character of an NL line → its handler. Anything else (external functions ``F``,
#: logical constraints ``L``, …) is not supported.
SEGMENT_HANDLERS: dict[str, Callable[[_Lifter, str], None]] = {
    "n": _lift_constant,
    "v": _shift_variable,
    "o": _copy_expression_line,
    "h": _copy_expression_line,
    **{digit: _copy_expression_line for digit in "0123456789"},
    "C": _copy_line,
    "O": _objective_header,
    "V": _defined_variable,
    "J": _constraint_linear_part,
    "G": _objective_linear_part,
    "r": _constraint_bounds,
    "b": _variable_bounds,
    "x": _initial_primal,
    "d": _skip_counted,
    "k": _skip_counted,
    "S": _skip_suffix,
    "": _skip_blank,
}


def _exponent_lines(lines: list[str]) -> set[int]:
    """Indices of the numeric exponents of ``pow`` (they stay in the structure)."""
    exponents = set()
    for index, line in enumerate(lines):
        if line == _NL_POWER:
            exponent_start = _subtree_end(lines, index + 1)
            if lines[exponent_start][:1] == "n":
                exponents.add(exponent_start)
    return exponents


def lift_nl(nl_text: str) -> LiftedNL:
    """Split NL text into a structure (every data number replaced by a parameter) and data.

    Each numeric constant ``n<value>`` of the expression segments ``C``/``O``/``V`` becomes a
    reference ``v<n_var + k>`` to an extra NL variable that is treated as parameter ``p[k]``,
    except numeric exponents of ``pow``, which stay in the structure (CasADi then keeps
    ``x**2`` as a square instead of a general power);
    the linear terms of defined variables (``V``) are rewritten as a sum of products
    ``p[k] * v`` and the linear parts of constraints and objective (``J``/``G``) are kept aside
    as (pattern, coefficient) and added to the CasADi graph by
    :func:`pyomo_irr.solvers.compiled.build_symbolic`. Bounds (``r``, ``b``) and initial
    values (``x``) become arrays; duals (``d``), suffixes (``S``) and the Jacobian column
    counts (``k``) are dropped (they are read from the model).

    Parameters
    ----------
    nl_text : str
        An NL file in text format as written by Pyomo's NL writer without symbolic labels.

    Returns
    -------
    LiftedNL

    Raises
    ------
    pyomo_irr.errors.InputError
        A segment the bridge cannot express (external functions, logical constraints,
        complementarity bounds).
    """
    lines = nl_text.split("\n")
    header = lines[:_NL_HEADER_LINES]
    n_var, n_con = (int(token) for token in header[1].split()[:2])
    n_linear_in_defined = sum(
        int(line.split()[1]) for line in lines[_NL_HEADER_LINES:] if line[:1] == "V")
    exponent_lines = _exponent_lines(lines)
    n_constants = sum(1 for line in lines[_NL_HEADER_LINES:] if line[:1] == "n")
    n_lifted = n_constants - len(exponent_lines) + n_linear_in_defined
    lifter = _Lifter(lines=lines, n_var=n_var, n_con=n_con, shift=n_lifted,
                     exponent_lines=exponent_lines)
    lifter.out.extend([header[0], " ".join([str(n_var + n_lifted)] + header[1].split()[1:5])])
    lifter.out.extend(header[2:_NL_HEADER_LINES])
    n_lines = len(lines)
    while lifter.position < n_lines:
        line = lines[lifter.position]
        lifter.position += 1
        handler = SEGMENT_HANDLERS.get(line[:1])
        if handler is None:
            raise InputError(
                f"NL segment '{line[:1]}' (external functions or logical constraints) is not "
                "supported by cyipopt_nl"
            )
        handler(lifter, line)
    return _lifted_nl(lifter)


def _lifted_nl(lifter: _Lifter) -> LiftedNL:
    """Assemble the :class:`LiftedNL` (and its structure key) from a finished pass."""
    jacobian_rows = _joined(lifter.jac_rows, np.int64)
    jacobian_cols = _joined(lifter.jac_cols, np.int64)
    gradient_cols = _joined(lifter.grad_cols, np.int64)
    casadi_text = "\n".join(lifter.out) + "\n"
    digest = hashlib.sha1(casadi_text.encode())
    for pattern in (jacobian_rows, jacobian_cols, gradient_cols):
        digest.update(pattern.tobytes())
        digest.update(b"|")
    return LiftedNL(
        casadi_text=casadi_text,
        structure_key=digest.hexdigest(),
        n_variables=lifter.n_var,
        n_constraints=lifter.n_con,
        n_lifted=lifter.shift,
        n_expression_lines=lifter.n_expression_lines,
        maximise=lifter.maximise,
        parameters=np.concatenate([np.asarray(lifter.lifted, dtype=float),
                                   _joined(lifter.jac_coefs, float),
                                   _joined(lifter.grad_coefs, float)]),
        jacobian_rows=jacobian_rows,
        jacobian_cols=jacobian_cols,
        gradient_cols=gradient_cols,
        x_lower=lifter.x_lower,
        x_upper=lifter.x_upper,
        g_lower=lifter.g_lower,
        g_upper=lifter.g_upper,
        x_initial=lifter.x_initial,
    )
