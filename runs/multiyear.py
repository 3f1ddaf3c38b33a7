"""Scenario 3's crop over many years as one Dask batch: the optimiser against both baselines.

Usage: ``python runs/multiyear.py --out runs/out/multiyear [--years 1983-2018] [--ntheta 8]
[--days N] [--workers N | --scheduler tcp://…] [--controllers mpc,fixed,mad]``

Writes ``OUT/scenario3_coarse.toml`` (``runs/scenario3.toml`` on a coarser field: ``ntheta``
sectors, optionally a shorter season, no plots), runs it in every year for each controller with
:func:`pyomo_irr.batch.run_batch` into ``OUT/<controller>/scenario3_coarse_<year>/`` (reruns skip
finished seasons), and writes ``OUT/multiyear.csv`` (one row per controller and year: water,
hours below the actual zone, yield deficiency, events, status) and ``OUT/multiyear.png``
(the three per year). Prints the table.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from distributed import Client  # noqa: E402

from pyomo_irr.batch import STATUS_OK, local_cluster, run_batch  # noqa: E402
from pyomo_irr.io import atomic_write_csv, atomic_write_text  # noqa: E402

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SCENARIO3 = Path(__file__).resolve().parent / "scenario3.toml"
#: Controller name -> ``run_batch`` baseline (None: the optimiser).
CONTROLLERS: dict[str, str | None] = {"mpc": None, "fixed": "fixed", "mad": "mad"}
FIGURES = {"total_water_mm": "water (mm)", "hours_below_lower_zone": "hours below the zone",
           "yield_deficiency": "yield deficiency (1 − Ya/Yp)"}
COLUMNS = ["controller", "year", "status", "n_events", *FIGURES, "min_root_head_m",
           "solver_failures", "wall_s"]


def _toml_value(value: Any) -> str:
    """One TOML value (the types ``tomllib`` returns for scenario files)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, dt.date):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(str(value))


def coarse_config(out: Path, ntheta: int, days: int | None) -> Path:
    """Scenario 3 on ``ntheta`` sectors (and ``days`` days), written to ``out``."""
    table = tomllib.loads(SCENARIO3.read_text(encoding="utf-8"))
    table["field"]["ntheta"] = ntheta
    table["weather"]["file"] = str((SCENARIO3.parent / table["weather"]["file"]).resolve())
    if days is not None:
        table["weather"]["season_days"] = days
    table["output"] = {"plots": False}
    text = "\n".join(f"[{name}]\n" + "".join(f"{key} = {_toml_value(value)}\n"
                                             for key, value in section.items())
                     for name, section in table.items())
    out.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(out / "scenario3_coarse.toml", text)


def plot_years(table: pd.DataFrame, path: Path) -> None:
    """Water, hours below the zone and yield deficiency per year, one line per controller."""
    fig, axes = plt.subplots(len(FIGURES), 1, figsize=(8, 8), sharex=True)
    for ax, (column, label) in zip(axes, FIGURES.items(), strict=True):
        for controller, rows in table.groupby("controller", sort=False):
            ax.plot(rows["year"], rows[column], marker="o", label=controller)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if column == "hours_below_lower_zone":  # the calendar's hundreds beside a few hours
            ax.set_yscale("symlog", linthresh=10.0)
    axes[0].legend()
    axes[-1].set_xlabel("year")
    fig.suptitle("Scenario 3 (lettuce, Champion NE) by year")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--years", default="1983-2018", help="FIRST-LAST")
    parser.add_argument("--ntheta", type=int, default=8)
    parser.add_argument("--days", type=int, help="shorten the season (default: scenario 3's)")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int)
    where.add_argument("--scheduler")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    first, _, last = args.years.partition("-")
    years = list(range(int(first), int(last or first) + 1))
    config = coarse_config(args.out, args.ntheta, args.days)
    cluster = None if args.scheduler else local_cluster(args.workers)
    frames = []
    with Client(args.scheduler or cluster) as client:
        for name in args.controllers.split(","):
            frame = run_batch([config], args.out / name, client=client,
                              baseline=CONTROLLERS[name], years=years, plots=False)
            frames.append(frame.assign(controller=name))
    if cluster is not None:
        cluster.close()
    table = pd.concat(frames, ignore_index=True).reindex(columns=COLUMNS)
    atomic_write_csv(args.out / "multiyear.csv", table, index=False, float_format="%.6g")
    ok = table[table["status"] == STATUS_OK]
    if len(ok):
        plot_years(ok, args.out / "multiyear.png")
    print(table.drop(columns=["wall_s"]).to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return 0 if len(ok) == len(table) else 1


if __name__ == "__main__":
    sys.exit(main())
