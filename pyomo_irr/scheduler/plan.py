"""The result of one horizon solve: :class:`HorizonPlan`, and :func:`read_plan`, which reads
it (decisions, trajectories, slacks, duals and binding zone constraints) from the solved model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from numpy.typing import NDArray

from pyomo_irr.scheduler.formulation import MEMBER_SEGMENTS, HorizonProblem, segment_block
from pyomo_irr.units import MM_PER_M, SECONDS_PER_DAY

__all__ = ["HorizonPlan", "SolveRecord", "read_plan"]

FloatArray = NDArray[np.float64]


@dataclass
class HorizonPlan:
    """Result of one horizon solve (:meth:`~pyomo_irr.scheduler.HorizonScheduler.solve`).

    Attributes
    ----------
    success : bool
        IPOPT converged (optimal or acceptable). A failed solve keeps the last point for
        inspection, but must not be applied.
    status : str
        IPOPT's status and the attempt that produced the plan, plus a note when the zone is not
        met.
    attempt : str
        The attempt whose point the plan is: "warm start", "cold check" (a converged warm
        start beaten by a cold start), "cold start", "dry-down start" or "adaptive barrier".
    rates_m_per_s, next_rates_m_per_s : ndarray, shape (nr,)
        Revolution-averaged rate of each sprinkler in segments 1 and 3 (m/s); segment 3's of
        :attr:`member`.
    irrigation_s : float
        Duration of segments 1 and 3 (s).
    dry_down_s : float
        ``T`` (s): of an ensemble, the smallest of the members' (the most cautious member,
        :attr:`member`), which the closed loop decides again after.
    depth_mm : ndarray, shape (nr,)
        Depth applied by each sprinkler in segment 1 (mm).
    times_s : ndarray, shape (N,)
        Collocation-grid times from the horizon start (s), segment joins once; this and the
        trajectories below are those of :attr:`member`.
    outputs_m : ndarray, shape (N, n_outputs)
        Predicted root-zone cluster heads (m).
    states_m : ndarray, shape (N, r)
        Predicted heads of every cluster (m).
    segment : ndarray of int, shape (N,)
        Segment (1–3) of each time.
    output_clusters : ndarray of int, shape (n_outputs,)
    yield_deficiency : float
        FAO-33 relative yield loss over the horizon (fraction of the season's yield).
    slacks : pandas.DataFrame
        ``time_s, output, lower_slack, upper_slack`` (m) at every zone point, ``member``
        (as in :attr:`duals`).
    binding : pandas.DataFrame
        Zone constraints within ``binding_tol_m`` of their bound: ``constraint`` ("lower" or
        "upper"), ``time_s``, ``output``, ``dual``, ``member``.
    duals : pandas.DataFrame
        ``constraint, time_s, index, value, member``: zone constraints (index = output) and
        the initial state (index = cluster); value = d objective / d bound (DESIGN §7);
        ``member`` −1 for the shared segment 1 and the initial state, else the weather
        member of segments 2 and 3 (0 deterministic, ``k`` = 1 … N the year season − k),
        ``time_s`` on that member's time grid.
    objective : float
    iterations : int
        IPOPT iterations of all attempts.
    wall_s : float
        Wall time of :meth:`~pyomo_irr.scheduler.HorizonScheduler.solve` (s).
    solver_timing : dict
        Timings of the last attempt (``results.timing`` of ``cyipopt_nl_persistent``) plus
        ``attempts``, ``initialise_s`` and ``reused_build`` of every attempt.
    zone_met : bool
        No slack exceeds ``settings.zone_tol_m``.
    report_zone_m : tuple
        The actual zone; ``outputs_m`` against it in :attr:`report_violation_m`.
    output_ring : ndarray of int, shape (n_outputs,)
        Ring (0 = centre) of each output cluster's nodes; −1 for a cluster that spans rings.
    ring_area_m2 : ndarray, shape (nr,)
        Plan area irrigated by each sprinkler (m², the grid's ring areas), the weights of
        :attr:`field_depth_mm`.
    initialise_s : float
        Time spent starting the attempts (s): a simulation, or the shifted previous solution.
    ipopt_s : float
        Time spent in IPOPT over all attempts (s).
    member : int
        Weather member whose ``T`` is :attr:`dry_down_s` (0 deterministic, else 1 … N).
    dry_down_s_members : ndarray, shape (n_members,)
        ``T`` of every weather member (s), in member order.
    """

    success: bool
    status: str
    attempt: str
    rates_m_per_s: FloatArray
    next_rates_m_per_s: FloatArray
    irrigation_s: float
    dry_down_s: float
    depth_mm: FloatArray
    times_s: FloatArray
    outputs_m: FloatArray
    states_m: FloatArray
    segment: NDArray[np.int64]
    output_clusters: NDArray[np.int64]
    yield_deficiency: float
    slacks: pd.DataFrame
    binding: pd.DataFrame
    duals: pd.DataFrame
    objective: float
    iterations: int
    wall_s: float
    solver_timing: dict[str, Any]
    zone_met: bool
    report_zone_m: tuple[float, float]
    output_ring: NDArray[np.int64]
    ring_area_m2: FloatArray
    initialise_s: float
    ipopt_s: float
    member: int
    dry_down_s_members: FloatArray

    @property
    def mean_sprinkler_depth_mm(self) -> float:
        """Mean of the sprinklers' segment-1 depths (mm), unweighted: ``Σ_s d_s / nr``."""
        return float(np.mean(self.depth_mm))

    @property
    def field_depth_mm(self) -> float:
        """Segment-1 water over the field area (mm): ``Σ_s A_s d_s / Σ_s A_s``.

        The depth the season summary's ``total_water_mm`` adds up; the outer rings, with
        the larger areas, weigh more than in :attr:`mean_sprinkler_depth_mm`.
        """
        return float(np.dot(self.ring_area_m2, self.depth_mm) / np.sum(self.ring_area_m2))

    @property
    def ring_min_head_m(self) -> FloatArray:
        """Lowest predicted root-zone head of each ring over the horizon (m), shape (nr,).

        The minimum of :attr:`outputs_m` over time and over the output clusters of the ring;
        NaN for a ring with no output cluster of its own.
        """
        lowest = self.outputs_m.min(axis=0)
        return np.array([lowest[self.output_ring == ring].min()
                         if np.any(self.output_ring == ring) else np.nan
                         for ring in range(self.ring_area_m2.size)])

    @property
    def max_lower_slack_m(self) -> float:
        """Largest slack below the imposed zone (m)."""
        return float(self.slacks["lower_slack"].max())

    @property
    def max_upper_slack_m(self) -> float:
        """Largest slack above the imposed zone (m)."""
        return float(self.slacks["upper_slack"].max())

    @property
    def report_violation_m(self) -> float:
        """Largest distance of a predicted output outside the actual zone (m, 0 inside)."""
        lower, upper = self.report_zone_m
        return float(max(0.0, np.max(lower - self.outputs_m), np.max(self.outputs_m - upper)))



@dataclass
class SolveRecord:
    """What the attempts of one solve left, for :func:`read_plan`.

    Attributes
    ----------
    success : bool
        The last attempt converged.
    status : str
        IPOPT's status and the name of the attempt that produced the point.
    attempt : str
        That attempt's name ("" when none ran).
    iterations : int
        IPOPT iterations of all attempts.
    results : pyomo.opt.SolverResults or None
        Results of the last attempt that reached the solver (None if none did).
    attempts : list of dict
        One entry per attempt: ``attempt``, ``status`` and, when the solver ran,
        ``iterations``, ``initialise_s``, ``shifted`` (started from the shifted previous
        solution), ``ipopt_s``, ``reused_build``.
    """

    success: bool
    status: str
    attempt: str
    iterations: int
    results: Any
    attempts: list[dict[str, Any]]


def read_plan(problem: HorizonProblem, record: SolveRecord, wall_s: float) -> HorizonPlan:
    """The plan at the model's current point (after the last attempt of a solve).

    Rates are clipped to ``[0, u_max]``; duals are read from the ``dual`` suffix (NaN where the
    solver gave none); a zone constraint binds when its body is within ``binding_tol_m`` of its
    bound; the zone is met when no slack exceeds ``zone_tol_m``.
    """
    m, s = problem.model, problem.settings
    status = record.status
    u_max = s.u_max_m_per_s
    members = problem.members
    dry_down_members = np.array([float(pyo.value(b.T_days)) for b in members]) * SECONDS_PER_DAY
    cautious = int(np.argmin(dry_down_members))
    block = members[cautious]
    rates = np.clip([pyo.value(m.v1[i]) for i in m.S], 0.0, 1.0) * u_max
    next_rates = np.clip([pyo.value(block.v3[i]) for i in m.S], 0.0, 1.0) * u_max
    dry_down_s = float(dry_down_members[cautious])
    times, segment, keys = problem.grid_times(dry_down_s)
    states = np.array([[pyo.value(segment_block(m, block, k).eta[tau, j]) for j in m.J]
                       for k, tau in keys])
    outputs = states[:, m.outputs]
    slack_rows, dual_rows, binding_rows = [], [], []
    numbers = s.member_numbers
    zone_blocks = [(-1, 1, m.seg[1], dry_down_s)] + [
        (numbers[i], k, b.seg[k], dry_down_members[i])
        for i, b in enumerate(members) for k in MEMBER_SEGMENTS]
    for number, k, b, member_dry_down_s in zone_blocks:
        for tau in b.zone_points:
            t = float(problem.segment_times_s(k, [tau], member_dry_down_s)[0])
            for q in m.Q:
                lo, up = pyo.value(b.eps_lower[tau, q]), pyo.value(b.eps_upper[tau, q])
                slack_rows.append({"time_s": t, "output": int(m.outputs[q]),
                                   "lower_slack": lo, "upper_slack": up, "member": number})
                for kind, con in (("lower", b.zone_lower[tau, q]),
                                  ("upper", b.zone_upper[tau, q])):
                    dual = float(m.dual.get(con, np.nan))
                    dual_rows.append({"constraint": f"zone_{kind}", "time_s": t,
                                      "index": int(m.outputs[q]), "value": dual,
                                      "member": number})
                    body = pyo.value(con.body)
                    gap = body - pyo.value(con.lower if kind == "lower" else con.upper)
                    if abs(gap) <= s.binding_tol_m:
                        binding_rows.append({"constraint": kind, "time_s": t,
                                             "output": int(m.outputs[q]), "dual": dual,
                                             "member": number})
    for j in m.J:
        dual_rows.append({"constraint": "initial", "time_s": 0.0, "index": int(j),
                          "value": float(m.dual.get(m.initial[j], np.nan)), "member": -1})
    slacks = pd.DataFrame(slack_rows, columns=["time_s", "output", "lower_slack",
                                               "upper_slack", "member"])
    max_slack = float(slacks[["lower_slack", "upper_slack"]].to_numpy().max())
    zone_met = max_slack <= s.zone_tol_m
    if not zone_met:
        status += f"; zone not met (max slack {max_slack:.3g} m)"
    timing = dict(record.results.timing) if record.results is not None else {}
    timing["attempts"] = record.attempts
    objective = float(pyo.value(m.objective))
    grid = problem.reduced_model.full_model.grid
    ring_area_m2 = np.asarray(np.bincount(grid.ring[: grid.n_surface],
                                          weights=grid.surface_area, minlength=grid.nr),
                              dtype=float)
    output_clusters = np.asarray(m.outputs)
    labels = problem.reduced_model.labels
    output_ring = np.array([rings[0] if (rings := np.unique(grid.ring[labels == c])).size == 1
                            else -1 for c in output_clusters], dtype=np.int64)
    return HorizonPlan(
        success=record.success, status=status, attempt=record.attempt, rates_m_per_s=rates,
        next_rates_m_per_s=next_rates, irrigation_s=s.irrigation_s, dry_down_s=dry_down_s,
        depth_mm=rates * s.irrigation_s * MM_PER_M, times_s=times, outputs_m=outputs,
        states_m=states, segment=segment, output_clusters=output_clusters,
        yield_deficiency=float(pyo.value(block.seg[3].Y[m.seg[3].tau.last()])),
        slacks=slacks,
        binding=pd.DataFrame(binding_rows, columns=["constraint", "time_s", "output",
                                                    "dual", "member"]),
        duals=pd.DataFrame(dual_rows, columns=["constraint", "time_s", "index", "value",
                                               "member"]),
        objective=objective, iterations=record.iterations, wall_s=wall_s, solver_timing=timing,
        zone_met=zone_met,
        report_zone_m=(s.report_zone_m[0], s.report_zone_m[1]),
        output_ring=output_ring,
        ring_area_m2=ring_area_m2,
        initialise_s=sum(float(a.get("initialise_s", 0.0)) for a in record.attempts),
        ipopt_s=sum(float(a.get("ipopt_s", 0.0)) for a in record.attempts),
        member=int(numbers[cautious]), dry_down_s_members=dry_down_members,
    )
