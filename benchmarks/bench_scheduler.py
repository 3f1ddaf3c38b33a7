"""Benchmark: one horizon (DESIGN §5) with the reduced model vs the full-order model.

The physics and settings of ``--config`` (default scenario 1: uniform loam, grass, ETo 4
mm/day, no rain, IC −2.0 m; ``runs/scenario2.toml`` gives kriged soils) on small grids
``nr × ntheta × nz``. For each grid, in a child process with a wall-clock timeout:

* the reduced model of :func:`pyomo_irr.reduction.build_reduced_model` (the config's
  ``[reduction]`` section) and the full-order model in the same form,
  ``ReducedModel(model, np.arange(n))``, each in a :class:`HorizonScheduler` with the
  scenario's settings (same formulation, same solver options);
* per model: Pyomo build time, first solve, re-solve after changing the initial heads only
  (by ``--delta-head`` m; the warm start is the first plan, as in a season), IPOPT iterations
  and the solver timing split (NL write, lift, AD build, IPOPT);
* the objective gap: the full-order optimum vs the reduced plan evaluated on the full model,
  twice: the whole plan held (the full-order horizon solved with the reduced plan's rates of
  segments 1 and 3 and ``T`` fixed), and its first move held (segment 1's rates fixed, the
  only decision a receding horizon applies; ``T`` and segment 3 re-optimised on the full
  model, as the next horizons re-decide them; the whole plan held where that is lower, as
  it is a point of the same problem and the re-optimisation can stop at a local optimum);
* the reduced model's prediction error under its own plan: the largest root-layer head error
  (m) against the full model, at the horizon's end and over the horizon;
* the speed ratios full / reduced.

``--default`` adds the default 1920-node grid: the reduced horizon is solved and the
full-order one is only *built* (Pyomo model; its NLP write/AD build/IPOPT is expected not to
finish within 10 minutes); both under the same timeout. Prints tables; no timing assertions.

``--tuned`` passes :data:`TUNED` (MUMPS and NLP scaling off) to IPOPT for both models; the
scheduler's defaults already turn MUMPS' scaling off, so it adds ``nlp_scaling_method="none"``.
The timing split includes ``update_s`` (the persistent solver reading the model's data; NL
write and lift are 0 on a re-solve).

``--skip-full-resolve`` leaves out the full-order re-solve (about 40 minutes on 480 nodes);
``--max-wall-s`` raises the IPOPT time per horizon, which the full-order horizon needs.

Usage: ``python benchmarks/bench_scheduler.py [--config runs/scenario1.toml]
[--grids 3x1x6,3x2x6,3x4x6] [--timeout 240] [--default] [--tuned] [--skip-full-resolve]
[--max-wall-s S]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "runs" / "scenario1.toml"
TAG = "RESULT "
TUNED = {"mumps_permuting_scaling": 0, "mumps_scaling": 0, "nlp_scaling_method": "none"}
"""IPOPT options with which the full-order horizon converges (default options: it crawls
with heavy inertia regularisation and hits max_iter even at n = 18)."""


# -- child: one grid ------------------------------------------------------------------------
def emit(record: dict[str, Any]) -> None:
    """One stage's result as a tagged JSON line (the parent keeps what arrived)."""
    print(TAG + json.dumps(record), flush=True)


def plan_record(stage: str, plan: Any) -> dict[str, Any]:
    timing = plan.solver_timing
    return {
        "stage": stage, "success": bool(plan.success), "status": plan.status,
        "iterations": int(plan.iterations), "wall_s": float(plan.wall_s),
        "attempts": len(timing.get("attempts", [])),
        **{key: float(timing.get(key, float("nan")))
           for key in ("nl_write_s", "nl_lift_s", "update_s", "ad_build_s", "ipopt_s")},
        "objective": float(plan.objective), "water_mm": float(plan.mean_sprinkler_depth_mm),
        "field_water_mm": float(plan.field_depth_mm),
        "T_days": float(plan.dry_down_s) / 86400.0,
        "max_lower_slack_m": float(plan.max_lower_slack_m),
        "rates_m_per_s": [float(v) for v in plan.rates_m_per_s],
        "next_rates_m_per_s": [float(v) for v in plan.next_rates_m_per_s],
        "dry_down_s": float(plan.dry_down_s),
    }


def n_variables(scheduler: Any) -> int:
    import pyomo.environ as pyo

    return sum(1 for _ in scheduler.model.component_data_objects(pyo.Var, active=True))


def run_child(config_path: Path, grid: tuple[int, int, int], delta_head_m: float,
              options: dict[str, Any], build_only_full: bool,
              max_wall_s: float | None, full_resolve: bool = True) -> None:
    from pyomo_irr.config import load_config
    from pyomo_irr.reduction import ReducedModel, build_reduced_model
    from pyomo_irr.scenario import build_scenario
    from pyomo_irr.scheduler import SchedulerSettings

    nr, ntheta, nz = grid
    config = load_config(config_path)
    config = dataclasses.replace(config, field=dataclasses.replace(config.field, nr=nr,
                                                                   ntheta=ntheta, nz=nz))
    tic = time.perf_counter()
    scenario = build_scenario(config)
    reduced = build_reduced_model(scenario)
    emit({"stage": "setup", "n": scenario.grid.n, "r": reduced.r,
          "reduction_s": time.perf_counter() - tic})
    settings = SchedulerSettings.from_config(config, solver_options=options)
    if max_wall_s is not None:
        settings = dataclasses.replace(settings, max_wall_s=max_wall_s)
    from pyomo_irr.scheduler import HorizonScheduler
    full = ReducedModel(scenario.model, np.arange(scenario.grid.n))
    plans: dict[str, Any] = {}
    for name, model in (("reduced", reduced), ("full", full)):
        tic = time.perf_counter()
        scheduler = HorizonScheduler(model, scenario.crop, settings)
        emit({"stage": f"{name}/build", "build_s": time.perf_counter() - tic,
              "n_vars": n_variables(scheduler), "states": model.r})
        if name == "full" and build_only_full:
            return
        heads0 = model.head_of_cluster(model.project(scenario.h0_m))
        first = scheduler.solve(heads0, scenario.forcing, 0.0, start_s=0.0)
        emit(plan_record(f"{name}/first", first))
        plans[name] = (scheduler, heads0, first)
        if name == "full" and not full_resolve:
            continue
        # start_s again: the warm start from the first plan, as a season's re-solve has
        again = scheduler.solve(heads0 + delta_head_m, scenario.forcing, 0.0, start_s=0.0)
        emit(plan_record(f"{name}/resolve", again))
    emit(prediction_record(plans["reduced"], plans["full"], reduced.labels,
                           np.isin(scenario.grid.layer, settings.output_layers),
                           scenario.forcing))
    scheduler, heads0, _ = plans["full"]
    guide = plans["reduced"][2]
    evaluated = scheduler.solve(heads0, scenario.forcing, 0.0,
                                fix_rates_m_per_s=guide.rates_m_per_s,
                                fix_next_rates_m_per_s=guide.next_rates_m_per_s,
                                fix_dry_down_s=guide.dry_down_s)
    emit(plan_record("full/evaluate_reduced_plan", evaluated))
    first_move = scheduler.solve(heads0, scenario.forcing, 0.0,
                                 fix_rates_m_per_s=guide.rates_m_per_s)
    emit(plan_record("full/evaluate_reduced_first_move", first_move))


def prediction_record(reduced: tuple[Any, Any, Any], full: tuple[Any, Any, Any],
                      labels: np.ndarray, in_root: np.ndarray, forcing: Any) -> dict[str, Any]:
    """Root-layer head error of the reduced model's prediction of its own plan (m).

    Both models integrate the reduced plan with scipy over the horizon (segment 3 included)
    under ``forcing``; the reduced heads are lifted to the nodes of their clusters.
    """
    reduced_scheduler, reduced_heads0, plan = reduced
    full_scheduler, full_heads0, _ = full
    horizon_s = plan.irrigation_s + plan.dry_down_s + plan.irrigation_s
    times_s = np.linspace(0.0, horizon_s, 49)
    decisions = (plan.rates_m_per_s, plan.next_rates_m_per_s, plan.dry_down_s, times_s)
    _, reduced_m, _ = reduced_scheduler.simulate(reduced_heads0, *decisions, forcing=forcing)
    _, full_m, _ = full_scheduler.simulate(full_heads0, *decisions, forcing=forcing)
    error_m = np.abs(reduced_m[:, labels][:, in_root] - full_m[:, in_root])
    return {"stage": "prediction", "end_error_m": float(error_m[-1].max()),
            "max_error_m": float(error_m.max()),
            "end_min_reduced_m": float(reduced_m[-1, labels][in_root].min()),
            "end_min_full_m": float(full_m[-1, in_root].min())}


# -- parent ---------------------------------------------------------------------------------
def run_grid(grid: tuple[int, int, int], args: argparse.Namespace,
             build_only_full: bool = False) -> tuple[dict[str, dict[str, Any]], str]:
    """Run one grid in a child process; return its records and how it ended."""
    command = [sys.executable, __file__, "--config", str(args.config),
               "--child", "x".join(map(str, grid)),
               "--delta-head", str(args.delta_head), "--max-iter", str(args.max_iter),
               "--ipopt", args.ipopt]
    if args.max_wall_s is not None:
        command += ["--max-wall-s", str(args.max_wall_s)]
    if build_only_full:
        command.append("--build-only-full")
    if args.skip_full_resolve:
        command.append("--skip-full-resolve")
    records: dict[str, dict[str, Any]] = {}
    tic = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        out, err = process.communicate(timeout=args.timeout)
        ended = f"finished in {time.perf_counter() - tic:.0f} s (exit {process.returncode})"
        if process.returncode:
            ended += "; " + (err.strip().splitlines() or ["no message"])[-1]
    except subprocess.TimeoutExpired:
        process.kill()  # only the child this function started
        out, err = process.communicate()
        ended = f"stopped at the {args.timeout:.0f} s timeout"
    for line in out.splitlines():
        if line.startswith(TAG):
            record = json.loads(line[len(TAG):])
            records[record["stage"]] = record
    return records, ended


def fmt(value: Any, spec: str = ".3g") -> str:
    if value is None:
        return "–"
    if isinstance(value, float) and np.isnan(value):
        return "–"
    return format(value, spec)


def report(grid: tuple[int, int, int], records: dict[str, dict[str, Any]], ended: str) -> None:
    setup = records.get("setup", {})
    print(f"\n## grid {grid[0]}×{grid[1]}×{grid[2]}: n = {setup.get('n', '?')}, "
          f"r = {setup.get('r', '?')} — {ended}")
    print("| model | states | NLP vars | build s | solve | ok | iter | wall s | NL write (lift) "
          "| update | AD build | IPOPT | objective | water mm | T d | lower slack m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in ("reduced", "full"):
        build = records.get(f"{name}/build")
        if build is None:
            print(f"| {name} | – | – | not reached | | | | | | | | | | | | |")
            continue
        stages = [s for s in ("first", "resolve", "evaluate_reduced_plan",
                              "evaluate_reduced_first_move")
                  if f"{name}/{s}" in records]
        if not stages:
            print(f"| {name} | {build['states']} | {build['n_vars']} | {build['build_s']:.2f} "
                  "| not finished | | | | | | | | | | | |")
        for stage in stages:
            p = records[f"{name}/{stage}"]
            print(f"| {name} | {build['states']} | {build['n_vars']} | {build['build_s']:.2f} "
                  f"| {stage} | {'yes' if p['success'] else 'NO'} | {p['iterations']} "
                  f"| {p['wall_s']:.2f} | {fmt(p['nl_write_s'], '.2f')} "
                  f"({fmt(p['nl_lift_s'], '.2f')}) | {fmt(p['update_s'], '.3f')} "
                  f"| {fmt(p['ad_build_s'], '.2f')} "
                  f"| {fmt(p['ipopt_s'], '.2f')} | {p['objective']:.5f} "
                  f"| {p['water_mm']:.2f} | {p['T_days']:.2f} "
                  f"| {fmt(p.get('max_lower_slack_m'), '.3g')} |")
            if not p["success"]:
                print(f"|  | status: {p['status']} |||||||||||||||")
    red, full = records.get("reduced/first"), records.get("full/first")
    evaluated = records.get("full/evaluate_reduced_plan")
    first_move = records.get("full/evaluate_reduced_first_move")
    prediction = records.get("prediction")
    if red and full:
        ratios = [f"first solve {full['wall_s'] / red['wall_s']:.1f}×",
                  f"IPOPT {full['ipopt_s'] / red['ipopt_s']:.1f}×"]
        if "reduced/resolve" in records and "full/resolve" in records:
            resolve = records["full/resolve"]["wall_s"] / records["reduced/resolve"]["wall_s"]
            ratios.append(f"re-solve {resolve:.1f}×")
        build = records["full/build"]["build_s"] / records["reduced/build"]["build_s"]
        ratios.append(f"Pyomo build {build:.1f}×")
        print("Speed ratio full / reduced (wall): " + ", ".join(ratios))
    if full and evaluated:
        gap = evaluated["objective"] - full["objective"]
        print(f"Objective gap: full-order optimum {full['objective']:.6f}; reduced plan on the "
              f"full model {evaluated['objective']:.6f} (gap {gap:.3g}, "
              f"{100 * gap / abs(full['objective']):.2f} % of |J*|); "
              f"full-order plan {full['water_mm']:.2f} mm, T {full['T_days']:.2f} d vs "
              f"reduced plan {red['water_mm']:.2f} mm, T {red['T_days']:.2f} d"
              if red else "")
        if first_move:
            # the whole plan is a point of the first-move problem too: a first-move solve
            # that ends above it stopped at another local optimum
            best = min(first_move, evaluated, key=lambda p: p["objective"])
            gap = best["objective"] - full["objective"]
            print(f"First move held (T and segment 3 re-optimised): "
                  f"{best['objective']:.6f} (gap {gap:.3g}, "
                  f"{100 * gap / abs(full['objective']):.2f} % of |J*|), "
                  f"{best['water_mm']:.2f} mm, T {best['T_days']:.2f} d"
                  + ("" if best is first_move else
                     f"; the whole plan held, as the first-move solve ended at a local "
                     f"optimum above it ({first_move['objective']:.6f}, "
                     f"T {first_move['T_days']:.2f} d)"))
        if not all(p["success"] for p in (full, evaluated, first_move) if p):
            print("  (a full-order solve did not converge: the gap is not an optimality gap)")
    if prediction:
        print(f"Reduced prediction of its plan, root layers: head error "
              f"{prediction['end_error_m']:.3f} m at the horizon's end "
              f"({prediction['max_error_m']:.3f} m at most); driest node there "
              f"{prediction['end_min_reduced_m']:.3f} m predicted, "
              f"{prediction['end_min_full_m']:.3f} m on the full model")


def parse_grid(text: str) -> tuple[int, int, int]:
    nr, ntheta, nz = (int(v) for v in text.lower().split("x"))
    return nr, ntheta, nz


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=CONFIG,
                        help="scenario TOML whose physics and settings are used (default "
                             "runs/scenario1.toml); the grid replaces its field's")
    parser.add_argument("--grids", default="3x1x6,3x2x6,3x4x6",
                        help="comma-separated nr x ntheta x nz grids")
    parser.add_argument("--timeout", type=float, default=240.0, help="seconds per grid")
    parser.add_argument("--default", action="store_true",
                        help="also the default 5x64x6 grid (full-order build only)")
    parser.add_argument("--delta-head", type=float, default=-0.2,
                        help="change of the initial heads for the re-solve (m)")
    parser.add_argument("--max-iter", type=int, default=500, help="IPOPT max_iter")
    parser.add_argument("--ipopt", default="{}",
                        help="extra IPOPT options as JSON, for both models, e.g. "
                             f"'{json.dumps(TUNED)}' (--tuned)")
    parser.add_argument("--tuned", action="store_true", help="use the TUNED IPOPT options")
    parser.add_argument("--max-wall-s", type=float,
                        help="IPOPT seconds per horizon solve, shared by its attempts "
                             "(default: the config's; the full-order horizon needs more)")
    parser.add_argument("--skip-full-resolve", action="store_true",
                        help="skip the full-order re-solve (about 40 min on 480 nodes)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--build-only-full", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.tuned:
        args.ipopt = json.dumps(TUNED)
    options = {"max_iter": args.max_iter, **json.loads(args.ipopt)}
    if args.child:
        run_child(args.config, parse_grid(args.child), args.delta_head, options,
                  args.build_only_full, args.max_wall_s, not args.skip_full_resolve)
        return 0
    print(f"# Horizon benchmark, {args.config.name}; timeout {args.timeout:.0f} s per grid; "
          f"re-solve after heads0 += {args.delta_head} m; IPOPT options {options}")
    grids = [parse_grid(g) for g in args.grids.split(",") if g]
    for grid in grids:
        records, ended = run_grid(grid, args)
        report(grid, records, ended)
    if args.default:
        grid = (5, 64, 6)
        records, ended = run_grid(grid, args, build_only_full=True)
        report(grid, records, ended)
        print("Default grid: the full-order horizon is built (Pyomo) only; its NL write, AD "
              "build and IPOPT solve are not attempted (expected > 10 min).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
