"""The seed paper's motivation figure: how long one irrigation keeps the root zone wet.

Default field (5 × 64 × 6 nodes), uniform loam, grass at full cover (``lai_max``), constant
ETo (default 4 mm/day), no rain, free drainage at 0.30 m. Initial head −3.1 m everywhere (the
lower zone limit: the field is just at the stress threshold). One pivot event of 3 revolutions
(24 h) at a revolution-averaged rate u_s = 0.6e-6 … 2.8e-6 m/s (step 0.2e-6) on every
sprinkler, then dry-down under constant ET. Reported: the days from the event's start until
the mean head of the root layer (layer 2, 0-based 1) is back at −3.1 m. Under the arm the
rate is 64·u_s (up to 1.8e-4 m/s): water ponds and whatever stands deeper than
``MAX_PONDING_M`` runs off.

Run: ``python runs/motivation.py [--rates 0.6e-6,1.0e-6] [--eto-mm-per-day 4]`` (default: the
whole sweep); writes ``runs/out/motivation.csv`` and ``runs/out/motivation.png`` (atomic
writes).
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import pandas as pd

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, get_crop
from pyomo_irr.forcing import SECONDS_PER_DAY, Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.io import atomic_write_csv
from pyomo_irr.pivot import DEFAULT_REVOLUTION_S, IrrigationEvent
from pyomo_irr.plots import plt, save_figure
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate import simulate
from pyomo_irr.soil import SOILS
from pyomo_irr.units import MM_PER_M

LOWER_LIMIT_M = -3.1
MAX_PONDING_M = 0.02
"""Ponded depth beyond which water runs off (m), the config default."""
ROOT_LAYER = 1
HORIZON_DAYS = 90
RATES_M_PER_S = np.round(np.arange(0.6e-6, 2.81e-6, 0.2e-6), 12)
PAPER_DAYS = {0.6e-6: 23, 2.8e-6: 61}
OUT = pathlib.Path(__file__).parent / "out"


def one_event(model: RichardsModel, forcing: Forcing, rate_m_per_s: float) -> dict[str, float]:
    """Days from the event's start until the root layer's mean head is at the lower limit,
    with the event's water account (mm over the field)."""
    event = IrrigationEvent(0.0, 3 * DEFAULT_REVOLUTION_S, (rate_m_per_s,) * model.grid.nr)
    trajectory = simulate(model, LOWER_LIMIT_M, [event], forcing, HORIZON_DAYS * SECONDS_PER_DAY,
                          max_ponding_m=MAX_PONDING_M)
    root = trajectory.layer_heads(model, ROOT_LAYER).mean(axis=1)
    after = (trajectory.times_s > event.end_s) & (root <= LOWER_LIMIT_M)
    balance = trajectory.water_balance()
    area_m2 = float(model.grid.surface_area.sum())
    row = {"rate_m_per_s": rate_m_per_s,
           "days": float(trajectory.times_s[after][0] / SECONDS_PER_DAY) if after.any()
           else np.inf,
           "paper_days": PAPER_DAYS.get(float(rate_m_per_s), np.nan),
           **{f"{name}_mm": balance[name] / area_m2 * MM_PER_M
              for name in ("irrigation", "runoff", "drainage", "evaporation", "uptake")},
           "balance_error": balance["relative_error"], "wall_s": trajectory.stats.wall_s}
    print(f"  {rate_m_per_s:.1e} m/s: {row['days']:5.1f} days; runoff "
          f"{row['runoff_mm'] / row['irrigation_mm']:.1%}, drainage {row['drainage_mm']:.0f} of "
          f"{row['irrigation_mm']:.0f} mm; wall {row['wall_s']:5.1f} s", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", help="comma-separated rates in m/s (default: the sweep)")
    parser.add_argument("--eto-mm-per-day", type=float, default=4.0)
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()
    rates = (np.array([float(r) for r in args.rates.split(",")]) if args.rates
             else RATES_M_PER_S)
    args.out.mkdir(parents=True, exist_ok=True)  # runs/out is not in the repository
    crop = get_crop("grass")
    model = RichardsModel(CylindricalGrid(), SOILS["loam"], crop=crop)
    tp, ev = crop.partition_et(args.eto_mm_per_day * MM_PER_DAY_TO_M_PER_S, crop.lai_max)
    forcing = Forcing.constant(HORIZON_DAYS, tp_m_per_s=float(tp), ev_m_per_s=float(ev))
    print(f"ETo {args.eto_mm_per_day} mm/day (Tp {float(tp) / MM_PER_DAY_TO_M_PER_S:.2f}, "
          f"EV {float(ev) / MM_PER_DAY_TO_M_PER_S:.2f} mm/day)")
    table = pd.DataFrame([one_event(model, forcing, float(rate)) for rate in rates])
    print(table.to_string(index=False, float_format="%.3g"))
    stem = f"motivation_eto{args.eto_mm_per_day:g}"
    atomic_write_csv(args.out / f"{stem}.csv", table, index=False, float_format="%.6g")
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(table["rate_m_per_s"] * 1e6, table["days"], "o-", label="this model")
    ax.plot(np.array(list(PAPER_DAYS)) * 1e6, list(PAPER_DAYS.values()), "s", label="paper")
    ax.set_xlabel("revolution-averaged rate (µm/s)")
    ax.set_ylabel(f"days until root layer at {LOWER_LIMIT_M} m")
    ax.legend()
    print(f"saved {save_figure(fig, args.out / f'{stem}.png')}")


if __name__ == "__main__":
    main()
