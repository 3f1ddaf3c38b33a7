"""Reproduce the seed paper's reduction study (DESIGN §4) on the default 5 × 64 × 6 grid.

For a uniform loam field and a non-uniform (kriged) field:

1. snapshots of the full model from IC −4.0 m under a constant 2e-6 m/s surface flux on every
   surface node (kriged field: 5e-7 m/s, below its smallest Ks — see KRIGED_INPUT_M_PER_S);
2. the threshold sweep 0.3 … 3.5 → order r and MSE of heads against the full model at IC
   −3.0 m, with the POD–Galerkin baseline of the same order; plain clustering, clustering
   constrained to grid neighbours, and clusters split by layer;
3. robustness of the clustering chosen at order ≈ 30: tested at IC −3.0 m and at inputs 1e-6,
   5e-7, 1e-7, 5e-8 m/s.

Usage: ``python runs/reduction.py [--out DIR] [--days D]``; tables are printed and written as
CSV with the MSE plot and cluster maps into ``DIR`` (default ``runs/out/reduction``).
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.kriging import krige_soil_parameters, load_soil_samples
from pyomo_irr.reduction import (
    ReductionCase,
    ReductionSettings,
    ReductionStudy,
    plot_clusters,
    plot_sweep,
    robustness_table,
    run_reduction_study,
)
from pyomo_irr.richards import RichardsModel
from pyomo_irr.soil import SOILS, VanGenuchten

ROOT = Path(__file__).resolve().parents[1]
SOIL_SAMPLES = ROOT / "data" / "soil_samples.csv"
KRIGED_DIGITS = 2
"""Significant digits of the kriged parameters (nodes with equal rounded soils share one)."""
ROBUSTNESS_INPUTS_M_PER_S = (1e-6, 5e-7, 1e-7, 5e-8)
PAPER_INPUT_M_PER_S = 2e-6
KRIGED_INPUT_M_PER_S = 5e-7
"""Training input of the kriged field: below its smallest Ks (clay loam, 7.2e-7 m/s). A
constant flux above Ks saturates the clay-loam columns, which without ponding pressurise
(h > 0, capacity = S_s only) and make the BDF integration crawl (> 4 min for 6 h here)."""


def kriged_field(grid: CylindricalGrid) -> list[VanGenuchten]:
    """One van Genuchten soil per node, kriged from ``data/soil_samples.csv``."""
    samples = load_soil_samples(SOIL_SAMPLES)
    x = grid.r * np.cos(grid.theta)
    y = grid.r * np.sin(grid.theta)
    kriged = krige_soil_parameters(samples, x, y, -grid.z)
    return kriged.to_soil_list(significant_digits=KRIGED_DIGITS)


def _write(table: pd.DataFrame, path: Path) -> None:
    """Write ``table`` as CSV atomically (temporary file, then rename)."""
    tmp = path.with_suffix(".tmp")
    table.to_csv(tmp, index=False)
    tmp.replace(path)


def study_field(name: str, model: RichardsModel, days: float, out: Path,
                u_train_m_per_s: float = PAPER_INPUT_M_PER_S) -> dict[str, ReductionStudy]:
    """Sweep (three clustering variants), choice at order ≈ 30 and robustness of one field.

    Robustness inputs above the field's smallest Ks are skipped (see KRIGED_INPUT_M_PER_S).
    """
    base = ReductionSettings(
        train_cases=(ReductionCase(h0_m=-4.0, u_m_per_s=u_train_m_per_s, days=days),),
        test_case=ReductionCase(h0_m=-3.0, u_m_per_s=u_train_m_per_s, days=days))
    variants = {"plain": base, "connected": replace(base, connectivity=True, pod=False),
                "split_layers": replace(base, split_layers=True, pod=False)}
    summary: dict[str, ReductionStudy] = {}
    for variant, settings in variants.items():
        start = time.perf_counter()
        study = run_reduction_study(model, settings)
        sweep = study.sweep
        print(f"\n== {name}: {variant} (chosen threshold {study.threshold}, order {study.order},"
              f" {time.perf_counter() - start:.0f} s)")
        print(sweep.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
        _write(sweep, out / f"{name}_{variant}_sweep.csv")
        plot_sweep(sweep, out / f"{name}_{variant}_sweep.png")
        plot_clusters(model.grid, study.labels, out / f"{name}_{variant}_clusters.png")
        summary[variant] = study
    plain = summary["plain"]
    ks_min = min(soil.Ks for soil in model.soil.soils)
    cases = [base.test_case] + [ReductionCase(h0_m=-4.0, u_m_per_s=u, days=days)
                                for u in ROBUSTNESS_INPUTS_M_PER_S
                                if u < ks_min and u != u_train_m_per_s]
    table = robustness_table(model, plain.labels, cases, pod_snapshots=plain.train)
    print(f"\n== {name}: robustness of U built at IC -4.0 m, {u_train_m_per_s:g} m/s "
          f"(order {plain.order})")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    _write(table, out / f"{name}_robustness.csv")
    return summary


def main() -> None:
    """Run the study on the uniform loam and the kriged field."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "out" / "reduction")
    parser.add_argument("--days", type=float, default=5.0, help="snapshot/test horizon (days)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    args.out.mkdir(parents=True, exist_ok=True)
    grid = CylindricalGrid()
    start = time.perf_counter()
    study_field("uniform_loam", RichardsModel(grid, SOILS["loam"]), args.days, args.out)
    soils = kriged_field(grid)
    print(f"\nkriged field: {len(set(soils))} distinct soils over {grid.n} nodes")
    study_field("kriged", RichardsModel(grid, soils), args.days, args.out, KRIGED_INPUT_M_PER_S)
    print(f"\ntotal {time.perf_counter() - start:.0f} s; outputs in {args.out}")


if __name__ == "__main__":
    main()
