"""Benchmark of ``SolverFactory("cyipopt_nl")`` on a pyomo.dae diffusion–reaction control problem.

The model: N concentrations on a line, fed through the first node by a control u(t),

.. math::

    \\dot c_i = D N^2 (c_{i-1} - 2 c_i + c_{i+1}) - k c_i^2 + N u \\delta_{i1},
    \\qquad \\dot J = \\frac{1}{N} \\sum_i (c_i - c_\\mathrm{ref})^2 + \\rho u^2,

with no-flux ends, c(0) = c0 (mutable Param), min J(1), 0 ≤ u ≤ 2, discretised by Radau
collocation (ncp = 3). For each size it prints the NL write, AD build and IPOPT times and the
iterations for both backends, the same NLP through ``casadi.nlpsol`` directly (Pyomo's NL file
imported as it is, no lifting, ``expand=True``) as the baseline, and the time of a re-solve after
a data change (new c0), less Pyomo's NL write, over IPOPT's own time (target ≤ 1.1). Times are
wall-clock (as in ``results.timing``); the process CPU time of each call is printed beside the
total because a shared machine can make the two differ a lot. No timing is asserted.

Run: ``python benchmarks/bench_solver.py`` (sizes ~1e3 and ~1e4 variables);
``--large`` adds ~1e5 variables (tens of minutes, IPOPT-bound); ``--sizes 1e5`` runs only the
named sizes; ``--mx`` also times the MX graph.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from importlib.metadata import version
from typing import Any

import casadi
import numpy as np
import pyomo.dae as dae
import pyomo.environ as pe
from pyomo.opt import SolverResults
from pyomo.repn.plugins.nl_writer import NLWriter

import pyomo_irr.solvers as solvers

#: (states N, finite elements) → about 1e3, 1e4 and 1e5 variables. The size grows along the
#: horizon, not across space, so the KKT matrix stays banded (MUMPS' cost per iteration stays
#: linear in the size, as for the scheduler's long horizons).
SIZES = {"1e3": (10, 15), "1e4": (10, 160), "1e5": (10, 1600)}
DIFFUSIVITY = 0.05
RATE = 0.5
CONTROL_WEIGHT = 1e-2
TARGET = 0.8
QUIET = {"print_level": 0, "sb": "yes", "tol": 1e-8}


def diffusion_reaction(n_states: int, nfe: int) -> pe.ConcreteModel:
    """Pyomo.dae model of the diffusion–reaction control problem (module docstring)."""
    model = pe.ConcreteModel()
    model.t = dae.ContinuousSet(bounds=(0, 1))
    model.i = pe.RangeSet(n_states)
    model.c0 = pe.Param(model.i, mutable=True, initialize=0.2)
    model.c = pe.Var(model.i, model.t, initialize=0.2, bounds=(0, 5))
    model.u = pe.Var(model.t, initialize=0.5, bounds=(0, 2))
    model.cost = pe.Var(model.t, initialize=0.0)
    model.dc = dae.DerivativeVar(model.c, wrt=model.t)
    model.dcost = dae.DerivativeVar(model.cost, wrt=model.t)
    scale = DIFFUSIVITY * n_states**2

    def transport(m: pe.ConcreteModel, i: int, t: float) -> Any:
        left = m.c[i - 1, t] if i > 1 else m.c[i, t]
        right = m.c[i + 1, t] if i < n_states else m.c[i, t]
        feed = n_states * m.u[t] if i == 1 else 0
        return m.dc[i, t] == scale * (left - 2 * m.c[i, t] + right) - RATE * m.c[i, t] ** 2 + feed

    model.transport = pe.Constraint(model.i, model.t, rule=transport)
    model.running = pe.Constraint(model.t, rule=lambda m, t: m.dcost[t] == sum(
        (m.c[i, t] - TARGET) ** 2 for i in m.i) / n_states + CONTROL_WEIGHT * m.u[t] ** 2)
    model.start = pe.Constraint(model.i, rule=lambda m, i: m.c[i, 0] == m.c0[i])
    model.cost_start = pe.Constraint(expr=model.cost[0] == 0)
    model.obj = pe.Objective(expr=model.cost[1])
    pe.TransformationFactory("dae.collocation").apply_to(
        model, nfe=nfe, ncp=3, scheme="LAGRANGE-RADAU")
    return model


def direct_nlpsol(model: pe.ConcreteModel) -> tuple[float, float, float, int]:
    """Baseline: Pyomo's NL file → ``NlpBuilder.import_nl`` → ``casadi.nlpsol`` (SX)."""
    tic = time.perf_counter()
    with tempfile.TemporaryDirectory() as directory:
        path = os.path.join(directory, "model.nl")
        with open(path, "w") as stream:
            NLWriter().write(model, stream, symbolic_solver_labels=False, linear_presolve=False)
        write_s = time.perf_counter() - tic
        tic = time.perf_counter()
        builder = casadi.NlpBuilder()
        builder.import_nl(path, {})
    nlp: dict[str, Any] = {
        "x": casadi.vertcat(*builder.x), "f": builder.f, "g": casadi.vertcat(*builder.g)}
    options: dict[str, Any] = {
        "ipopt": QUIET, "print_time": False, "expand": True, "calc_lam_p": False}
    solver = casadi.nlpsol("direct", "ipopt", nlp, options)
    build_s = time.perf_counter() - tic
    tic = time.perf_counter()
    solver(x0=builder.x_init, lbx=builder.x_lb, ubx=builder.x_ub, lbg=builder.g_lb,
           ubg=builder.g_ub)
    ipopt_s = time.perf_counter() - tic
    return write_s, build_s, ipopt_s, solver.stats()["iter_count"]


def timed_solve(opt: Any, model: pe.ConcreteModel) -> tuple[SolverResults, float]:
    """Solve and return the results and the process CPU time of the call (s)."""
    tic = time.process_time()
    results = opt.solve(model, options=QUIET)
    return results, time.process_time() - tic


def row(label: str, results: SolverResults, cpu_s: float) -> None:
    """Print one line of timings of ``results``."""
    timing, iterations = results.timing, results.solver.iterations
    print(f"  {label:<22} write {timing['nl_write_s'] + timing['nl_lift_s']:7.2f} s "
          f"(lift {timing['nl_lift_s']:5.2f})  AD build {timing['ad_build_s']:7.2f} s  "
          f"IPOPT {timing['ipopt_s']:7.2f} s  iterations {iterations:4d}  "
          f"total {timing['total_s']:7.2f} s (CPU {cpu_s:7.2f} s)")


def bench_size(label: str, n_states: int, nfe: int, graphs: list[str]) -> None:
    """Time both backends (and each graph) and the direct baseline at one size."""
    tic = time.perf_counter()
    model = diffusion_reaction(n_states, nfe)
    build_model_s = time.perf_counter() - tic
    n_variables = sum(1 for v in model.component_data_objects(pe.Var) if not v.fixed)
    print(f"\n== size {label}: N = {n_states}, nfe = {nfe}, {n_variables} variables "
          f"(Pyomo model built in {build_model_s:.1f} s)")
    for graph in graphs:
        for backend in ("casadi", "cyipopt"):
            solvers.compiled_nlp_cache.clear()
            opt = pe.SolverFactory("cyipopt_nl", backend=backend, ad_graph=graph)
            for index in model.i:
                model.c0[index] = 0.2
            row(f"{backend}/{graph} first", *timed_solve(opt, model))
            builds = solvers.compiled_nlp_cache.builds
            for index in model.i:
                model.c0[index] = 0.2 + 0.3 * index / n_states
            again, cpu_s = timed_solve(opt, model)
            row(f"{backend}/{graph} data change", again, cpu_s)
            timing = again.timing
            overhead = (timing["total_s"] - timing["nl_write_s"]) / timing["ipopt_s"]
            print(f"    re-solve (total − NL write) / IPOPT = {overhead:5.2f} (target ≤ 1.1); "
                  f"rebuilt: {solvers.compiled_nlp_cache.builds != builds}")
    for index in model.i:
        model.c0[index] = 0.2
    write_s, build_s, ipopt_s, iterations = direct_nlpsol(model)
    print(f"  {'casadi.nlpsol direct':<22} write {write_s:7.2f} s                AD build "
          f"{build_s:7.2f} s  IPOPT {ipopt_s:7.2f} s  iterations {iterations:4d}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", action="store_true", help="include the ~1e5-variable case")
    parser.add_argument("--mx", action="store_true", help="also time the MX graph")
    parser.add_argument("--sizes", nargs="+", choices=sorted(SIZES),
                        help="run only these sizes (overrides --large)")
    arguments = parser.parse_args()
    labels = arguments.sizes or ["1e3", "1e4"] + (["1e5"] if arguments.large else [])
    graphs = ["SX", "MX"] if arguments.mx else ["SX"]
    print(f"casadi {version('casadi')}, numpy {np.__version__}")
    for label in labels:
        bench_size(label, *SIZES[label], graphs)


if __name__ == "__main__":
    main()
