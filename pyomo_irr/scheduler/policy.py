"""The solve policy: :class:`HorizonScheduler` builds the horizon model once and, for each new
state and forecast, writes the data, initialises from a simulation and solves, with retries.

Attempts: (1) the warm start, the previous solution from the measured state
(:mod:`~pyomo_irr.scheduler.warmstart`), when there is one; (2) the cold start, a simulation
under the default guess (mid rates, ``T = Tub/3``) with ``mu_init =`` :data:`RETRY_MU_INIT`;
where neither converged, two retries, both run and the converged point with the lower
objective kept, as they reach different local optima: (3) the dry-down start, as (2) with
``T`` the dry-down until the driest output reaches the conservative lower limit
(:func:`~pyomo_irr.scheduler.initialisation.dry_down_guess_s`), a start near the optimum's
``T`` where the fixed guess is days off (a forecast of rain); (4) the adaptive barrier: as (2)
with IPOPT's adaptive barrier update (:data:`ADAPTIVE_BARRIER_OPTIONS`) and ``tol =
settings.retry_tol``, another path from the same start where the monotone one has stalled.
The attempts share one budget per horizon (``settings.max_iterations`` IPOPT iterations and
``settings.max_wall_s`` seconds of IPOPT: the warm start gets
``settings.warm_start_max_iterations``, the cold and dry-down starts a third each, the
adaptive barrier the rest), so retries never exceed it. A converged warm start whose dry-down
is shorter than ``settings.cold_check_below_s`` is solved from the cold start too and the
lower objective kept (a warm start can stay at a short-``T`` local optimum). A failure of all
attempts is returned as a plan with ``success=False``. Only a failed initialisation
(:class:`~pyomo_irr.errors.SolverError`) is caught; anything else, a ``KeyboardInterrupt``
included, propagates out of :meth:`HorizonScheduler.solve` at once.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pyomo.environ as pyo
from numpy.typing import ArrayLike, NDArray
from pyomo.opt import TerminationCondition

import pyomo_irr.solvers  # noqa: F401  (registers SolverFactory("cyipopt_nl_persistent"))
from pyomo_irr.crop import Crop
from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.forcing import Forcing
from pyomo_irr.reduction import ReducedOrderModel
from pyomo_irr.scheduler.formulation import (
    MIN_DRIFT_M_PER_DAY,
    WEATHER_NAMES,
    WEIGHT_NAMES,
    HorizonProblem,
    build_horizon_model,
    model_crop,
)
from pyomo_irr.scheduler.initialisation import dry_down_guess_s, initialise, simulate
from pyomo_irr.scheduler.plan import HorizonPlan, SolveRecord, read_plan
from pyomo_irr.scheduler.settings import (
    DEFAULT_SOLVER_OPTIONS,
    STRUCTURAL_FIELDS,
    SchedulerSettings,
)
from pyomo_irr.scheduler.warmstart import SolutionLayout, can_shift, warm_state, write_warm_start
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S, SECONDS_PER_DAY

__all__ = ["MULTIPLIER_OPTIONS", "RETRY_MU_INIT", "SHIFTED_OPTIONS", "HorizonScheduler"]

FloatArray = NDArray[np.float64]
Guess = tuple[FloatArray, FloatArray, float]
"""Segment-1 rates (m/s), segment-3 rates (m/s) and ``T`` (s) to initialise from."""
Fixed = tuple[FloatArray | None, FloatArray | None, float | None]
"""Held segment-1 rates, segment-3 rates (m/s) and ``T`` (s); None where free."""
logger = logging.getLogger(__name__)

RETRY_MU_INIT = 1e-4
"""IPOPT ``mu_init`` of the retries: a start from a simulation is nearly feasible, and a small
initial barrier keeps IPOPT near it (measured: converged from starts where 0.1 did not)."""
ADAPTIVE_BARRIER_OPTIONS: dict[str, Any] = {"mu_strategy": "adaptive"}
"""IPOPT options of the last attempt, over the cold start's: the barrier parameter follows
the iterate (Nocedal, Wächter & Waltz 2009) instead of Fiacco–McCormick's monotone decrease.
On scenario 3 the monotone cold start of one horizon had not converged after 250 iterations
(489 with no limit); from the same start the adaptive update converged in 109 (106 to
``retry_tol``)."""
SHIFTED_OPTIONS: dict[str, Any] = {"mu_init": 1e-4}
"""IPOPT options of a start from the previous primal solution only (a warm state
without multipliers), which is near the optimum: a small initial barrier keeps IPOPT there."""
MULTIPLIER_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes", "mu_init": 1e-9, "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9}
"""IPOPT options of a start from the previous solution with its multipliers: IPOPT
takes the multipliers as they are, pushed off their bounds by at most 1e-9, and starts at a
barrier near the previous solution's (measured on six scenario-1 re-solves: 181 iterations
and half the IPOPT time of the primal-only start; with 1e-6 for all three, 159 iterations
but 1.5x the IPOPT time)."""


class HorizonScheduler:
    """Build the horizon model once and solve it for each new state and forecast.

    Parameters
    ----------
    reduced_model : ReducedOrderModel
    crop : Crop, optional
        The crop of ``reduced_model.full_model`` (its rhs computes the uptake with it, the
        yield deficiency must use the same); default that crop. Another crop raises
        :class:`~pyomo_irr.errors.InputError` naming ``crop``.
    settings : SchedulerSettings, optional
        Defaults of :class:`SchedulerSettings`. Data-only fields (weights, zones, bounds,
        solver options) may be changed later through :attr:`settings`.

    Attributes
    ----------
    model : pyomo.environ.ConcreteModel
        The model of :func:`build_horizon_model`.
    build_s : float
        Time to build and discretise it (s).
    last_plan : HorizonPlan or None
        Previous successful plan, used as the warm start.
    """

    def __init__(self, reduced_model: ReducedOrderModel, crop: Crop | None = None,
                 settings: SchedulerSettings | None = None) -> None:
        crop = model_crop(reduced_model, crop)
        settings = SchedulerSettings() if settings is None else settings
        tic = time.perf_counter()
        model = build_horizon_model(reduced_model, crop, settings)
        self.build_s = time.perf_counter() - tic
        self._problem = HorizonProblem(model, reduced_model, crop, settings)
        self._last_plan: HorizonPlan | None = None
        self._warm_start: dict[str, FloatArray] = {}
        self._layout = SolutionLayout.of(model)
        self._solver = pyo.SolverFactory("cyipopt_nl_persistent")
        self._solver.set_instance(model)

    @property
    def model(self) -> pyo.ConcreteModel:
        """The horizon model (:func:`build_horizon_model`)."""
        return self._problem.model

    @property
    def reduced_model(self) -> ReducedOrderModel:
        """The reduced model the horizon model was built from."""
        return self._problem.reduced_model

    @property
    def crop(self) -> Crop:
        """The crop of the reduced model's full model (uptake and yield deficiency)."""
        return self._problem.crop

    @property
    def last_plan(self) -> HorizonPlan | None:
        """The previous successful plan of this scheduler (None after a restore)."""
        return self._last_plan

    @last_plan.setter
    def last_plan(self, plan: HorizonPlan | None) -> None:
        self._last_plan = plan
        self._warm_start = {} if plan is None else \
            warm_state(self._problem, self._layout, plan, None)

    @property
    def settings(self) -> SchedulerSettings:
        """The settings; assigning new ones may change data fields only."""
        return self._problem.settings

    @settings.setter
    def settings(self, new: SchedulerSettings) -> None:
        old = self._problem.settings
        changed = [name for name in STRUCTURAL_FIELDS if getattr(new, name) != getattr(old, name)]
        if changed:
            raise InputError(f"{changed} shape the model; build a new HorizonScheduler",
                             column=changed[0])
        self._problem = dataclasses.replace(self._problem, settings=new)

    def warm_start_state(self) -> dict[str, FloatArray]:
        """What the next solve's warm start depends on, as arrays (empty without a last plan).

        ``rates_m_per_s`` (segment-1 rates, m/s), ``dry_down_s`` (``T``, s, shape ()) and,
        after a solve given ``start_s``, the previous trajectory
        (:data:`~pyomo_irr.scheduler.warmstart.TRAJECTORY_KEYS`: its start on the season's
        clock, grid times, cluster heads and segment-3 rates) from which the next solve
        starts (:mod:`~pyomo_irr.scheduler.warmstart`).
        """
        return {key: np.array(value, dtype=float) for key, value in self._warm_start.items()}

    def restore_warm_start(self, state: Mapping[str, FloatArray]) -> None:
        """Restore what :meth:`warm_start_state` returned (an empty mapping clears it)."""
        self._last_plan = None
        self._warm_start = {key: np.array(value, dtype=float) for key, value in state.items()}

    def simulate(self, heads0: ArrayLike, rates_m_per_s: ArrayLike,
                 next_rates_m_per_s: ArrayLike, dry_down_s: float,
                 times_s: ArrayLike | None = None, rtol: float = 1e-8,
                 atol: float = 1e-10, member: int = 0,
                 forcing: Forcing | Sequence[Forcing] | None = None, t0_s: float = 0.0
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Integrate the reduced model over the horizon with scipy (BDF) under given inputs.

        Uses the weather held by the model (set by the last :meth:`solve`, or by ``forcing``)
        and the same smooth Feddes α and weather blending as the Pyomo model, so at a
        solution the two differ only by the collocation error.

        Parameters
        ----------
        heads0 : array_like, shape (r,)
            Initial cluster heads (m).
        rates_m_per_s, next_rates_m_per_s : array_like, shape (nr,)
            Rates of segments 1 and 3 (m/s).
        dry_down_s : float
            ``T`` (s).
        times_s : array_like, optional
            Output times from the horizon start (s, sorted); default the collocation grid.
        rtol, atol : float
            Tolerances of :func:`scipy.integrate.solve_ivp`.
        member : int, default=0
            Weather member (model index, 0 … n_members − 1) whose weather is used.
        forcing : Forcing or sequence of Forcing, optional
            Weather to write into the model first, as :meth:`solve` does with its
            ``forcing`` and ``t0_s`` (the initial heads too): a plan can be simulated before
            any solve, or under other weather. Default: the weather the model holds.
        t0_s : float, default=0.0
            With ``forcing``: the horizon's start on the forcing's clock (s), as in :meth:`solve`.

        Returns
        -------
        times_s : ndarray, shape (N,)
        heads_m : ndarray, shape (N, r)
        yield_deficiency : ndarray, shape (N,)
        """
        if forcing is not None:
            self._set_data(self._check_heads(heads0), forcing, t0_s)
        return simulate(self._problem, heads0, rates_m_per_s, next_rates_m_per_s, dry_down_s,
                        times_s, rtol, atol, member)

    # -- solve -------------------------------------------------------------------------------
    def solve(
        self,
        heads0: ArrayLike,
        forcing: Forcing | Sequence[Forcing],
        t0_s: float = 0.0,
        *,
        fix_rates_m_per_s: ArrayLike | None = None,
        fix_next_rates_m_per_s: ArrayLike | None = None,
        fix_dry_down_s: float | None = None,
        max_dry_down_s: float | None = None,
        start_s: float | None = None,
        actual_margin_m: ArrayLike | None = None,
        next_start_margin_m: ArrayLike | None = None,
        next_start_drift_m_per_day: ArrayLike | None = None,
    ) -> HorizonPlan:
        """Solve one horizon from the current cluster heads and the forecast.

        Attempts (module docstring): (1) with ``start_s`` and a previous solution, start from
        it, its heads moved to ``heads0`` (every weather member's); (2) start from a
        simulation under the default guess (mid rates, ``T = Tub/3``) with ``mu_init =``
        :data:`RETRY_MU_INIT`; where neither converged, both (3) as (2) with ``T`` from the
        simulated dry-down and (4) as (2) with IPOPT's adaptive barrier and ``tol =
        settings.retry_tol``, the lower converged objective kept; within one budget of
        ``settings.max_iterations`` iterations and ``settings.max_wall_s`` seconds
        (:meth:`_limits`). A converged warm start with ``T`` below
        ``settings.cold_check_below_s`` is compared with (2), and the lower objective kept
        (``plan.attempt`` says which). A failure of all attempts is returned as a plan with
        ``success=False`` (never raised, never silent). An interrupt (``KeyboardInterrupt``)
        is not retried: it propagates.

        Parameters
        ----------
        heads0 : array_like, shape (r,)
            Cluster heads at the horizon start (m), e.g.
            ``reduced.head_of_cluster(reduced.project(h))``.
        forcing : Forcing or sequence of Forcing
            Daily weather on the same clock as ``t0_s`` (forecast then climatology); the day
            of horizon time ``t`` is that of ``t0_s + t``, the last day repeats. For an
            ensemble (``settings.ensemble_members`` ≥ 1) one forcing per member, in member
            order (:func:`~pyomo_irr.weather.horizon_weather` with ``member=k``), or one for
            all; the shared segment 1 takes the first member's weather (the forecast days,
            equal in all).
        t0_s : float, default=0
            Horizon start on the forcing's clock (s).
        fix_rates_m_per_s, fix_next_rates_m_per_s : array_like, shape (nr,), optional
            Hold the rates of segment 1 / 3 at these values (through equal bounds, so the
            compiled derivatives are reused), e.g. to evaluate a given plan.
        fix_dry_down_s : float, optional
            Hold ``T`` (s) at this value.
        max_dry_down_s : float, optional
            Upper bound on ``T`` (s) for this solve only, within the settings' bounds: the
            second irrigation must begin by then (the closed loop's re-plan when the plan
            check predicts stress).
        start_s : float, optional
            Horizon start on a clock shared by successive solves (s, e.g. the season's time;
            ``t0_s`` is on the forcing's clock, which moves with each forecast). Given here
            and for the previous plan, the first attempt starts from the previous solution
            (:mod:`~pyomo_irr.scheduler.warmstart`) instead of a simulation; ``start_s``
            before the previous start (an older state) starts from a simulation.
        actual_margin_m, next_start_margin_m : array_like, shape (n_outputs,), optional
            Margins (m, ≥ 0) above the actual zone's lower limit that each output must hold
            at every point and where the second irrigation starts (the end of segment 2),
            for this solve only, e.g. the closed loop's measured
            :class:`~pyomo_irr.margins.MeasuredMargins`; default 0 (the next start's default
            is ``actual_margin_m``).
        next_start_drift_m_per_day : array_like, shape (n_outputs,), optional
            How much more (m, ≥ 0) the next start's margin is per day of dry-down ``T``;
            default (and at least) :data:`~pyomo_irr.scheduler.formulation.MIN_DRIFT_M_PER_DAY`.

        Returns
        -------
        HorizonPlan
        """
        tic = time.perf_counter()
        heads0 = self._check_heads(heads0)
        if start_s is not None and not math.isfinite(start_s):
            raise InputError(f"start_s must be finite, got {start_s}", column="start_s")
        self._set_data(heads0, forcing, t0_s)
        self._set_actual_margins(actual_margin_m, next_start_margin_m,
                                 next_start_drift_m_per_day)
        try:
            fixed = self._fix(fix_rates_m_per_s, fix_next_rates_m_per_s, fix_dry_down_s)
            if max_dry_down_s is not None:
                self._bound_dry_down(max_dry_down_s)
            shift = start_s if all(f is None for f in fixed) else None
            record = self._attempts(heads0, fixed, shift)
        finally:
            self._restore_bounds()
        plan = read_plan(self._problem, record, time.perf_counter() - tic)
        if plan.success and all(f is None for f in fixed):
            self._last_plan = plan
            self._warm_start = warm_state(self._problem, self._layout, plan, start_s)
        return plan

    def _attempts(self, heads0: FloatArray, fixed: Fixed, start_s: float | None) -> SolveRecord:
        """Initialise and solve until an attempt converges, each within :meth:`_limits`
        (see :meth:`solve`): the warm start only when ``start_s`` is given and the warm state
        has a trajectory to shift, then the cold start; where neither converged, both retries
        (:meth:`_retries`). A converged warm start with a short dry-down is checked against a
        cold start (:meth:`_needs_cold_check`), and the better of the two kept."""
        attempts: list[str] = ["cold start"]
        if start_s is not None and can_shift(self._warm_start, start_s):
            attempts.insert(0, "warm start")
        log: list[dict[str, Any]] = []
        results = None
        name = ""
        for name in attempts:
            attempt = self._run_attempt(name, heads0, fixed, start_s, log)
            if attempt is None:
                continue
            results = attempt
            if _converged(results):
                break
            logger.warning("horizon solve (%s) stopped with %s", name, results.solver.message)
        success = results is not None and _converged(results)
        if success and name == "warm start" and self._needs_cold_check(fixed):
            name, results = self._cold_check(heads0, fixed, results, log)
        elif not success:
            name, results = self._retries(heads0, fixed, log, (name, results))
            success = results is not None and _converged(results)
        iterations = sum(int(entry.get("iterations", 0)) for entry in log)
        kept = [entry for entry in log if entry["attempt"] == name]
        status = f"{kept[-1]['status']} ({name})" if kept else "no attempt ran"
        return SolveRecord(success, status, name if kept else "", iterations, results, log)

    def _retries(self, heads0: FloatArray, fixed: Fixed, log: list[dict[str, Any]],
                 failed: tuple[str, Any]) -> tuple[str, Any]:
        """Where the cold start did not converge: the dry-down start (not when ``T`` is held,
        where it would repeat the cold start) and the adaptive barrier, both, and the
        converged point with the lower objective kept.

        The two reach different local optima: on the multi-year study's 1991 season (day
        20.1) the adaptive barrier failed where the dry-down start converged in 25
        iterations; on scenario 3 with the plant synchronised every 2 h (day 44.0) the
        dry-down start converged to a short dry-down (``T`` 0.02 d, J 0.450) where the
        adaptive barrier found ``T`` 5.5 d and J 0.056. Returns the kept attempt's name and
        results; where neither converged, the last attempt's (``failed`` where neither
        initialised)."""
        retries = ["dry-down start", "adaptive barrier"] if fixed[2] is None \
            else ["adaptive barrier"]
        best: tuple[str, Any, _SolutionPoint] | None = None
        last = failed
        for name in retries:
            results = self._run_attempt(name, heads0, fixed, None, log)
            if results is None:
                continue
            last = (name, results)
            if not _converged(results):
                logger.warning("horizon solve (%s) stopped with %s", name,
                               results.solver.message)
            elif best is None or float(pyo.value(self.model.objective)) < best[2].objective:
                best = (name, results, _SolutionPoint.take(self.model))
        if best is None:
            return last
        best[2].restore()  # a later attempt, even one whose start failed, wrote over it
        return best[0], best[1]

    def _run_attempt(self, name: str, heads0: FloatArray, fixed: Fixed,
                     start_s: float | None, log: list[dict[str, Any]]) -> Any:
        """Initialise and solve once, with :meth:`_options` and within :meth:`_limits` of
        ``name``; append the attempt's entry to ``log`` and return the solver's results
        (None when the initialisation failed)."""
        s = self.settings
        max_iter, max_wall_s = self._limits(name)
        t_init = time.perf_counter()
        shift = ""
        try:
            if name == "warm start":
                assert start_s is not None  # a warm start needs the clock
                shift = write_warm_start(self._problem, self._layout, self._warm_start,
                                         start_s, heads0)
            else:
                initialise(self._problem, heads0, *self._guess(name, heads0, fixed))
        except SolverError as error:
            logger.warning("horizon initialisation (%s) failed: %s", name, error)
            log.append({"attempt": name, "status": f"initialisation failed: {error}"})
            return None
        initialise_s = time.perf_counter() - t_init
        shift_options = {"": {}, "primal": SHIFTED_OPTIONS,
                         "multipliers": MULTIPLIER_OPTIONS}[shift]
        options = {**DEFAULT_SOLVER_OPTIONS, **shift_options, **s.solver_options,
                   **self._options(name)}
        options["max_iter"] = min(int(options.get("max_iter", max_iter)), max_iter)
        options["max_wall_time"] = min(float(options.get("max_wall_time", max_wall_s)),
                                       max_wall_s)
        results = self._solver.solve(self.model, options=options)
        log.append({"attempt": name, "status": str(results.solver.message),
                    "iterations": int(results.solver.iterations),
                    "initialise_s": initialise_s, "shifted": bool(shift),
                    "multipliers": shift == "multipliers",
                    "ipopt_s": float(results.timing["ipopt_s"]),
                    "reused_build": bool(results.timing["reused_build"]),
                    "objective": float(pyo.value(self.model.objective))})
        return results

    def _needs_cold_check(self, fixed: Fixed) -> bool:
        """A warm plan's dry-down is shorter than ``settings.cold_check_below_s`` although
        ``T`` is free to be longer: a warm start can stay at a short-``T`` local optimum
        when the new forecast allows a long dry-down (scenario 3, days 6.6 and 8.1: ``T``
        0.49 and 0.85 d warm, 4.59 and 12 d cold, with a lower objective)."""
        threshold_days = self.settings.cold_check_below_s / SECONDS_PER_DAY
        members = self._problem.members
        if fixed[2] is not None or min(b.T_days.ub for b in members) <= threshold_days:
            return False
        return min(float(pyo.value(b.T_days)) for b in members) < threshold_days

    def _cold_check(self, heads0: FloatArray, fixed: Fixed, warm_results: Any,
                    log: list[dict[str, Any]]) -> tuple[str, Any]:
        """Solve from the cold start too; keep its point if it converged to a lower
        objective, else put the warm solution back. Returns the kept attempt's name and
        results."""
        warm = _SolutionPoint.take(self.model)
        results = self._run_attempt("cold check", heads0, fixed, None, log)
        if results is not None and _converged(results) \
                and float(pyo.value(self.model.objective)) < warm.objective:
            return "cold check", results
        warm.restore()
        return "warm start", warm_results

    def _options(self, attempt: str) -> dict[str, Any]:
        """IPOPT options an attempt adds to the solver's: none for the warm start (its
        own come with the shifted start); ``mu_init =`` :data:`RETRY_MU_INIT` for every
        start from a simulation; for the adaptive barrier also
        :data:`ADAPTIVE_BARRIER_OPTIONS` and ``tol = settings.retry_tol``."""
        if attempt == "warm start":
            return {}
        if attempt == "adaptive barrier":
            return {"mu_init": RETRY_MU_INIT, **ADAPTIVE_BARRIER_OPTIONS,
                    "tol": self.settings.retry_tol}
        return {"mu_init": RETRY_MU_INIT}

    def _limits(self, attempt: str) -> tuple[int, float]:
        """IPOPT ``max_iter`` and ``max_wall_time`` (s) of an attempt.

        Of ``settings.max_iterations`` (and, in the same shares, ``max_wall_s``) the warm
        start gets ``settings.warm_start_max_iterations`` (at most a quarter), the cold start
        (or the cold check of a converged warm start) and the dry-down start a third each,
        the adaptive barrier the rest, so the attempts of one horizon never exceed the
        budget. A warm start that converges does so in few iterations; one that does not is
        cut short for a cold start, which converges where the warm start wanders (scenario
        3). The limits do not depend on what an attempt used, so the IPOPT options, and with
        them the compiled solver, repeat from horizon to horizon.
        """
        s = self.settings
        warm = min(s.warm_start_max_iterations, s.max_iterations // 4)
        cold = s.max_iterations // 3
        iterations = {"warm start": warm, "cold start": cold, "cold check": cold,
                      "dry-down start": cold,
                      "adaptive barrier": s.max_iterations - 2 * cold - warm}[attempt]
        return max(iterations, 1), s.max_wall_s * iterations / s.max_iterations

    def _default_guess(self) -> Guess:
        """Mid rates and ``T = Tub/3`` of the settings (clipped to the model's bounds on
        ``T``, which a solve may have lowered)."""
        s = self.settings
        rates = np.full(self._problem.nr, 0.5 * (s.u_min_m_per_s + s.u_max_m_per_s))
        return rates, rates.copy(), self._problem.clip_dry_down_s(s.t_ub_s / 3.0)

    def _guess(self, attempt: str, heads0: FloatArray, fixed: Fixed) -> Guess:
        """The decisions a cold attempt initialises from: the default guess with the held
        decisions in place; for the dry-down start, ``T`` from
        :func:`~pyomo_irr.scheduler.initialisation.dry_down_guess_s` under segment 1's rates."""
        rates, next_rates, dry_down_s = self._apply_fixed(self._default_guess(), fixed)
        if attempt == "dry-down start":
            dry_down_s = dry_down_guess_s(self._problem, heads0, rates)
        return rates, next_rates, dry_down_s

    @staticmethod
    def _apply_fixed(guess: Guess, fixed: Fixed) -> Guess:
        """The guess with the held decisions in place of the guessed ones."""
        rates, next_rates, dry_down_s = (g if f is None else f
                                         for g, f in zip(guess, fixed, strict=True))
        return rates, next_rates, dry_down_s  # type: ignore[return-value]

    # -- data --------------------------------------------------------------------------------
    def _check_heads(self, heads0: ArrayLike) -> FloatArray:
        """``heads0`` as an array of ``r`` finite heads inside the head bounds."""
        heads = np.asarray(heads0, dtype=float)
        lower, upper = self.settings.head_bounds_m
        r = self.reduced_model.r
        if heads.shape != (r,):
            raise InputError(f"need {r} cluster heads, got shape {heads.shape}",
                             column="heads0")
        if not (np.isfinite(heads).all() and heads.min() > lower and heads.max() < upper):
            raise InputError(f"cluster heads must lie in ({lower}, {upper}) m, got "
                             f"[{heads.min():.4g}, {heads.max():.4g}]", column="heads0")
        return heads

    def _check_forcings(self, forcing: Forcing | Sequence[Forcing]) -> list[Forcing]:
        """One forcing per weather member: ``forcing`` for all, or the sequence checked."""
        n = self.settings.n_members
        forcings = [forcing] * n if isinstance(forcing, Forcing) else list(forcing) \
            if isinstance(forcing, Sequence) else []
        if len(forcings) != n or not all(isinstance(f, Forcing) for f in forcings):
            raise InputError(f"forcing must be a Forcing or {n} of them (one per weather "
                             f"member), got {type(forcing).__name__}", column="forcing")
        return forcings

    def _set_data(self, heads0: FloatArray, forcing: Forcing | Sequence[Forcing],
                  t0_s: float) -> None:
        """Write the initial heads, each member's weather window (``forcing``: one for all
        members or one each), zone, weights and bounds into the model's Params and bounds."""
        if not math.isfinite(t0_s) or t0_s < 0:
            raise InputError(f"t0_s must be finite and >= 0, got {t0_s}", column="t0_s")
        m, s = self.model, self.settings
        forcings = self._check_forcings(forcing)
        for j, h in enumerate(heads0):
            m.h0[j] = float(h)
        first_day = int(math.floor(t0_s / SECONDS_PER_DAY))
        m.clock_days = t0_s / SECONDS_PER_DAY - first_day
        for block, forcing in zip(self._problem.members, forcings, strict=True):
            window = forcing.slice(first_day, s.n_weather_days)
            for name, values in zip(WEATHER_NAMES, (window.tp_m_per_s, window.ev_m_per_s,
                                                    window.rain_m_per_s), strict=True):
                param = getattr(block, f"{name}_day")
                for d, value in enumerate(np.asarray(values) / MM_PER_DAY_TO_M_PER_S):
                    param[d] = float(value)
        _, first = self._problem.element_forcing(s.t_lb_s)[1]
        b = m.seg[1]
        for i, name in enumerate(WEATHER_NAMES):
            param = getattr(b, f"{name}_avg")
            for e in b.E:
                param[e] = float(first[e, i] / MM_PER_DAY_TO_M_PER_S)
        m.zone_lower_m, m.zone_upper_m = s.zone_m
        for name in WEIGHT_NAMES:
            getattr(m, f"Q_{name}").set_value(getattr(s, f"weight_{name}"))
        self._restore_bounds()

    def _set_actual_margins(self, everywhere_m: ArrayLike | None,
                            next_start_m: ArrayLike | None,
                            drift_m_per_day: ArrayLike | None) -> None:
        """Raise the actual lower limit per output by ``everywhere_m`` at every point and by
        ``next_start_m`` (default ``everywhere_m``) plus ``drift_m_per_day · T`` at the
        second irrigation's start."""
        m = self.model
        margins = []
        for name, values in (("actual_margin_m", everywhere_m),
                             ("next_start_margin_m", next_start_m),
                             ("next_start_drift_m_per_day", drift_m_per_day)):
            margin = np.zeros(len(m.Q)) if values is None else np.asarray(values, dtype=float)
            if (margin.shape != (len(m.Q),) or not np.all(np.isfinite(margin))
                    or margin.min() < 0):
                raise InputError(f"{name} must be {len(m.Q)} finite values >= 0, got "
                                 f"{margin.size} with minimum {np.min(margin, initial=0.0)}",
                                 column=name)
            margins.append(margin)
        if next_start_m is None:
            margins[1] = margins[0]
        lower = self.settings.report_zone_m[0]
        for q, everywhere, next_start, drift in zip(m.Q, *margins, strict=True):
            m.actual_floor_m[q] = lower + float(everywhere)
            m.next_start_floor_m[q] = lower + float(next_start)
            m.next_start_drift_m_per_day[q] = max(float(drift), MIN_DRIFT_M_PER_DAY)

    def _fix(self, rates: ArrayLike | None, next_rates: ArrayLike | None,
             dry_down_s: float | None) -> Fixed:
        """Clamp the bounds of the given decisions; return the held values (m/s, s)."""
        m, s = self.model, self.settings
        nr = self._problem.nr
        members = self._problem.members
        out: list[FloatArray | None] = []
        for variables, values, name in (([m.v1], rates, "fix_rates_m_per_s"),
                                        ([b.v3 for b in members], next_rates,
                                         "fix_next_rates_m_per_s")):
            if values is None:
                out.append(None)
                continue
            v = np.asarray(values, dtype=float) / s.u_max_m_per_s
            lowest = variables[0][0].lb
            if v.shape != (nr,) or v.min() < lowest - 1e-12 or v.max() > 1 + 1e-12:
                raise InputError(f"need {nr} rates within the u bounds, got {values}",
                                 column=name)
            for var in variables:
                for i in var:
                    var[i].setlb(float(v[i]))
                    var[i].setub(float(v[i]))
            out.append(v * s.u_max_m_per_s)
        if dry_down_s is not None:
            if not s.t_lb_s <= dry_down_s <= s.t_ub_s:
                raise InputError(f"must lie in [{s.t_lb_s}, {s.t_ub_s}] s, got {dry_down_s}",
                                 column="fix_dry_down_s")
            for b in members:
                b.T_days.setlb(dry_down_s / SECONDS_PER_DAY)
                b.T_days.setub(dry_down_s / SECONDS_PER_DAY)
            dry_down_s = float(dry_down_s)
        return out[0], out[1], dry_down_s

    def _bound_dry_down(self, max_dry_down_s: float) -> None:
        """Lower every member's upper bound on ``T`` to ``max_dry_down_s`` (s), which must
        lie within the settings' bounds and not below a held ``T``."""
        s = self.settings
        if not (math.isfinite(max_dry_down_s) and s.t_lb_s <= max_dry_down_s <= s.t_ub_s):
            raise InputError(f"must lie in [{s.t_lb_s}, {s.t_ub_s}] s, got {max_dry_down_s}",
                             column="max_dry_down_s")
        held_s = max(b.T_days.lb for b in self._problem.members) * SECONDS_PER_DAY
        if max_dry_down_s < held_s:
            raise InputError(f"must not be below the held T ({held_s} s), got {max_dry_down_s}",
                             column="max_dry_down_s")
        for b in self._problem.members:
            b.T_days.setub(min(b.T_days.ub, max_dry_down_s / SECONDS_PER_DAY))

    def _restore_bounds(self) -> None:
        """The settings' bounds on the rates (normalised) and on ``T`` (days) of every
        member."""
        s = self.settings
        u_lb = s.u_min_m_per_s / s.u_max_m_per_s
        members = self._problem.members
        for var in [self.model.v1] + [b.v3 for b in members]:
            for i in var:
                var[i].setlb(u_lb)
                var[i].setub(1.0)
        for b in members:
            b.T_days.setlb(s.t_lb_s / SECONDS_PER_DAY)
            b.T_days.setub(s.t_ub_s / SECONDS_PER_DAY)


def _converged(results: Any) -> bool:
    """IPOPT ended at an optimal point."""
    return bool(results.solver.termination_condition == TerminationCondition.optimal)


@dataclasses.dataclass
class _SolutionPoint:
    """A model's primal point, stale flags and suffix values (multipliers), to put back
    after another attempt overwrote them."""

    values: list[tuple[Any, Any, bool]]
    suffixes: list[tuple[pyo.Suffix, list[tuple[Any, Any]]]]
    objective: float

    @classmethod
    def take(cls, model: pyo.ConcreteModel) -> _SolutionPoint:
        values = [(var, var.value, var.stale) for var in model.component_data_objects(pyo.Var)]
        suffixes = [(suffix, list(suffix.items()))
                    for suffix in model.component_objects(pyo.Suffix)]
        return cls(values, suffixes, float(pyo.value(model.objective)))

    def restore(self) -> None:
        for var, value, stale in self.values:
            var.set_value(value, skip_validation=True)
            var.stale = stale
        for suffix, items in self.suffixes:
            suffix.clear()
            suffix.update(items)
