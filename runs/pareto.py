"""The water–pivot-run trade-off of the optimiser: a sweep of its weights and event length.

Each point of the sweep is a whole optimiser season with the water weight ``[weights] water``,
the time weight ``[weights] time`` and the irrigation length ``[horizon]
irrigation_revolutions`` (whole revolutions of the first segment) set to one combination of the
given values; the fixed calendar and the MAD rule run once beside them. Every season is scored
on the full-order plant: total water, pivot runs (events), hours below the actual zone.

Usage: ``python runs/pareto.py runs/scenario1.toml --out runs/out/pareto1 [--water 0.3,1,3]
[--time 1,3] [--revolutions 3,6] [--days N] [--ntheta N]``

Writes ``OUT/tradeoff.csv`` (one row per season), ``OUT/tradeoff.png`` (water against pivot
runs, coloured by hours below the zone, baselines as red markers) and every season's files in
``OUT/<point>/``; an interrupted sweep resumes from the seasons' checkpoints.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pyomo_irr.io import atomic_write_csv
from pyomo_irr.plots import plot_tradeoff
from pyomo_irr.studies import (
    add_study_arguments,
    study_from_arguments,
    sweep_points,
    tradeoff_study,
)


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v]


def ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_study_arguments(parser)
    parser.add_argument("--water", type=floats, default=[0.3, 1.0, 3.0])
    parser.add_argument("--time", type=floats, default=[1.0, 3.0])
    parser.add_argument("--revolutions", type=ints, default=[3, 6])
    args = parser.parse_args()
    study = study_from_arguments(args, plots=False)
    points = sweep_points({"weights.water": args.water, "weights.time": args.time,
                           "horizon.irrigation_revolutions": args.revolutions})
    table = tradeoff_study(study, points)
    atomic_write_csv(study.out_dir / "tradeoff.csv", table, index=False, float_format="%.6g")
    plot_tradeoff(study.out_dir / "tradeoff.png", table, f"Trade-off: {Path(args.config).stem}")
    print(table.to_string(index=False))


if __name__ == "__main__":
    main()
