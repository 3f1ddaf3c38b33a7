"""Season studies: the three controllers side by side, the water–pivot-run trade-off of the
optimiser's weights, and its robustness to the initial state (the seed paper's study).

Every season runs in closed loop against the full-order plant (:func:`~pyomo_irr.closedloop.
run_season`) and writes its files into a directory of its own, as ``pyomo-irr season`` does,
with a checkpoint, so that an interrupted study resumes where it stopped. Variants of a
scenario are :func:`~pyomo_irr.config.with_overrides` of its config (``{"weights.water": 0.3}``).
The optimiser's reduced model is fitted once per study: its snapshots and clustering depend on
the field, soil, crop, weather and ``[reduction]``, not on the weights, the horizon, the
initial state or the plant's integration settings, so a study whose variants change only those
shares one clustering (checked).
"""

from __future__ import annotations

import argparse
import itertools
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pyomo_irr.closedloop import (
    CHECKPOINT_NAME,
    CONTROLLER_NAMES,
    SeasonResult,
    hours_where,
    make_controller,
    read_checkpoint,
    run_season,
)
from pyomo_irr.config import ScenarioConfig, load_config, with_overrides
from pyomo_irr.errors import InputError
from pyomo_irr.outputs import write_season
from pyomo_irr.reduction import ReducedModel, build_reduced_model
from pyomo_irr.scenario import Scenario, build_scenario
from pyomo_irr.units import SECONDS_PER_DAY

__all__ = ["SHARED_REDUCTION_KEYS", "SHARED_REDUCTION_SECTIONS", "SUMMARY_COLUMNS", "SeasonStudy",
           "add_study_arguments", "compare_controllers", "initial_state_study", "markdown_table",
           "replace_marked", "results_markdown", "root_node_heads", "study_from_arguments",
           "sweep_points", "tradeoff_study"]

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

SUMMARY_COLUMNS = ["controller", "n_events", "mean_interval_days", "total_water_mm",
                   "water_in_season_mm",
                   "yield_deficiency", "transpiration_mm", "potential_transpiration_mm",
                   "evaporation_mm", "rain_mm", "drainage_mm", "storage_change_mm",
                   "min_root_head_m", "hours_below_lower_zone",
                   "hours_below_conservative_zone", "hours_above_upper_zone",
                   "mass_balance_rel_error", "solver_failures", "fallbacks", "wall_s"]
"""The ``summary.json`` figures a study tabulates, in this order."""
SHARED_REDUCTION_SECTIONS = frozenset({"weights", "horizon", "initial", "closedloop",
                                       "baseline", "output", "simulation"})
"""Config sections whose keys a study may vary while sharing one reduced model."""
SHARED_REDUCTION_KEYS = frozenset({"weather.ensemble_members", "weather.forecast_noise_rel",
                                   "weather.member_forecast_spread_rel"})
"""Further keys a study may vary with one reduced model: the optimiser's weather only."""


@dataclass
class SeasonStudy:
    """Seasons of variants of one scenario, each in ``out_dir/<name>/``.

    Parameters
    ----------
    config : ScenarioConfig
        The base scenario.
    out_dir : Path
        Root of the study's season directories.
    days : int, optional
        Shorten every season to this many days.
    plots : bool, default=True
        Write each season's plots.
    """

    config: ScenarioConfig
    out_dir: Path
    days: int | None = None
    plots: bool = True

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        if self.days is not None:
            self.config = with_overrides(self.config, {"weather.season_days": self.days})
        self._labels: NDArray[np.int64] | None = None

    def scenario(self, overrides: Mapping[str, Any] | None = None) -> Scenario:
        """The scenario of the base config with ``overrides`` (``{"section.key": value}``)."""
        return build_scenario(with_overrides(self.config, overrides or {}))

    def reduced_model(self, scenario: Scenario, overrides: Mapping[str, Any]) -> ReducedModel:
        """The study's reduced model on ``scenario``'s full model (clustered once).

        Raises
        ------
        InputError
            An override of a section outside :data:`SHARED_REDUCTION_SECTIONS` (other than
            :data:`SHARED_REDUCTION_KEYS`).
        """
        foreign = sorted(key for key in overrides
                         if key.partition(".")[0] not in SHARED_REDUCTION_SECTIONS
                         and key not in SHARED_REDUCTION_KEYS)
        if foreign:
            raise InputError("a study shares one reduced model, so its variants may change "
                             f"only [{'], ['.join(sorted(SHARED_REDUCTION_SECTIONS))}]",
                             column=foreign[0])
        if self._labels is None:
            self._labels = build_reduced_model(scenario).labels
        return ReducedModel(scenario.model, self._labels)

    def run(self, name: str, controller: str = "mpc",
            overrides: Mapping[str, Any] | None = None) -> SeasonResult:
        """One season in ``out_dir/name/``, resumed from its checkpoint if that is of the same
        config and controller (a finished season is read back; the checkpoint does not know
        the code, so after a change of code start the study in a new folder)."""
        overrides = dict(overrides or {})
        scenario = self.scenario(overrides)
        directory = self.out_dir / name
        directory.mkdir(parents=True, exist_ok=True)
        resume = _resumable(directory / CHECKPOINT_NAME, scenario, controller)
        log.info("season %s (%s)%s", name, controller, ", resumed" if resume else "")
        reduced = self.reduced_model(scenario, overrides) if controller == "mpc" else None
        result = run_season(scenario, make_controller(scenario, controller, reduced),
                            checkpoint_dir=directory, resume=resume, progress=False)
        write_season(directory, scenario, result, plots=self.plots)
        return result


def _resumable(checkpoint: Path, scenario: Scenario, controller: str) -> bool:
    """Whether ``checkpoint`` is of this config and controller (else the season starts anew)."""
    if not checkpoint.exists():
        return False
    try:
        read_checkpoint(checkpoint, scenario, controller)
    except InputError as error:
        log.info("not resumed: %s", error)
        return False
    return True


def compare_controllers(
        study: SeasonStudy, controllers: Sequence[str] = CONTROLLER_NAMES,
) -> tuple[pd.DataFrame, dict[str, SeasonResult]]:
    """Each controller's season of the study's base scenario, in ``out_dir/<controller>/``.

    Returns the table of :data:`SUMMARY_COLUMNS` (one row per controller) and the results.
    """
    results = {name: study.run(name, name) for name in controllers}
    table = pd.DataFrame([r.summary for r in results.values()])[SUMMARY_COLUMNS]
    return table, results


def tradeoff_study(study: SeasonStudy, points: Sequence[Mapping[str, Any]],
                   baselines: Sequence[str] = ("fixed", "mad")) -> pd.DataFrame:
    """The optimiser's seasons at each point of ``points`` (config overrides), and baselines.

    One row per season: ``point`` (``mpc_<k>`` or the baseline's name), ``controller``, the
    overrides as columns (empty for the baselines) and :data:`SUMMARY_COLUMNS`. The number of
    events is the number of pivot runs.
    """
    rows = []
    for k, overrides in enumerate(points):
        result = study.run(f"mpc_{k}", "mpc", overrides)
        rows.append({"point": f"mpc_{k}", **overrides, **result.summary})
    for name in baselines:
        rows.append({"point": name, **study.run(name, name).summary})
    table = pd.DataFrame(rows)
    keys = sorted({key for overrides in points for key in overrides})
    return table[["point", *keys, *(c for c in SUMMARY_COLUMNS)]]


def initial_state_study(
        study: SeasonStudy, initial_heads_m: Sequence[float], settle_days: float = 1.0,
) -> tuple[pd.DataFrame, dict[float, SeasonResult]]:
    """The optimiser's season from each uniform initial head (the seed's robustness study).

    The table has one row per initial head: ``initial_head_m``, :data:`SUMMARY_COLUMNS` and
    ``hours_below_after_settling`` — the hours the root zone's lowest node spends below the
    actual lower limit after the first ``settle_days`` days (a field that starts below the
    zone needs the first irrigation to come back).
    """
    rows, results = [], {}
    for head in initial_heads_m:
        result = study.run(f"initial_{head:+.2f}m", "mpc", {"initial.head_m": float(head)})
        results[float(head)] = result
        rows.append({"initial_head_m": float(head), **result.summary,
                     "hours_below_after_settling": _hours_below(
                         result, study.config.zone.actual_m[0], settle_days * SECONDS_PER_DAY)})
    table = pd.DataFrame(rows)
    return table[["initial_head_m", *SUMMARY_COLUMNS, "hours_below_after_settling"]], results


def _hours_below(result: SeasonResult, limit_m: float, after_s: float) -> float:
    """Hours after ``after_s`` that the lowest root-zone head of ``result`` is below ``limit_m``."""
    times = result.times_s
    return hours_where(times, (result.root_heads_m.min(axis=1) < limit_m) & (times > after_s))


def sweep_points(axes: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the values of ``axes`` (``{"weights.water": [0.3, 1]}``)."""
    keys = list(axes)
    return [dict(zip(keys, values, strict=True))
            for values in itertools.product(*(axes[key] for key in keys))]


def root_node_heads(scenario: Scenario, result: SeasonResult, ring: int = 0,
                    sector: int = 0) -> tuple[FloatArray, FloatArray]:
    """Time (days) and head (m) of the root-zone node of ``ring``, ``sector`` in the first root
    layer, from a season's recorded root-zone heads."""
    node = scenario.grid.index(min(scenario.root_layers), ring, sector)
    column = int(np.flatnonzero(scenario.root_nodes() == node)[0])
    return result.times_s / SECONDS_PER_DAY, result.root_heads_m[:, column]


RESULTS_TABLE_HEADER = ("| scenario | controller | events | water (mm) | yield deficiency | "
                        "transpiration (% of potential) | min root head (m) | "
                        "hours below zone | solver failures | water-balance error |\n"
                        "|---|---|---|---|---|---|---|---|---|---|\n")
CONTROLLER_LABELS = {"mpc": "optimiser", "fixed": "fixed calendar", "mad": "MAD rule"}


def results_markdown(tables: Mapping[str, pd.DataFrame]) -> str:
    """The README's results table: one block of rows per scenario (label → the table of
    :func:`compare_controllers`)."""
    return _scenario_rows(RESULTS_TABLE_HEADER, tables, lambda row: (
        f"{row.yield_deficiency:.3g} | "
        f"{_percent(row.transpiration_mm, row.potential_transpiration_mm)} | "
        f"{row.min_root_head_m:.2f} | {row.hours_below_lower_zone:.0f} | "
        f"{row.solver_failures} | {row.mass_balance_rel_error:.1e}"))


WATER_BALANCE_HEADER = ("| scenario | controller | events | water (mm) | within the season (mm) | "
                        "rain (mm) | transpiration (mm, % of potential) | evaporation (mm) | "
                        "drainage (mm) | storage change (mm) |\n"
                        "|---|---|---|---|---|---|---|---|---|---|\n")


def water_balance_markdown(tables: Mapping[str, pd.DataFrame]) -> str:
    """Where each season's water went (the README's second table): the scheduled water, what
    of it the field received within the season, and rain, against transpiration, evaporation,
    drainage and the change in storage, one block of rows per scenario (label → the table of
    :func:`compare_controllers`)."""
    return _scenario_rows(WATER_BALANCE_HEADER, tables, lambda row: (
        f"{row.water_in_season_mm:.1f} | {row.rain_mm:.1f} | {row.transpiration_mm:.1f} "
        f"({_percent(row.transpiration_mm, row.potential_transpiration_mm)} %) | "
        f"{row.evaporation_mm:.1f} | {row.drainage_mm:.1f} | {row.storage_change_mm:+.1f}"))


def _scenario_rows(header: str, tables: Mapping[str, pd.DataFrame],
                   cells: Callable[[Any], str]) -> str:
    """``header`` and one row per controller of each scenario's table: scenario (on its first
    row), controller, events, water (mm), then ``cells(row)``."""
    lines = [header]
    for label, table in tables.items():
        for k, row in enumerate(table.itertuples(index=False)):
            lines.append(f"| {label if k == 0 else ''} | "
                         f"{CONTROLLER_LABELS.get(row.controller, row.controller)} | "
                         f"{row.n_events} | {row.total_water_mm:.1f} | {cells(row)} |\n")
    return "".join(lines)


def _percent(part: float, whole: float) -> str:
    """``part`` as a percentage of ``whole`` (blank when ``whole`` is 0)."""
    return f"{100.0 * part / whole:.1f}" if whole > 0 else ""


def replace_marked(text: str, marker: str, content: str) -> str:
    """``text`` with the lines between ``<!-- marker:start -->`` and ``<!-- marker:end -->``
    replaced by ``content``.

    Raises
    ------
    InputError
        The markers are missing or out of order.
    """
    start, end = f"<!-- {marker}:start -->", f"<!-- {marker}:end -->"
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise InputError(f"needs the lines {start} and {end}, in that order", column=marker)
    return text[:i + len(start)] + "\n" + content + text[j:]


def markdown_table(frame: pd.DataFrame, float_format: str = "{:.4g}") -> str:
    """``frame`` as a Markdown table (numbers with ``float_format``, blanks for missing)."""
    def cell(value: Any) -> str:
        if value is None or (isinstance(value, float) and not np.isfinite(value)):
            return ""
        return float_format.format(value) if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(map(str, frame.columns)) + " |",
             "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |"
              for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments every study script takes: ``config``, ``--out``, ``--days``, ``--ntheta``."""
    parser.add_argument("config", help="scenario TOML file")
    parser.add_argument("--out", required=True, help="folder of the study's seasons")
    parser.add_argument("--days", type=int, help="shorten every season to this many days")
    parser.add_argument("--ntheta", type=int, help="replace the field's sectors (quick runs)")


def study_from_arguments(args: argparse.Namespace, plots: bool = True) -> SeasonStudy:
    """The :class:`SeasonStudy` of :func:`add_study_arguments`' arguments (logging at INFO)."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    config = load_config(args.config)
    if args.ntheta:
        config = with_overrides(config, {"field.ntheta": args.ntheta})
    return SeasonStudy(config, Path(args.out), days=args.days, plots=plots)
