"""Benchmark: warm against cold starts on the horizon states of a closed-loop season.

Runs the optimiser's season of ``CONFIG`` (``--days`` to shorten it) and records the input of
every horizon solve (cluster heads, forecast, clock). Each horizon whose warm start (the
previous solution, its stored water moved to the measured state) converged on its first attempt
(kept, or beaten by the scheduler's cold check of a short dry-down) is then solved again from a
cold start (a simulation under the default guess, no previous solution) on the same scheduler,
with the same bound on ``T`` when it was a re-plan.
Reported per horizon: ``T`` (days), objective and IPOPT iterations of both, and the share of
horizons where the two agree on ``T`` within ``--tol-days``. Target: 0.1 d on ten horizon
states of scenarios 1 and 3. Prints a table; no timing assertions.

Usage: ``python benchmarks/bench_starts.py runs/scenario1.toml [--days 40] [--horizons 10]``
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

import numpy as np

from pyomo_irr.closedloop import RecedingHorizonController, make_controller, run_season
from pyomo_irr.config import load_config, with_overrides
from pyomo_irr.scenario import build_scenario
from pyomo_irr.scheduler import HorizonPlan
from pyomo_irr.units import SECONDS_PER_DAY


@dataclass
class HorizonInput:
    """What one horizon solve of the season was given, and its plan."""

    heads0: np.ndarray
    forcing: Any
    t0_s: float
    start_s: float
    max_dry_down_s: float | None
    """The re-plan's bound on ``T`` (s), if the solve had one."""
    plan: HorizonPlan


def record_season(config_path: str, days: int | None) -> tuple[RecedingHorizonController,
                                                                list[HorizonInput]]:
    """The season's controller and the input of each of its horizon solves."""
    config = load_config(config_path)
    if days is not None:
        config = with_overrides(config, {"weather.season_days": days})
    scenario = build_scenario(config)
    controller = make_controller(scenario, "mpc")
    assert isinstance(controller, RecedingHorizonController)
    scheduler = controller.scheduler
    solve = scheduler.solve
    inputs: list[HorizonInput] = []

    def recording_solve(heads0: np.ndarray, forcing: Any, t0_s: float = 0.0,
                        **kwargs: Any) -> HorizonPlan:
        plan = solve(heads0, forcing, t0_s, **kwargs)
        inputs.append(HorizonInput(np.array(heads0), forcing, t0_s,
                                   float(kwargs.get("start_s") or 0.0),
                                   kwargs.get("max_dry_down_s"), plan))
        return plan

    scheduler.solve = recording_solve  # type: ignore[method-assign]
    run_season(scenario, controller, progress=False)
    scheduler.solve = solve  # type: ignore[method-assign]
    return controller, inputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--days", type=int, help="shorten the season to this many days")
    parser.add_argument("--horizons", type=int, default=10,
                        help="warm-started horizons to re-solve cold (default 10)")
    parser.add_argument("--tol-days", type=float, default=0.1)
    args = parser.parse_args()
    controller, inputs = record_season(args.config, args.days)
    scheduler = controller.scheduler
    warm = [h for h in inputs if h.plan.success
            and h.plan.attempt in ("warm start", "cold check")]
    print(f"{len(inputs)} horizons, {len(warm)} converged on the warm start")
    print("| start (d) | T warm (d) | T cold (d) | J warm | J cold | it warm | it cold |")
    print("|---|---|---|---|---|---|---|")
    agree = 0
    compared = warm[:args.horizons]
    for h in compared:
        scheduler.last_plan = None
        cold = scheduler.solve(h.heads0, h.forcing, h.t0_s, max_dry_down_s=h.max_dry_down_s)
        t_warm, t_cold = (p.dry_down_s / SECONDS_PER_DAY for p in (h.plan, cold))
        agree += bool(cold.success and abs(t_warm - t_cold) <= args.tol_days)
        print(f"| {h.start_s / SECONDS_PER_DAY:.2f} | {t_warm:.3f} | {t_cold:.3f} | "
              f"{h.plan.objective:.4f} | {cold.objective:.4f} | {h.plan.iterations} | "
              f"{cold.iterations}{'' if cold.success else ' (failed)'} |")
    print(f"T within {args.tol_days} d: {agree} of {len(compared)}")


if __name__ == "__main__":
    main()
