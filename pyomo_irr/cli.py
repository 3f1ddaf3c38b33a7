"""Command line ``pyomo-irr`` (DESIGN §7).

``pyomo-irr season CONFIG --out DIR`` runs a season in closed loop (``--baseline fixed|mad``
for a rule instead of the optimiser, ``--resume`` to continue from the checkpoint);
``pyomo-irr simulate CONFIG --out DIR [--schedule CSV]`` runs the full-order model under a
schedule; ``pyomo-irr reduce CONFIG --out DIR`` sweeps the clustering threshold (MSE vs
order); ``pyomo-irr info CONFIG`` prints the field, soils, crop and weather a config loads;
``pyomo-irr batch CONFIG... --out DIR`` runs many seasons as Dask tasks (exit 1 when a task
failed, after writing ``DIR/batch_summary.csv``).

Exit status: 0 done; 2 bad input (config, data files, arguments, an output directory that
cannot be written, or any other :class:`OSError`), with one line on stderr naming the file and
the row, column or key; 3 a solver failure; 130 interrupted (Ctrl-C), the last checkpoint of a
season kept for ``--resume``. Never a traceback for these.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pyomo_irr import __version__
from pyomo_irr.errors import InputError, SolverError

log = logging.getLogger("pyomo_irr")

EXIT_INPUT_ERROR = 2
EXIT_SOLVER_ERROR = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention


class _UsageError(Exception):
    """A bad command line (argparse's error, raised instead of printed with the usage)."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(f"{prog}: error: {message} (see {prog} --help)")


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors reach :func:`main` as one line, not usage text and exit."""

    def error(self, message: str) -> Any:
        """argparse's hook for a bad command line: raise instead of printing and exiting."""
        raise _UsageError(self.prog, message)


def _count(text: str) -> int:
    """argparse type: a whole number ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {value}")
    return value


def _check_out(text: str) -> Path:
    """The output directory ``--out``, checked before any work and without creating anything.

    It may exist (as a writable directory) or not (then its nearest existing parent must be a
    writable directory); it is created by :func:`_make_out` once the inputs are loaded.
    """
    if not text.strip():
        raise InputError("the output directory is an empty string; name a directory",
                         column="--out")
    out = Path(text)
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        what = "is" if existing == out else f"is inside {existing}, which is"
        raise InputError(f"{what} a file, not a directory", source=out, column="--out")
    if not os.access(existing, os.W_OK | os.X_OK):
        where = "" if existing == out else f" (in {existing}, which is not writable)"
        raise InputError(f"output directory cannot be written{where}", source=out,
                         column="--out")
    return out


def _make_out(out: Path) -> Path:
    """Create the checked output directory (before any simulation or solve)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror or exc}",
                         source=out, column="--out") from None
    return out


def _cmd_info(args: argparse.Namespace) -> int:
    scenario = _load_scenario(args)
    print(scenario.describe())
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from pyomo_irr.outputs import write_simulation
    from pyomo_irr.schedule import load_schedule
    from pyomo_irr.simulate import simulate
    from pyomo_irr.units import SECONDS_PER_DAY

    out = _check_out(args.out)
    scenario = _load_scenario(args)
    days = scenario.config.weather.season_days
    events = [] if args.schedule is None else load_schedule(
        args.schedule, scenario.grid.nr, season_days=days,
        u_max_m_per_s=scenario.config.pivot.u_max_m_per_s)
    _make_out(out)
    log.info("simulating %d days with %d irrigation events", days, len(events))
    trajectory = simulate(scenario.model, scenario.h0_m, events, scenario.forcing,
                          days * SECONDS_PER_DAY, pivot=scenario.pivot,
                          settings=scenario.simulation_settings())
    write_simulation(out, scenario, trajectory,
                     plots=scenario.config.output.plots and not args.no_plots)
    balance = trajectory.water_balance()
    print(f"simulated {days} days in {trajectory.stats.wall_s:.1f} s; water balance relative "
          f"error {balance['relative_error']:.2e}; outputs in {args.out}")
    return 0


def _load_scenario(args: argparse.Namespace) -> Any:
    """The scenario of ``args.config``, with ``--days`` shortening the season."""
    from dataclasses import replace

    from pyomo_irr.config import load_config
    from pyomo_irr.scenario import build_scenario

    config = load_config(args.config)
    if getattr(args, "days", None) is not None:
        config = replace(config, weather=replace(config.weather, season_days=args.days))
    return build_scenario(config)


def _cmd_season(args: argparse.Namespace) -> int:
    from pyomo_irr.closedloop import CHECKPOINT_NAME, make_controller, read_checkpoint, run_season
    from pyomo_irr.outputs import write_season

    out = _check_out(args.out)
    scenario = _load_scenario(args)
    name = args.baseline or "mpc"
    if name == "mpc":
        scenario.scheduler_settings()  # checked before the reduction runs
    if args.resume:  # the checkpoint checked before any work; the directory left as it is
        read_checkpoint(out / CHECKPOINT_NAME, scenario, name)
    else:
        _make_out(out)
    controller = make_controller(scenario, name)
    result = run_season(scenario, controller, checkpoint_dir=out, resume=args.resume,
                        max_horizons=args.max_horizons, progress=not args.quiet)
    write_season(out, scenario, result, plots=scenario.config.output.plots and not args.no_plots)
    s = result.summary
    state = "season" if result.complete else "season so far (resume with --resume)"
    print(f"{state}: {s['n_events']} events, {s['total_water_mm']:.1f} mm, yield deficiency "
          f"{s['yield_deficiency']:.4f}, root head {s['min_root_head_m']:.2f} to "
          f"{s['max_root_head_m']:.2f} m, {s['hours_below_lower_zone']:.1f} h below the zone, "
          f"water balance error {s['mass_balance_rel_error']:.1e}, {s['solver_failures']} "
          f"solver failures, {s['wall_s']:.0f} s; outputs in {out}")
    return 0


def _cmd_reduce(args: argparse.Namespace) -> int:
    from pyomo_irr.io import atomic_write_csv, atomic_write_json
    from pyomo_irr.reduction import plot_clusters, plot_sweep, reduction_study

    out = _check_out(args.out)
    scenario = _load_scenario(args)
    _make_out(out)
    study = reduction_study(scenario)  # the clustering the season uses, with the sweep beside it
    atomic_write_csv(out / "mse_sweep.csv", study.sweep, index=False, float_format="%.6g")
    atomic_write_json(out / "reduction.json", {"chosen_threshold": study.threshold,
                                               "order": study.order, "wall_s": study.wall_s})
    if scenario.config.output.plots and not args.no_plots:
        plot_sweep(study.sweep, out / "mse_sweep.png")
        plot_clusters(scenario.grid, study.labels, out / "clusters.png")
    print(study.sweep.to_string(index=False))
    print(f"the season's threshold ([reduction] distance_threshold) {study.threshold:g}: order "
          f"{study.order}; outputs in {out}")
    return 0


def _years(text: str) -> tuple[int, ...]:
    """argparse type of ``--years``: ``FIRST-LAST`` (inclusive) or one ``YEAR``."""
    first, sep, last = text.partition("-")
    try:
        low, high = int(first), int(last if sep else first)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be FIRST-LAST or YEAR, got {text!r}") from None
    if not 1 <= low <= high <= 9999:
        raise argparse.ArgumentTypeError(f"must be years 1…9999 with FIRST <= LAST, got {text!r}")
    return tuple(range(low, high + 1))


def _cmd_batch(args: argparse.Namespace) -> int:
    from distributed import Client

    from pyomo_irr.batch import BATCH_SUMMARY_NAME, STATUS_OK, batch_tasks, local_cluster, run_batch

    if not args.verbose:
        logging.getLogger("distributed").setLevel(logging.WARNING)
    out = _check_out(args.out)
    batch_tasks(args.config, args.years)  # duplicate stems or bad years: exit 2, nothing run
    _make_out(out)
    if args.scheduler is not None:
        try:
            client = Client(args.scheduler)  # dask's distributed.comm.timeouts.connect
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot connect to the scheduler {args.scheduler!r}: {exc}",
                             column="--scheduler") from None
        cluster = None
    else:
        cluster = local_cluster(args.workers)
        client = Client(cluster)
    try:
        summary = run_batch(args.config, out, client=client, days=args.days,
                            baseline=args.baseline, years=args.years, plots=not args.no_plots,
                            progress=not args.quiet)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    failed = summary[summary["status"] != STATUS_OK]
    for row in failed.itertuples():
        print(f"{row.name}: {row.status}", file=sys.stderr)
    print(f"{len(summary) - len(failed)} of {len(summary)} seasons ok "
          f"({int(summary['skipped'].sum())} skipped as complete); summary in "
          f"{out / BATCH_SUMMARY_NAME}")
    return 1 if len(failed) else 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pyomo-irr``."""
    parser = _Parser(prog="pyomo-irr", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"pyomo_irr {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True)

    info = sub.add_parser("info", help="print what a scenario config loads")
    info.add_argument("config", help="scenario TOML file")
    info.set_defaults(handler=_cmd_info)

    season = sub.add_parser("season", help="a whole season in closed loop")
    season.add_argument("config", help="scenario TOML file")
    season.add_argument("--out", required=True, help="output directory")
    season.add_argument("--baseline", choices=("fixed", "mad"),
                        help="run a rule-based baseline instead of the optimiser")
    season.add_argument("--resume", action="store_true",
                        help="continue from DIR/checkpoint.npz (written after every decision)")
    season.add_argument("--days", type=_count, help="shorten the season to this many days")
    season.add_argument("--max-horizons", type=_count,
                        help="stop after this many decisions (resume later)")
    season.add_argument("--no-plots", action="store_true", help="skip the plots")
    season.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    season.set_defaults(handler=_cmd_season)

    red = sub.add_parser("reduce", help="MSE-vs-order sweep of the clustering reduction")
    red.add_argument("config", help="scenario TOML file")
    red.add_argument("--out", required=True, help="output directory")
    red.add_argument("--no-plots", action="store_true", help="skip the plots")
    red.set_defaults(handler=_cmd_reduce)

    sim = sub.add_parser("simulate", help="full-order simulation under a schedule")
    sim.add_argument("config", help="scenario TOML file")
    sim.add_argument("--out", required=True, help="output directory")
    sim.add_argument("--schedule", help="schedule CSV (schedule.csv format); default: none")
    sim.add_argument("--days", type=_count, help="days to simulate (default: the season)")
    sim.add_argument("--no-plots", action="store_true", help="skip the plots")
    sim.set_defaults(handler=_cmd_simulate)

    bat = sub.add_parser("batch", help="many seasons as Dask tasks (docs/batch.md)")
    bat.add_argument("config", nargs="+", help="scenario TOML files (distinct stems)")
    bat.add_argument("--out", required=True, help="output directory (DIR/<stem>[_<year>]/)")
    where = bat.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_count,
                       help="local single-threaded worker processes (default: the cores)")
    where.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://…")
    bat.add_argument("--days", type=_count, help="shorten every season to this many days")
    bat.add_argument("--baseline", choices=("fixed", "mad"),
                     help="run a rule-based baseline instead of the optimiser")
    bat.add_argument("--years", type=_years,
                     help="FIRST-LAST: run every config in each year (same month and day)")
    bat.add_argument("--no-plots", action="store_true", help="skip the plots")
    bat.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    bat.set_defaults(handler=_cmd_batch)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (see the module docstring)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _UsageError as exc:
        return _fail(str(exc), EXIT_INPUT_ERROR)
    prefix = "pyomo-irr: "
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except InputError as exc:
        return _fail(f"{prefix}error: {exc}", EXIT_INPUT_ERROR)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        return _fail(f"{prefix}error: {where}{exc.strerror or exc}", EXIT_INPUT_ERROR)
    except SolverError as exc:
        return _fail(f"{prefix}solver failed: {exc}", EXIT_SOLVER_ERROR)
    except KeyboardInterrupt:
        return _fail(f"{prefix}interrupted{_checkpoint_note(args)}", EXIT_INTERRUPTED)


def _fail(message: str, status: int) -> int:
    """Print ``message`` as one line on stderr and return ``status``."""
    print(" ".join(message.splitlines()), file=sys.stderr)
    return status


def _checkpoint_note(args: argparse.Namespace) -> str:
    """After an interrupted season: where its last checkpoint is kept."""
    from pyomo_irr.closedloop import CHECKPOINT_NAME

    if args.command != "season" or not args.out.strip():
        return ""
    checkpoint = Path(args.out) / CHECKPOINT_NAME
    if not checkpoint.is_file():
        return "; no checkpoint written yet"
    return f"; the last checkpoint is kept in {checkpoint}: continue with --resume"


if __name__ == "__main__":
    sys.exit(main())
