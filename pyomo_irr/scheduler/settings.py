"""Settings of one horizon problem: :class:`SchedulerSettings` and the constants it refers to.

Which fields shape the Pyomo model (:data:`STRUCTURAL_FIELDS`) and which are data written
before each solve is decided here, next to the fields themselves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pyomo_irr.config import (
    HorizonConfig,
    PivotConfig,
    WeatherConfig,
    WeightsConfig,
    ZoneConfig,
    declared_default,
)
from pyomo_irr.crop import DEFAULT_SMOOTHING_M
from pyomo_irr.errors import InputError
from pyomo_irr.scenario import scheduler_fields, scheduler_settings
from pyomo_irr.units import SECONDS_PER_DAY

if TYPE_CHECKING:
    from pyomo_irr.config import ScenarioConfig

__all__ = ["COLLOCATION_SCHEMES", "DEFAULT_SOLVER_OPTIONS", "STRUCTURAL_FIELDS",
           "SchedulerSettings"]

DEFAULT_SOLVER_OPTIONS: Mapping[str, Any] = {
    "tol": 1e-7, "hessian_approximation": "exact",
    "mumps_permuting_scaling": 0, "mumps_scaling": 0}
"""IPOPT options of every attempt (``SchedulerSettings.solver_options`` overrides them).

MUMPS' own scaling off: with it on (IPOPT's default) most iterations of the horizon NLP need
inertia regularisation and the linear solves dominate (measured on scenario 1 with 24 states:
350 iterations, failed retries; off: 34–40 iterations). Iteration and time limits come from
``SchedulerSettings.max_iterations`` and ``max_wall_s``."""
COLLOCATION_SCHEMES = {"radau": "LAGRANGE-RADAU", "legendre": "LAGRANGE-LEGENDRE"}
"""Settings name → pyomo.dae collocation scheme."""
_FROM_CONFIG = scheduler_fields(HorizonConfig(), WeightsConfig(), PivotConfig(), ZoneConfig(),
                                declared_default(WeatherConfig, "season_days"),
                                declared_default(WeatherConfig, "ensemble_members"))
"""Defaults of the fields a config decides: its sections' declared defaults, mapped once."""
STRUCTURAL_FIELDS = ("irrigation_s", "u_max_m_per_s", "elements", "collocation_points", "scheme",
                     "output_layers", "feddes_width_m", "feddes_h3_m", "weather_width_s",
                     "season_s", "head_bounds_m", "ensemble_members")
"""Settings that shape the Pyomo model; the others are data written before each solve."""


@dataclass(frozen=True)
class SchedulerSettings:
    """Settings of one horizon problem (DESIGN §5); build from a config with :meth:`from_config`.

    Attributes
    ----------
    irrigation_s : float, default=86400
        Duration of segments 1 and 3 (s), whole revolutions (3 × 8 h).
    t_lb_s, t_ub_s : float, default=1800, 16 days
        Bounds of the dry-down duration ``T`` (s).
    elements : tuple of 3 int, default=(4, 8, 4)
        Finite elements ``N1, N2, N3`` of the segments.
    collocation_points : int, default=2
        Collocation points per element (2–3 recommended).
    scheme : {"radau", "legendre"}, default="radau"
    weight_yield, weight_water, weight_time, weight_lower, weight_upper, weight_actual : float
        ``Qy, Qu, QT, Q_r`` (slack below the conservative zone), ``Q̄_r`` (above it), ``Q_a``
        (slack below the actual zone); defaults 1, 1, 1, 100, 1, 1e4.
    zone_m : tuple (lower, upper), default=(-2.8, -1.0)
        Zone imposed on the root-zone heads (m): the *conservative* zone.
    report_zone_m : tuple (lower, upper), default=(-3.1, -0.25)
        Zone the plan is reported against (m): the *actual* stress-free zone.
    u_min_m_per_s, u_max_m_per_s : float, default=0, 4e-7
        Bounds of each sprinkler's revolution-averaged rate (m/s).
    output_layers : tuple of int, default=(1,)
        Root layers (0-based); outputs are the clusters holding their nodes.
    feddes_width_m : float, default=0.02
        Smoothing width of the Feddes α (m of head), dynamics and yield.
    feddes_h3_m : float or None, default=None
        Feddes ``h3`` (m), fixed in the model; ``None`` takes the crop's ``h3`` at high
        transpiration (the wetter, conservative threshold).
    weather_width_s : float, default=300
        Width :math:`\\epsilon` of the smooth ramps of the cumulative daily weather (s;
        :mod:`~pyomo_irr.scheduler.cumulative`): an element's total differs from the daily
        values' by at most :math:`\\epsilon/2` times the day-to-day change.
    season_s : float, default=100 days
        Season length in the yield deficiency (s).
    head_bounds_m : tuple (lower, upper), default=(-100, -0.001)
        Bounds on every cluster head (m); the van Genuchten expressions need ``h < 0``.
    solver_options : mapping, default=:data:`DEFAULT_SOLVER_OPTIONS`
        IPOPT options of every attempt (over :data:`DEFAULT_SOLVER_OPTIONS`).
    retry_tol : float, default=1e-5
        IPOPT ``tol`` of the last attempt (the adaptive barrier).
    max_iterations : int, default=750
        IPOPT iterations of one horizon over all its attempts: the warm start gets
        ``warm_start_max_iterations``, the cold and the dry-down start a third each, the
        adaptive barrier the rest (``max_iter`` in ``solver_options`` caps every attempt).
    warm_start_max_iterations : int, default=60
        IPOPT iterations of the warm start (at most a quarter of ``max_iterations``): on
        scenario 1 a warm start converges in a median 22 and at most 98 iterations; on
        scenario 3, where rain changes the forecast between horizons, 16 of 24 had not
        converged after 100, while a cold start converged on 22 of 24 horizons within 250.
    cold_check_below_s : float, default=86400
        A converged warm start whose dry-down ``T`` is shorter than this (s), with ``T`` free
        to be longer, is solved again from the cold start and the lower objective kept
        (scenario 3: warm starts stayed at ``T`` of 0.49 and 0.85 d where the cold start
        found 4.59 and 12 d); 0 turns the check off.
    max_wall_s : float, default=1200
        IPOPT wall time of one horizon over all its attempts (s), split as
        ``max_iterations`` (IPOPT's ``max_wall_time`` of each attempt): a guard against a
        runaway solve, set well above what the iteration budget takes, so that a season's
        decisions do not depend on how busy the machine is.
    zone_tol_m : float, default=0.02
        A plan meets the zone when no slack exceeds this (m); quadratic slack penalties always
        leave small violations, which the margin between the conservative and the actual zone
        absorbs.
    binding_tol_m : float, default=1e-5
        A zone constraint binds when ``y ± ε`` is within this of its bound (m).
    ensemble_members : int, default=0
        Weather members of the horizon model (``[weather] ensemble_members``): 0 plans
        against one forecast (the deterministic model); ``N`` ≥ 1 holds ``N`` copies of
        segments 2 and 3, each with its own weather, ``T`` and segment-3 rates, after one
        shared segment 1 (:mod:`~pyomo_irr.scheduler.formulation`).
    """

    irrigation_s: float = _FROM_CONFIG["irrigation_s"]
    t_lb_s: float = _FROM_CONFIG["t_lb_s"]
    t_ub_s: float = _FROM_CONFIG["t_ub_s"]
    elements: tuple[int, int, int] = _FROM_CONFIG["elements"]
    collocation_points: int = _FROM_CONFIG["collocation_points"]
    scheme: str = _FROM_CONFIG["scheme"]
    weight_yield: float = _FROM_CONFIG["weight_yield"]
    weight_water: float = _FROM_CONFIG["weight_water"]
    weight_time: float = _FROM_CONFIG["weight_time"]
    weight_lower: float = _FROM_CONFIG["weight_lower"]
    weight_upper: float = _FROM_CONFIG["weight_upper"]
    weight_actual: float = _FROM_CONFIG["weight_actual"]
    zone_m: tuple[float, float] = _FROM_CONFIG["zone_m"]
    report_zone_m: tuple[float, float] = _FROM_CONFIG["report_zone_m"]
    u_min_m_per_s: float = _FROM_CONFIG["u_min_m_per_s"]
    u_max_m_per_s: float = _FROM_CONFIG["u_max_m_per_s"]
    output_layers: tuple[int, ...] = _FROM_CONFIG["output_layers"]
    feddes_width_m: float = DEFAULT_SMOOTHING_M
    feddes_h3_m: float | None = None
    weather_width_s: float = 300.0
    season_s: float = _FROM_CONFIG["season_s"]
    head_bounds_m: tuple[float, float] = (-100.0, -1e-3)
    solver_options: Mapping[str, Any] = field(
        default_factory=lambda: dict(DEFAULT_SOLVER_OPTIONS))
    retry_tol: float = 1e-5
    max_iterations: int = 750
    warm_start_max_iterations: int = 60
    cold_check_below_s: float = SECONDS_PER_DAY
    max_wall_s: float = 1200.0
    zone_tol_m: float = 0.02
    binding_tol_m: float = 1e-5
    ensemble_members: int = _FROM_CONFIG["ensemble_members"]

    def __post_init__(self) -> None:
        def fail(name: str, message: str) -> None:
            raise InputError(f"{message}, got {getattr(self, name)!r}", column=name)

        if not (self.irrigation_s > 0 and math.isfinite(self.irrigation_s)):
            fail("irrigation_s", "must be a positive duration (s)")
        if not 0 < self.t_lb_s < self.t_ub_s < math.inf:
            fail("t_lb_s", "need 0 < t_lb_s < t_ub_s (s)")
        if len(self.elements) != 3 or min(self.elements) < 1:
            fail("elements", "need three positive element counts")
        if self.collocation_points < 1:
            fail("collocation_points", "must be >= 1")
        if self.scheme not in COLLOCATION_SCHEMES:
            fail("scheme", f"must be one of {', '.join(COLLOCATION_SCHEMES)}")
        for name in ("weight_yield", "weight_water", "weight_time", "weight_lower",
                     "weight_upper", "weight_actual"):
            if not getattr(self, name) >= 0:
                fail(name, "weights must be >= 0")
        for name in ("zone_m", "report_zone_m", "head_bounds_m"):
            lower, upper = getattr(self, name)
            if not lower < upper:
                fail(name, "need lower < upper")
        if not self.head_bounds_m[1] < 0:
            fail("head_bounds_m", "the upper head bound must be < 0 m")
        if not 0 <= self.u_min_m_per_s <= self.u_max_m_per_s or not self.u_max_m_per_s > 0:
            fail("u_max_m_per_s", "need 0 <= u_min_m_per_s <= u_max_m_per_s and u_max > 0")
        if not self.output_layers or min(self.output_layers) < 0:
            fail("output_layers", "need at least one 0-based layer")
        if isinstance(self.ensemble_members, bool) or not isinstance(
                self.ensemble_members, int | np.integer) or self.ensemble_members < 0:
            fail("ensemble_members", "must be an integer >= 0")
        if self.max_iterations < 4:
            fail("max_iterations", "must be >= 4 (the warm start gets up to a quarter)")
        if self.warm_start_max_iterations < 1:
            fail("warm_start_max_iterations", "must be >= 1")
        if not 0 <= self.cold_check_below_s < math.inf:
            fail("cold_check_below_s", "must be a finite duration >= 0 (s)")
        for name in ("feddes_width_m", "weather_width_s", "season_s", "retry_tol",
                     "zone_tol_m", "binding_tol_m", "max_wall_s"):
            if not getattr(self, name) > 0:
                fail(name, "must be > 0")
        object.__setattr__(self, "ensemble_members", int(self.ensemble_members))
        object.__setattr__(self, "elements", tuple(int(e) for e in self.elements))
        object.__setattr__(self, "output_layers", tuple(int(k) for k in self.output_layers))
        object.__setattr__(self, "solver_options", dict(self.solver_options))

    @classmethod
    def from_config(cls, config: ScenarioConfig, **overrides: Any) -> SchedulerSettings:
        """Settings from a config (:func:`pyomo_irr.scenario.scheduler_settings`).

        The conservative zone is imposed, the actual one reported; root layers become
        0-based. ``overrides`` replace any field.
        """
        return scheduler_settings(config, **overrides)

    @property
    def n_members(self) -> int:
        """Copies of segments 2 and 3 in the model: ``max(ensemble_members, 1)``."""
        return max(int(self.ensemble_members), 1)

    @property
    def member_numbers(self) -> tuple[int, ...]:
        """Number of each model member in the outputs: ``(0,)`` for the deterministic
        forecast, else ``1 … N`` (member ``k`` has the weather of the season's year − k)."""
        if self.ensemble_members == 0:
            return (0,)
        return tuple(range(1, int(self.ensemble_members) + 1))

    @property
    def n_weather_days(self) -> int:
        """Daily weather values the model holds: the longest horizon plus a partial day."""
        return int(math.ceil((2 * self.irrigation_s + self.t_ub_s) / SECONDS_PER_DAY)) + 1

