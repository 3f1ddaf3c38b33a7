"""Tests of ``SolverFactory("cyipopt_nl_persistent")`` against ``cyipopt_nl`` on re-solves."""

from __future__ import annotations

import numpy as np
import pyomo.environ as pyo
import pytest

import pyomo_irr  # noqa: F401  (registers the solvers)
from pyomo_irr.errors import InputError


def build() -> pyo.ConcreteModel:
    """A small NLP with mutable Params in bodies, bounds and the objective."""
    m = pyo.ConcreteModel()
    m.I = pyo.RangeSet(0, 3)
    m.x = pyo.Var(m.I, bounds=(-5, 5), initialize=1.0)
    m.y = pyo.Var(initialize=0.5)
    m.p = pyo.Param(m.I, mutable=True, initialize=lambda m, i: 1.0 + i)
    m.q = pyo.Param(mutable=True, initialize=2.0)
    m.c = pyo.Constraint(m.I, rule=lambda m, i: m.x[i] ** 2 + m.p[i] * m.y >= m.q)
    m.e = pyo.Constraint(expr=sum(m.x[i] for i in m.I) == m.q * m.y)
    m.o = pyo.Objective(expr=sum((m.x[i] - m.p[i]) ** 2 for i in m.I) + m.q * m.y ** 2)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zL_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zU_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    return m


def change(m: pyo.ConcreteModel, step: int) -> None:
    """Step 1: Params (one to 0); 2: a variable bound; 3: a fixed Var's value."""
    if step == 1:
        m.p[2] = 0.0
        m.q = 3.0
    elif step == 2:
        m.x[0].setub(0.5)
    elif step == 3:
        m.x[3].fix(0.3)
    elif step == 4:
        m.x[3].fix(-0.4)


def outcome(m: pyo.ConcreteModel) -> np.ndarray:
    """Primal values, duals and bound multipliers of ``m``, in component order."""
    vars_ = list(m.x.values()) + [m.y]
    cons = list(m.component_data_objects(pyo.Constraint, active=True))
    return np.concatenate([[pyo.value(v) for v in vars_], [m.dual[c] for c in cons],
                           [m.ipopt_zL_out.get(v, 0.0) for v in vars_ if not v.fixed],
                           [m.ipopt_zU_out.get(v, 0.0) for v in vars_ if not v.fixed]])


def test_resolves_match_cyipopt_nl_and_rebuild_only_on_structure() -> None:
    plain_model, model = build(), build()
    plain = pyo.SolverFactory("cyipopt_nl")
    persistent = pyo.SolverFactory("cyipopt_nl_persistent")
    persistent.set_instance(model)
    rebuilt = []
    for step in range(5):
        change(plain_model, step)
        change(model, step)
        expected = plain.solve(plain_model, options={"tol": 1e-10})
        results = persistent.solve(options={"tol": 1e-10})
        assert results.solver.termination_condition == pyo.TerminationCondition.optimal
        assert results.solver.iterations == expected.solver.iterations
        assert results.problem.upper_bound == pytest.approx(expected.problem.upper_bound,
                                                            rel=1e-8)
        assert results.problem.number_of_variables == expected.problem.number_of_variables
        np.testing.assert_allclose(outcome(model), outcome(plain_model), atol=1e-7)
        rebuilt.append(results.timing["rebuilt"])
        if step in (1, 2, 4):  # data only: nothing written, nothing built
            assert results.timing["nl_write_s"] == 0.0 and results.timing["reused_build"]
    # set_instance compiles; fixing x[3] (step 3) is structural; its new value (step 4) is data
    assert rebuilt == [True, False, False, True, False]
    assert persistent.rebuilds == 2
    assert model.x[3].stale  # fixed: not loaded, as Pyomo's ipopt leaves it


def test_deactivated_constraint_and_new_expression_rebuild() -> None:
    model = build()
    persistent = pyo.SolverFactory("cyipopt_nl_persistent")
    first = persistent.solve(model)
    model.c[0].deactivate()
    relaxed = persistent.solve(model)
    assert relaxed.timing["rebuilt"] and persistent.rebuilds == 2
    assert relaxed.problem.number_of_constraints == first.problem.number_of_constraints - 1
    model.c[0].activate()
    model.c[0].set_value(model.x[0] ** 2 + model.p[0] * model.y >= 2 * model.q)
    reference = model.clone()  # same start
    tighter = persistent.solve(model)
    assert tighter.timing["rebuilt"] and persistent.rebuilds == 3
    expected = pyo.SolverFactory("cyipopt_nl").solve(reference)
    assert tighter.problem.upper_bound == pytest.approx(expected.problem.upper_bound,
                                                        rel=1e-8)


def test_parameter_exponent_change_rebuilds() -> None:
    model = pyo.ConcreteModel()
    model.k = pyo.Param(mutable=True, initialize=2.0)
    model.x = pyo.Var(bounds=(0.1, 10), initialize=1.0)
    model.o = pyo.Objective(expr=(model.x - 3) ** model.k)
    persistent = pyo.SolverFactory("cyipopt_nl_persistent")
    persistent.solve(model)
    assert pyo.value(model.x) == pytest.approx(3.0, abs=1e-6)
    model.k = 4.0
    results = persistent.solve(model)
    assert results.timing["rebuilt"]
    assert pyo.value(model.x) == pytest.approx(3.0, abs=1e-2)


def test_other_model_is_refused() -> None:
    persistent = pyo.SolverFactory("cyipopt_nl_persistent")
    persistent.set_instance(build())
    with pytest.raises(InputError, match="set_instance"):
        persistent.solve(build())
