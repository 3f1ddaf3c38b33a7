"""Closed-loop seasons: a controller decides, the full-order plant responds (DESIGN §6).

At each decision time the controller sees the plant's heads (optionally with measurement noise)
and returns an irrigation decision — rates per sprinkler for one irrigation of the configured
length, or none — and when to decide next. The plant, always the full-order
:func:`~pyomo_irr.simulate.simulate` model, integrates to that time under the realised weather.
Three controllers share the loop:

* :class:`RecedingHorizonController` — the optimiser: the reduced model's horizon problem
  (:class:`~pyomo_irr.scheduler.HorizonScheduler`) with ``Ts`` days of forecast then
  climatology. It applies the first segment (the irrigation) and re-solves after the planned
  dry-down ``T``, or ``Ts`` after the decision if the irrigation and ``T`` together would run
  past the forecast. A failed solve (the scheduler has already
  retried) is replaced by the safe rule: irrigate at the maximum rate if the root zone is below
  the conservative lower limit, else wait ``fallback_check_h``; failures are logged and counted.
* :class:`FixedCalendarController` — a fixed depth every ``N`` days.
* :class:`MadController` — management-allowed depletion, as pyfao56's autoirrigate rule: when
  the root zone has used ``mad_fraction`` of the water held between the conservative zone's
  limits, refill it to the upper limit.

After every decision the loop state is checkpointed atomically to ``checkpoint.npz``, data
only (a JSON part and numeric arrays, read without unpickling; see :func:`save_checkpoint`);
:func:`run_season` with ``resume=True`` continues from it and gives the identical result. An
interrupt (``KeyboardInterrupt``) leaves the last checkpoint as it was.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pyomo_irr import __version__
from pyomo_irr.errors import InputError
from pyomo_irr.forcing import Forcing
from pyomo_irr.io import read_data_bundle, remove_stale_temporaries, write_data_bundle
from pyomo_irr.margins import MeasuredMargins, expected_lows_of_noise
from pyomo_irr.pivot import IrrigationEvent
from pyomo_irr.scenario import Scenario
from pyomo_irr.simulate import FLUX_NAMES, simulate
from pyomo_irr.units import MM_PER_M, SECONDS_PER_DAY, SECONDS_PER_HOUR
from pyomo_irr.weather import climatology, horizon_weather, past_year_weather

if TYPE_CHECKING:
    from pyomo_irr.reduction import ReducedOrderModel
    from pyomo_irr.scheduler import HorizonScheduler

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.npz"
#: Version of the checkpoint layout; a checkpoint of another version is not resumed.
CHECKPOINT_FORMAT = 2
#: The pickled checkpoint of earlier versions, recognised only to say it is not read.
OLD_CHECKPOINT_NAME = "checkpoint.pkl"
#: Stream of the measurement-noise generator, seeded per decision by (seed, stream, decision).
_MEASUREMENT_STREAM = 1
#: Stream of the noise on the field's record between decisions (``Controller.interrupt_s``).
_RECORD_STREAM = 2
#: Points of the plan check's reduced-model run over the applied part of a plan.
PLAN_CHECK_POINTS = 97
#: How far (m) below the actual zone the plan check lets a root-zone cluster go.
PLAN_CHECK_TOL_M = 0.01


@dataclass(frozen=True)
class Decision:
    """A controller's answer at one decision time.

    Attributes
    ----------
    rates_m_per_s : ndarray of shape (nr,) or None
        Revolution-averaged rate per sprinkler for an irrigation starting now; ``None`` for none.
    irrigation_s : float
        Length of that irrigation (s).
    wait_s : float
        Time from the end of the irrigation (or from now, without one) to the next decision.
    planned_interval_days : float or None
        The dry-down the controller plans before the next irrigation (schedule.csv's
        ``next_event_in_days``).
    solver_failed, fallback : bool
        The optimiser failed; the safe rule decided instead.
    plan_corrected : bool
        The plan check found the plan would leave the actual zone before the next decision
        (:class:`RecedingHorizonController`): the horizon was re-planned, or the next decision
        brought forward.
    replanned : bool
        The applied plan is the re-plan with ``T`` bounded by the check's predicted crossing.
    plan : object, optional
        The optimiser's :class:`~pyomo_irr.scheduler.HorizonPlan`.
    zone_margin_m, start_margin_m, start_drift_m_per_day : ndarray of shape (n_outputs,), optional
        The measured margins above the actual lower limit the plan held at every point and
        where its second irrigation starts (m; there plus ``start_drift_m_per_day`` per day of
        dry-down, :mod:`~pyomo_irr.margins`).
    predicted_output_heads_m : ndarray of shape (n_outputs,), optional
        The root-zone cluster heads the plan check predicts for the next decision (m).
    predicted_times_s, predicted_outputs_m : ndarray, optional
        The plan check's times (s after the decision) and root-zone cluster heads there (m,
        shape (times, n_outputs)): what the field is compared with during the dry-down.
    """

    rates_m_per_s: FloatArray | None
    irrigation_s: float
    wait_s: float
    planned_interval_days: float | None = None
    solver_failed: bool = False
    fallback: bool = False
    plan_corrected: bool = False
    replanned: bool = False
    plan: Any = None
    zone_margin_m: FloatArray | None = None
    start_margin_m: FloatArray | None = None
    start_drift_m_per_day: FloatArray | None = None
    predicted_output_heads_m: FloatArray | None = None
    predicted_times_s: FloatArray | None = None
    predicted_outputs_m: FloatArray | None = None


class Controller(Protocol):
    """What the loop needs of a controller."""

    name: str

    def decide(self, t_s: float, heads_m: FloatArray) -> Decision:
        """Decision at season time ``t_s`` given the measured heads of every node."""
        ...

    def observe(self, times_s: FloatArray, heads_m: FloatArray,
                events: Sequence[IrrigationEvent]) -> None:
        """The field's record from the last decision to the next (``heads_m`` (T, n)) and
        the events applied in it."""
        ...

    def interrupt_s(self, t_s: float, decision: Decision, times_s: FloatArray,
                    measured_m: FloatArray) -> float | None:
        """The first of ``times_s`` after the decision at ``t_s`` at which the measured heads
        (``measured_m`` (T, n)) call for deciding again before ``decision``'s wait ends, or
        ``None``."""
        ...

    def state(self) -> dict[str, Any]:
        """State that, restored, makes the next decisions identical: JSON data (str, numbers,
        bools, None, lists, dicts) with numpy arrays of numbers at any depth of dicts."""
        ...

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state`."""
        ...


def _theta_at(scenario: Scenario, head_m: float) -> FloatArray:
    """Water content of every node at one head (each node's own soil)."""
    return scenario.model.theta(np.full(scenario.model.n, head_m))


class _RuleController:
    """What the rule-based baselines share: they decide from the measured heads alone."""

    def observe(self, times_s: FloatArray, heads_m: FloatArray,
                events: Sequence[IrrigationEvent]) -> None:
        """Nothing: a rule reads only the heads at its decisions."""

    def interrupt_s(self, t_s: float, decision: Decision, times_s: FloatArray,
                    measured_m: FloatArray) -> float | None:
        """Never: a rule's next decision is its own."""
        return None

    def state(self) -> dict[str, Any]:
        """Nothing: the rule depends only on the measured heads."""
        return {}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Nothing to restore."""


class FixedCalendarController(_RuleController):
    """Irrigate a fixed depth every ``fixed_interval_days`` (the calendar baseline).

    The depth defaults to the season's mean crop ET over the interval,
    ``N · mean(Tp + EV)``, applied by every sprinkler over one irrigation of the configured
    length (capped at the pivot's maximum rate).
    """

    name = "fixed"

    def __init__(self, scenario: Scenario) -> None:
        b, pivot = scenario.config.baseline, scenario.config.pivot
        self.irrigation_s = scenario.irrigation_s
        self.interval_s = b.fixed_interval_days * SECONDS_PER_DAY
        f = scenario.forcing
        depth_m = (b.fixed_depth_mm / MM_PER_M if b.fixed_depth_mm is not None
                   else float(np.mean(f.tp_m_per_s + f.ev_m_per_s)) * self.interval_s)
        rate = min(depth_m / self.irrigation_s, pivot.u_max_m_per_s)
        self.rates = np.full(scenario.grid.nr, rate)

    def decide(self, t_s: float, heads_m: FloatArray) -> Decision:
        return Decision(self.rates.copy(), self.irrigation_s,
                        max(self.interval_s - self.irrigation_s, 0.0),
                        planned_interval_days=self.interval_s / SECONDS_PER_DAY)


class MadController(_RuleController):
    """Management-allowed-depletion trigger (pyfao56 ``autoirrigate``-like).

    Depletion is measured between the water contents at the conservative zone's upper and
    lower heads (the band the optimiser is asked to keep, so both pursue the same target),
    ``D = mean_i (θ_up,i − θ_i)/(θ_up,i − θ_low,i)`` over the root-zone nodes. When
    ``D ≥ mad_fraction`` each sprinkler refills its ring's root zone to ``θ_up`` over the
    crop's rooting depth, ``depth = Σ_k max(θ_up − θ_k, 0) Δz_k`` (capped at the maximum rate).
    Refilling to the actual zone's upper head (−0.25 m, near saturation) instead would drain
    much of the water through the free-drainage bottom.
    """

    name = "mad"

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        c = scenario.config
        self.irrigation_s = scenario.irrigation_s
        self.check_s = c.baseline.mad_check_h * SECONDS_PER_HOUR
        self.fraction = c.baseline.mad_fraction
        self.u_max = c.pivot.u_max_m_per_s
        self.root_nodes = scenario.root_nodes()
        lower, upper = c.zone.conservative_m
        self.column_nodes = np.flatnonzero(scenario.model.root_fraction > 0)
        theta_up = _theta_at(scenario, upper)
        self.theta_up = theta_up[self.root_nodes]
        self.theta_low = _theta_at(scenario, lower)[self.root_nodes]
        self.theta_up_column = theta_up[self.column_nodes]

    def decide(self, t_s: float, heads_m: FloatArray) -> Decision:
        theta_all = self.scenario.model.theta(heads_m)
        theta = theta_all[self.root_nodes]
        depletion = float(np.mean((self.theta_up - theta) / (self.theta_up - self.theta_low)))
        if depletion < self.fraction:
            return Decision(None, 0.0, self.check_s)
        return Decision(self.refill_rates(heads_m), self.irrigation_s, self.check_s)

    def refill_rates(self, heads_m: FloatArray) -> FloatArray:
        """Rates (m/s) at which one irrigation refills each ring's root zone to ``θ_up``
        (capped at the maximum rate)."""
        theta_all = self.scenario.model.theta(heads_m)
        g = self.scenario.grid
        nodes = self.column_nodes
        theta_col = theta_all[nodes]
        deficit_m = (np.maximum(self.theta_up_column - theta_col, 0.0) * g.dz
                     * self.scenario.model.root_fraction[nodes])
        # Per ring: the area-weighted mean over its sectors of the column deficit.
        per_node_area = g.volumes[nodes] / g.dz
        ring = g.ring[nodes]
        depth = (np.bincount(ring, deficit_m * per_node_area, minlength=g.nr)
                 / np.bincount(g.ring[g.surface_nodes], g.surface_area, minlength=g.nr))
        return np.minimum(depth / self.irrigation_s, self.u_max)


class RecedingHorizonController:
    """The optimiser (DESIGN §5–§6) as a controller.

    Parameters
    ----------
    scenario : Scenario
    reduced_model : ReducedModel
        Built once for the season (:func:`pyomo_irr.reduction.build_reduced_model`).
    scheduler : HorizonScheduler, optional
        Built from the scenario's config when not given.
    """

    name = "mpc"

    def __init__(self, scenario: Scenario, reduced_model: ReducedOrderModel,
                 scheduler: HorizonScheduler | None = None) -> None:
        from pyomo_irr.scheduler import HorizonScheduler

        self.scenario = scenario
        self.reduced = reduced_model
        self.settings = scenario.scheduler_settings()
        self.scheduler = scheduler or HorizonScheduler(reduced_model, scenario.crop,
                                                       self.settings)
        c = scenario.config
        self.irrigation_s = self.settings.irrigation_s
        self.forecast_s = c.weather.forecast_days * SECONDS_PER_DAY
        self.horizon_days = self.settings.n_weather_days
        self.climate = _season_climatology(scenario)
        self.rng = np.random.default_rng(c.closedloop.seed)
        self.lower_conservative = c.zone.conservative_m[0]
        self.fallback_wait_s = c.closedloop.fallback_check_h * SECONDS_PER_HOUR
        self.min_depth_m = c.closedloop.min_event_depth_mm / MM_PER_M
        self.u_max = c.pivot.u_max_m_per_s
        self.outputs = np.asarray(self.scheduler.model.outputs)
        self._refill = MadController(scenario)
        root = scenario.root_nodes()
        #: Root-zone nodes of each output cluster, in output order.
        self.output_nodes = [root[reduced_model.labels[root] == q] for q in self.outputs]
        noise_m = c.closedloop.measurement_noise_m
        self.noise_low_m = expected_lows_of_noise(self.output_nodes, noise_m)
        self.decide_when_behind = c.closedloop.decide_when_behind
        self.lower_actual = c.zone.actual_m[0]
        self.margins: MeasuredMargins | None = None
        if c.closedloop.measured_margins:
            self.margins = MeasuredMargins(scenario.model, self.output_nodes, self.irrigation_s,
                                           self.lower_actual, noise_m)

    def horizon_forcing(self, t_s: float, member: int = 0, seed: int | None = None,
                        forecast_bias_rel: float = 0.0) -> tuple[Forcing, float]:
        """Forecast-then-climatology forcing from the day of ``t_s``, and ``t_s``'s offset.

        The forecast covers the ``forecast_days`` after ``t_s`` (every day that window
        touches, :func:`~pyomo_irr.weather.horizon_weather`), so the applied part of a plan,
        which ends within them, and its check see forecast weather only.
        ``member`` ``k`` ≥ 1: the forecast, then the weather of the same days ``k`` years
        earlier (:func:`~pyomo_irr.weather.horizon_weather`); ``seed`` of the forecast noise,
        default the controller's generator; ``forecast_bias_rel`` makes the forecast days
        drier (> 0) or wetter (< 0), ETo times ``1 + b`` and rain times ``1 − b``.
        """
        c = self.scenario.config
        day = int(t_s // SECONDS_PER_DAY)
        offset_s = t_s - day * SECONDS_PER_DAY
        start = self.scenario.season_start + pd.Timedelta(days=day)
        weather = horizon_weather(self.scenario.weather, start, self.horizon_days,
                                  c.weather.forecast_days, start_offset_s=offset_s,
                                  noise_rel=c.weather.forecast_noise_rel,
                                  seed=self.rng if seed is None else seed, climate=self.climate,
                                  member=member, forecast_bias_rel=forecast_bias_rel)
        forcing = Forcing.from_weather(weather, self.scenario.crop, crop_day0=day)
        return forcing, offset_s

    def ensemble_forcing(self, t_s: float) -> tuple[list[Forcing], float]:
        """One forcing per weather member (:meth:`horizon_forcing` of members ``1 … N``), all
        from the same forecast: one noise seed, drawn from the controller's generator, for
        every member, each member's forecast days made drier or wetter by its
        :func:`member_forecast_biases` (``[weather] member_forecast_spread_rel``)."""
        seed = int(self.rng.integers(2**63))
        biases = member_forecast_biases(self.settings.ensemble_members,
                                        self.scenario.config.weather.member_forecast_spread_rel)
        members = [self.horizon_forcing(t_s, k, seed, bias)
                   for k, bias in zip(self.settings.member_numbers, biases, strict=True)]
        return [forcing for forcing, _ in members], members[0][1]

    def decide(self, t_s: float, heads_m: FloatArray) -> Decision:
        """Solve the horizon and apply its segment 1 (:meth:`plan_decision`), with the
        measured margins (:mod:`~pyomo_irr.margins`, ``[closedloop] measured_margins``);
        remember what the plan check predicts for the next decision."""
        cluster_heads = self.reduced.head_of_cluster(self.reduced.project(heads_m))
        if self.margins is None:
            return self.plan_decision(t_s, heads_m, cluster_heads)
        outputs = cluster_heads[self.outputs]
        everywhere = self.margins.everywhere_m(outputs, heads_m)
        next_start, drift = self.margins.next_start_m(t_s, outputs, heads_m)
        decision = self.plan_decision(t_s, heads_m, cluster_heads, everywhere, next_start, drift)
        if decision.predicted_output_heads_m is not None:
            elapsed_s = decision.irrigation_s + decision.wait_s
            self.margins.predict(t_s + elapsed_s, decision.predicted_output_heads_m, elapsed_s)
        return replace(decision, zone_margin_m=everywhere, start_margin_m=next_start,
                       start_drift_m_per_day=drift)

    def observe(self, times_s: FloatArray, heads_m: FloatArray,
                events: Sequence[IrrigationEvent]) -> None:
        """Read the field's record since the last decision (the measured margins' fall)."""
        if self.margins is not None and events:
            self.margins.observe(times_s, heads_m, events[0].start_s)

    def interrupt_s(self, t_s: float, decision: Decision, times_s: FloatArray,
                    measured_m: FloatArray) -> float | None:
        """The field behind the plan (``[closedloop] decide_when_behind``): the first output
        of the dry-down, before the decision due at its end, at which some root-zone
        cluster's driest measured node ``i`` (raised by the expected low of the measurement
        noise) lies below the conservative zone and, held the same water short of the plan
        check's prediction ``ŷ_q`` for its cluster, would fall below the actual zone (within
        ``PLAN_CHECK_TOL_M``, as the plan check) before the next decision:

        .. math::

            \\theta_i(\\min_{\\tau \\ge t} \\hat y_q(\\tau))
                - \\big(\\theta_i(\\hat y_q(t)) - \\theta_i(h_i(t))\\big)
            < \\theta_i(A_{lb}).

        The plan holds ``ŷ_q`` above ``A_lb`` by the cluster's spread, so a field that keeps
        to the plan does not call; a forecast that promised rain which did not fall, or a
        model that dries slower than the field, does, and the loop decides again from the
        measured state. Only nodes below the conservative zone count: without that, scenario
        3's season called once, just after an irrigation, far from stress."""
        if (not self.decide_when_behind or decision.predicted_outputs_m is None
                or decision.predicted_times_s is None):
            return None
        predicted_times = decision.predicted_times_s
        dry_down = np.flatnonzero((times_s > t_s + decision.irrigation_s)
                                  & (times_s < times_s[-1]))
        model = self.scenario.model
        for k in dry_down:
            elapsed = times_s[k] - t_s
            for q, nodes in enumerate(self.output_nodes):
                column = decision.predicted_outputs_m[:, q]
                node = nodes[np.argmin(measured_m[k, nodes])][None]
                driest = measured_m[k, node] + self.noise_low_m[q]
                if driest[0] >= self.lower_conservative:
                    continue
                now = np.interp(elapsed, predicted_times, column)
                lowest = min(now, float(column[predicted_times >= elapsed].min(initial=now)))
                short = max(float(model.theta_at([now], node)[0]
                                  - model.theta_at(driest, node)[0]), 0.0)
                if (model.theta_at([lowest], node)[0] - short
                        < model.theta_at([self.lower_actual - PLAN_CHECK_TOL_M], node)[0]):
                    return float(times_s[k])
        return None

    def plan_decision(self, t_s: float, heads_m: FloatArray, cluster_heads: FloatArray,
                      zone_margin_m: FloatArray | None = None,
                      start_margin_m: FloatArray | None = None,
                      start_drift_m_per_day: FloatArray | None = None) -> Decision:
        """Solve the horizon and apply its segment 1, checked (:meth:`stress_crossing_s`).

        ``zone_margin_m``, ``start_margin_m`` and ``start_drift_m_per_day`` (per output, m and
        m/day) raise the actual lower limit everywhere and where the second irrigation starts
        (:meth:`~pyomo_irr.scheduler.HorizonScheduler.solve`); the check holds the first.

        A plan the check finds leaving the actual zone is solved again with ``T`` bounded by
        the predicted crossing of the conservative lower limit, so that its second
        irrigation begins in time; with a coarse dry-down element the collocation can see a
        forecast rain earlier than it falls, and the shorter ``T`` resolves it. The re-plan
        is applied if it converges (its check may still bring the next decision forward);
        else the first plan with the next decision brought forward.
        """
        forcing: Forcing | list[Forcing]
        if self.settings.ensemble_members:
            forcing, offset_s = self.ensemble_forcing(t_s)
        else:
            forcing, offset_s = self.horizon_forcing(t_s)
        plan = self.scheduler.solve(cluster_heads, forcing, offset_s, start_s=t_s,
                                    actual_margin_m=zone_margin_m,
                                    next_start_margin_m=start_margin_m,
                                    next_start_drift_m_per_day=start_drift_m_per_day)
        if not plan.success:
            log.warning("horizon at day %.2f failed (%s); safe rule decides", t_s / SECONDS_PER_DAY,
                        plan.status)
            rates = self._safe_rates(heads_m)
            return Decision(rates, self.irrigation_s if rates is not None else 0.0,
                            self.fallback_wait_s, solver_failed=True, fallback=True, plan=plan)
        weather = (forcing if isinstance(forcing, list) else [forcing], offset_s)
        decision, crossing_s = self._checked_decision(cluster_heads, plan, weather,
                                                      zone_margin_m)
        if crossing_s is None:
            return decision
        s = self.settings
        bound_s = float(np.clip(crossing_s, s.t_lb_s, s.t_ub_s))
        replan = self.scheduler.solve(cluster_heads, forcing, offset_s, start_s=t_s,
                                      max_dry_down_s=bound_s, actual_margin_m=zone_margin_m,
                                      next_start_margin_m=start_margin_m,
                                      next_start_drift_m_per_day=start_drift_m_per_day)
        if not replan.success:
            log.warning("plan at day %.2f leaves the actual zone in the reduced model's check and "
                        "its re-plan with T <= %.1f h failed (%s); next decision after %.1f h",
                        t_s / SECONDS_PER_DAY, bound_s / SECONDS_PER_HOUR, replan.status,
                        decision.wait_s / SECONDS_PER_HOUR)
            return decision
        combined = replace(
            replan, iterations=plan.iterations + replan.iterations,
            wall_s=plan.wall_s + replan.wall_s, initialise_s=plan.initialise_s
            + replan.initialise_s, ipopt_s=plan.ipopt_s + replan.ipopt_s)
        redecision, recrossing_s = self._checked_decision(cluster_heads, combined, weather,
                                                          zone_margin_m)
        log.warning("plan at day %.2f leaves the actual zone in the reduced model's check; "
                    "re-planned with T <= %.1f h: %.1f mm now, next decision after %.1f h%s",
                    t_s / SECONDS_PER_DAY, bound_s / SECONDS_PER_HOUR,
                    float(np.max(replan.depth_mm)) if redecision.rates_m_per_s is not None
                    else 0.0, (redecision.irrigation_s + redecision.wait_s) / SECONDS_PER_HOUR,
                    "" if recrossing_s is None else " (brought forward: it too leaves the zone)")
        return replace(redecision, plan_corrected=True, replanned=True)

    def _safe_rates(self, heads_m: FloatArray) -> FloatArray | None:
        """The safe rule's irrigation after a failed solve: the MAD rule's refill of each
        ring's root zone to the conservative zone's upper head (:meth:`MadController.
        refill_rates`), whatever the depletion, or none if that is below
        ``min_event_depth_mm``."""
        rates = self._refill.refill_rates(heads_m)
        return rates if float(np.max(rates)) * self.irrigation_s >= self.min_depth_m else None

    def _checked_decision(self, cluster_heads: FloatArray, plan: Any,
                          weather: tuple[list[Forcing], float],
                          zone_margin_m: FloatArray | None
                          ) -> tuple[Decision, float | None]:
        """The decision that applies ``plan``'s segment 1, and the check's crossing time.

        The next decision comes after the planned dry-down, within the forecast (DESIGN §6:
        at ``k + Ts`` if ``T > Ts``; of an ensemble, after the most cautious member's ``T``,
        ``plan.dry_down_s``, the smallest), or earlier where :meth:`checked_wait_s` brings it
        forward. The crossing is :meth:`stress_crossing_s`'s (``None`` if the check passes).
        """
        rates = np.asarray(plan.rates_m_per_s, dtype=float)
        irrigate = float(np.max(rates)) * plan.irrigation_s >= self.min_depth_m
        wait_s = max(min(plan.dry_down_s, self.forecast_s - plan.irrigation_s), 0.0)
        applied = rates if irrigate else np.zeros_like(rates)
        crossing_s, times, outputs = self._check(cluster_heads, applied, plan, wait_s,
                                                 weather, zone_margin_m)
        checked_wait_s = self._wait_before(crossing_s, wait_s)
        next_s = plan.irrigation_s + checked_wait_s
        predicted = np.array([np.interp(next_s, times, column) for column in outputs.T])
        decision = Decision(applied if irrigate else None, plan.irrigation_s if irrigate else 0.0,
                            checked_wait_s if irrigate else next_s,
                            planned_interval_days=plan.dry_down_s / SECONDS_PER_DAY,
                            plan_corrected=crossing_s is not None, plan=plan,
                            predicted_output_heads_m=predicted, predicted_times_s=times,
                            predicted_outputs_m=outputs)
        return decision, crossing_s

    def stress_crossing_s(self, cluster_heads: FloatArray, rates_m_per_s: FloatArray, plan: Any,
                          wait_s: float, weather: tuple[list[Forcing], float],
                          zone_margin_m: FloatArray | None = None) -> float | None:
        """The plan check: when, if at all, the applied part of a plan leads to stress.

        The applied part of the plan (its irrigation at ``rates_m_per_s``, then the dry-down
        up to ``wait_s``) is integrated on the reduced model with scipy, independently of the
        collocation, under the horizon's daily weather (``weather``: one forcing per member
        and the horizon's start on their clock, as :meth:`horizon_forcing` gives them;
        :func:`~pyomo_irr.reduction.simulate_reduced_forcing`): the collocation's elements
        average the weather, so a coarse dry-down element can bring a day's rain into the
        plan before it falls, the check cannot. If a root-zone cluster, less its ``zone_margin_m``
        (per output, m; default 0), falls below the actual zone's lower limit within it, the
        result is the time after the irrigation (s, ≥ 0) at which the first one crosses the
        conservative lower limit (so lowered too); else ``None``. An ensemble's plan is
        checked under every member's weather and the earliest such time is taken.
        """
        return self._check(cluster_heads, rates_m_per_s, plan, wait_s, weather,
                           zone_margin_m)[0]

    def _check(self, cluster_heads: FloatArray, rates_m_per_s: FloatArray, plan: Any,
               wait_s: float, weather: tuple[list[Forcing], float],
               zone_margin_m: FloatArray | None
               ) -> tuple[float | None, FloatArray, FloatArray]:
        """:meth:`stress_crossing_s`, with the check's times (s from now) and the output
        heads it integrated under the first member's weather (m, shape (times, outputs))."""
        from pyomo_irr.reduction import simulate_reduced_forcing

        lower_actual = self.scenario.config.zone.actual_m[0]
        times = np.linspace(0.0, plan.irrigation_s + wait_s, PLAN_CHECK_POINTS)
        margin = 0.0 if zone_margin_m is None else zone_margin_m
        crossings = []
        first_member = np.empty((0, self.outputs.size))
        forcings, offset_s = weather
        for member, forcing in enumerate(forcings):
            heads = simulate_reduced_forcing(self.reduced, cluster_heads, rates_m_per_s,
                                             plan.irrigation_s, forcing, offset_s, times)
            outputs = heads[:, self.outputs]
            if member == 0:
                first_member = outputs
            lowest = (outputs - margin).min(axis=1)
            if lowest.min() >= lower_actual - PLAN_CHECK_TOL_M:
                continue
            crossing = times[np.argmax(lowest < self.lower_conservative)] - plan.irrigation_s
            crossings.append(max(float(crossing), 0.0))
        return (min(crossings) if crossings else None), times, first_member

    def _wait_before(self, crossing_s: float | None, wait_s: float) -> float:
        """``wait_s``, or the check's crossing if sooner (at least ``fallback_check_h``)."""
        if crossing_s is None:
            return wait_s
        return float(min(wait_s, max(crossing_s, self.fallback_wait_s)))

    def checked_wait_s(self, cluster_heads: FloatArray, rates_m_per_s: FloatArray, plan: Any,
                       wait_s: float, weather: tuple[list[Forcing], float]) -> float:
        """How long after the irrigation the next decision may wait: ``wait_s``, or, if the
        plan check (:meth:`stress_crossing_s`) finds stress, the crossing of the conservative
        lower limit (at least ``[closedloop] fallback_check_h`` after the irrigation)."""
        return self._wait_before(
            self.stress_crossing_s(cluster_heads, rates_m_per_s, plan, wait_s, weather), wait_s)

    def state(self) -> dict[str, Any]:
        """The forecast-noise generator, the scheduler's warm start and the measured
        margins' record (arrays)."""
        return {"rng": self.rng.bit_generator.state,
                "warm_start": self.scheduler.warm_start_state(),
                "margins": None if self.margins is None else self.margins.state()}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.rng.bit_generator.state = state["rng"]
        self.scheduler.restore_warm_start(state["warm_start"])
        if self.margins is not None and state.get("margins") is not None:
            self.margins.restore(state["margins"])


def member_forecast_biases(members: int, spread_rel: float) -> FloatArray:
    """Each weather member's bias of the forecast days (``forecast_bias_rel`` of
    :func:`~pyomo_irr.weather.horizon_weather`): 0 for member 1, which keeps the forecast, and
    ``spread_rel · z`` for members 2 … N, ``z`` evenly from +1 (member 2, the driest: ETo
    times ``1 + s``, rain times ``1 − s``) to −1 (member N, the wettest; for N = 2 the one
    member is the driest) — the extremes of an uncertain parameter as branches of multi-stage
    MPC (Lucia, Finkler & Engell 2013), here the forecast's error.

    Examples
    --------
    >>> member_forecast_biases(3, 0.2).tolist()
    [0.0, 0.2, -0.2]
    """
    biases = np.zeros(max(members, 1))
    if members >= 2:
        biases[1:] = spread_rel * np.linspace(1.0, -1.0, members - 1)  # N = 2: [1.0]
    return biases


def check_member_years(scenario: Scenario, members: int, horizon_days: int) -> None:
    """Raise :class:`~pyomo_irr.errors.InputError` naming ``ensemble_members`` unless the
    weather record holds the season's days (and a horizon beyond) of each of the ``members``
    years before the season (cheap: run before the reduction)."""
    if members == 0:
        return
    dates = pd.date_range(scenario.season_start,
                          periods=scenario.config.weather.season_days + horizon_days)
    for k in sorted({1, members}):  # the latest days (k = 1) and the earliest (k = N)
        past_year_weather(scenario.weather, dates, k)


def _season_climatology(scenario: Scenario) -> pd.DataFrame | None:
    """Day-of-year climatology of the years before the season (None without a full year)."""
    try:
        return climatology(scenario.weather, before=scenario.season_start)
    except InputError:
        log.warning("less than a year of weather before the season: climatology beyond the "
                    "forecast uses the realised weather")
        return None


@dataclass
class _LoopState:
    """Everything the loop carries from one decision to the next (checkpointed)."""

    t_s: float
    heads_m: FloatArray
    ponding_m: FloatArray
    horizon: int = 0
    events: list[IrrigationEvent] = field(default_factory=list)
    planned_interval_days: list[float | None] = field(default_factory=list)
    times_s: list[FloatArray] = field(default_factory=list)
    root_heads_m: list[FloatArray] = field(default_factory=list)
    balance: dict[str, float] = field(default_factory=dict)
    duals: list[pd.DataFrame] = field(default_factory=list)
    solver_failures: int = 0
    fallbacks: int = 0
    plans_corrected: int = 0
    horizons: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0

    def to_data(self) -> tuple[dict[str, Any], dict[str, FloatArray]]:
        """JSON data and arrays of the state (trajectories and duals joined into one piece)."""
        duals = pd.concat(self.duals, ignore_index=True) if self.duals else pd.DataFrame()
        meta = {"t_s": self.t_s, "horizon": self.horizon,
                "events": [[e.start_s, e.duration_s, list(e.rate_m_per_s)] for e in self.events],
                "planned_interval_days": self.planned_interval_days, "balance": self.balance,
                "solver_failures": self.solver_failures, "fallbacks": self.fallbacks,
                "plans_corrected": self.plans_corrected, "horizons": self.horizons,
                "wall_s": self.wall_s,
                "duals_columns": list(duals.columns)}
        arrays = {"heads_m": self.heads_m, "ponding_m": self.ponding_m,
                  "times_s": _joined(self.times_s, (0,)),
                  "root_heads_m": _joined(self.root_heads_m, (0, 0))}
        for name in duals.columns:
            column = duals[name]
            arrays[f"duals.{name}"] = (column.to_numpy(str) if column.dtype == object
                                       else column.to_numpy())
        return meta, arrays

    @classmethod
    def from_data(cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> _LoopState:
        """Inverse of :meth:`to_data` (KeyError, TypeError or ValueError if malformed)."""
        columns = meta["duals_columns"]
        duals = pd.DataFrame({name: arrays[f"duals.{name}"] for name in columns})
        times, heads = arrays["times_s"], arrays["root_heads_m"]
        return cls(
            t_s=float(meta["t_s"]), heads_m=np.asarray(arrays["heads_m"], dtype=float),
            ponding_m=np.asarray(arrays["ponding_m"], dtype=float),
            horizon=int(meta["horizon"]),
            events=[IrrigationEvent(float(start), float(duration), tuple(rates))
                    for start, duration, rates in meta["events"]],
            planned_interval_days=list(meta["planned_interval_days"]),
            times_s=[times] if times.size else [], root_heads_m=[heads] if times.size else [],
            balance={str(k): float(v) for k, v in meta["balance"].items()},
            duals=[duals] if columns else [], solver_failures=int(meta["solver_failures"]),
            fallbacks=int(meta["fallbacks"]),
            plans_corrected=int(meta.get("plans_corrected", 0)), horizons=list(meta["horizons"]),
            wall_s=float(meta["wall_s"]))


def _joined(chunks: list[FloatArray], empty_shape: tuple[int, ...]) -> FloatArray:
    """The chunks of a trajectory as one array."""
    return np.concatenate(chunks) if chunks else np.empty(empty_shape)


@dataclass(frozen=True)
class SeasonResult:
    """A finished (or interrupted) season.

    Attributes
    ----------
    controller : str
    events : list of IrrigationEvent
    planned_interval_days : list of float or None
    times_s : ndarray, shape (T,)
    root_heads_m : ndarray, shape (T, n_root_nodes)
    duals : pandas.DataFrame
        ``constraint, time_s, index, value, member, horizon, start_day`` of every solved
        horizon (``member``: :attr:`~pyomo_irr.scheduler.HorizonPlan.duals`).
    horizons : pandas.DataFrame
        One row per decision: time, status, iterations, solve time, objective.
    summary : dict
        The ``summary.json`` figures (see :func:`season_summary`).
    complete : bool
        ``False`` when stopped early by ``max_horizons``.
    final_heads_m : ndarray, shape (n,)
        The plant's heads of every node where the run stopped (m).
    """

    controller: str
    events: list[IrrigationEvent]
    planned_interval_days: list[float | None]
    times_s: FloatArray
    root_heads_m: FloatArray
    duals: pd.DataFrame
    horizons: pd.DataFrame
    summary: dict[str, Any]
    complete: bool
    final_heads_m: FloatArray


def _config_digest(scenario: Scenario) -> str:
    """Fingerprint of the validated config (overrides such as a shorter season included)."""
    return hashlib.sha256(repr(scenario.config).encode("utf-8")).hexdigest()


def _split_arrays(value: Any, prefix: str, arrays: dict[str, np.ndarray]) -> Any:
    """``value`` with every ndarray moved into ``arrays`` (key ``prefix.path``) and replaced by
    ``{"__array__": key}``."""
    if isinstance(value, np.ndarray):
        arrays[prefix] = value
        return {"__array__": prefix}
    if isinstance(value, Mapping):
        return {str(k): _split_arrays(v, f"{prefix}.{k}", arrays) for k, v in value.items()}
    return value


def _join_arrays(value: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    """Inverse of :func:`_split_arrays`."""
    if isinstance(value, dict):
        if set(value) == {"__array__"}:
            return arrays[value["__array__"]]
        return {k: _join_arrays(v, arrays) for k, v in value.items()}
    return value


def save_checkpoint(path: Path, scenario: Scenario, controller: Controller,
                    state: _LoopState) -> None:
    """Write the loop and controller state to ``path`` atomically, as data only.

    One ``.npz`` file (:func:`pyomo_irr.io.write_data_bundle`): a JSON part with the format
    number, the package version, a fingerprint of the validated config, the controller's name,
    the loop's scalars, events and per-decision rows and the controller's JSON data; arrays for
    the heads, ponded depths, root-zone trajectory, duals and the controller's arrays
    (``controller.<key>``). Nothing in it is code: reading it never runs anything.
    """
    meta, arrays = state.to_data()
    payload = {"format": CHECKPOINT_FORMAT, "pyomo_irr_version": __version__,
               "config_sha256": _config_digest(scenario), "controller": controller.name,
               "state": meta,
               "controller_state": _split_arrays(controller.state(), "controller", arrays)}
    write_data_bundle(path, payload, arrays)


def read_checkpoint(path: Path, scenario: Scenario, controller_name: str
                    ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The JSON part and arrays of a checkpoint, checked to belong to this run.

    Cheap (nothing is built), so the command line calls it before any work when resuming.

    Raises
    ------
    InputError
        No checkpoint; an old pickled checkpoint; a damaged or foreign file; another
        checkpoint format; a config changed since; another controller.
    """
    old = path.with_name(OLD_CHECKPOINT_NAME)
    if not path.exists() and old.is_file():
        raise InputError("an old checkpoint format (pickle), which this version does not read "
                         "(it could run code); start anew without --resume", source=old)
    if not path.exists():
        raise InputError("no checkpoint to resume from", source=path)
    payload, arrays = read_data_bundle(path)
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"checkpoint format {payload.get('format')!r} (pyomo_irr "
                         f"{payload.get('pyomo_irr_version')}), this version reads format "
                         f"{CHECKPOINT_FORMAT}; start anew without --resume", source=path)
    if payload.get("config_sha256") != _config_digest(scenario):
        raise InputError("the config changed since the checkpoint was written; start anew "
                         "without --resume", source=path)
    if payload.get("controller") != controller_name:
        raise InputError(f"checkpoint is of controller {payload.get('controller')!r}, not "
                         f"{controller_name!r}", source=path)
    return payload, arrays


def load_checkpoint(path: Path, scenario: Scenario, controller: Controller) -> _LoopState:
    """Read :func:`save_checkpoint`'s file (:func:`read_checkpoint`), restore the controller
    and return the loop state.

    Raises
    ------
    InputError
        As :func:`read_checkpoint`, and for a state that is incomplete or does not fit the field.
    """
    payload, arrays = read_checkpoint(path, scenario, controller.name)
    try:
        state = _LoopState.from_data(payload["state"], arrays)
        controller_state = _join_arrays(payload["controller_state"], arrays)
        _check_shapes(state, scenario)
        controller.restore(controller_state)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"damaged checkpoint ({type(exc).__name__}: {exc}); start anew "
                         "without --resume", source=path) from None
    return state


def _check_shapes(state: _LoopState, scenario: Scenario) -> None:
    """ValueError unless the state's arrays fit the scenario's field."""
    n_root = scenario.root_nodes().size
    times = state.times_s[0] if state.times_s else np.empty(0)
    heads = state.root_heads_m[0] if state.root_heads_m else np.empty((0, n_root))
    expected = {"heads_m": (state.heads_m.shape, (scenario.grid.n,)),
                "ponding_m": (state.ponding_m.shape, (scenario.grid.n_surface,)),
                "root_heads_m": (heads.shape, (times.size, n_root))}
    for name, (shape, want) in expected.items():
        if shape != want:
            raise ValueError(f"{name} has shape {shape}, expected {want}")
    if not 0.0 <= state.t_s <= scenario.season_s:
        raise ValueError(f"time {state.t_s} s is outside the season")


def run_season(
    scenario: Scenario,
    controller: Controller,
    *,
    checkpoint_dir: Path | None = None,
    resume: bool = False,
    max_horizons: int | None = None,
    progress: bool = True,
    on_decision: Callable[[int, Decision], None] | None = None,
) -> SeasonResult:
    """Run the season in closed loop against the full-order plant.

    Parameters
    ----------
    scenario : Scenario
    controller : Controller
    checkpoint_dir : Path, optional
        Where ``checkpoint.npz`` is written after every decision (:func:`save_checkpoint`).
    resume : bool, default=False
        Continue from ``checkpoint_dir/checkpoint.npz`` (:func:`load_checkpoint`).
    max_horizons : int, optional
        Stop after this many decisions in this call (the season can be resumed).
    progress : bool, default=True
        Show a progress bar of simulated days.
    on_decision : callable, optional
        Called with the decision index and the decision (for logging or tests).
    """
    from tqdm import tqdm

    season_s = scenario.season_s
    plant_settings = scenario.simulation_settings()
    checkpoint = None if checkpoint_dir is None else Path(checkpoint_dir) / CHECKPOINT_NAME
    if checkpoint is not None:
        for stale in remove_stale_temporaries(checkpoint):
            log.info("removed %s, left by an interrupted checkpoint write", stale)
    if resume:
        if checkpoint is None:
            raise InputError("resume needs a checkpoint directory", column="checkpoint_dir")
        state = load_checkpoint(checkpoint, scenario, controller)
        log.info("resuming %s at day %.2f (decision %d)", controller.name,
                 state.t_s / SECONDS_PER_DAY, state.horizon)
    else:
        state = _LoopState(0.0, scenario.h0_m.copy(), np.zeros(scenario.grid.n_surface),
                           balance={k: 0.0 for k in ("storage_change", "error", "scale",
                                                     *FLUX_NAMES)})
    seed = scenario.config.closedloop.seed
    noise_m = scenario.config.closedloop.measurement_noise_m
    root_nodes = scenario.root_nodes()
    bar = tqdm(total=round(season_s / SECONDS_PER_DAY, 2), unit="day", disable=not progress,
               desc=f"season ({controller.name})", initial=round(state.t_s / SECONDS_PER_DAY, 2))
    done_here = 0
    try:
        while state.t_s < season_s * (1 - 1e-12) and (max_horizons is None
                                                      or done_here < max_horizons):
            wall0 = time.perf_counter()
            # One generator per decision, so a resumed season draws the same noise.
            measure_rng = np.random.default_rng((seed, _MEASUREMENT_STREAM, state.horizon))
            measured = state.heads_m + (measure_rng.normal(0.0, noise_m, state.heads_m.size)
                                        if noise_m > 0 else 0.0)
            decision = controller.decide(state.t_s, measured)
            if on_decision is not None:
                on_decision(state.horizon, decision)
            events = []
            if decision.rates_m_per_s is not None:
                events = [IrrigationEvent(state.t_s, decision.irrigation_s,
                                          tuple(decision.rates_m_per_s))]
            t_end = min(state.t_s + decision.irrigation_s + max(decision.wait_s, 60.0), season_s)
            run_plant = partial(simulate, scenario.model, state.heads_m, events,
                                scenario.forcing, pivot=scenario.pivot, t_start_s=state.t_s,
                                ponding0_m=state.ponding_m, settings=plant_settings)
            trajectory = run_plant(t_end)
            record_rng = np.random.default_rng((seed, _RECORD_STREAM, state.horizon))
            interrupt_s = controller.interrupt_s(
                state.t_s, decision, trajectory.times_s, trajectory.heads_m
                + (record_rng.normal(0.0, noise_m, trajectory.heads_m.shape)
                   if noise_m > 0 else 0.0))
            if interrupt_s is not None:
                log.info("day %.2f: the field is behind the plan of day %.2f; deciding again",
                         interrupt_s / SECONDS_PER_DAY, state.t_s / SECONDS_PER_DAY)
                # Run again to the cut rather than truncate the record: its outputs are
                # interpolated inside the integrator's steps, an end point is not.
                t_end = interrupt_s
                trajectory = run_plant(t_end)
            controller.observe(trajectory.times_s, trajectory.heads_m, events)
            _record(state, decision, events, trajectory, root_nodes,
                    interrupted=interrupt_s is not None)
            state.wall_s += time.perf_counter() - wall0
            bar.n = round(t_end / SECONDS_PER_DAY, 2)
            bar.refresh()
            state.t_s = t_end
            state.horizon += 1
            done_here += 1
            if checkpoint is not None:
                save_checkpoint(checkpoint, scenario, controller, state)
    finally:
        bar.close()
    return _result(scenario, controller, state, complete=state.t_s >= season_s * (1 - 1e-12))


def _record(state: _LoopState, decision: Decision, events: list[IrrigationEvent],
            trajectory: Any, root_nodes: NDArray[np.int64], interrupted: bool) -> None:
    if events:
        state.events.extend(events)
        state.planned_interval_days.append(decision.planned_interval_days)
    skip = 1 if state.times_s else 0  # the first output repeats the previous chunk's last
    state.times_s.append(trajectory.times_s[skip:])
    state.root_heads_m.append(trajectory.heads_m[skip:, root_nodes])
    state.heads_m = trajectory.final_heads_m.copy()
    state.ponding_m = trajectory.final_ponding_m.copy()
    balance = trajectory.water_balance()
    for key in ("storage_change", "error", *FLUX_NAMES):
        state.balance[key] += balance[key]
    state.balance["scale"] += abs(balance["storage_change"]) + sum(
        abs(balance[k]) for k in FLUX_NAMES if k != "infiltration")
    state.solver_failures += int(decision.solver_failed)
    state.fallbacks += int(decision.fallback)
    state.plans_corrected += int(decision.plan_corrected)
    plan = decision.plan
    row = {"horizon": state.horizon, "start_day": state.t_s / SECONDS_PER_DAY,
           "irrigated": bool(events), "solver_failed": decision.solver_failed,
           "fallback": decision.fallback, "plan_corrected": decision.plan_corrected,
           "replanned": decision.replanned, "interrupted": interrupted}
    if plan is not None:
        row.update(status=plan.status, attempt=plan.attempt, iterations=plan.iterations,
                   solve_wall_s=plan.wall_s,
                   initialise_s=plan.initialise_s, ipopt_s=plan.ipopt_s,
                   objective=plan.objective, dry_down_days=plan.dry_down_s / SECONDS_PER_DAY,
                   yield_deficiency_predicted=plan.yield_deficiency,
                   max_lower_slack_m=plan.max_lower_slack_m,
                   max_upper_slack_m=plan.max_upper_slack_m,
                   **{column: (0.0 if margin is None else float(np.max(margin)))
                      for column, margin in (
                          ("max_zone_margin_m", decision.zone_margin_m),
                          ("max_start_margin_m", decision.start_margin_m),
                          ("max_start_drift_m_per_day", decision.start_drift_m_per_day))},
                   **{f"min_head_ring_{k + 1}_m": float(h)
                      for k, h in enumerate(plan.ring_min_head_m)})
        if len(plan.dry_down_s_members) > 1:
            row.update(cautious_member=plan.member,
                       **{f"dry_down_days_member_{k + 1}": float(t) / SECONDS_PER_DAY
                          for k, t in enumerate(plan.dry_down_s_members)})
        if plan.duals is not None and len(plan.duals):
            state.duals.append(plan.duals.assign(horizon=state.horizon,
                                                 start_day=state.t_s / SECONDS_PER_DAY))
    state.horizons.append(row)


def _step_lengths_s(times_s: FloatArray) -> FloatArray:
    """Length of the output step ending at each time (s; 0 for the first)."""
    return np.diff(times_s, prepend=times_s[0]) if times_s.size else times_s


def hours_where(times_s: FloatArray, mask: NDArray[np.bool_]) -> float:
    """Hours of the output steps that end where ``mask`` holds (the summary's hours outside a
    zone)."""
    return float(np.sum(_step_lengths_s(times_s)[mask]) / SECONDS_PER_HOUR)


def season_summary(scenario: Scenario, controller: str, events: list[IrrigationEvent],
                   times_s: FloatArray, root_heads_m: FloatArray, balance: dict[str, float],
                   solver_failures: int, fallbacks: int, plans_corrected: int,
                   wall_s: float) -> dict[str, Any]:
    """The ``summary.json`` figures of a season.

    ``total_water_mm`` is the scheduled volume over the field area, every event whole;
    ``water_in_season_mm`` what the field received before the season's end (less, when the
    last event runs past it), the term that closes the water balance with ``rain_mm``,
    ``transpiration_mm``, ``evaporation_mm``, ``drainage_mm``, ``runoff_mm`` and
    ``storage_change_mm``; ``yield_deficiency`` the
    FAO-33 relative yield loss from the plant's root-zone heads,
    ``Ky Σ_k (1 − mean_i α(h_i(t_k))) Δt_k / t_season`` with the exact Feddes α at the day's
    potential transpiration; hours outside a zone count the time the root zone's lowest
    (highest) head is below (above) the limit. ``transpiration_mm`` is the plant's root uptake
    over the whole profile, against ``potential_transpiration_mm`` (``∫ Tp dt``): roots below
    the zone's layers that dry out transpire less without showing in the yield deficiency.
    """
    g, zone = scenario.grid, scenario.config.zone
    area = float(g.surface_area.sum())
    ring_area = np.bincount(g.ring[g.surface_nodes], g.surface_area, minlength=g.nr)
    volume = sum(float(np.dot(e.depth_m(), ring_area)) for e in events)
    dt = _step_lengths_s(times_s)
    tp = scenario.forcing.tp_m_per_s[scenario.forcing.day_index(times_s)]
    alpha = scenario.crop.feddes_alpha(root_heads_m, tp[:, None])
    yield_def = scenario.crop.yield_deficiency(alpha.mean(axis=1), dt, scenario.season_s)
    low = root_heads_m.min(axis=1)
    high = root_heads_m.max(axis=1)

    def hours(mask: NDArray[np.bool_]) -> float:
        return hours_where(times_s, mask)

    starts = np.array([e.start_s for e in events]) / SECONDS_PER_DAY
    return {
        "controller": controller,
        "n_events": len(events),
        "mean_interval_days": float(np.mean(np.diff(starts))) if len(events) > 1 else None,
        "total_water_mm": volume / area * MM_PER_M,
        "water_in_season_mm": balance["irrigation"] / area * MM_PER_M,
        "yield_deficiency": yield_def,
        "min_root_head_m": float(low.min()),
        "max_root_head_m": float(high.max()),
        "hours_below_lower_zone": hours(low < zone.actual_m[0]),
        "hours_above_upper_zone": hours(high > zone.actual_m[1]),
        "hours_below_conservative_zone": hours(low < zone.conservative_m[0]),
        "hours_above_conservative_zone": hours(high > zone.conservative_m[1]),
        "mass_balance_rel_error": abs(balance["error"]) / balance["scale"]
        if balance["scale"] > 0 else 0.0,
        "transpiration_mm": balance["uptake"] / area * MM_PER_M,
        "potential_transpiration_mm": scenario.forcing.total_m(
            "tp_m_per_s", 0.0, float(times_s[-1]) if times_s.size else 0.0) * MM_PER_M,
        "evaporation_mm": balance["evaporation"] / area * MM_PER_M,
        "rain_mm": balance["rain"] / area * MM_PER_M,
        "storage_change_mm": balance["storage_change"] / area * MM_PER_M,
        "drainage_mm": balance["drainage"] / area * MM_PER_M,
        "runoff_mm": balance["runoff"] / area * MM_PER_M,
        "solver_failures": solver_failures,
        "fallbacks": fallbacks,
        "plans_corrected": plans_corrected,
        "ensemble_members": scenario.config.weather.ensemble_members if controller == "mpc"
        else 0,
        "wall_s": wall_s,
    }


def _result(scenario: Scenario, controller: Controller, state: _LoopState,
            complete: bool) -> SeasonResult:
    times = np.concatenate(state.times_s) if state.times_s else np.empty(0)
    heads = (np.concatenate(state.root_heads_m) if state.root_heads_m
             else np.empty((0, scenario.root_nodes().size)))
    duals = (pd.concat(state.duals, ignore_index=True) if state.duals
             else pd.DataFrame(columns=["constraint", "time_s", "index", "value", "member",
                                        "horizon", "start_day"]))
    summary = season_summary(scenario, controller.name, state.events, times, heads,
                             state.balance, state.solver_failures, state.fallbacks,
                             state.plans_corrected, state.wall_s)
    return SeasonResult(controller.name, list(state.events), list(state.planned_interval_days),
                        times, heads, duals, pd.DataFrame(state.horizons), summary, complete,
                        state.heads_m.copy())


CONTROLLER_NAMES = ("mpc", "fixed", "mad")
"""The controllers of :func:`make_controller`: the optimiser, the fixed calendar, the MAD rule."""


def make_controller(scenario: Scenario, name: str = "mpc",
                    reduced_model: ReducedOrderModel | None = None) -> Controller:
    """The controller ``name`` (one of :data:`CONTROLLER_NAMES`) for ``scenario``.

    The optimiser's settings are checked before its reduced model is built (from a snapshot
    run of the scenario's full model, :func:`~pyomo_irr.reduction.build_reduced_model`) unless
    ``reduced_model`` is given.

    Raises
    ------
    InputError
        An unknown name, or optimiser settings the scheduler refuses.
    """
    if name == "fixed":
        return FixedCalendarController(scenario)
    if name == "mad":
        return MadController(scenario)
    if name != "mpc":
        raise InputError(f"unknown controller {name!r}; one of {', '.join(CONTROLLER_NAMES)}",
                         column="controller")
    settings = scenario.scheduler_settings()  # checked before the reduction runs
    check_member_years(scenario, settings.ensemble_members, settings.n_weather_days)
    if reduced_model is None:
        from pyomo_irr.reduction import build_reduced_model

        log.info("building the reduced model from a snapshot run")
        reduced_model = build_reduced_model(scenario)
        log.info("reduced model: %d states (from %d)", reduced_model.r, scenario.grid.n)
    return RecedingHorizonController(scenario, reduced_model)
