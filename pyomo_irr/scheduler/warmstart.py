"""Warm start of a re-solve: the previous solution, segment by segment, from the measured state.

The closed loop decides again where the previous plan's dry-down ends, so the new horizon
poses the previous problem once more (irrigate, dry down, irrigate) from the state the plant
reached: the start is the previous solution itself, every variable at the same place of the
same segment, ``T`` and the rates of both segments kept, every constraint multiplier
(``dual``) and bound multiplier (``ipopt_zL_in``/``ipopt_zU_in``, from the previous
``ipopt_zL_out``/``ipopt_zU_out``) copied, and each cluster's stored water moved by the
difference between the measured initial state and the previous one, fading linearly over the
first cycle (:math:`D + T`; :func:`_write_moved`). The element-average weather is computed
from the new forecast. With weather members every member starts from its own previous
solution (its ``T``, segment-3 rates and trajectory), moved with the same fade, as they share
segment 1.

Why not the previous solution shifted in time (the plan read as a periodic schedule and
interpolated at the same phase, the start used before): the previous plan's segment 3 is a
terminal segment, which irrigates little or nothing, so the shifted heads jumped at the join
of the new segments 1 and 2 from the dried-out end of the old segment 3 to the wet start of
the old segment 2 (3 m on scenario 1's second horizon), the collocation equations were
violated by up to 120 (m per unit τ), and most warm starts ran out of their iteration budget.
On the first ten horizons of scenario 1 the shifted start took 679 IPOPT iterations over 13
attempts (3 warm attempts failed); this start takes 148 over 10, every horizon on its first
attempt (3–23 iterations after the cold first one).

Everything the start depends on is in :func:`warm_state` as plain arrays, so a season resumed
from a checkpoint starts each solve from the same point.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyomo.environ as pyo
from numpy.typing import NDArray

from pyomo_irr.scheduler.formulation import HorizonProblem, segment_block
from pyomo_irr.scheduler.initialisation import write_start
from pyomo_irr.scheduler.plan import HorizonPlan
from pyomo_irr.units import SECONDS_PER_DAY

__all__ = ["MULTIPLIER_KEYS", "TRAJECTORY_KEYS", "SolutionLayout", "can_shift",
           "warm_state", "write_warm_start"]

FloatArray = NDArray[np.float64]

TRAJECTORY_KEYS = ("start_s", "times_s", "states_m", "next_rates_m_per_s")
"""Warm-state entries, beside ``rates_m_per_s`` and ``dry_down_s``, that a warm start
needs; a state without them (an older checkpoint) starts from a simulation instead."""
MULTIPLIER_KEYS = ("primal", "dual", "z_lower", "z_upper")
"""Warm-state entries of the whole solution in :class:`SolutionLayout` order: every
variable's value and bound multipliers, every active constraint's multiplier (Pyomo's ipopt
sign convention). Without them (or of another layout) only the primal start is written."""
MULTIPLIER_SUFFIXES = ("ipopt_zL_in", "ipopt_zU_in")
"""Export suffixes the persistent solver reads bound multipliers from."""


@dataclass(frozen=True)
class SolutionLayout:
    """Every variable and active constraint of a horizon model, in a fixed order: the order
    of the :data:`MULTIPLIER_KEYS` arrays.

    Attributes
    ----------
    variables, constraints : list
        Pyomo ``VarData`` and active ``ConstraintData`` in model order.
    """

    variables: list[Any]
    constraints: list[Any]

    @classmethod
    def of(cls, model: pyo.ConcreteModel) -> SolutionLayout:
        """The layout of a model of :func:`~pyomo_irr.scheduler.formulation.
        build_horizon_model`."""
        return cls(list(model.component_data_objects(pyo.Var, descend_into=True)),
                   list(model.component_data_objects(pyo.Constraint, active=True,
                                                     descend_into=True)))

    def read(self, model: pyo.ConcreteModel) -> dict[str, FloatArray]:
        """The model's current solution as :data:`MULTIPLIER_KEYS` arrays (0 where a suffix
        has no value)."""
        def suffix_values(name: str, components: list[Any]) -> FloatArray:
            suffix = model.component(name)
            return np.array([float(suffix.get(c, 0.0) or 0.0) if suffix is not None else 0.0
                             for c in components])

        return {"primal": np.array([np.nan if v.value is None else float(v.value)
                                    for v in self.variables]),
                "dual": suffix_values("dual", self.constraints),
                "z_lower": suffix_values("ipopt_zL_out", self.variables),
                "z_upper": suffix_values("ipopt_zU_out", self.variables)}

    def fits(self, state: Mapping[str, FloatArray]) -> bool:
        """Whether ``state`` holds :data:`MULTIPLIER_KEYS` arrays of this layout's sizes."""
        sizes = {"primal": len(self.variables), "dual": len(self.constraints),
                 "z_lower": len(self.variables), "z_upper": len(self.variables)}
        return all(key in state and np.shape(state[key]) == (size,)
                   for key, size in sizes.items())

    def write(self, model: pyo.ConcreteModel, state: Mapping[str, FloatArray]) -> None:
        """Write the state's solution into the model's free variables and its ``dual``,
        ``ipopt_zL_in``, ``ipopt_zU_in`` suffixes."""
        for var, value in zip(self.variables, np.asarray(state["primal"]).tolist(),
                              strict=True):
            if not var.fixed and np.isfinite(value):
                var.set_value(value, skip_validation=True)
        for name in MULTIPLIER_SUFFIXES:
            if model.component(name) is None:
                model.add_component(name, pyo.Suffix(direction=pyo.Suffix.EXPORT))
        model.dual.update(zip(self.constraints, np.asarray(state["dual"]).tolist(),
                              strict=True))
        model.ipopt_zL_in.update(zip(self.variables, np.asarray(state["z_lower"]).tolist(),
                                     strict=True))
        model.ipopt_zU_in.update(zip(self.variables, np.asarray(state["z_upper"]).tolist(),
                                     strict=True))


def warm_state(problem: HorizonProblem, layout: SolutionLayout, plan: HorizonPlan,
               start_s: float | None) -> dict[str, FloatArray]:
    """What the next solve's warm start needs from ``plan``, as arrays.

    ``rates_m_per_s``, ``dry_down_s`` and, when the plan's start on the season's clock
    ``start_s`` (s) is known, :data:`TRAJECTORY_KEYS` and :data:`MULTIPLIER_KEYS` (read from
    the model, which holds the plan's solution: every weather member's).
    """
    state = {"rates_m_per_s": np.array(plan.rates_m_per_s, dtype=float),
             "dry_down_s": np.array(plan.dry_down_s, dtype=float)}
    if start_s is not None:
        state.update(start_s=np.array(start_s, dtype=float),
                     times_s=np.array(plan.times_s, dtype=float),
                     states_m=np.array(plan.states_m, dtype=float),
                     next_rates_m_per_s=np.array(plan.next_rates_m_per_s, dtype=float))
        state.update(layout.read(problem.model))
    return state


def can_shift(state: Mapping[str, FloatArray], start_s: float) -> bool:
    """Whether :func:`write_warm_start` can start from ``state`` at ``start_s``: it holds
    :data:`TRAJECTORY_KEYS` and ``start_s`` is not before the previous start."""
    return (all(key in state for key in TRAJECTORY_KEYS)
            and start_s >= float(state["start_s"]))


def write_warm_start(problem: HorizonProblem, layout: SolutionLayout,
                  state: Mapping[str, FloatArray], start_s: float, heads0: FloatArray) -> str:
    """Write the previous solution, its heads moved to start from ``heads0``, into the model
    (module notes), for every weather member.

    Returns ``"multipliers"`` when the whole solution and its multipliers were written,
    ``"primal"`` when only the plan's trajectory and decisions were (a state without
    :data:`MULTIPLIER_KEYS` of this layout, e.g. an older checkpoint), and ``""`` (writing
    nothing) when ``state`` lacks :data:`TRAJECTORY_KEYS` or ``start_s`` is before the
    previous start.
    """
    if not can_shift(state, start_s):
        return ""
    rates = np.asarray(state["rates_m_per_s"], dtype=float)
    planned_s = problem.clip_dry_down_s(float(state["dry_down_s"]))
    # One fade for every member (they share segment 1): over the plan's first cycle D + T.
    fade_s = problem.settings.irrigation_s + planned_s
    if not layout.fits(state):
        times = problem.grid_times(planned_s)[0]
        heads = np.column_stack([np.interp(times, np.asarray(state["times_s"], dtype=float), c)
                                 for c in np.asarray(state["states_m"], dtype=float).T])
        _write_moved(problem, heads, heads0, rates, np.asarray(state["next_rates_m_per_s"]),
                     planned_s, fade_s, 0)
        return "primal"
    layout.write(problem.model, state)
    u_max = problem.settings.u_max_m_per_s
    for member, block in enumerate(problem.members):
        dry_down_s = problem.clip_dry_down_s(float(block.T_days.value) * SECONDS_PER_DAY)
        keys = problem.grid_times(dry_down_s)[2]
        heads = np.array([[segment_block(problem.model, block, k).eta[tau, j].value
                           for j in problem.model.J] for k, tau in keys], dtype=float)
        next_rates = np.array([block.v3[i].value for i in problem.model.S]) * u_max
        _write_moved(problem, heads, heads0, rates, next_rates, dry_down_s, fade_s, member)
    return "multipliers"


def _write_moved(problem: HorizonProblem, heads: FloatArray, heads0: FloatArray,
                 rates: FloatArray, next_rates: FloatArray, dry_down_s: float, fade_s: float,
                 member: int) -> None:
    """Write a member's start: ``heads`` on the grid of ``dry_down_s`` moved to start from
    ``heads0``, each cluster's stored water by its difference at the start, fading linearly
    to nothing over ``fade_s``.

    The move is in stored water, not head: a dry cluster can be tens of metres of head from
    the previous start for a few litres (scenario 1's bottom layer, −13 → −53 m in 3.7 days),
    and a linear fade of that head bends the trajectory against the dynamics (collocation
    residual 50, and IPOPT's restoration for 60 iterations); the same water on the previous
    trajectory keeps its shape.
    """
    times = problem.grid_times(dry_down_s)[0]
    fade = np.clip(1.0 - times / fade_s, 0.0, 1.0)
    reduced = problem.reduced_model
    stored = reduced.storage_of_heads(heads.T)
    change = reduced.storage_of_heads(heads0) - stored[:, 0]
    target = stored + np.outer(change, fade)
    # The moved head lies between the previous one and the previous one moved by the start's
    # difference in head.
    shifted = heads.T + (heads0 - heads[0])[:, None]
    moved = reduced.heads_of_storage(target, np.minimum(heads.T, shifted),
                                     np.maximum(heads.T, shifted)).T
    write_start(problem, moved, rates, next_rates, dry_down_s, member=member)
