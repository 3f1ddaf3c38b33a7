"""Simulator benchmark: a 100-day season on the default field, against scipy BDF and CVODE.

Default 1920-node field (5 rings × 64 sectors × 6 layers), uniform loam, grass, ETo 4 mm/day,
no rain, initial head −2 m; irrigation every 10 days, 3 revolutions at 4e-7 m/s per sprinkler.
Prints wall times, work counters, the water-balance error and ratios against baselines run in
the same process: ``method="scipy_bdf"`` (scipy BDF) and ``method="cvode"`` (SUNDIALS CVODE
through scikit-sundae, sparse direct solver), both with the sparsity-grouped finite-difference
Jacobian and restarted at every input change; scipy BDF takes more than 20 min for one
irrigation day + 9 dry days here, so both are timed on the first hour of an irrigation event
and on 9 dry days and scaled to the season (10 × (24 × hour + 9 dry days)); the global step
(``multirate=False``) and the multirate scheme with hourly synchronisation on one irrigation
day. Then the cost per simulated day against n on a one-hour irrigation window. No timing
assertions.
"""

from __future__ import annotations

import time

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S, get_crop
from pyomo_irr.forcing import SECONDS_PER_DAY, Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.pivot import DEFAULT_REVOLUTION_S, IrrigationEvent
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate import Trajectory, simulate
from pyomo_irr.soil import SOILS

ETO_M_PER_S = 4.0 * MM_PER_DAY_TO_M_PER_S
RATE_M_PER_S = 4e-7
REVOLUTIONS = 3
H0_M = -2.0
SCALING_GRIDS = ((5, 64, 6, SECONDS_PER_DAY), (10, 128, 12, SECONDS_PER_DAY),
                 (20, 256, 24, 3600.0))
"""(nr, nθ, nz, simulated span): a whole irrigation day where it takes minutes at most, the
first hour of the event (× 24, which overstates a day) on the largest grid."""


def field(nr: int = 5, ntheta: int = 64, nz: int = 6) -> tuple[RichardsModel, Forcing]:
    """Model and 100-day forcing of the benchmark field."""
    crop = get_crop("grass")
    model = RichardsModel(CylindricalGrid(nr=nr, ntheta=ntheta, nz=nz), SOILS["loam"], crop=crop)
    tp, ev = crop.partition_et(ETO_M_PER_S, crop.lai_max)
    return model, Forcing.constant(100, tp_m_per_s=float(tp), ev_m_per_s=float(ev))


def events(n_events: int, nr: int = 5) -> list[IrrigationEvent]:
    """Irrigation every 10 days from day 0."""
    return [IrrigationEvent(10 * k * SECONDS_PER_DAY, REVOLUTIONS * DEFAULT_REVOLUTION_S,
                            (RATE_M_PER_S,) * nr) for k in range(n_events)]


def run(label: str, model: RichardsModel, forcing: Forcing, evs: list[IrrigationEvent],
        t_end_s: float, **options: object) -> Trajectory:
    """Simulate and print one line of figures (CPU time too: the machine's wall times carry
    hypervisor steal)."""
    cpu0 = time.process_time()
    trajectory = simulate(model, H0_M, evs, forcing, t_end_s, **options)
    s = trajectory.stats
    print(f"{label:<38s} wall {s.wall_s:8.2f} s  CPU {time.process_time() - cpu0:8.2f} s  "
          f"steps {s.steps:7d}  rejected "
          f"{s.rejected_steps:6d}  Newton {s.newton_iterations:6d}  Jacobians "
          f"{s.jacobian_evaluations:6d}  water balance "
          f"{trajectory.water_balance()['relative_error']:.1e}", flush=True)
    return trajectory


def main() -> None:
    model, forcing = field()
    print(f"field: {model.n} nodes; steps count sector steps in the multirate scheme")
    season = run("multirate, 100 days (10 events)", model, forcing, events(10),
                 100 * SECONDS_PER_DAY)
    hour = run("multirate, first hour of an event", model, forcing, events(1), 3600.0)
    bdf_hour = run("scipy BDF, first hour of an event", model, forcing, events(1), 3600.0,
                   method="scipy_bdf")
    dry = run("multirate, 9 dry days", model, forcing, [], 9 * SECONDS_PER_DAY)
    bdf_dry = run("scipy BDF, 9 dry days", model, forcing, [], 9 * SECONDS_PER_DAY,
                  method="scipy_bdf")
    cvode_hour = run("CVODE, first hour of an event", model, forcing, events(1), 3600.0,
                     method="cvode")
    cvode_dry = run("CVODE, 9 dry days", model, forcing, [], 9 * SECONDS_PER_DAY,
                    method="cvode")
    for name, lib_hour, lib_dry in (("scipy BDF", bdf_hour, bdf_dry),
                                    ("CVODE", cvode_hour, cvode_dry)):
        lib_season_s = 10 * (24 * lib_hour.stats.wall_s + lib_dry.stats.wall_s)
        print(f"{name} 100 days (scaled, 10 × (24 × hour + 9 dry days)): {lib_season_s:.0f} s; "
              f"{name} / multirate: season {lib_season_s / season.stats.wall_s:.1f}×, "
              f"irrigation hour {lib_hour.stats.wall_s / hour.stats.wall_s:.1f}×, dry days "
              f"{lib_dry.stats.wall_s / dry.stats.wall_s:.1f}×")
    day = run("multirate, 1 irrigation day", model, forcing, events(1), SECONDS_PER_DAY)
    hourly_day = run("multirate, sync 1 h, 1 irrigation day", model, forcing, events(1),
                     SECONDS_PER_DAY, multirate_sync_s=3600.0)
    global_day = run("global step, 1 irrigation day", model, forcing, events(1),
                     SECONDS_PER_DAY, multirate=False)
    print(f"irrigation day: global / multirate = {global_day.stats.wall_s / day.stats.wall_s:.1f}×"
          f", sync 1 h / default = {hourly_day.stats.wall_s / day.stats.wall_s:.1f}×")
    print("scaling (cost per simulated irrigation day):")
    for nr, ntheta, nz, span_s in SCALING_GRIDS:
        m, f = field(nr, ntheta, nz)
        t = run(f"  n = {m.n:6d} ({nr}×{ntheta}×{nz}), {span_s / 3600:.0f} h", m, f,
                events(1, nr), span_s)
        per_day = t.stats.wall_s * SECONDS_PER_DAY / span_s
        print(f"  n = {m.n:6d}: {per_day:8.1f} s per irrigation day, "
              f"{per_day / m.n * 1e3:.3f} ms per node-day", flush=True)


if __name__ == "__main__":
    main()
