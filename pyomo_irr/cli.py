"""Command line ``pyomo-irr`` (DESIGN §7).

``pyomo-irr info CONFIG`` prints the field, soils, crop and weather a config loads;
``pyomo-irr simulate CONFIG --out DIR [--schedule CSV]`` runs the full-order model under a
schedule. A bad input exits with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from pyomo_irr import __version__
from pyomo_irr.errors import InputError, SolverError

log = logging.getLogger("pyomo_irr")

EXIT_INPUT_ERROR = 2
EXIT_SOLVER_ERROR = 3


def _cmd_info(args: argparse.Namespace) -> int:
    from pyomo_irr.config import load_config
    from pyomo_irr.scenario import build_scenario

    scenario = build_scenario(load_config(args.config))
    print(scenario.describe())
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from pyomo_irr.config import load_config
    from pyomo_irr.outputs import write_simulation
    from pyomo_irr.scenario import build_scenario
    from pyomo_irr.schedule import load_schedule
    from pyomo_irr.simulate import simulate

    scenario = build_scenario(load_config(args.config))
    events = [] if args.schedule is None else load_schedule(args.schedule, scenario.grid.nr)
    days = args.days or scenario.config.weather.season_days
    log.info("simulating %d days with %d irrigation events", days, len(events))
    sim = scenario.config.simulation
    trajectory = simulate(scenario.model, scenario.h0_m, events, scenario.forcing,
                          days * 86400.0, pivot=scenario.pivot, rtol=sim.rtol, atol_m=sim.atol_m,
                          max_ponding_m=sim.max_ponding_m)
    write_simulation(Path(args.out), scenario, trajectory,
                     plots=scenario.config.output.plots and not args.no_plots)
    balance = trajectory.water_balance()
    print(f"simulated {days} days in {trajectory.stats.wall_s:.1f} s; water balance relative "
          f"error {balance['relative_error']:.2e}; outputs in {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pyomo-irr``."""
    parser = argparse.ArgumentParser(prog="pyomo-irr", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"pyomo_irr {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="print what a scenario config loads")
    info.add_argument("config", help="scenario TOML file")
    info.set_defaults(handler=_cmd_info)

    sim = sub.add_parser("simulate", help="full-order simulation under a schedule")
    sim.add_argument("config", help="scenario TOML file")
    sim.add_argument("--out", required=True, help="output directory")
    sim.add_argument("--schedule", help="schedule CSV (schedule.csv format); default: none")
    sim.add_argument("--days", type=int, help="days to simulate (default: the season)")
    sim.add_argument("--no-plots", action="store_true", help="skip the plots")
    sim.set_defaults(handler=_cmd_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except InputError as exc:
        print(f"pyomo-irr: error: {exc}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except SolverError as exc:
        print(f"pyomo-irr: solver failed: {exc}", file=sys.stderr)
        return EXIT_SOLVER_ERROR
    except KeyboardInterrupt:
        print("pyomo-irr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
