"""Tests of the NL → CasADi → IPOPT bridge ``SolverFactory("cyipopt_nl")``.

Known KKT points are checked by hand: every multiplier is d(optimal objective)/d(bound)
(Pyomo's ipopt convention, see :mod:`pyomo_irr.solvers`).
"""

from __future__ import annotations

import logging
import os
import signal
import sys

import casadi
import numpy as np
import pyomo.dae as dae
import pyomo.environ as pe
import pytest
from pyomo.opt import SolverStatus, TerminationCondition

import pyomo_irr.solvers as solvers
from pyomo_irr.errors import InputError, SolverError

BACKENDS = ("casadi", "cyipopt")
TIGHT = {"tol": 1e-10}


def add_import_suffixes(model):
    """Attach the suffixes Pyomo's ipopt fills: duals and bound multipliers."""
    model.dual = pe.Suffix(direction=pe.Suffix.IMPORT)
    model.ipopt_zL_out = pe.Suffix(direction=pe.Suffix.IMPORT)
    model.ipopt_zU_out = pe.Suffix(direction=pe.Suffix.IMPORT)
    return model


def solve(model, backend="casadi", **kwargs):
    options = dict(TIGHT)
    options.update(kwargs.pop("options", {}))
    return pe.SolverFactory("cyipopt_nl", backend=backend).solve(model, options=options, **kwargs)


def is_optimal(results):
    return results.solver.termination_condition == TerminationCondition.optimal


def hs071():
    """Hock–Schittkowski problem 71 (the IPOPT tutorial problem)."""
    model = pe.ConcreteModel()
    model.x = pe.Var([1, 2, 3, 4], bounds=(1, 5))
    for index, start in zip([1, 2, 3, 4], [1.0, 5.0, 5.0, 1.0], strict=True):
        model.x[index] = start
    x = model.x
    model.product = pe.Constraint(expr=x[1] * x[2] * x[3] * x[4] >= 25)
    model.sphere = pe.Constraint(expr=sum(x[i] ** 2 for i in x) == 40)
    model.obj = pe.Objective(expr=x[1] * x[4] * (x[1] + x[2] + x[3]) + x[3])
    return add_import_suffixes(model)


def constrained_rosenbrock(radius=1.0):
    """min (1 − x)² + 100 (y − x²)² s.t. x² + y² ≤ r (r a mutable Param)."""
    model = pe.ConcreteModel()
    model.r = pe.Param(mutable=True, initialize=radius)
    model.x = pe.Var(initialize=-1.2)
    model.y = pe.Var(initialize=1.0)
    model.disc = pe.Constraint(expr=model.x**2 + model.y**2 <= model.r)
    model.obj = pe.Objective(expr=(1 - model.x) ** 2 + 100 * (model.y - model.x**2) ** 2)
    return add_import_suffixes(model)


def optimal_control(nfe=20, ncp=3):
    """min ∫₀¹ x² + u² dt, dx/dt = u, x(0) = x0 (Param); J* = tanh(1)·x0² (Riccati)."""
    model = pe.ConcreteModel()
    model.t = dae.ContinuousSet(bounds=(0, 1))
    model.x0 = pe.Param(mutable=True, initialize=1.0)
    model.x = pe.Var(model.t, initialize=1.0)
    model.u = pe.Var(model.t, initialize=0.0, bounds=(-10, 10))
    model.cost = pe.Var(model.t, initialize=0.0)
    model.dx = dae.DerivativeVar(model.x, wrt=model.t)
    model.dcost = dae.DerivativeVar(model.cost, wrt=model.t)
    model.stage = pe.Expression(model.t, rule=lambda m, t: m.x[t] ** 2 + m.u[t] ** 2)
    model.dynamics = pe.Constraint(model.t, rule=lambda m, t: m.dx[t] == m.u[t])
    model.running = pe.Constraint(model.t, rule=lambda m, t: m.dcost[t] == m.stage[t])
    model.x_start = pe.Constraint(expr=model.x[0] == model.x0)
    model.cost_start = pe.Constraint(expr=model.cost[0] == 0)
    model.obj = pe.Objective(expr=model.cost[1])
    pe.TransformationFactory("dae.collocation").apply_to(
        model, nfe=nfe, ncp=ncp, scheme="LAGRANGE-RADAU")
    return add_import_suffixes(model)


def test_out_of_memory_in_the_derivative_build_is_a_clear_error(monkeypatch):
    from pyomo_irr.solvers import compiled

    def exhausted(nlp):
        raise RuntimeError("std::bad_alloc")

    monkeypatch.setattr(compiled, "build_derivatives", exhausted)
    monkeypatch.setattr(compiled.compiled_nlp_cache, "_entries", type(
        compiled.compiled_nlp_cache._entries)())
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var()
    model.c = pe.Constraint(expr=model.x >= 1.25)
    model.obj = pe.Objective(expr=model.x**2)
    with pytest.raises(SolverError, match="out of memory building the derivatives of a "
                                          "1-variable, 1-constraint NLP"):
        solve(model)


# -- known KKT points ------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_equality_qp(backend):
    # min x² + y² s.t. x + y = b: x = y = b/2, f* = b²/2, dual = b.
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var()
    model.y = pe.Var()
    model.sum = pe.Constraint(expr=model.x + model.y == 1)
    model.obj = pe.Objective(expr=model.x**2 + model.y**2)
    results = solve(model, backend)
    assert is_optimal(results)
    assert pe.value(model.x) == pytest.approx(0.5, abs=1e-8)
    assert pe.value(model.y) == pytest.approx(0.5, abs=1e-8)
    assert results.solver.objective_value == pytest.approx(0.5, abs=1e-8)
    assert model.dual[model.sum] == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_inequality_qp_binding_signs(backend):
    # min (x − 2)² s.t. x ≤ 1: f* = (b − 2)², dual = 2(b − 2) = −2 (≤ binding: negative).
    # min (z + 2)² s.t. z ≥ −1: f* = (b + 2)², dual = 2(b + 2) = +2 (≥ binding: positive).
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(initialize=0.0)
    model.z = pe.Var(initialize=0.0)
    model.upper = pe.Constraint(expr=model.x <= 1)
    model.lower = pe.Constraint(expr=model.z >= -1)
    model.obj = pe.Objective(expr=(model.x - 2) ** 2 + (model.z + 2) ** 2)
    results = solve(model, backend)
    assert is_optimal(results)
    assert pe.value(model.x) == pytest.approx(1.0, abs=1e-7)
    assert pe.value(model.z) == pytest.approx(-1.0, abs=1e-7)
    assert model.dual[model.upper] == pytest.approx(-2.0, abs=1e-6)
    assert model.dual[model.lower] == pytest.approx(2.0, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_variable_bounds_binding(backend):
    # min (x − 2)² + (y + 3)², x ≤ 1, y ≥ −1: zU_x = 2(1 − 2) = −2, zL_y = 2(−1 + 3) = 4.
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(bounds=(0, 1), initialize=0.5)
    model.y = pe.Var(bounds=(-1, 5), initialize=0.0)
    model.obj = pe.Objective(expr=(model.x - 2) ** 2 + (model.y + 3) ** 2)
    results = solve(model, backend)
    assert is_optimal(results)
    assert model.ipopt_zU_out[model.x] == pytest.approx(-2.0, abs=1e-6)
    assert model.ipopt_zL_out[model.y] == pytest.approx(4.0, abs=1e-6)
    assert abs(model.ipopt_zL_out[model.x]) < 1e-6
    assert abs(model.ipopt_zU_out[model.y]) < 1e-6


@pytest.mark.parametrize("backend", BACKENDS)
def test_maximisation_signs(backend):
    # max −(x − 2)² − (y + 3)² s.t. x ≤ 1 (constraint), y ≥ −1 (bound):
    # f* = −(b − 2)² → dual = −2(b − 2) = +2; zL_y = −2(−1 + 3) = −4.
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(initialize=0.0)
    model.y = pe.Var(bounds=(-1, None), initialize=0.0)
    model.upper = pe.Constraint(expr=model.x <= 1)
    model.obj = pe.Objective(expr=-((model.x - 2) ** 2) - (model.y + 3) ** 2, sense=pe.maximize)
    results = solve(model, backend)
    assert is_optimal(results)
    assert results.solver.objective_value == pytest.approx(-5.0, abs=1e-7)
    assert model.dual[model.upper] == pytest.approx(2.0, abs=1e-6)
    assert model.ipopt_zL_out[model.y] == pytest.approx(-4.0, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_constrained_rosenbrock(backend):
    model = constrained_rosenbrock()
    results = solve(model, backend)
    assert is_optimal(results)
    assert pe.value(model.x) == pytest.approx(0.786415, abs=1e-5)
    assert pe.value(model.y) == pytest.approx(0.617698, abs=1e-5)
    assert pe.value(model.obj) == pytest.approx(0.0456748, abs=1e-6)
    assert model.dual[model.disc] < 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_hs071_published_solution(backend):
    model = hs071()
    results = solve(model, backend)
    assert is_optimal(results)
    expected = [1.0, 4.74299963, 3.82114998, 1.37940829]
    assert [pe.value(model.x[i]) for i in model.x] == pytest.approx(expected, abs=1e-6)
    assert pe.value(model.obj) == pytest.approx(17.0140173, abs=1e-6)
    # IPOPT's published λ = (−0.552294, 0.161469); Pyomo's dual = −λ when minimising.
    assert model.dual[model.product] == pytest.approx(0.552294, abs=1e-5)
    assert model.dual[model.sphere] == pytest.approx(-0.161469, abs=1e-5)
    assert model.ipopt_zL_out[model.x[1]] == pytest.approx(1.087871, abs=1e-5)


# -- failures are reported -------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_reported(backend, caplog):
    model = pe.ConcreteModel()
    model.x = pe.Var(initialize=0.0)
    model.low = pe.Constraint(expr=model.x**2 >= 4)
    model.high = pe.Constraint(expr=model.x**2 <= 1)
    model.obj = pe.Objective(expr=model.x)
    with caplog.at_level(logging.WARNING, logger="pyomo_irr.solvers"):
        results = solve(model, backend)
    assert results.solver.termination_condition == TerminationCondition.infeasible
    assert results.solver.status == SolverStatus.warning
    assert "warning status" in caplog.text


@pytest.mark.parametrize("backend", BACKENDS)
def test_max_iter_reported(backend):
    model = constrained_rosenbrock()
    results = solve(model, backend, options={"max_iter": 2})
    assert results.solver.termination_condition == TerminationCondition.maxIterations
    assert results.solver.iterations == 2


@pytest.mark.parametrize("backend", BACKENDS)
def test_time_limit_reported(backend):
    results = solve(optimal_control(), backend, options={"max_cpu_time": 1e-9})
    assert results.solver.termination_condition == TerminationCondition.maxTimeLimit


def test_raise_on_failure():
    model = constrained_rosenbrock()
    with pytest.raises(SolverError, match="Maximum_Iterations_Exceeded"):
        solve(model, options={"max_iter": 1}, raise_on_failure=True)


def test_bad_option_value_names_it():
    with pytest.raises(InputError, match="backend"):
        solve(constrained_rosenbrock(), backend="knitro")


@pytest.mark.parametrize("backend", BACKENDS)
def test_unknown_ipopt_option_names_it(backend):
    with pytest.raises(InputError, match="no_such_option"):
        solve(constrained_rosenbrock(), backend, options={"no_such_option": 3})


def test_load_solutions_false_leaves_model_untouched():
    model = constrained_rosenbrock()
    results = solve(model, load_solutions=False)
    assert is_optimal(results)
    assert pe.value(model.x) == -1.2
    results.nlp_solution.load_into(model)
    assert pe.value(model.x) == pytest.approx(0.786415, abs=1e-5)


# -- pyomo.dae, sensitivities ----------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_dae_optimal_control(backend):
    model = optimal_control()
    results = solve(model, backend)
    assert is_optimal(results)
    assert pe.value(model.obj) == pytest.approx(np.tanh(1.0), abs=1e-5)
    # d J*/d x0 = 2 tanh(1) x0: the dual of x(0) = x0.
    assert model.dual[model.x_start] == pytest.approx(2 * np.tanh(1.0), abs=1e-4)


def test_duals_match_finite_difference_sensitivity():
    step = 1e-4
    model = constrained_rosenbrock(radius=0.8)
    solve(model)
    dual = model.dual[model.disc]
    objectives = []
    for radius in (0.8 + step, 0.8 - step):
        model.r = radius
        objectives.append(solve(model, options={"tol": 1e-12}).solver.objective_value)
    finite_difference = (objectives[0] - objectives[1]) / (2 * step)
    assert dual == pytest.approx(finite_difference, abs=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ranged_constraint_dual(backend):
    # min (x − 3)² s.t. 0 ≤ x ≤ 1: upper side active, dual = 2(1 − 3) = −4;
    # min (x + 3)² over the same range: lower side active, dual = 2(0 + 3) = +6.
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(initialize=0.5)
    model.target = pe.Param(mutable=True, initialize=3.0)
    model.range = pe.Constraint(expr=pe.inequality(0, model.x, 1))
    model.obj = pe.Objective(expr=(model.x - model.target) ** 2)
    solve(model, backend)
    assert model.dual[model.range] == pytest.approx(-4.0, abs=1e-6)
    model.target = -3.0
    solve(model, backend)
    assert pe.value(model.x) == pytest.approx(0.0, abs=1e-7)
    assert model.dual[model.range] == pytest.approx(6.0, abs=1e-6)


# -- build once, solve many ------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_param_change_reuses_compiled_functions(backend):
    model = optimal_control()
    solve(model, backend)
    builds = solvers.compiled_nlp_cache.builds
    model.x0 = 2.0  # enters an equality's right-hand side
    results = solve(model, backend)
    assert solvers.compiled_nlp_cache.builds == builds
    assert results.timing["reused_build"] is True
    assert results.timing["ad_build_s"] == 0.0
    assert pe.value(model.obj) == pytest.approx(4 * np.tanh(1.0), abs=1e-4)


def test_casadi_nlpsol_for_new_options_builds_no_function():
    # casadi.nlpsol makes its objective and constraint functions from the problem it is given
    # and, unless told not to, the Lagrangian's gradient in x and p, which this bridge never
    # reads (scenario 2's horizon: about 10 s for every new set of IPOPT options). It gets
    # the compiled f and g as calls, and no such gradient.
    model = optimal_control()
    solve(model)
    objective = pe.value(model.obj)
    solve(model, options={"mu_init": 1e-3})
    assert pe.value(model.obj) == pytest.approx(objective, abs=1e-8)
    nlp = list(solvers.compiled_nlp_cache._entries.values())[-1]  # the one just used
    assert len(nlp.nlpsol_by_options) >= 2  # these two options, and any earlier tests used
    for nlpsol in nlp.nlpsol_by_options.values():
        assert not nlpsol.has_function("nlp_grad")
        assert nlpsol.get_function("nlp_f").is_a("MXFunction")


@pytest.mark.parametrize("solver", ["cyipopt_nl", "cyipopt_nl_persistent"])
def test_casadi_blas_held_to_blas_threads_during_a_solve(monkeypatch, solver):
    # CasADi's wheel bundles an OpenBLAS that starts a thread per core, whose waiting threads
    # spin; a solve holds it to blas_threads (default 1) and gives its count back afterwards.
    # The parameter vector is converted inside the solve's block: record the count there.
    from pyomo_irr.solvers import backends

    counts = []
    convert = backends._casadi_parameters

    def recording(parameters):
        counts.append([lib.num_threads for lib in backends._casadi_blas().lib_controllers])
        return convert(parameters)

    monkeypatch.setattr(backends, "_casadi_parameters", recording)
    model = constrained_rosenbrock()
    opt = pe.SolverFactory(solver)
    if solver == "cyipopt_nl_persistent":
        opt.set_instance(model)
    opt.solve(model)
    library = backends._casadi_blas()
    assert library.lib_controllers, "CasADi's bundled OpenBLAS was not found"
    own = [lib.num_threads for lib in library.lib_controllers]
    opt.solve(model, options={"blas_threads": 2})
    opt.solve(model, options={"blas_threads": None})
    assert counts == [[1], [2], own]
    assert [lib.num_threads for lib in library.lib_controllers] == own


def test_bad_blas_threads_names_it():
    with pytest.raises(InputError, match="blas_threads"):
        solve(constrained_rosenbrock(), options={"blas_threads": 0})


def test_param_inside_nonlinear_expression_reuses():
    # p multiplies a nonlinear term and is the linear coefficient of x: both are lifted.
    model = add_import_suffixes(pe.ConcreteModel())
    model.p = pe.Param(mutable=True, initialize=2.0)
    model.x = pe.Var(initialize=1.0)
    model.obj = pe.Objective(expr=model.p * model.x**4 / 4 - model.p**2 * model.x)
    solve(model)
    assert pe.value(model.x) == pytest.approx(2.0 ** (1 / 3), abs=1e-7)  # x³ = p
    builds = solvers.compiled_nlp_cache.builds
    model.p = 3.0
    results = solve(model)
    assert solvers.compiled_nlp_cache.builds == builds
    assert results.timing["reused_build"]
    assert pe.value(model.x) == pytest.approx(3.0 ** (1 / 3), abs=1e-7)


def test_shared_expression_matches_inline_model():
    # A named Expression used several times is written as an NL defined variable (V segment,
    # here with a Param-weighted linear part); the answer must equal the inlined model's.
    def build(shared):
        model = add_import_suffixes(pe.ConcreteModel())
        model.p = pe.Param(mutable=True, initialize=3.0)
        model.x = pe.Var(initialize=1.0)
        model.y = pe.Var(initialize=1.0)
        inner = model.p * model.x + model.y**2 + 1
        if shared:
            model.e = pe.Expression(expr=inner)
            inner = model.e
        model.c1 = pe.Constraint(expr=inner * model.x >= 2)
        model.c2 = pe.Constraint(expr=inner + model.x**2 <= 10)
        model.obj = pe.Objective(expr=inner**2 + (model.x - 1) ** 2 + model.y**2)
        return model

    shared, inline = build(True), build(False)
    solve(shared)
    solve(inline)
    assert pe.value(shared.x) == pytest.approx(pe.value(inline.x), abs=1e-9)
    assert shared.dual[shared.c1] == pytest.approx(inline.dual[inline.c1], abs=1e-8)
    shared.p = 2.0
    inline.p = 2.0
    builds = solvers.compiled_nlp_cache.builds
    solve(shared)
    assert solvers.compiled_nlp_cache.builds == builds
    solve(inline)
    assert pe.value(shared.obj) == pytest.approx(pe.value(inline.obj), abs=1e-9)


def test_structural_change_rebuilds():
    model = constrained_rosenbrock()
    solve(model)
    builds = solvers.compiled_nlp_cache.builds
    model.extra = pe.Constraint(expr=model.x + model.y <= 1.2)
    results = solve(model)
    assert solvers.compiled_nlp_cache.builds > builds
    assert not results.timing["reused_build"]
    assert pe.value(model.x + model.y) <= 1.2 + 1e-7  # IPOPT relaxes bounds by 1e-8


def test_fixed_variable_value_change_reuses():
    # min x² s.t. x·y ≥ 3 with y fixed: x = 3 / y.
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(initialize=1.0)
    model.y = pe.Var(initialize=2.0)
    model.y.fix()
    model.product = pe.Constraint(expr=model.x * model.y >= 3)
    model.obj = pe.Objective(expr=model.x**2)
    solve(model)
    assert pe.value(model.x) == pytest.approx(1.5, abs=1e-7)
    builds = solvers.compiled_nlp_cache.builds
    model.y.fix(3.0)
    solve(model)
    assert solvers.compiled_nlp_cache.builds == builds
    assert pe.value(model.x) == pytest.approx(1.0, abs=1e-7)
    assert pe.value(model.y) == 3.0
    assert model.y.fixed


@pytest.mark.parametrize("backend", BACKENDS)
def test_feasibility_problem_without_objective(backend):
    model = add_import_suffixes(pe.ConcreteModel())
    model.x = pe.Var(initialize=3.0)
    model.square = pe.Constraint(expr=model.x**2 == 4)
    results = solve(model, backend)
    assert is_optimal(results)
    assert pe.value(model.x) == pytest.approx(2.0, abs=1e-8)
    assert results.solver.objective_value == 0.0


def test_all_variables_fixed_is_an_input_error():
    model = pe.ConcreteModel()
    model.x = pe.Var(initialize=1.0)
    model.x.fix()
    model.obj = pe.Objective(expr=model.x**2)
    with pytest.raises(InputError, match="no free variable"):
        solve(model)


def test_two_objectives_is_an_input_error():
    model = constrained_rosenbrock()
    model.other = pe.Objective(expr=model.x)
    with pytest.raises(InputError, match="one objective"):
        solve(model)


def test_unused_variable_keeps_value():
    model = constrained_rosenbrock()
    model.spare = pe.Var(initialize=7.5)
    model.untouched = pe.Var()
    solve(model)
    assert pe.value(model.spare) == 7.5
    assert model.untouched.value is None


@pytest.mark.parametrize("backend", BACKENDS)
def test_scaled_model_gives_unscaled_answers(backend):
    reference = hs071()
    solve(reference, backend)
    model = hs071()
    model.scaling_factor = pe.Suffix(direction=pe.Suffix.EXPORT)
    model.scaling_factor[model.x[2]] = 10.0
    model.scaling_factor[model.product] = 0.1
    model.scaling_factor[model.obj] = 2.0
    solve(model, backend)
    for index in model.x:
        assert pe.value(model.x[index]) == pytest.approx(pe.value(reference.x[index]), abs=1e-6)
        assert model.ipopt_zL_out[model.x[index]] == pytest.approx(
            reference.ipopt_zL_out[reference.x[index]], abs=1e-6)
    assert model.dual[model.product] == pytest.approx(reference.dual[reference.product], abs=1e-6)
    assert model.dual[model.sphere] == pytest.approx(reference.dual[reference.sphere], abs=1e-6)


# -- backends, warm start, independent reference --------------------------------------------
def test_backends_agree():
    by_backend = {}
    for backend in BACKENDS:
        model = optimal_control()
        results = solve(model, backend)
        assert is_optimal(results)
        by_backend[backend] = (
            np.array([pe.value(v) for v in model.u.values()]),
            np.array([model.dual[c] for c in model.dynamics.values()]),
        )
    for casadi_values, cyipopt_values in zip(*by_backend.values(), strict=True):
        np.testing.assert_allclose(casadi_values, cyipopt_values, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mx_graph_matches_sx_graph(backend):
    objectives = {}
    for graph in ("SX", "MX"):
        model = optimal_control(nfe=5)
        results = solve(model, backend, ad_graph=graph)
        assert is_optimal(results)
        objectives[graph] = pe.value(model.obj)
    assert objectives["MX"] == pytest.approx(objectives["SX"], abs=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_warm_start_reduces_iterations(backend):
    model = hs071()
    model.ipopt_zL_in = pe.Suffix(direction=pe.Suffix.EXPORT)
    model.ipopt_zU_in = pe.Suffix(direction=pe.Suffix.EXPORT)
    cold = solve(model, backend)
    model.ipopt_zL_in.update(model.ipopt_zL_out)
    model.ipopt_zU_in.update(model.ipopt_zU_out)
    warm = solve(model, backend, options={
        "warm_start_init_point": "yes", "mu_init": 1e-9, "warm_start_bound_push": 1e-9,
        "warm_start_mult_bound_push": 1e-9})
    assert is_optimal(warm)
    assert warm.solver.iterations < cold.solver.iterations
    assert pe.value(model.obj) == pytest.approx(17.0140173, abs=1e-6)


def test_tee_streams_ipopt_log(capfd):
    solve(constrained_rosenbrock(), backend="cyipopt", tee=True)
    assert "EXIT: Optimal Solution Found" in capfd.readouterr().out


def test_quiet_without_tee(capfd):
    solve(constrained_rosenbrock(), backend="cyipopt")
    assert "EXIT" not in capfd.readouterr().out


@pytest.mark.parametrize("backend", BACKENDS)
def test_matches_independent_casadi_nlpsol(backend):
    # The same NLP written by hand in CasADi and solved by casadi.nlpsol with CasADi's own
    # derivatives: no NL file, no lifting, no compiled callbacks, no sign conversion.
    x = casadi.SX.sym("x", 4)
    nlp = {"x": x, "f": x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
           "g": casadi.vertcat(x[0] * x[1] * x[2] * x[3], casadi.sumsqr(x))}
    reference = casadi.nlpsol("reference", "ipopt", nlp, {
        "ipopt": {"print_level": 0, "sb": "yes", **TIGHT}, "print_time": False})(
        x0=[1.0, 5.0, 5.0, 1.0], lbx=1, ubx=5, lbg=[25, 40], ubg=[np.inf, 40])
    lam_x = reference["lam_x"].full().ravel()
    model = hs071()
    assert is_optimal(solve(model, backend))
    primal = [pe.value(model.x[i]) for i in model.x]
    np.testing.assert_allclose(primal, reference["x"].full().ravel(), atol=1e-7)
    # Pyomo's convention when minimising: dual = −λ, zL_out = z_L ≥ 0, zU_out = −z_U ≤ 0.
    duals = [model.dual[model.product], model.dual[model.sphere]]
    np.testing.assert_allclose(duals, -reference["lam_g"].full().ravel(), atol=1e-6)
    np.testing.assert_allclose([model.ipopt_zL_out[v] for v in model.x.values()],
                               np.maximum(-lam_x, 0.0), atol=1e-6)
    np.testing.assert_allclose([model.ipopt_zU_out[v] for v in model.x.values()],
                               -np.maximum(lam_x, 0.0), atol=1e-6)


# -- stale flags, interrupts -----------------------------------------------------------------
def test_stale_flags_as_pyomo_loads_them():
    # As ModelSolutions.load_from: loaded variables fresh, the others (fixed, unused) stale.
    model = constrained_rosenbrock()
    model.spare = pe.Var(initialize=7.5)
    model.fixed = pe.Var(initialize=1.0)
    model.fixed.fix()
    model.tie = pe.Constraint(expr=model.x + model.fixed >= -5)
    assert is_optimal(solve(model))
    assert not model.x.stale and not model.y.stale
    assert model.spare.stale and model.fixed.stale


def chained_rosenbrock(n_variables=100):
    """Chained Rosenbrock function from the standard start; ~1000 L-BFGS iterations, seconds."""
    model = pe.ConcreteModel()
    model.i = pe.RangeSet(n_variables)
    model.x = pe.Var(model.i, initialize=lambda m, i: -1.2 if i % 2 else 1.0)
    model.obj = pe.Objective(expr=sum(
        100 * (model.x[i + 1] - model.x[i] ** 2) ** 2 + (1 - model.x[i]) ** 2
        for i in range(1, n_variables)))
    return model


SLOW_IPOPT = {"tol": 1e-12, "hessian_approximation": "limited-memory",
              "limited_memory_max_history": 2, "acceptable_iter": 0, "max_cpu_time": 60.0}
CALLBACKS = {"objective", "gradient", "constraints", "jacobian", "hessian", "intermediate"}


@pytest.mark.parametrize("backend", BACKENDS)
def test_ctrl_c_during_ipopt_raises_keyboard_interrupt(backend):
    # A SIGINT half a second into IPOPT (as Ctrl-C sends it), after the derivatives are built.
    model = chained_rosenbrock()
    opt = pe.SolverFactory("cyipopt_nl", backend=backend)
    opt.solve(model, options={**SLOW_IPOPT, "max_iter": 1})
    for index in model.i:
        model.x[index] = -1.2 if index % 2 else 1.0
    previous = signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        with pytest.raises(KeyboardInterrupt) as interrupt:
            opt.solve(model, options=SLOW_IPOPT)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    if backend == "casadi":  # caught by CasADi inside IPOPT, raised again by the bridge
        assert "interrupted after" in str(interrupt.value)
    else:  # raised in a callback, stored by cyipopt and raised after IPOPT stopped
        assert CALLBACKS & {entry.name for entry in interrupt.traceback}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# -- options (ConfigDict), availability ------------------------------------------------------
def test_config_declares_the_options_and_defaults():
    assert solvers.CONFIG.backend == "casadi"
    assert solvers.CONFIG.ad_graph == "auto"
    assert solvers.CONFIG.blas_threads == 1
    assert solvers.CONFIG.raise_on_failure is False
    opt = pe.SolverFactory("cyipopt_nl", backend="cyipopt", options={"tol": 1e-9})
    assert opt.config.backend == "cyipopt"
    assert opt.options["tol"] == 1e-9
    assert solvers.CONFIG.options.value() == {}


def test_option_precedence():
    # instance options < call options < call keywords; bridge options may sit in options.
    opt = pe.SolverFactory("cyipopt_nl")
    opt.options["max_iter"] = 2
    opt.options["backend"] = "cyipopt"
    results = opt.solve(constrained_rosenbrock())
    assert results.solver.backend == "cyipopt"
    assert results.solver.termination_condition == TerminationCondition.maxIterations
    results = opt.solve(constrained_rosenbrock(), options={"max_iter": 3, "backend": "casadi"})
    assert results.solver.backend == "casadi"
    assert results.solver.iterations == 3
    results = opt.solve(constrained_rosenbrock(), options={"backend": "casadi"},
                        backend="cyipopt", raise_on_failure=False)
    assert results.solver.backend == "cyipopt"
    assert opt.config.backend == "casadi" and opt.options["backend"] == "cyipopt"


def test_ipopt_that_never_starts_reports_no_iterations():
    """A linear solver IPOPT cannot load ends the run before its first iteration: the count
    is 0, not what CasADi left in its unset ``iter_count``."""
    results = solve(constrained_rosenbrock(), options={"linear_solver": "ma27"},
                    raise_on_failure=False)
    if is_optimal(results):
        pytest.skip("this IPOPT build loads HSL's MA27")
    assert results.solver.iterations == 0


def test_bad_constructor_keyword_raised_on_solve():
    opt = pe.SolverFactory("cyipopt_nl", ad_graph="XX")
    with pytest.raises(InputError, match="ad_graph"):
        opt.solve(constrained_rosenbrock())
    with pytest.raises(InputError, match="bogus"):
        pe.SolverFactory("cyipopt_nl", bogus=1).available()


def test_unknown_solve_keyword_names_it():
    with pytest.raises(InputError, match="symbolic_labels"):
        pe.SolverFactory("cyipopt_nl").solve(constrained_rosenbrock(), symbolic_labels=True)


@pytest.mark.parametrize("backend", BACKENDS)
def test_available(backend):
    assert pe.SolverFactory("cyipopt_nl", backend=backend).available() is True


def test_unavailable_backends(monkeypatch):
    monkeypatch.setitem(sys.modules, "cyipopt", None)  # import cyipopt now fails
    monkeypatch.setattr(casadi, "has_nlpsol", lambda name: False)
    for backend in BACKENDS:
        opt = pe.SolverFactory("cyipopt_nl", backend=backend)
        assert opt.available(exception_flag=False) is False
        with pytest.raises(SolverError, match=backend):
            opt.available()
        with pytest.raises(SolverError, match="does not load"):
            opt.solve(constrained_rosenbrock())


@pytest.mark.parametrize("backend", BACKENDS)
def test_numeric_options_are_taken_as_int_or_float(backend):
    # max_cpu_time is a real option given as an int; max_iter an integer one given as a float.
    results = solve(hs071(), backend, options={"max_cpu_time": 20, "max_iter": 100.0})
    assert is_optimal(results)
    with pytest.raises(InputError, match="max_iter"):
        solve(hs071(), "cyipopt", options={"max_iter": 2.5})


def test_casadi_parameter_vector_is_converted_once_per_array() -> None:
    from pyomo_irr.solvers.backends import _ParameterVector

    convert = _ParameterVector()
    first = np.arange(5.0)
    converted = convert(first)
    np.testing.assert_array_equal(converted.full().ravel(), first)
    assert convert(first) is converted  # the same array: its conversion is kept
    other = first + 1.0  # another array: converted anew, and the first one's forgotten
    np.testing.assert_array_equal(convert(other).full().ravel(), other)
    assert convert(first) is not converted
