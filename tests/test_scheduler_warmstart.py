"""Re-solves that start from the previous solution shifted in time (no simulation)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction import ReducedModel
from pyomo_irr.richards import RichardsModel
from pyomo_irr.scheduler import HorizonScheduler, SchedulerSettings
from pyomo_irr.scheduler.warmstart import TRAJECTORY_KEYS

DAY_S = 86400.0
FORCING = Forcing.constant(40, tp_m_per_s=3.2 * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=0.6 * MM_PER_DAY_TO_M_PER_S)


@pytest.fixture(scope="module")
def scheduler(make_model: Callable[..., RichardsModel],
              make_ring_layer_reduced: Callable[[RichardsModel], ReducedModel]
              ) -> HorizonScheduler:
    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=4, nz=4)
    reduced = make_ring_layer_reduced(make_model(grid, "loam", "grass"))
    return HorizonScheduler(reduced, None, SchedulerSettings(output_layers=(1,),
                                                             elements=(3, 6, 3)))


def test_shifted_start_agrees_with_a_cold_start_and_resumes(scheduler: HorizonScheduler
                                                            ) -> None:
    r = scheduler.reduced_model.r
    first = scheduler.solve(np.full(r, -1.5), FORCING, 0.0, start_s=0.0)
    assert first.success, first.status
    state = scheduler.warm_start_state()
    assert set(TRAJECTORY_KEYS) <= set(state)
    # the next decision: after segment 1 and the planned dry-down, from the predicted heads
    elapsed_s = first.irrigation_s + first.dry_down_s
    heads = first.states_m[np.argmin(np.abs(first.times_s - elapsed_s))]
    t0_s = elapsed_s % DAY_S
    warm = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    assert warm.success, warm.status
    assert warm.solver_timing["attempts"][0]["shifted"]
    scheduler.last_plan = None  # a cold start: simulation under the default guess
    cold = scheduler.solve(heads, FORCING, t0_s)
    assert cold.success and not cold.solver_timing["attempts"][0]["shifted"]
    assert abs(warm.dry_down_s - cold.dry_down_s) < 0.1 * DAY_S
    # a resumed season restores the state as arrays and starts from the same point
    scheduler.restore_warm_start(state)
    resumed = scheduler.solve(heads, FORCING, t0_s, start_s=elapsed_s)
    assert resumed.solver_timing["attempts"][0]["shifted"]
    assert resumed.iterations == warm.iterations
    assert resumed.dry_down_s == pytest.approx(warm.dry_down_s, rel=1e-9)
