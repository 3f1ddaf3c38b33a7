"""Collocation error of a solved horizon: the Pyomo model's heads against a tight scipy run of
the same reduced model under the plan's decisions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyomo.environ as pyo
from pyomo.common.collections import ComponentSet
from pyomo.core.expr import identify_variables

from pyomo_irr.crop import MM_PER_DAY_TO_M_PER_S
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction import ReducedModel
from pyomo_irr.richards import RichardsModel
from pyomo_irr.scheduler import HorizonScheduler, SchedulerSettings, build_horizon_model

FORCING = Forcing.constant(40, tp_m_per_s=3.2 * MM_PER_DAY_TO_M_PER_S,
                           ev_m_per_s=0.6 * MM_PER_DAY_TO_M_PER_S)
#: Largest head difference allowed at any grid point (m); measured 4.2 mm with Radau ncp = 3
#: on (2, 8, 2) elements (16.8 mm with ncp = 2 on (4, 8, 4)), largest in the dry-down.
COLLOCATION_TOL_M = 0.005


def test_collocation_heads_match_a_tight_scipy_run(
        make_model: Callable[..., RichardsModel],
        make_ring_layer_reduced: Callable[[RichardsModel], ReducedModel]) -> None:
    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=4, nz=4)
    reduced = make_ring_layer_reduced(make_model(grid, "loam", "grass"))
    scheduler = HorizonScheduler(reduced, None, SchedulerSettings(
        output_layers=(1,), elements=(2, 8, 2), collocation_points=3))
    heads0 = np.full(reduced.r, -1.5)
    plan = scheduler.solve(heads0, FORCING, 0.0)
    assert plan.success, plan.status
    assert plan.dry_down_s > 2 * 86400.0  # a dry-down of several elements of a day or more
    _, simulated, _ = scheduler.simulate(heads0, plan.rates_m_per_s, plan.next_rates_m_per_s,
                                         plan.dry_down_s, plan.times_s, rtol=1e-10,
                                         atol=1e-12)
    error_m = np.abs(simulated - plan.states_m)
    assert error_m.max() <= COLLOCATION_TOL_M, error_m.max()


def test_the_nlp_holds_no_derivative_variables(
        make_model: Callable[..., RichardsModel],
        make_ring_layer_reduced: Callable[[RichardsModel], ReducedModel]) -> None:
    """The ODEs are written on the collocation polynomial's derivative: pyomo.dae's
    derivative variables are in no active constraint, and the NLP has, per segment, one head
    variable per state and point (no derivative variable per collocation point)."""
    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=4, nz=4)
    reduced = make_ring_layer_reduced(make_model(grid, "loam", "grass"))
    model = build_horizon_model(reduced, None, SchedulerSettings(output_layers=(1,)))
    used = ComponentSet(v for c in model.component_data_objects(pyo.Constraint, active=True)
                        for v in identify_variables(c.body))
    derivatives = [v for b in model.seg.values() for d in (b.deta, b.dY) for v in d.values()]
    assert derivatives and not any(v in used for v in derivatives)
    for b in model.seg.values():
        heads_in_nlp = sum(v in used for v in b.eta.values())
        assert heads_in_nlp == len(b.tau) * reduced.r
        assert len(b.ode) == (len(b.tau) - 1) * reduced.r  # Radau: every point but τ = 0
