"""Warm start of a re-solve: the previous solution shifted by the time elapsed since its start.

The previous plan is read as a periodic schedule: it irrigates for ``D`` from its start (rates
:math:`u^{(1)}`) and again every :math:`P = D + T` after (rates :math:`u^{(3)}`); its
predicted heads :math:`x(s)` are known on :math:`[0, P + D]`. A new horizon that starts
:math:`\\Delta` later sees, at its time :math:`t`, the previous time :math:`s = t + \\Delta`,
mapped beyond the previous horizon to the same phase of the cycle,

.. math::

    \\phi(s) = \\begin{cases} s & s \\le P + D \\\\
        P + c & c = (s - P) \\bmod P \\le D \\ \\text{(irrigation: segment 3)} \\\\
        c & \\text{otherwise (dry-down: segment 2)} \\end{cases}

Decisions: segment 1 takes the rates of the previous cycle's phase at its midpoint (0 in a
dry-down), ``T`` runs to the next irrigation of the periodic schedule, segment 3 takes
:math:`u^{(3)}`. Heads are interpolated linearly on the previous grid at :math:`\\phi(t +
\\Delta)`, plus the difference between the measured initial heads and the prediction, fading
linearly over the first cycle.

Every other variable and every constraint multiplier (``dual``) and bound multiplier
(``ipopt_zL_in``/``ipopt_zU_in``, from the previous ``ipopt_zL_out``/``ipopt_zU_out``) is
shifted by the same map, generically (:class:`TimeLayout`): a component of a segment block
indexed by its ``tau``, or a constraint over such variables, has a time; entries of one
*family* (component name and position among the entries of the same time) at the same
*collocation rank* (position of the point in its finite element) are interpolated linearly
in time, so an entry takes the values of entries at the same kind of point (the same
quadrature weight). A constraint outside the segments takes the latest time of its variables
(``initial``: 0, ``continuity``: the join); entries without a time (the decisions ``v1``,
``v3``, ``T_days``) keep their values. Everything the start depends on is in
:func:`warm_state` as plain arrays, so a season resumed from a checkpoint starts each solve
from the same point.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyomo.environ as pyo
from numpy.typing import NDArray
from pyomo.core.expr.visitor import identify_variables

from pyomo_irr.scheduler.formulation import SEGMENTS, HorizonProblem, element_of_points
from pyomo_irr.scheduler.initialisation import write_start
from pyomo_irr.scheduler.plan import HorizonPlan

__all__ = ["MULTIPLIER_KEYS", "TRAJECTORY_KEYS", "TimeLayout", "can_shift", "shifted_start",
           "warm_state"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

TRAJECTORY_KEYS = ("start_s", "times_s", "states_m", "next_rates_m_per_s")
"""Warm-state entries, beside ``rates_m_per_s`` and ``dry_down_s``, that a shifted start
needs; a state without them (an older checkpoint) starts from a simulation instead."""
MULTIPLIER_KEYS = ("primal", "dual", "z_lower", "z_upper")
"""Warm-state entries of the whole solution in :class:`TimeLayout` order: every variable's
value and bound multipliers, every active constraint's multiplier (Pyomo's ipopt sign
convention). Without them (or of another layout) only the primal start is shifted."""
MULTIPLIER_SUFFIXES = ("ipopt_zL_in", "ipopt_zU_in")
"""Export suffixes the persistent solver reads bound multipliers from."""


@dataclass(frozen=True)
class _Places:
    """Where in time the entries of one kind (variables or constraints) lie."""

    segment: IntArray
    """Segment of each entry, 0 for an entry without a time."""
    tau: FloatArray
    """Its ``tau`` in the segment (0 without a time)."""
    group: IntArray
    """Family and collocation rank, numbered: entries interpolated among each other."""

    def times_s(self, problem: HorizonProblem, dry_down_s: float) -> FloatArray:
        """Horizon times (s) of the entries (0 without a time)."""
        times = np.zeros(self.tau.size)
        for k in SEGMENTS:
            inside = self.segment == k
            times[inside] = problem.segment_times_s(k, self.tau[inside], dry_down_s)
        return times

    def shift(self, values: FloatArray, times_s: FloatArray, mapped_s: FloatArray) -> FloatArray:
        """``values`` at ``times_s`` interpolated at ``mapped_s`` within each group; entries
        without a time keep theirs."""
        out = np.array(values, dtype=float)
        timed = self.segment > 0
        for g in np.unique(self.group[timed]):
            members = np.flatnonzero(timed & (self.group == g))
            order = members[np.argsort(times_s[members], kind="stable")]
            out[members] = np.interp(mapped_s[members], times_s[order], values[order])
        return out


@dataclass(frozen=True)
class TimeLayout:
    """Every variable and active constraint of a horizon model, in a fixed order, with its
    place in time (module notes).

    Attributes
    ----------
    variables, constraints : list
        Pyomo ``VarData`` and active ``ConstraintData`` in model order.
    """

    variables: list[Any]
    constraints: list[Any]
    variable_places: _Places
    constraint_places: _Places

    @classmethod
    def of(cls, model: pyo.ConcreteModel) -> TimeLayout:
        """The layout of a model of :func:`~pyomo_irr.scheduler.formulation.
        build_horizon_model`."""
        variables = list(model.component_data_objects(pyo.Var, descend_into=True))
        constraints = list(model.component_data_objects(pyo.Constraint, active=True,
                                                        descend_into=True))
        ranks = {k: _collocation_ranks(model.seg[k].tau) for k in SEGMENTS}
        var_keys = [_indexed_place(model, v, ranks) for v in variables]
        place_of = {id(v): key for v, key in zip(variables, var_keys, strict=True)}
        con_keys = []
        for con in constraints:
            key = _indexed_place(model, con, ranks)
            if key is None:
                timed = [place for v in identify_variables(con.body)
                         if (place := place_of.get(id(v))) is not None]
                key = max(timed) if timed else None
            con_keys.append(key)
        return cls(variables, constraints, _places(variables, var_keys),
                   _places(constraints, con_keys))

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

    def write_shifted(self, problem: HorizonProblem, state: Mapping[str, FloatArray],
                      previous_dry_down_s: float, dry_down_s: float, elapsed_s: float,
                      period_s: float) -> None:
        """Write the state's solution, shifted by ``elapsed_s`` through :math:`\\phi`, into the
        model's variables and its ``dual``, ``ipopt_zL_in``, ``ipopt_zU_in`` suffixes."""
        model, d = problem.model, problem.settings.irrigation_s
        values: dict[str, FloatArray] = {}
        for places, keys in ((self.variable_places, ("primal", "z_lower", "z_upper")),
                             (self.constraint_places, ("dual",))):
            before = places.times_s(problem, previous_dry_down_s)
            mapped = _phase(places.times_s(problem, dry_down_s) + elapsed_s, d, period_s)
            for key in keys:
                values[key] = places.shift(np.asarray(state[key], dtype=float), before, mapped)
        for var, value in zip(self.variables, values["primal"].tolist(), strict=True):
            if not var.fixed and np.isfinite(value):
                var.set_value(value, skip_validation=True)
        for name in MULTIPLIER_SUFFIXES:
            if model.component(name) is None:
                model.add_component(name, pyo.Suffix(direction=pyo.Suffix.EXPORT))
        model.dual.update(zip(self.constraints, values["dual"].tolist(), strict=True))
        model.ipopt_zL_in.update(zip(self.variables, values["z_lower"].tolist(), strict=True))
        model.ipopt_zU_in.update(zip(self.variables, values["z_upper"].tolist(), strict=True))


def _collocation_ranks(tau: Any) -> dict[float, int]:
    """Position of each point of a discretised ``tau`` in its finite element (τ = 0: 0; the
    points of element ``e`` in ``(τ_e, τ_{e+1}]``: 1, 2, …)."""
    points = list(tau)
    elements = element_of_points(tau, points)
    ranks: dict[float, int] = {}
    for t, e in zip(points, elements, strict=True):
        ranks[t] = 0 if t == points[0] else sum(1 for p, f in zip(points, elements, strict=True)
                                                 if f == e and points[0] < p <= t)
    return ranks


def _indexed_place(model: pyo.ConcreteModel, data: Any,
                   ranks: dict[int, dict[float, int]]) -> tuple[int, float, int] | None:
    """``(segment, tau, rank)`` of a component entry indexed by its segment's ``tau``, else
    None."""
    component = data.parent_component()
    block = component.parent_block()
    if block.parent_component() is not model.seg or not component.is_indexed():
        return None
    k = int(block.index())
    index = data.index()
    index = index if isinstance(index, tuple) else (index,)
    position = 0
    for subset in component.index_set().subsets():
        if subset is block.tau:
            tau = float(index[position])
            return k, tau, ranks[k][tau]
        position += subset.dimen
    return None


def _places(entries: list[Any], keys: list[tuple[int, float, int] | None]) -> _Places:
    """Segments, taus and groups: entries of one family are those of one component name at
    the same position among that component's entries at the same (segment, tau)."""
    slot_counter: dict[tuple[str, int, float], int] = defaultdict(int)
    groups: dict[tuple[str, int, int], int] = {}
    segment, tau, group = [], [], []
    for entry, key in zip(entries, keys, strict=True):
        if key is None:
            segment.append(0)
            tau.append(0.0)
            group.append(-1)
            continue
        k, t, rank = key
        name = entry.parent_component().local_name
        slot = slot_counter[(name, k, t)]
        slot_counter[(name, k, t)] += 1
        segment.append(k)
        tau.append(t)
        group.append(groups.setdefault((name, slot, rank), len(groups)))
    return _Places(np.asarray(segment, dtype=np.int64), np.asarray(tau, dtype=float),
                   np.asarray(group, dtype=np.int64))


def warm_state(problem: HorizonProblem, layout: TimeLayout | None, plan: HorizonPlan,
               start_s: float | None) -> dict[str, FloatArray]:
    """What the next solve's warm start needs from ``plan``, as arrays.

    ``rates_m_per_s``, ``dry_down_s`` and, when the plan's start on the season's clock
    ``start_s`` (s) and a ``layout`` are known (no layout: an ensemble, whose re-solves start
    from a simulation), :data:`TRAJECTORY_KEYS` and :data:`MULTIPLIER_KEYS` (read from the
    model, which holds the plan's solution).
    """
    state = {"rates_m_per_s": np.array(plan.rates_m_per_s, dtype=float),
             "dry_down_s": np.array(plan.dry_down_s, dtype=float)}
    if start_s is not None and layout is not None:
        state.update(start_s=np.array(start_s, dtype=float),
                     times_s=np.array(plan.times_s, dtype=float),
                     states_m=np.array(plan.states_m, dtype=float),
                     next_rates_m_per_s=np.array(plan.next_rates_m_per_s, dtype=float))
        state.update(layout.read(problem.model))
    return state


def _phase(s: FloatArray, irrigation_s: float, period_s: float) -> FloatArray:
    """:math:`\\phi(s)` of the module notes."""
    cycle = np.mod(s - period_s, period_s)
    beyond = np.where(cycle <= irrigation_s, period_s + cycle, cycle)
    return np.where(s <= period_s + irrigation_s, s, beyond)


def can_shift(state: Mapping[str, FloatArray], start_s: float) -> bool:
    """Whether :func:`shifted_start` can start from ``state`` at ``start_s``: it holds
    :data:`TRAJECTORY_KEYS` and ``start_s`` is not before the previous start."""
    return (all(key in state for key in TRAJECTORY_KEYS)
            and start_s >= float(state["start_s"]))


def shifted_start(problem: HorizonProblem, layout: TimeLayout,
                  state: Mapping[str, FloatArray], start_s: float, heads0: FloatArray) -> str:
    """Write the previous solution shifted to ``start_s`` into the model (module notes).

    Returns ``"multipliers"`` when the multipliers were shifted too, ``"primal"`` when only
    the primal start was (a state without :data:`MULTIPLIER_KEYS` of this layout), and
    ``""`` (writing nothing) when ``state`` lacks :data:`TRAJECTORY_KEYS` or ``start_s`` is
    before the previous start.
    """
    if not can_shift(state, start_s):
        return ""
    elapsed_s = start_s - float(state["start_s"])
    s = problem.settings
    d = s.irrigation_s
    previous_dry_down_s = float(state["dry_down_s"])
    period = d + previous_dry_down_s
    rates = np.asarray(state["rates_m_per_s"], dtype=float)
    next_rates = np.asarray(state["next_rates_m_per_s"], dtype=float)
    middle = float(_phase(np.array(elapsed_s + 0.5 * d), d, period))
    first = rates if middle <= d else next_rates if middle >= period else \
        np.full_like(rates, s.u_min_m_per_s)
    cycles = np.floor((elapsed_s + 0.5 * d) / period) + 1
    dry_down_s = problem.clip_dry_down_s(cycles * period - elapsed_s - d)
    multipliers = layout.fits(state)
    if multipliers:
        layout.write_shifted(problem, state, previous_dry_down_s, dry_down_s, elapsed_s,
                             period)
    times = problem.grid_times(dry_down_s)[0]
    previous_times = np.asarray(state["times_s"], dtype=float)
    previous = np.asarray(state["states_m"], dtype=float)
    mapped = _phase(times + elapsed_s, d, period)
    heads = np.column_stack([np.interp(mapped, previous_times, column)
                             for column in previous.T])
    fade = np.clip(1.0 - times / (d + dry_down_s), 0.0, 1.0)
    heads += np.outer(fade, heads0 - heads[0])
    write_start(problem, heads, first, next_rates, dry_down_s)
    return "multipliers" if multipliers else "primal"
