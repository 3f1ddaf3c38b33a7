"""The persistent plugin ``SolverFactory("cyipopt_nl_persistent")``: compile once, re-solve.

:meth:`CyIpoptNLPersistentSolver.set_instance` writes a *parametric* copy of the model's active
constraints and objective to NL once: every mutable Param and fixed Var that appears in them is
replaced by a data variable held by equal bounds, which IPOPT treats as a parameter (its
default ``fixed_variable_treatment = make_parameter``). The copy references the model's own
free variables, so the solution needs no mapping. A re-solve reads, from the model, straight
into the compiled NLP's vectors (no NL write, no parse):

* the data variables' bounds and starts: the current values of the mutable Params and fixed
  Vars;
* the free variables' bounds and starting values;
* the constraint bounds: the current value of each constraint's lower and upper bound minus
  the constant part of its body, which holds numbers only and is read once; so are the bounds
  that are numbers (``== 0`` of a collocation equation), and only bounds that hold a mutable
  Param or fixed Var are evaluated again.

A mutable Param in a numeric exponent (``x ** p``) stays a number (``pow`` with a variable
exponent is undefined for ``x < 0``); a change of its value rebuilds. So does any structural
change: a constraint or objective (de)activated, added, removed or given a new expression,
an objective's sense, a variable fixed or unfixed. Param values that the plain NL writer would
fold differently (to or from 0) need no rebuild here: Params are variables of the compiled
NLP, no term is dropped.
"""

from __future__ import annotations

import dataclasses
import io
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyomo.environ as pyo
from pyomo.core.base.block import BlockData
from pyomo.core.base.constraint import Constraint
from pyomo.core.base.objective import Objective
from pyomo.core.base.suffix import Suffix
from pyomo.core.expr.numeric_expr import PowExpression
from pyomo.core.expr.numvalue import is_constant
from pyomo.core.expr.visitor import (
    identify_mutable_parameters,
    identify_variables,
    replace_expressions,
)
from pyomo.opt import SolverFactory, SolverResults, TerminationCondition
from pyomo.repn.plugins.nl_writer import NLWriter

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.solvers.backends import IpoptRun, run_backend
from pyomo_irr.solvers.compiled import CompiledNLP, choose_graph
from pyomo_irr.solvers.nl import FloatArray, LiftedNL, lift_nl
from pyomo_irr.solvers.plugin import (
    CyIpoptNLSolver,
    _load,
    _results,
    _SolveRecord,
)
from pyomo_irr.solvers.solution import NLPSolution, Scaling, starting_point, to_pyomo_solution
from pyomo_irr.solvers.statuses import classify

__all__ = ["CyIpoptNLPersistentSolver"]


def _exponent_parameters(expression: Any) -> list[Any]:
    """Mutable Params inside the exponent of a ``**`` of ``expression`` (kept as numbers)."""
    found: list[Any] = []
    stack = [expression]
    while stack:
        node = stack.pop()
        if not hasattr(node, "is_expression_type") or not node.is_expression_type():
            continue
        if isinstance(node, PowExpression):
            found.extend(identify_mutable_parameters(node.args[1]))
        stack.extend(node.args)
    return found


@dataclass
class _WriterView:
    """The NL order of the parametric copy as :mod:`~pyomo_irr.solvers.solution` reads it:
    NL variables (the model's free variables and the data variables) and the model's own
    constraints."""

    variables: list[Any]
    constraints: list[Any]
    eliminated_vars: list[Any]
    scaling: None = None


@dataclass
class _Instance:
    """A compiled model and what a re-solve reads from it (see the module docstring)."""

    model: BlockData
    constraints: list[Any]
    expressions: list[Any]
    objective: Any
    objective_expression: Any
    objective_sense: int
    sources: list[Any]
    frozen: list[tuple[Any, float]]
    free: list[Any]
    view: _WriterView
    lifted: LiftedNL
    data_columns: np.ndarray
    free_columns: np.ndarray
    body_constants: FloatArray
    bounds: _ConstraintBounds
    nl_write_s: float
    nl_lift_s: float
    solved: bool = False
    nlp: CompiledNLP | None = None
    graph: str = ""


@SolverFactory.register(
    "cyipopt_nl_persistent",
    doc="cyipopt_nl compiled once per model: re-solves read Params, fixed Vars, bounds and "
    "starting values into the compiled NLP without writing NL (pyomo_irr)",
)
class CyIpoptNLPersistentSolver(CyIpoptNLSolver):
    """Persistent ``cyipopt_nl``: ``set_instance(model)`` once, then ``solve()`` after data
    changes.

    Options, results, duals and bound multipliers as :class:`CyIpoptNLSolver`
    (``SolverFactory("cyipopt_nl")``); ``results.timing`` also has ``update_s`` (reading the
    model's data) and ``rebuilt`` (this call compiled the model again). What a re-solve
    follows and what rebuilds: module docstring.

    Attributes
    ----------
    rebuilds : int
        How many times the model was compiled (``set_instance`` and each detected
        structural change).
    """

    name = "cyipopt_nl_persistent"

    def __init__(self, **keywords: Any) -> None:
        super().__init__(**keywords)
        self._instance: _Instance | None = None
        self.rebuilds = 0

    def set_instance(self, model: BlockData) -> None:
        """Write the parametric copy of ``model`` to NL and compile it.

        Raises
        ------
        pyomo_irr.errors.InputError
            A model with several active objectives, no free variable, a ``scaling_factor``
            suffix, or a mutable Param or fixed Var without a value.
        """
        suffix = model.component("scaling_factor")
        if isinstance(suffix, Suffix) and len(suffix):
            raise InputError("cyipopt_nl_persistent does not take a scaling_factor suffix; "
                             "use cyipopt_nl", column="scaling_factor")
        objectives = list(model.component_data_objects(Objective, active=True))
        if len(objectives) > 1:
            raise InputError("cyipopt_nl_persistent solves one objective; deactivate the "
                             "others", column="objective")
        constraints = list(model.component_data_objects(Constraint, active=True))
        expressions = [c.expr for c in constraints]
        objective = objectives[0] if objectives else None
        bodies = [c.body for c in constraints]
        parts = bodies + ([objective.expr] if objective is not None else [])
        frozen_ids: dict[int, Any] = {}
        for part in parts:
            frozen_ids.update((id(p), p) for p in _exponent_parameters(part))
        sources: dict[int, Any] = {}
        for part in parts:
            for param in identify_mutable_parameters(part):
                if id(param) not in frozen_ids:
                    sources.setdefault(id(param), param)
            for var in identify_variables(part, include_fixed=True):
                if var.fixed:
                    sources.setdefault(id(var), var)
        source_list = list(sources.values())
        values = [self._data_value(source) for source in source_list]

        tic = time.perf_counter()
        copy = pyo.ConcreteModel(name=f"{model.name} (parametric)")
        copy.data = pyo.Var(range(len(source_list)), dense=True)
        substitution = {id(source): copy.data[k] for k, source in enumerate(source_list)}
        for k, value in enumerate(values):
            copy.data[k].value = value
            copy.data[k].setlb(value)
            copy.data[k].setub(value)
        copy.c = pyo.Constraint(range(len(constraints)))
        for i, (con, body) in enumerate(zip(constraints, bodies, strict=True)):
            lower, upper = con.lower, con.upper
            new_body = replace_expressions(body, substitution)
            if con.equality:
                copy.c[i] = new_body == pyo.value(lower)
            else:
                copy.c[i] = (None if lower is None else pyo.value(lower), new_body,
                             None if upper is None else pyo.value(upper))
        if objective is not None:
            copy.o = pyo.Objective(expr=replace_expressions(objective.expr, substitution),
                                   sense=objective.sense)
        stream = io.StringIO()
        info = NLWriter().write(copy, stream, symbolic_solver_labels=False,
                                linear_presolve=False)
        nl_write_s = time.perf_counter() - tic
        if not info.variables or all(v.parent_component() is copy.data for v in info.variables):
            raise InputError("no free variable appears in the active constraints or objective")
        tic = time.perf_counter()
        lifted = lift_nl(stream.getvalue())
        nl_lift_s = time.perf_counter() - tic
        position = {id(c): i for i, c in enumerate(copy.c.values())}
        order = [position[id(c)] for c in info.constraints]
        data_index = {id(v): k for k, v in enumerate(copy.data.values())}
        data_columns = np.array([data_index.get(id(v), -1) for v in info.variables])
        bounds = _ConstraintBounds.of([constraints[i] for i in order])
        lower, upper = bounds.lower, bounds.upper
        with np.errstate(invalid="ignore"):
            body_constants = np.where(np.isfinite(lower), lower - lifted.g_lower,
                                      upper - lifted.g_upper)
        self._instance = _Instance(
            model=model, constraints=constraints, expressions=expressions,
            objective=objective,
            objective_expression=None if objective is None else objective.expr,
            objective_sense=0 if objective is None else int(objective.sense),
            sources=source_list,
            frozen=[(p, float(pyo.value(p))) for p in frozen_ids.values()],
            free=[v for v in info.variables if id(v) not in data_index],
            view=_WriterView(list(info.variables), [constraints[i] for i in order], []),
            lifted=lifted, data_columns=data_columns,
            free_columns=np.flatnonzero(data_columns < 0),
            body_constants=np.nan_to_num(body_constants), bounds=bounds,
            nl_write_s=nl_write_s, nl_lift_s=nl_lift_s,
        )
        self.rebuilds += 1

    @staticmethod
    def _data_value(source: Any) -> float:
        """The current value of a mutable Param or fixed Var (``InputError`` if none)."""
        value = source.value
        if value is None or not np.isfinite(float(value)):
            raise InputError(f"{source.name} has no finite value", column=source.name)
        return float(value)

    def _structure_changed(self, instance: _Instance) -> bool:
        """Whether the model no longer matches its compiled form (module docstring)."""
        model = instance.model
        constraints = list(model.component_data_objects(Constraint, active=True))
        if len(constraints) != len(instance.constraints) or any(
                c is not old or c.expr is not expr for c, old, expr in
                zip(constraints, instance.constraints, instance.expressions, strict=True)):
            return True
        objectives = list(model.component_data_objects(Objective, active=True))
        objective = objectives[0] if len(objectives) == 1 else None
        if len(objectives) > 1 or objective is not instance.objective:
            return True
        if objective is not None and (objective.expr is not instance.objective_expression
                                      or int(objective.sense) != instance.objective_sense):
            return True
        if any(v.fixed for v in instance.free):
            return True
        if any(not s.fixed for s in instance.sources if s.is_variable_type()):
            return True
        return any(float(pyo.value(p)) != value for p, value in instance.frozen)

    def _current_data(self, instance: _Instance) -> LiftedNL:
        """The compiled NLP's bounds and starts from the model's current values."""
        lifted = instance.lifted
        x_lower = lifted.x_lower.copy()
        x_upper = lifted.x_upper.copy()
        x_initial = lifted.x_initial.copy()
        data = instance.data_columns
        for column in np.flatnonzero(data >= 0):
            value = self._data_value(instance.sources[data[column]])
            x_lower[column] = x_upper[column] = x_initial[column] = value
        for column, var in zip(instance.free_columns, instance.free, strict=True):
            lb, ub = var.lb, var.ub
            x_lower[column] = -np.inf if lb is None else lb
            x_upper[column] = np.inf if ub is None else ub
            x_initial[column] = 0.0 if var.value is None else var.value
        lower, upper = instance.bounds.current(instance.view.constraints)
        return dataclasses.replace(
            lifted, x_lower=x_lower, x_upper=x_upper, x_initial=x_initial,
            g_lower=lower - instance.body_constants, g_upper=upper - instance.body_constants)

    def solve(self, model: BlockData | None = None, options: dict[str, Any] | None = None,
              **keywords: Any) -> SolverResults:
        """Re-solve the instance from the model's current data (see the class docstring).

        ``model`` may be omitted or must be the instance of :meth:`set_instance`; without an
        instance, ``model`` becomes it. Parameters, results and exceptions as
        :meth:`CyIpoptNLSolver.solve`.
        """
        tic_total = time.perf_counter()
        if self._invalid is not None:
            raise self._invalid
        if self._instance is None:
            if model is None:
                raise InputError("call set_instance(model) before solve()", column="model")
            self.set_instance(model)
        instance = self._instance
        assert instance is not None
        if model is not None and model is not instance.model:
            raise InputError("solve() got another model than set_instance(); call "
                             "set_instance(model) first", column="model")
        if instance.solved and self._structure_changed(instance):
            self.set_instance(instance.model)
            instance = self._instance
            assert instance is not None
        rebuilt, instance.solved = not instance.solved, True
        config, backend, ipopt_options = self._run_settings(options, keywords)

        tic = time.perf_counter()
        data = self._current_data(instance)
        update_s = time.perf_counter() - tic
        graph = choose_graph(config.ad_graph, data)
        symbolic_s = 0.0
        if instance.nlp is None or instance.graph != graph:
            instance.nlp, symbolic_s = self.cache.compiled(data, graph)
            instance.graph = graph
        nlp = instance.nlp
        scales = Scaling.from_writer(instance.view, data.n_variables, data.n_constraints)
        warm_start_duals = str(ipopt_options.get("warm_start_init_point", "no")) == "yes"
        start = starting_point(instance.model, instance.view, data, scales, warm_start_duals)
        outcome = run_backend(backend, IpoptRun(nlp, data, start, ipopt_options, self.cache,
                                                config.blas_threads))
        full = to_pyomo_solution(outcome, instance.view, data, scales)
        free = instance.free_columns
        solution = NLPSolution(
            variables=instance.free, constraints=full.constraints, eliminated_vars=[],
            primal=full.primal[free], duals=full.duals, z_lower=full.z_lower[free],
            z_upper=full.z_upper[free])
        statuses = classify(outcome.status_name)
        if config.raise_on_failure and statuses.termination != TerminationCondition.optimal:
            raise SolverError(
                f"cyipopt_nl_persistent ({config.backend}): IPOPT stopped with "
                f"{outcome.status_name} after {outcome.iterations} iterations")
        tic = time.perf_counter()
        if config.load_solutions:
            _load(instance.model, solution, statuses, outcome.status_name)
        load_s = time.perf_counter() - tic
        objective = -outcome.objective if data.maximise else outcome.objective
        timing = {
            "nl_write_s": instance.nl_write_s if rebuilt else 0.0,
            "nl_lift_s": instance.nl_lift_s if rebuilt else 0.0,
            "update_s": update_s,
            "ad_build_s": symbolic_s + outcome.build_s,
            "ipopt_s": outcome.ipopt_s,
            "load_s": load_s,
            "total_s": time.perf_counter() - tic_total,
            "reused_build": symbolic_s == 0.0 and outcome.build_s == 0.0,
            "rebuilt": rebuilt,
        }
        shown = dataclasses.replace(data, n_variables=len(instance.free))
        results = _results(_SolveRecord(instance.model, config, shown, outcome, solution,
                                        statuses, objective, timing))
        results.solver.name = f"cyipopt_nl_persistent ({config.backend})"
        return results


@dataclass(frozen=True)
class _ConstraintBounds:
    """Lower and upper bounds of the constraints in NL order (−inf / +inf where there is
    none) as read at compile time, and the rows whose bounds hold a mutable Param or fixed Var
    (``varying``), the only ones a re-solve reads again."""

    lower: FloatArray
    upper: FloatArray
    varying: np.ndarray

    @classmethod
    def of(cls, constraints: list[Any]) -> _ConstraintBounds:
        """Read every bound of ``constraints`` and note which are not numbers."""
        lower, upper = _bounds(constraints)
        varying = [i for i, c in enumerate(constraints)
                   if not all(bound is None or is_constant(bound)
                              for bound in (c.lower, c.upper))]
        return cls(lower, upper, np.array(varying, dtype=np.int64))

    def current(self, constraints: list[Any]) -> tuple[FloatArray, FloatArray]:
        """The bounds now: those of the ``varying`` rows of ``constraints`` read again."""
        lower, upper = self.lower.copy(), self.upper.copy()
        if self.varying.size:
            lower[self.varying], upper[self.varying] = _bounds(
                [constraints[i] for i in self.varying.tolist()])
        return lower, upper


def _bounds(constraints: list[Any]) -> tuple[FloatArray, FloatArray]:
    """Current lower and upper bounds of ``constraints`` (−inf / +inf where there is none)."""
    lower = np.array([-np.inf if c.lower is None else float(pyo.value(c.lower))
                      for c in constraints], dtype=float)
    upper = np.array([np.inf if c.upper is None else float(pyo.value(c.upper))
                      for c in constraints], dtype=float)
    return lower, upper
