"""The seed paper's motivation figure: how long one irrigation keeps the root zone wet.

Default field (5 × 64 × 6 nodes), uniform loam, grass, ETo 4 mm/day, no rain. Initial head
−3.1 m everywhere (the lower zone limit: the field is just at the stress threshold). One pivot
event of 3 revolutions (24 h) at a revolution-averaged rate u_s = 0.6e-6 … 2.8e-6 m/s
(step 0.2e-6) on every sprinkler, then dry-down under constant ET. Reported: the days from the
event's start until the mean head of the root layer (layer 2, 0-based 1) is back at −3.1 m.
Under the arm the rate is 64·u_s (up to 1.8e-4 m/s): water ponds and whatever stands deeper
than ``MAX_PONDING_M`` runs off.

Run: ``python runs/motivation.py [RATE_M_PER_S ...]`` (default: the whole sweep); writes
``runs/out/motivation.png``.
"""

from __future__ import annotations

import pathlib
import sys

import matplotlib
import numpy as np

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, get_crop
from pyomo_irr.forcing import SECONDS_PER_DAY, Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.pivot import DEFAULT_REVOLUTION_S, IrrigationEvent
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate import simulate
from pyomo_irr.soil import SOILS

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LOWER_LIMIT_M = -3.1
MAX_PONDING_M = 0.02
"""Ponded depth beyond which water runs off (m), the config default."""
ROOT_LAYER = 1
HORIZON_DAYS = 90
RATES_M_PER_S = np.round(np.arange(0.6e-6, 2.81e-6, 0.2e-6), 12)
PAPER_DAYS = {0.6e-6: 23, 2.8e-6: 61}
OUT = pathlib.Path(__file__).parent / "out"


def days_until_dry(model: RichardsModel, forcing: Forcing, rate_m_per_s: float) -> float:
    """Days from the event's start until the root layer's mean head is at the lower limit."""
    event = IrrigationEvent(0.0, 3 * DEFAULT_REVOLUTION_S, (rate_m_per_s,) * model.grid.nr)
    trajectory = simulate(model, LOWER_LIMIT_M, [event], forcing, HORIZON_DAYS * SECONDS_PER_DAY,
                          max_ponding_m=MAX_PONDING_M)
    root = trajectory.layer_heads(model, ROOT_LAYER).mean(axis=1)
    after = (trajectory.times_s > event.end_s) & (root <= LOWER_LIMIT_M)
    balance = trajectory.water_balance()
    days = float(trajectory.times_s[after][0] / SECONDS_PER_DAY) if after.any() else np.inf
    print(f"  {rate_m_per_s:.1e} m/s: {days:5.1f} days; wall {trajectory.stats.wall_s:5.1f} s, "
          f"runoff {balance['runoff'] / balance['irrigation']:.1%} of the water, balance error "
          f"{balance['relative_error']:.1e}", flush=True)
    return days


def main() -> None:
    crop = get_crop("grass")
    model = RichardsModel(CylindricalGrid(), SOILS["loam"], crop=crop)
    tp, ev = crop.partition_et(4.0 * MM_PER_DAY_TO_M_PER_S, crop.lai_max)
    forcing = Forcing.constant(HORIZON_DAYS, tp_m_per_s=float(tp), ev_m_per_s=float(ev))
    rates = np.array([float(r) for r in sys.argv[1:]]) if sys.argv[1:] else RATES_M_PER_S
    days = [days_until_dry(model, forcing, rate) for rate in rates]
    print(f"\n{'rate (m/s)':>11s} {'days':>7s} {'paper':>6s}")
    for rate, d in zip(rates, days, strict=True):
        paper = PAPER_DAYS.get(float(rate))
        print(f"{rate:11.1e} {d:7.1f} {'' if paper is None else paper:>6}")
    OUT.mkdir(exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(rates * 1e6, days, "o-", label="this model")
    ax.plot(np.array(list(PAPER_DAYS)) * 1e6, list(PAPER_DAYS.values()), "s", label="paper")
    ax.set_xlabel("revolution-averaged rate (µm/s)")
    ax.set_ylabel(f"days until root layer at {LOWER_LIMIT_M} m")
    ax.legend()
    fig.tight_layout()
    fig.savefig(OUT / "motivation.png", dpi=120)
    print(f"saved {OUT / 'motivation.png'}")


if __name__ == "__main__":
    main()
