"""Benchmark: seasons on 2 Dask workers against 1 (the batch's parallel speed-up).

Runs the same ``--seasons`` seasons (scenario 3 on an ``--ntheta``-sector field, the years
ending 2018, a baseline or the optimiser) through :func:`pyomo_irr.batch.run_batch` on a
:func:`~pyomo_irr.batch.local_cluster` of 1 and then 2 single-threaded worker processes, in
this process, each into a fresh folder. Workers are started and have imported pyomo_irr's
season modules before the clock starts, so the ratio measures the tasks, not the start-up.
Target: 1 worker / 2 workers ≥ 1.7 on 8 seasons (two idle cores). Prints a table.

Usage: ``python benchmarks/bench_batch.py [--seasons 8] [--days N] [--ntheta 8]
[--baseline mad|fixed|none]``
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from pathlib import Path

from distributed import Client

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runs"))

from multiyear import coarse_config  # noqa: E402

from pyomo_irr.batch import STATUS_OK, local_cluster, run_batch  # noqa: E402

#: Modules a season imports, loaded in every worker before timing.
SEASON_MODULES = ("pyomo_irr.batch", "pyomo_irr.closedloop", "pyomo_irr.outputs",
                  "pyomo_irr.prescription", "pyomo_irr.reduction", "pyomo_irr.scheduler")


def _warm() -> None:
    for name in SEASON_MODULES:
        importlib.import_module(name)


def timed_batch(config: Path, out: Path, workers: int, years: list[int],
                baseline: str | None) -> float:
    """Wall time (s) of the batch on ``workers`` warmed-up worker processes."""
    with local_cluster(workers) as cluster, Client(cluster) as client:
        client.run(_warm)
        start = time.perf_counter()
        frame = run_batch([config], out, client=client, baseline=baseline, years=years,
                          plots=False, progress=False)
        wall_s = time.perf_counter() - start
    failed = frame[frame["status"] != STATUS_OK]
    if len(failed):
        raise SystemExit(f"{len(failed)} seasons failed: {failed['status'].iloc[0]}")
    return wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seasons", type=int, default=8)
    parser.add_argument("--days", type=int, help="season length (default: scenario 3's)")
    parser.add_argument("--ntheta", type=int, default=8)
    parser.add_argument("--baseline", default="mad", choices=("mad", "fixed", "none"))
    args = parser.parse_args()
    baseline = None if args.baseline == "none" else args.baseline
    years = list(range(2019 - args.seasons, 2019))
    with tempfile.TemporaryDirectory() as tmp:
        config = coarse_config(Path(tmp), args.ntheta, args.days)
        one = timed_batch(config, Path(tmp) / "one", 1, years, baseline)
        two = timed_batch(config, Path(tmp) / "two", 2, years, baseline)
    print(f"{args.seasons} seasons ({args.baseline}, ntheta {args.ntheta}, years "
          f"{years[0]}-{years[-1]})")
    print("| workers | wall (s) | speed-up |\n|---|---|---|")
    print(f"| 1 | {one:.1f} | 1.00 |\n| 2 | {two:.1f} | {one / two:.2f} |")


if __name__ == "__main__":
    main()
