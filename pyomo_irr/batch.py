"""Many seasons as Dask tasks: several fields, several years, one summary (docs/batch.md).

Each config (× year, when ``years`` are given: the season moved to that year, same month and
day) is one :mod:`dask.distributed` task that runs the season exactly as ``pyomo-irr season``
does — :func:`~pyomo_irr.scenario.build_scenario`, the controller,
:func:`~pyomo_irr.closedloop.run_season` with its checkpoint, and
:func:`~pyomo_irr.outputs.write_season` — into ``out_dir/<config stem>[_<year>]/``. A task
whose config or season fails reports its error in its row and the others go on. A rerun skips
the tasks whose ``run.json`` says complete and whose checkpoint belongs to the same validated
config and controller. ``out_dir/batch_summary.csv`` has one row per task: ``name, config,
year, status`` (``ok`` or the error's one line), ``skipped``, ``wall_s`` (the task's wall
time, reduction included; empty when skipped) and the ``summary.json`` figures, whose own
``wall_s`` (the closed loop's) is renamed ``season_wall_s``.

Without a client, :func:`run_batch` starts a :class:`distributed.LocalCluster` of
single-threaded worker processes, one per core, with the BLAS thread pools pinned to one
thread (:func:`local_cluster`). Workers of a cluster started elsewhere must import the same
pyomo_irr and see ``out_dir`` and the configs at the same paths.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from pyomo_irr.errors import InputError, SolverError

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

    from pyomo_irr.config import ScenarioConfig
    from pyomo_irr.scenario import Scenario

__all__ = [
    "BATCH_SUMMARY_NAME",
    "BLAS_THREAD_VARIABLES",
    "STATUS_OK",
    "BatchTask",
    "batch_tasks",
    "local_cluster",
    "run_batch",
    "run_season_task",
    "task_config",
]

log = logging.getLogger(__name__)

BATCH_SUMMARY_NAME = "batch_summary.csv"
"""The batch's summary table, in the output directory."""
STATUS_OK = "ok"
"""``status`` of a task that finished its season."""
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Environment variables set to 1 in the local workers: one process per core, one thread each."""
BASELINES = ("fixed", "mad")
"""The rule-based controllers a batch can run instead of the optimiser."""
_SUMMARY_BASE = ["name", "config", "year", "status", "skipped", "wall_s"]


@dataclass(frozen=True)
class BatchTask:
    """One season of a batch.

    Attributes
    ----------
    name : str
        Its output folder: the config's stem, with ``_<year>`` when the season is moved.
    config : pathlib.Path
        The scenario TOML file.
    year : int or None
        The year the season is moved to (same month and day); ``None`` keeps the config's.
    """

    name: str
    config: Path
    year: int | None = None


def batch_tasks(configs: Sequence[str | os.PathLike[str]],
                years: Sequence[int] | None = None) -> list[BatchTask]:
    """The tasks of ``configs`` × ``years`` (config-major).

    Raises
    ------
    InputError
        No config, two configs with the same stem (their folders would collide), or a year
        outside 1 … 9999.
    """
    if not configs:
        raise InputError("no config given", column="CONFIG")
    paths = [Path(c) for c in configs]
    seen: dict[str, Path] = {}
    for path in paths:
        if path.stem in seen:
            raise InputError(f"{path} and {seen[path.stem]} have the same stem {path.stem!r}, "
                             "so their output folders would collide; rename one",
                             column="CONFIG")
        seen[path.stem] = path
    if years is None:
        return [BatchTask(path.stem, path) for path in paths]
    bad = [y for y in years if not dt.MINYEAR <= y <= dt.MAXYEAR]
    if bad:
        raise InputError(f"year {bad[0]} is outside {dt.MINYEAR}…{dt.MAXYEAR}", column="--years")
    return [BatchTask(f"{path.stem}_{year}", path, year) for path in paths for year in years]


def local_cluster(n_workers: int | None = None) -> LocalCluster:
    """A :class:`distributed.LocalCluster` of ``n_workers`` single-threaded worker processes
    (default: one per core) with :data:`BLAS_THREAD_VARIABLES` set to 1, no dashboard.
    Its scheduler's HTTP server (always started) takes a free port, so that batches run side
    by side on one machine do not compete for distributed's default 8787.

    Its scheduler's ``worker-saturation`` is 1: a worker holds one season at a time, so no
    season waits behind another on a busy worker while a worker is idle.
    """
    import dask
    from distributed import LocalCluster

    n = n_workers if n_workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise InputError(f"{n} workers; need at least 1", column="--workers")
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            dashboard_address=":0", scheduler_kwargs={"dashboard": False},
                            env={name: "1" for name in BLAS_THREAD_VARIABLES})


def task_config(task: BatchTask, days: int | None = None) -> ScenarioConfig:
    """The validated config of ``task``: its season moved to ``task.year`` and shortened to
    ``days``."""
    from pyomo_irr.config import load_config

    config = load_config(task.config)
    weather = config.weather
    if days is not None:
        weather = replace(weather, season_days=days)
    if task.year is not None:
        start = weather.season_start
        try:
            weather = replace(weather, season_start=start.replace(year=task.year))
        except ValueError:
            raise InputError(f"the season starts on {start:%d %B}, which {task.year} does not "
                             "have", source=f"{task.config} [weather]",
                             column="season_start") from None
    return replace(config, weather=weather)


def _check_forecast_weather(scenario: Scenario) -> None:
    """InputError unless the weather holds the optimiser's climatology (a full year before
    the season) and the forecast of a decision inside the season's last day (its forecast
    days and the day they end in)."""
    from pyomo_irr.weather import climatology, forecast_span_days

    w = scenario.config.weather
    climatology(scenario.weather, before=scenario.season_start)
    span = forecast_span_days(w.forecast_days, inside_day=True)
    last = scenario.season_start + pd.Timedelta(days=w.season_days - 1 + span - 1)
    if last > scenario.weather.index[-1]:
        raise InputError(f"the season's forecast reaches {last.date()}, past the weather's end "
                         f"{scenario.weather.index[-1].date()}", source=w.file,
                         column="season_start/season_days/forecast_days")


def _completed_summary(out: Path, scenario: Scenario, controller_name: str
                       ) -> dict[str, Any] | None:
    """The ``summary.json`` of a complete season of this config and controller in ``out``."""
    from pyomo_irr.closedloop import CHECKPOINT_NAME, read_checkpoint

    try:
        run = json.loads((out / "run.json").read_text(encoding="utf-8"))
        if not (run.get("complete") and run.get("controller") == controller_name):
            return None
        read_checkpoint(out / CHECKPOINT_NAME, scenario, controller_name)
        summary: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):  # missing or damaged files; InputError: another config
        return None
    return summary


def run_season_task(task: BatchTask, out_dir: Path, *, days: int | None = None,
                    baseline: str | None = None, plots: bool = True) -> dict[str, Any]:
    """Run one task's season into ``out_dir / task.name`` (the Dask task).

    Returns its summary row; a failure of the config, the weather or the season is caught
    and reported in ``status``, so it fails alone.
    """
    from pyomo_irr.closedloop import make_controller, run_season
    from pyomo_irr.outputs import write_season
    from pyomo_irr.scenario import build_scenario

    wall0 = time.perf_counter()
    row: dict[str, Any] = {"name": task.name, "config": str(task.config), "year": task.year,
                           "status": STATUS_OK, "skipped": False}
    out = out_dir / task.name
    try:
        scenario = build_scenario(task_config(task, days))
        if task.year is not None and baseline is None:
            _check_forecast_weather(scenario)
        summary = _completed_summary(out, scenario, baseline or "mpc")
        if summary is not None:
            row["skipped"] = True
            wall_s = math.nan
        else:
            controller = make_controller(scenario, baseline or "mpc")
            out.mkdir(parents=True, exist_ok=True)
            result = run_season(scenario, controller, checkpoint_dir=out, progress=False)
            write_season(out, scenario, result, plots=scenario.config.output.plots and plots)
            summary = result.summary
            wall_s = time.perf_counter() - wall0
    except (InputError, SolverError, OSError) as exc:
        return {**row, "status": _one_line(exc), "wall_s": time.perf_counter() - wall0}
    except Exception as exc:  # a failed season must not stop the others
        log.exception("task %s failed", task.name)
        return {**row, "status": _one_line(exc, named=True),
                "wall_s": time.perf_counter() - wall0}
    season = {("season_wall_s" if k == "wall_s" else k): v for k, v in summary.items()}
    return {**row, "wall_s": wall_s, **season}


def _one_line(exc: BaseException, named: bool = False) -> str:
    """The error as one line (with its type for errors that are not the user's input)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if named or isinstance(exc, SolverError) else text


def run_batch(configs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str], *,
              client: Client | None = None, days: int | None = None,
              baseline: str | None = None, years: Sequence[int] | None = None,
              plots: bool = True, progress: bool = True) -> pd.DataFrame:
    """Run the seasons of ``configs`` (× ``years``) as Dask tasks and summarise them.

    Parameters
    ----------
    configs : sequence of path
        Scenario TOML files, with distinct stems.
    out_dir : path
        Each task writes ``out_dir/<stem>[_<year>]/`` (the files of ``pyomo-irr season``);
        the summary goes to ``out_dir/batch_summary.csv``.
    client : distributed.Client, optional
        Where the tasks run; default: a :func:`local_cluster` for the call.
    days : int, optional
        Shorten every season to this many days.
    baseline : {"fixed", "mad"}, optional
        Run a rule-based baseline instead of the optimiser.
    years : sequence of int, optional
        Run every config in each of these years (season start moved, same month and day).
    plots : bool, default=True
        Write the season plots (when the config's ``[output] plots`` is on).
    progress : bool, default=True
        A progress bar counting finished tasks.

    Returns
    -------
    pandas.DataFrame
        The ``batch_summary.csv`` table, one row per task in task order.

    Raises
    ------
    InputError
        Bad arguments (duplicate stems, a bad year, ``days`` or ``baseline``), before any task
        runs. A task's own failure is in its row's ``status``.
    """
    from distributed import Client, as_completed
    from tqdm import tqdm

    from pyomo_irr.io import atomic_write_csv

    if baseline is not None and baseline not in BASELINES:
        raise InputError(f"unknown baseline {baseline!r}; choose one of {', '.join(BASELINES)}",
                         column="baseline")
    if days is not None and days < 1:
        raise InputError(f"{days} days; need at least 1", column="days")
    tasks = batch_tasks(configs, years)
    out = Path(out_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    own_cluster = local_cluster() if client is None else None
    runner: Client = client if client is not None else Client(own_cluster)
    try:
        futures = {runner.submit(run_season_task, task, out, days=days, baseline=baseline,
                                 plots=plots, pure=False): task for task in tasks}
        rows: dict[str, dict[str, Any]] = {}
        for future in tqdm(as_completed(futures), total=len(futures), unit="season",
                           desc="batch", disable=not progress):
            task = futures[future]
            try:
                rows[task.name] = future.result()
            except Exception as exc:  # the worker died or the task could not run
                rows[task.name] = {"name": task.name, "config": str(task.config),
                                   "year": task.year, "status": _one_line(exc, named=True),
                                   "skipped": False}
    finally:
        if own_cluster is not None:
            runner.close()
            own_cluster.close()
    records = [rows[t.name] for t in tasks]
    frame = pd.DataFrame(records)
    frame = frame.reindex(columns=_SUMMARY_BASE + [c for c in frame.columns
                                                   if c not in _SUMMARY_BASE])
    counts = {"year"} | {k for r in records for k, v in r.items()
                         if isinstance(v, int) and not isinstance(v, bool)}
    frame = frame.astype({k: "Int64" for k in counts})  # whole numbers stay whole beside gaps
    atomic_write_csv(out / BATCH_SUMMARY_NAME, frame, index=False)
    failed = int((frame["status"] != STATUS_OK).sum())
    log.info("batch: %d tasks, %d failed, %d skipped", len(frame), failed,
             int(frame["skipped"].sum()))
    return frame
