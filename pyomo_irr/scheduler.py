"""Receding-horizon irrigation scheduler: the three-segment Pyomo collocation model (DESIGN §5).

One horizon has three segments, solved together:

1. *irrigate* — a fixed duration :math:`D` (whole pivot revolutions), a revolution-averaged
   rate :math:`u_s` per sprinkler (ring) is decided;
2. *dry-down* — :math:`u = 0` for a free duration :math:`T_{lb} \\le T \\le T_{ub}`;
3. *next irrigation* — duration :math:`D`, rates :math:`u^{(3)}_s` decided.

Each segment lives on its own ``ContinuousSet`` :math:`\\tau \\in [0, 1]` with absolute time
:math:`t = t_k + \\tau\\,\\Delta_k` (:math:`\\Delta_1 = \\Delta_3 = D`, :math:`\\Delta_2 = T`, the
free-end-time change of variables), so the reduced model of :mod:`pyomo_irr.reduction` in
cluster heads :math:`\\eta` (m) becomes

.. math::

    \\frac{d\\eta}{d\\tau} = \\Delta_k\\, g\\big(\\eta, u^{(k)} + r(t), T_p(t), E_p(t)\\big),
    \\qquad
    \\frac{dY}{d\\tau} = \\Delta_k\\,\\frac{K_y}{t_{season}}
        \\sum_q w_q \\big(1 - \\alpha_\\epsilon(y_q)\\big),

with ``g`` = :meth:`~pyomo_irr.reduction.ReducedModel.pyomo_rhs`, rain ``r`` entering as a
flux into the surface, the outputs :math:`y_q = \\eta_{c_q}` (heads of the clusters of the root
layers), :math:`w_q` the share of root-layer nodes in cluster :math:`c_q` and
:math:`\\alpha_\\epsilon` the smooth Feddes reduction (:meth:`pyomo_irr.crop.Crop.
pyomo_feddes_alpha`). The yield deficiency is integrated as a state, not written as one sum over
the collocation points, whose dense Jacobian row defeats the derivative colouring (DESIGN §9).
The problem is

.. math::

    \\min\\; Q_y Y(t_{end})^2
        + \\frac{Q_u}{2 n_r}\\sum_{k \\in\\{1,3\\}}\\sum_s \\frac{u^{(k)}_s}{u_{max}}
        - Q_T\\,\\frac{T}{T_{ub}}
        + \\frac{1}{N_\\epsilon}\\sum_{i,q}\\big(\\bar Q\\,\\bar\\epsilon_{iq}^2
            + \\underline Q\\,\\underline\\epsilon_{iq}^2\\big)
    \\quad\\text{s.t.}\\quad
    V_{lb} - \\underline\\epsilon_{iq} \\le y_q(t_i) \\le V_{ub} + \\bar\\epsilon_{iq},
    \\; \\epsilon \\ge 0,\\; u_{min} \\le u \\le u_{max}

over every collocation point :math:`t_i` after the initial state and every output
(:math:`N_\\epsilon` pairs). Normalisations, so that weights of order one (scenario 1:
:math:`Q_y, Q_u, Q_T, \\underline Q, \\bar Q = 1, 1, 1, 100, 1`) trade comparable terms: the water
term is the mean normalised rate over sprinklers and both decided segments, in [0, 1], as is
the time term (so :math:`Q_u = Q_T` prices a full-rate irrigation of both segments like the
longest dry-down, and irrigating pays while the stored water lengthens ``T``); the
slack term is a mean over points, so :math:`\\underline Q = 100` prices a violation of 0.1 m
held over the whole horizon like the whole time reward. :math:`Y` is the FAO-33 relative
yield loss of the horizon as a fraction of the season (small, so :math:`Q_y Y^2` only breaks
ties unless :math:`Q_y` is large).

Discretisation: pyomo.dae collocation on finite elements (Radau IIA by default, Biegler 2010
ch. 10), ``ncp`` points per element. States are the cluster heads (O(1) m), rates are
normalised by :math:`u_{max}`, ``T`` is in days and weather in mm/day, so every variable is
O(1). Data that changes between horizons — initial heads, daily weather, time-of-day phase,
bounds, zone limits, weights — are mutable Params or variable bounds, never structure, so the
``cyipopt_nl`` solver reuses its compiled derivatives on every re-solve.

Weather in segments 2 and 3 depends on ``T`` through :math:`t`. Daily values :math:`v_d` are
blended smoothly,

.. math::

    v(t) = \\sum_d v_d\\,\\big(S_d(t) - S_{d+1}(t)\\big), \\qquad
    S_d(t) = \\tfrac12\\Big(1 + \\tanh\\frac{t - t_d}{2\\,w}\\Big),\\; S_0 \\equiv 1,\\;
    S_{n} \\equiv 0,

with :math:`t_d` the start of day ``d`` and ``w`` the width (logistic steps written with tanh,
which cannot overflow); the window weights sum to one. Daily values are floored at
:data:`WEATHER_FLOOR_MM_PER_DAY` so that no coefficient is exactly zero (a zero coefficient is
dropped by the NL writer and would change the structure).

References
----------
Seed paper: knowledge-based optimal irrigation scheduling of a centre-pivot field with a
structure-preserving reduced model of the 3-D Richards equation (DESIGN §5).
L. T. Biegler, *Nonlinear Programming: Concepts, Algorithms, and Applications to Chemical
Processes*, SIAM, 2010, ch. 10 (direct transcription by orthogonal collocation on finite
elements, free final time by scaling the time of a segment).
J. Doorenbos and A. H. Kassam, *Yield response to water*, FAO Irrigation and Drainage Paper 33,
1979. R. A. Feddes, P. J. Kowalik and H. Zaradny, *Simulation of field water use and crop
yield*, Pudoc, 1978.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from numpy.typing import ArrayLike, NDArray
from pyomo.dae import ContinuousSet, DerivativeVar
from pyomo.opt import TerminationCondition
from scipy.integrate import solve_ivp

import pyomo_irr.solvers  # noqa: F401  (registers SolverFactory("cyipopt_nl"))
from pyomo_irr.crop import DEFAULT_SMOOTHING_M, Crop
from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.forcing import Forcing
from pyomo_irr.reduction import ReducedModel, ring_to_surface
from pyomo_irr.units import (
    MM_PER_DAY_TO_M_PER_S,
    MM_PER_M,
    SECONDS_PER_DAY,
    SECONDS_PER_HOUR,
)

__all__ = [
    "DEFAULT_SOLVER_OPTIONS",
    "HorizonPlan",
    "HorizonScheduler",
    "SchedulerSettings",
    "WEATHER_FLOOR_MM_PER_DAY",
    "build_horizon_model",
    "smooth_daily",
]

FloatArray = NDArray[np.float64]
logger = logging.getLogger(__name__)

SEGMENTS = (1, 2, 3)
"""Segment numbers: 1 irrigate, 2 dry-down (free duration T), 3 next irrigation."""
WEATHER_FLOOR_MM_PER_DAY = 1e-9
"""Floor of daily weather values (mm/day) so that no coefficient of the NLP is exactly zero."""
DEFAULT_SOLVER_OPTIONS: Mapping[str, Any] = {"tol": 1e-7, "max_iter": 500}
"""IPOPT options of the first attempt (``SchedulerSettings.solver_options`` overrides them)."""
CLOCK_OFFSET_DAYS = 1.0
"""Offset of the model's weather clock (days), so that the clock Param is never 0."""
STEP_SHIFT_DAYS = 1e-7
"""The weather steps sit this long (8.6 ms) after midnight, so that no step argument has a
constant part of exactly 0 (which the NL writer would drop) when the horizon starts at
midnight."""
RETRY_MU_INIT = 1e-4
"""IPOPT ``mu_init`` of the retries: a start from a simulation is nearly feasible, and a small
initial barrier keeps IPOPT near it (measured: converged from starts where 0.1 did not)."""
COLLOCATION_SCHEMES = {"radau": "LAGRANGE-RADAU", "legendre": "LAGRANGE-LEGENDRE"}
"""Settings name → pyomo.dae collocation scheme."""
_STRUCTURAL_FIELDS = ("irrigation_s", "u_max_m_per_s", "elements", "collocation_points", "scheme",
                      "output_layers", "feddes_width_m", "feddes_h3_m", "weather_width_s",
                      "season_s", "head_bounds_m")
"""Settings that shape the Pyomo model; the others are data written before each solve."""


# -- settings --------------------------------------------------------------------------------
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
    weight_yield, weight_water, weight_time, weight_lower, weight_upper : float
        ``Qy, Qu, QT, Q_r`` (slack below the zone), ``Q̄_r`` (above); defaults 1, 1, 1, 100, 1.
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
    weather_width_s : float, default=3600
        Width ``w`` of the logistic steps between daily weather values (s).
    season_s : float, default=100 days
        Season length in the yield deficiency (s).
    head_bounds_m : tuple (lower, upper), default=(-100, -0.001)
        Bounds on every cluster head (m); the van Genuchten expressions need ``h < 0``.
    solver_options : mapping, default=:data:`DEFAULT_SOLVER_OPTIONS`
        Options of ``SolverFactory("cyipopt_nl")`` for the first attempt.
    retry_tol : float, default=1e-5
        IPOPT ``tol`` of the last, relaxed, attempt.
    zone_tol_m : float, default=0.02
        A plan meets the zone when no slack exceeds this (m); quadratic slack penalties always
        leave small violations, which the margin between the conservative and the actual zone
        absorbs.
    binding_tol_m : float, default=1e-5
        A zone constraint binds when ``y ± ε`` is within this of its bound (m).
    """

    irrigation_s: float = 3 * 8 * SECONDS_PER_HOUR
    t_lb_s: float = 0.5 * SECONDS_PER_HOUR
    t_ub_s: float = 16 * SECONDS_PER_DAY
    elements: tuple[int, int, int] = (4, 8, 4)
    collocation_points: int = 2
    scheme: str = "radau"
    weight_yield: float = 1.0
    weight_water: float = 1.0
    weight_time: float = 1.0
    weight_lower: float = 100.0
    weight_upper: float = 1.0
    zone_m: tuple[float, float] = (-2.8, -1.0)
    report_zone_m: tuple[float, float] = (-3.1, -0.25)
    u_min_m_per_s: float = 0.0
    u_max_m_per_s: float = 4e-7
    output_layers: tuple[int, ...] = (1,)
    feddes_width_m: float = DEFAULT_SMOOTHING_M
    feddes_h3_m: float | None = None
    weather_width_s: float = SECONDS_PER_HOUR
    season_s: float = 100 * SECONDS_PER_DAY
    head_bounds_m: tuple[float, float] = (-100.0, -1e-3)
    solver_options: Mapping[str, Any] = field(
        default_factory=lambda: dict(DEFAULT_SOLVER_OPTIONS))
    retry_tol: float = 1e-5
    zone_tol_m: float = 0.02
    binding_tol_m: float = 1e-5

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
                     "weight_upper"):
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
        for name in ("feddes_width_m", "weather_width_s", "season_s", "retry_tol",
                     "zone_tol_m", "binding_tol_m"):
            if not getattr(self, name) > 0:
                fail(name, "must be > 0")
        object.__setattr__(self, "elements", tuple(int(e) for e in self.elements))
        object.__setattr__(self, "output_layers", tuple(int(k) for k in self.output_layers))
        object.__setattr__(self, "solver_options", dict(self.solver_options))

    @classmethod
    def from_config(cls, config: Any, **overrides: Any) -> SchedulerSettings:
        """Settings from a :class:`~pyomo_irr.config.ScenarioConfig`.

        The conservative zone is imposed, the actual one reported; root layers become
        0-based. ``overrides`` replace any field.
        """
        h, w, p, z = config.horizon, config.weights, config.pivot, config.zone
        values = dict(
            irrigation_s=h.irrigation_revolutions * p.revolution_h * SECONDS_PER_HOUR,
            t_lb_s=h.t_min_h * SECONDS_PER_HOUR,
            t_ub_s=h.t_max_days * SECONDS_PER_DAY,
            elements=tuple(h.elements),
            collocation_points=h.collocation_points,
            scheme=h.scheme,
            weight_yield=w.yield_, weight_water=w.water, weight_time=w.time,
            weight_lower=w.lower, weight_upper=w.upper,
            zone_m=tuple(z.conservative_m), report_zone_m=tuple(z.actual_m),
            u_min_m_per_s=p.u_min_m_per_s, u_max_m_per_s=p.u_max_m_per_s,
            output_layers=tuple(k - 1 for k in z.root_layers),
            season_s=config.weather.season_days * SECONDS_PER_DAY,
        )
        values.update(overrides)
        return cls(**values)

    @property
    def n_weather_days(self) -> int:
        """Daily weather values the model holds: the longest horizon plus a partial day."""
        return int(math.ceil((2 * self.irrigation_s + self.t_ub_s) / SECONDS_PER_DAY)) + 1


# -- weather blending ------------------------------------------------------------------------
def _steps(t_days: Any, n_days: int, width_days: float, tanh: Callable[[Any], Any],
           origin_days: float = 0.0) -> list[Any]:
    """Smooth steps ``S_1 … S_{n−1}`` at the day starts ``origin + d``, ``d = 1 … n−1``."""
    return [0.5 * (1.0 + tanh((t_days - d - origin_days) / (2.0 * width_days)))
            for d in range(1, n_days)]


def _window_sum(values: Sequence[Any] | NDArray[Any], steps: Sequence[Any]) -> Any:
    """``Σ_d v_d (S_d − S_{d+1})`` with ``S_0 = 1`` and ``S_n = 0``."""
    bounded = [1.0, *steps, 0.0]
    return sum(v * (bounded[d] - bounded[d + 1]) for d, v in enumerate(values))


def smooth_daily(values: ArrayLike, t_days: ArrayLike, width_days: float) -> FloatArray:
    """Smooth interpolation of daily values, the numpy twin of the model's weather.

    .. math:: v(t) = \\sum_d v_d\\,(S_d(t) - S_{d+1}(t)),\\quad
              S_d = \\tfrac12\\big(1 + \\tanh\\tfrac{t - d - \\delta}{2w}\\big),\\
              S_0 = 1,\\ S_n = 0

    (:math:`\\delta` = :data:`STEP_SHIFT_DAYS`).

    Parameters
    ----------
    values : array_like, shape (n,)
        Value of each day ``d`` covering ``[d, d + 1)`` days.
    t_days : array_like
        Times (days, same origin).
    width_days : float
        Width ``w`` of the logistic steps (days).
    """
    values = np.asarray(values, dtype=float)
    t = np.asarray(t_days, dtype=float)
    steps = _steps(t, values.size, width_days, np.tanh, STEP_SHIFT_DAYS)
    return np.asarray(_window_sum(values, steps))


# -- model -----------------------------------------------------------------------------------
def _collocation_points(tau: Any, scheme: str) -> list[float]:
    """Points of a discretised ``tau`` where the ODE holds (Radau: all but 0; Legendre: the
    interior collocation points)."""
    points = list(tau)
    if scheme == "radau":
        return points[1:]
    elements = set(tau.get_finite_elements())
    return [t for t in points if t not in elements]


def build_horizon_model(reduced_model: ReducedModel, crop: Crop,
                        settings: SchedulerSettings) -> pyo.ConcreteModel:
    """Build the three-segment horizon NLP once (see the module notes for the formulation).

    Parameters
    ----------
    reduced_model : ReducedModel
        Cluster model of the field (``labels = np.arange(n)`` gives the full-order problem).
    crop : Crop
        Feddes α and ``Ky`` of the yield deficiency.
    settings : SchedulerSettings

    Returns
    -------
    pyomo.environ.ConcreteModel
        Components: ``seg[k]`` blocks (``tau``, ``eta[τ, j]`` cluster heads m, ``deta``,
        ``Y``, ``dY``, weather ``tp``, ``ev``, ``rain`` in mm/day, slacks ``eps_lower``,
        ``eps_upper`` m, constraints ``ode``, ``yield_ode``, ``weather``, ``zone_lower``,
        ``zone_upper``), ``v1``/``v3`` (rates / u_max per sprinkler), ``T_days``, mutable
        Params ``h0`` (m), ``tp_day``, ``ev_day``, ``rain_day`` (mm/day), ``clock_days``,
        ``zone_lower_m``, ``zone_upper_m``, the weights ``Q*``, constraints ``initial``,
        ``continuity``, ``yield_start``, ``yield_continuity``; objective ``objective`` and
        ``dual``, ``ipopt_zL_out``, ``ipopt_zU_out`` import suffixes. Attributes ``outputs``
        (cluster of each output), ``output_weight`` and ``h3_m``.
    """
    grid = reduced_model.full_model.grid
    if max(settings.output_layers) >= grid.nz:
        raise InputError(f"output layers {settings.output_layers} outside 0..{grid.nz - 1}",
                         column="output_layers")
    r, nr = reduced_model.r, grid.nr
    outputs = reduced_model.output_clusters(settings.output_layers)
    in_root = np.isin(grid.layer, settings.output_layers)
    root_count = np.bincount(reduced_model.labels[in_root], minlength=r)[outputs]
    output_weight = root_count / root_count.sum()
    h3 = crop.feddes_h3_high_m if settings.feddes_h3_m is None else float(settings.feddes_h3_m)
    width = settings.feddes_width_m
    n_days = settings.n_weather_days
    irrigation_days = settings.irrigation_s / SECONDS_PER_DAY
    weather_width_days = settings.weather_width_s / SECONDS_PER_DAY
    m = pyo.ConcreteModel(name="irrigation_horizon")
    m.outputs = outputs
    m.output_weight = output_weight
    m.h3_m = h3

    m.J = pyo.RangeSet(0, r - 1)
    m.S = pyo.RangeSet(0, nr - 1)
    m.Q = pyo.RangeSet(0, outputs.size - 1)
    m.D = pyo.RangeSet(0, n_days - 1)
    m.h0 = pyo.Param(m.J, mutable=True, initialize=-1.0)
    floor = WEATHER_FLOOR_MM_PER_DAY
    m.tp_day = pyo.Param(m.D, mutable=True, initialize=floor)
    m.ev_day = pyo.Param(m.D, mutable=True, initialize=floor)
    m.rain_day = pyo.Param(m.D, mutable=True, initialize=floor)
    # Clock of the first weather day: 1 + (fraction of the day elapsed at the horizon start);
    # the offset of one day keeps the value away from 0, which the NL writer would drop.
    m.clock_days = pyo.Param(mutable=True, initialize=1.0)
    m.zone_lower_m = pyo.Param(mutable=True, initialize=settings.zone_m[0])
    m.zone_upper_m = pyo.Param(mutable=True, initialize=settings.zone_m[1])
    for name in ("yield", "water", "time", "lower", "upper"):
        m.add_component(f"Q_{name}", pyo.Param(mutable=True,
                                               initialize=getattr(settings, f"weight_{name}")))
    u_lb = settings.u_min_m_per_s / settings.u_max_m_per_s
    m.v1 = pyo.Var(m.S, bounds=(u_lb, 1.0), initialize=0.5)
    m.v3 = pyo.Var(m.S, bounds=(u_lb, 1.0), initialize=0.5)
    m.T_days = pyo.Var(bounds=(settings.t_lb_s / SECONDS_PER_DAY,
                               settings.t_ub_s / SECONDS_PER_DAY),
                       initialize=0.5 * (settings.t_lb_s + settings.t_ub_s) / SECONDS_PER_DAY)
    m.shared = pyo.Expression(pyo.Any)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zL_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zU_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)

    m.seg = pyo.Block(SEGMENTS)
    for k in SEGMENTS:
        b = m.seg[k]
        b.tau = ContinuousSet(bounds=(0.0, 1.0))
        b.eta = pyo.Var(b.tau, m.J, bounds=settings.head_bounds_m, initialize=-1.0)
        b.deta = DerivativeVar(b.eta, wrt=b.tau)
        b.Y = pyo.Var(b.tau, initialize=0.0)
        b.dY = DerivativeVar(b.Y, wrt=b.tau)
        pyo.TransformationFactory("dae.collocation").apply_to(
            m, wrt=b.tau, nfe=settings.elements[k - 1], ncp=settings.collocation_points,
            scheme=COLLOCATION_SCHEMES[settings.scheme])

    durations_days = {1: irrigation_days, 2: m.T_days, 3: irrigation_days}
    starts_days = {1: 0.0, 2: irrigation_days, 3: irrigation_days + m.T_days}
    rates = {1: m.v1, 2: None, 3: m.v3}
    counter = iter(range(10**12))

    def share(expression: Any) -> Any:
        key = next(counter)
        m.shared[key] = expression
        return m.shared[key]

    n_slack = 0
    for k in SEGMENTS:
        b = m.seg[k]
        points = _collocation_points(b.tau, settings.scheme)
        zone_points = list(b.tau)[1:]
        n_slack += len(zone_points) * outputs.size
        b.ode_points = pyo.Set(initialize=points, ordered=True)
        b.zone_points = pyo.Set(initialize=zone_points, ordered=True)
        b.tp = pyo.Var(b.ode_points, initialize=1.0)
        b.ev = pyo.Var(b.ode_points, initialize=1.0)
        b.rain = pyo.Var(b.ode_points, initialize=0.0)
        b.eps_lower = pyo.Var(b.zone_points, m.Q, bounds=(0.0, None), initialize=0.0)
        b.eps_upper = pyo.Var(b.zone_points, m.Q, bounds=(0.0, None), initialize=0.0)
        duration_s = SECONDS_PER_DAY * durations_days[k]
        b.weather = pyo.ConstraintList()
        b.ode = pyo.ConstraintList()
        b.yield_ode = pyo.ConstraintList()
        if k == 1:  # known times: the blended values are Params set with the data
            b.tp_known = pyo.Param(b.ode_points, mutable=True, initialize=floor)
            b.ev_known = pyo.Param(b.ode_points, mutable=True, initialize=floor)
            b.rain_known = pyo.Param(b.ode_points, mutable=True, initialize=floor)
        for tau in points:
            if k == 1:
                for var, known in ((b.tp, b.tp_known), (b.ev, b.ev_known),
                                   (b.rain, b.rain_known)):
                    b.weather.add(var[tau] == known[tau])
            else:
                t_days = starts_days[k] + tau * durations_days[k] + m.clock_days
                steps = [share(s) for s in _steps(t_days, n_days, weather_width_days, pyo.tanh,
                                                  CLOCK_OFFSET_DAYS + STEP_SHIFT_DAYS)]
                for var, daily in ((b.tp, m.tp_day), (b.ev, m.ev_day), (b.rain, m.rain_day)):
                    b.weather.add(var[tau] == _window_sum([daily[d] for d in m.D], steps))
            rain = b.rain[tau] * MM_PER_DAY_TO_M_PER_S
            u_ring = [rain if rates[k] is None
                      else rates[k][s] * settings.u_max_m_per_s + rain for s in m.S]
            heads = [b.eta[tau, j] for j in m.J]
            rhs = reduced_model.pyomo_rhs(heads, u_ring, b.tp[tau] * MM_PER_DAY_TO_M_PER_S,
                                          b.ev[tau] * MM_PER_DAY_TO_M_PER_S, h3_m=h3,
                                          width_m=width, subexpression=share)
            for j in m.J:
                b.ode.add(b.deta[tau, j] == duration_s * rhs[j])
            stress = sum(float(output_weight[q])
                         * (1.0 - crop.pyomo_feddes_alpha(b.eta[tau, int(outputs[q])], h3, width))
                         for q in m.Q)
            b.yield_ode.add(b.dY[tau] == duration_s * crop.ky / settings.season_s * stress)
        b.zone_lower = pyo.Constraint(
            b.zone_points, m.Q,
            rule=lambda b, t, q: b.eta[t, int(outputs[q])] + b.eps_lower[t, q] >= m.zone_lower_m)
        b.zone_upper = pyo.Constraint(
            b.zone_points, m.Q,
            rule=lambda b, t, q: b.eta[t, int(outputs[q])] - b.eps_upper[t, q] <= m.zone_upper_m)

    first, last = m.seg[1].tau.first(), m.seg[1].tau.last()
    m.initial = pyo.Constraint(m.J, rule=lambda m, j: m.seg[1].eta[first, j] == m.h0[j])
    m.yield_start = pyo.Constraint(expr=m.seg[1].Y[first] == 0.0)
    m.continuity = pyo.Constraint(
        [2, 3], m.J, rule=lambda m, k, j: m.seg[k].eta[first, j] == m.seg[k - 1].eta[last, j])
    m.yield_continuity = pyo.Constraint(
        [2, 3], rule=lambda m, k: m.seg[k].Y[first] == m.seg[k - 1].Y[last])

    water = (pyo.quicksum(m.v1[s] for s in m.S) + pyo.quicksum(m.v3[s] for s in m.S)) / (2 * nr)
    slack = pyo.quicksum(m.Q_lower * b.eps_lower[i] ** 2 + m.Q_upper * b.eps_upper[i] ** 2
                         for b in m.seg.values() for i in b.eps_lower) / n_slack
    m.objective = pyo.Objective(
        expr=m.Q_yield * m.seg[3].Y[last] ** 2 + m.Q_water * water
        - m.Q_time * m.T_days * SECONDS_PER_DAY / settings.t_ub_s + slack)
    return m


# -- plan ------------------------------------------------------------------------------------
@dataclass
class HorizonPlan:
    """Result of one horizon solve (:meth:`HorizonScheduler.solve`).

    Attributes
    ----------
    success : bool
        IPOPT converged (optimal or acceptable). A failed solve keeps the last point for
        inspection, but must not be applied.
    status : str
        IPOPT's status and the attempt that produced the plan, plus a note when the zone is not
        met.
    rates_m_per_s, next_rates_m_per_s : ndarray, shape (nr,)
        Revolution-averaged rate of each sprinkler in segments 1 and 3 (m/s).
    irrigation_s : float
        Duration of segments 1 and 3 (s).
    dry_down_s : float
        ``T`` (s).
    depth_mm : ndarray, shape (nr,)
        Depth applied by each sprinkler in segment 1 (mm).
    times_s : ndarray, shape (N,)
        Collocation-grid times from the horizon start (s), segment joins once.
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
        ``time_s, output, lower_slack, upper_slack`` (m) at every zone point.
    binding : pandas.DataFrame
        Zone constraints within ``binding_tol_m`` of their bound: ``constraint`` ("lower" or
        "upper"), ``time_s``, ``output``, ``dual``.
    duals : pandas.DataFrame
        ``constraint, time_s, index, value``: zone constraints (index = output) and the initial
        state (index = cluster); value = d objective / d bound (DESIGN §7).
    objective : float
    iterations : int
        IPOPT iterations of all attempts.
    wall_s : float
        Wall time of :meth:`HorizonScheduler.solve` (s).
    solver_timing : dict
        Timings of the last attempt (``results.timing`` of ``cyipopt_nl``) plus ``attempts``,
        ``initialise_s`` and ``reused_build`` of every attempt.
    zone_met : bool
        No slack exceeds ``settings.zone_tol_m``.
    report_zone_m : tuple
        The actual zone; ``outputs_m`` against it in :attr:`report_violation_m`.
    """

    success: bool
    status: str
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

    @property
    def total_water_mm(self) -> float:
        """Mean depth over the sprinklers in segment 1 (mm)."""
        return float(np.mean(self.depth_mm))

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


# -- scheduler -------------------------------------------------------------------------------
class HorizonScheduler:
    """Build the horizon model once and solve it for each new state and forecast.

    Parameters
    ----------
    reduced_model : ReducedModel
    crop : Crop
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

    def __init__(self, reduced_model: ReducedModel, crop: Crop,
                 settings: SchedulerSettings | None = None) -> None:
        self.reduced_model = reduced_model
        self.crop = crop
        self._settings = SchedulerSettings() if settings is None else settings
        tic = time.perf_counter()
        self.model = build_horizon_model(reduced_model, crop, self._settings)
        self.build_s = time.perf_counter() - tic
        self._last_plan: HorizonPlan | None = None
        self._warm_start: tuple[FloatArray, float] | None = None
        self._solver = pyo.SolverFactory("cyipopt_nl")

    @property
    def last_plan(self) -> HorizonPlan | None:
        """The previous successful plan of this scheduler (None after a restore)."""
        return self._last_plan

    @last_plan.setter
    def last_plan(self, plan: HorizonPlan | None) -> None:
        self._last_plan = plan
        self._warm_start = None if plan is None else (plan.rates_m_per_s, plan.dry_down_s)

    @property
    def settings(self) -> SchedulerSettings:
        """The settings; assigning new ones may change data fields only."""
        return self._settings

    @settings.setter
    def settings(self, new: SchedulerSettings) -> None:
        changed = [name for name in _STRUCTURAL_FIELDS
                   if getattr(new, name) != getattr(self._settings, name)]
        if changed:
            raise InputError(f"{changed} shape the model; build a new HorizonScheduler",
                             column=changed[0])
        self._settings = new

    def warm_start_state(self) -> dict[str, FloatArray]:
        """What the next solve's warm start depends on, as arrays (empty without a last plan).

        ``rates_m_per_s`` (segment-1 rates, m/s) and ``dry_down_s`` (``T``, s, shape ()).
        """
        if self._warm_start is None:
            return {}
        rates, dry_down_s = self._warm_start
        return {"rates_m_per_s": np.array(rates, dtype=float),
                "dry_down_s": np.array(dry_down_s, dtype=float)}

    def restore_warm_start(self, state: Mapping[str, FloatArray]) -> None:
        """Restore what :meth:`warm_start_state` returned (an empty mapping clears it)."""
        self._last_plan = None
        self._warm_start = None if not state else (
            np.array(state["rates_m_per_s"], dtype=float), float(state["dry_down_s"]))

    # -- data --------------------------------------------------------------------------------
    def _segment_times_s(self, k: int, taus: Sequence[float], dry_down_s: float) -> FloatArray:
        d = self._settings.irrigation_s
        start = {1: 0.0, 2: d, 3: d + dry_down_s}[k]
        duration = dry_down_s if k == 2 else d
        return start + duration * np.asarray(taus, dtype=float)

    def _set_data(self, heads0: FloatArray, forcing: Forcing, t0_s: float) -> None:
        m, s = self.model, self._settings
        for j, h in enumerate(heads0):
            m.h0[j] = float(h)
        first_day = int(math.floor(t0_s / SECONDS_PER_DAY))
        m.clock_days = CLOCK_OFFSET_DAYS + t0_s / SECONDS_PER_DAY - first_day
        window = forcing.slice(first_day, s.n_weather_days)
        for name, values in (("tp_day", window.tp_m_per_s), ("ev_day", window.ev_m_per_s),
                             ("rain_day", window.rain_m_per_s)):
            param = getattr(m, name)
            for d, value in enumerate(self._floored_mm_per_day(values)):
                param[d] = value
        b = m.seg[1]
        for tau in b.ode_points:
            tp, ev, rain = self._weather_m_per_s(tau * s.irrigation_s)
            b.tp_known[tau] = max(tp / MM_PER_DAY_TO_M_PER_S, WEATHER_FLOOR_MM_PER_DAY)
            b.ev_known[tau] = max(ev / MM_PER_DAY_TO_M_PER_S, WEATHER_FLOOR_MM_PER_DAY)
            b.rain_known[tau] = max(rain / MM_PER_DAY_TO_M_PER_S, WEATHER_FLOOR_MM_PER_DAY)
        m.zone_lower_m, m.zone_upper_m = s.zone_m
        for name in ("yield", "water", "time", "lower", "upper"):
            getattr(m, f"Q_{name}").set_value(getattr(s, f"weight_{name}"))
        u_lb = s.u_min_m_per_s / s.u_max_m_per_s
        for var in (m.v1, m.v3):
            for index in var:
                var[index].setlb(u_lb)
                var[index].setub(1.0)
        m.T_days.setlb(s.t_lb_s / SECONDS_PER_DAY)
        m.T_days.setub(s.t_ub_s / SECONDS_PER_DAY)

    @staticmethod
    def _floored_mm_per_day(values_m_per_s: ArrayLike) -> FloatArray:
        return np.maximum(np.asarray(values_m_per_s) / MM_PER_DAY_TO_M_PER_S,
                          WEATHER_FLOOR_MM_PER_DAY)

    def _weather_m_per_s(self, t_s: float) -> tuple[float, float, float]:
        """``(tp, ev, rain)`` (m/s) at horizon time ``t_s`` from the Params, smoothed."""
        m, s = self.model, self._settings
        t_days = t_s / SECONDS_PER_DAY + pyo.value(m.clock_days) - CLOCK_OFFSET_DAYS
        width = s.weather_width_s / SECONDS_PER_DAY
        out = [float(smooth_daily([pyo.value(p[d]) for d in m.D], t_days, width))
               * MM_PER_DAY_TO_M_PER_S for p in (m.tp_day, m.ev_day, m.rain_day)]
        return out[0], out[1], out[2]

    # -- simulation --------------------------------------------------------------------------
    def _rhs(self, t_s: float, state: FloatArray, rates: FloatArray) -> FloatArray:
        """``[dη/dt, dY/dt]`` of the reduced model with the model's smooth α and weather."""
        m, s = self.model, self._settings
        tp, ev, rain = self._weather_m_per_s(t_s)
        grid = self.reduced_model.full_model.grid
        heads = state[:-1]
        u_surface = ring_to_surface(grid, rates + rain)
        deta = self.reduced_model.head_rhs(heads, u_surface, tp, ev, smooth=True, h3_m=m.h3_m,
                                           width_m=s.feddes_width_m)
        alpha = self.crop.feddes_alpha_smooth(heads[m.outputs], m.h3_m, s.feddes_width_m)
        dy = self.crop.ky / s.season_s * float(np.dot(m.output_weight, 1.0 - alpha))
        return np.append(deta, dy)

    def simulate(self, heads0: ArrayLike, rates_m_per_s: ArrayLike,
                 next_rates_m_per_s: ArrayLike, dry_down_s: float,
                 times_s: ArrayLike | None = None, rtol: float = 1e-8,
                 atol: float = 1e-10) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Integrate the reduced model over the horizon with scipy (BDF) under given inputs.

        Uses the weather held by the model (set by the last :meth:`solve` or
        :meth:`set_forecast`) and the same smooth Feddes α and weather blending as the Pyomo
        model, so at a solution the two differ only by the collocation error.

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

        Returns
        -------
        times_s : ndarray, shape (N,)
        heads_m : ndarray, shape (N, r)
        yield_deficiency : ndarray, shape (N,)
        """
        d = self._settings.irrigation_s
        segments = [(0.0, d, np.asarray(rates_m_per_s, dtype=float)),
                    (d, d + dry_down_s, np.zeros(self.reduced_model.full_model.grid.nr)),
                    (d + dry_down_s, 2 * d + dry_down_s,
                     np.asarray(next_rates_m_per_s, dtype=float))]
        if times_s is None:
            times_s = self._grid_times(dry_down_s)[0]
        times = np.asarray(times_s, dtype=float)
        state = np.append(np.asarray(heads0, dtype=float), 0.0)
        out = np.empty((times.size, state.size))
        for index, (start, end, rates) in enumerate(segments):
            last = index == len(segments) - 1
            inside = (times >= start) & ((times <= end) if last else (times < end))
            solution = solve_ivp(self._rhs, (start, end), state, method="BDF", args=(rates,),
                                 dense_output=True, rtol=rtol, atol=atol)
            if solution.status != 0:
                raise SolverError(f"reduced-model integration failed: {solution.message}")
            if inside.any():
                out[inside] = solution.sol(times[inside]).T
            state = solution.y[:, -1]
        return times, out[:, :-1], out[:, -1]

    def _grid_times(self, dry_down_s: float) -> tuple[FloatArray, NDArray[np.int64],
                                                       list[tuple[int, float]]]:
        """Times (s), segment and (segment, τ) of the collocation grid, joins once."""
        times: list[float] = []
        segments: list[int] = []
        keys: list[tuple[int, float]] = []
        for k in SEGMENTS:
            taus = list(self.model.seg[k].tau)
            if k > 1:
                taus = taus[1:]
            times.extend(self._segment_times_s(k, taus, dry_down_s))
            segments.extend([k] * len(taus))
            keys.extend((k, tau) for tau in taus)
        return np.asarray(times), np.asarray(segments, dtype=np.int64), keys

    def _initialise(self, heads0: FloatArray, rates: FloatArray, next_rates: FloatArray,
                    dry_down_s: float) -> None:
        """Set every variable from a simulation under the guessed inputs (consistent start)."""
        m, s = self.model, self._settings
        m.v1.set_values(dict(enumerate(np.clip(rates / s.u_max_m_per_s, 0.0, 1.0))))
        m.v3.set_values(dict(enumerate(np.clip(next_rates / s.u_max_m_per_s, 0.0, 1.0))))
        m.T_days.set_value(dry_down_s / SECONDS_PER_DAY)
        times, _, keys = self._grid_times(dry_down_s)
        _, heads, yields = self.simulate(heads0, rates, next_rates, dry_down_s, times)
        lower, upper = s.zone_m
        joins = {(1, 1.0): (2, 0.0), (2, 1.0): (3, 0.0)}
        seg_rates = {1: rates, 2: np.zeros_like(rates), 3: next_rates}
        for row, (k, tau) in enumerate(keys):
            targets = [(k, tau)] + ([joins[(k, tau)]] if (k, tau) in joins else [])
            for kk, tt in targets:
                b = m.seg[kk]
                for j in m.J:
                    b.eta[tt, j].set_value(float(np.clip(heads[row, j], *s.head_bounds_m)))
                b.Y[tt].set_value(float(yields[row]))
        for k in SEGMENTS:
            b = m.seg[k]
            duration = dry_down_s if k == 2 else s.irrigation_s
            for tau in b.ode_points:
                t = float(self._segment_times_s(k, [tau], dry_down_s)[0])
                tp, ev, rain = self._weather_m_per_s(t)
                b.tp[tau].set_value(tp / MM_PER_DAY_TO_M_PER_S)
                b.ev[tau].set_value(ev / MM_PER_DAY_TO_M_PER_S)
                b.rain[tau].set_value(rain / MM_PER_DAY_TO_M_PER_S)
                state = np.append([b.eta[tau, j].value for j in m.J], b.Y[tau].value)
                rate = self._rhs(t, state, seg_rates[k]) * duration
                for j in m.J:
                    b.deta[tau, j].set_value(float(rate[j]))
                b.dY[tau].set_value(float(rate[-1]))
            for tau, q in b.eps_lower:
                y = b.eta[tau, int(m.outputs[q])].value
                b.eps_lower[tau, q].set_value(max(0.0, lower - y))
                b.eps_upper[tau, q].set_value(max(0.0, y - upper))

    # -- solve -------------------------------------------------------------------------------
    def _warm_guess(self) -> tuple[FloatArray, FloatArray, float]:
        """The previous plan's segment-1 rates (for both segments) and ``T``, else
        :meth:`_default_guess`."""
        if self._warm_start is None:
            return self._default_guess()
        rates, dry_down_s = self._warm_start
        return rates.copy(), rates.copy(), dry_down_s

    def _default_guess(self) -> tuple[FloatArray, FloatArray, float]:
        """Mid rates and ``T = Tub/3`` (clipped to the bounds)."""
        s = self._settings
        nr = self.reduced_model.full_model.grid.nr
        rates = np.full(nr, 0.5 * (s.u_min_m_per_s + s.u_max_m_per_s))
        return rates, rates.copy(), float(np.clip(s.t_ub_s / 3.0, s.t_lb_s, s.t_ub_s))

    def solve(
        self,
        heads0: ArrayLike,
        forcing: Forcing,
        t0_s: float = 0.0,
        *,
        fix_rates_m_per_s: ArrayLike | None = None,
        fix_next_rates_m_per_s: ArrayLike | None = None,
        fix_dry_down_s: float | None = None,
    ) -> HorizonPlan:
        """Solve one horizon from the current cluster heads and the forecast.

        Attempts, until one converges: (1) start from a simulation under the warm-start
        guess (previous plan's segment-1 rates and ``T``, else mid rates and ``T = Tub/3``)
        with ``settings.solver_options``; (2) re-initialise from the default guess with
        ``mu_init =`` :data:`RETRY_MU_INIT`; (3) as (2) with ``tol = settings.retry_tol``.
        A failure of all three is returned as a plan with ``success=False`` (never raised,
        never silent).

        Parameters
        ----------
        heads0 : array_like, shape (r,)
            Cluster heads at the horizon start (m), e.g.
            ``reduced.head_of_cluster(reduced.project(h))``.
        forcing : Forcing
            Daily weather on the same clock as ``t0_s`` (forecast then climatology); the day
            of horizon time ``t`` is that of ``t0_s + t``, the last day repeats.
        t0_s : float, default=0
            Horizon start on the forcing's clock (s).
        fix_rates_m_per_s, fix_next_rates_m_per_s : array_like, shape (nr,), optional
            Hold the rates of segment 1 / 3 at these values (through equal bounds, so the
            compiled derivatives are reused), e.g. to evaluate a given plan.
        fix_dry_down_s : float, optional
            Hold ``T`` (s) at this value.

        Returns
        -------
        HorizonPlan
        """
        tic = time.perf_counter()
        heads0 = self._check_heads(heads0)
        if not isinstance(forcing, Forcing):
            raise InputError(f"forcing must be a Forcing, got {type(forcing).__name__}",
                             column="forcing")
        if not math.isfinite(t0_s) or t0_s < 0:
            raise InputError(f"t0_s must be finite and >= 0, got {t0_s}", column="t0_s")
        s = self._settings
        self._set_data(heads0, forcing, t0_s)
        fixed = self._fix(fix_rates_m_per_s, fix_next_rates_m_per_s, fix_dry_down_s)
        attempts = [("warm start", self._warm_guess(), {}),
                    ("cold start", self._default_guess(), {"mu_init": RETRY_MU_INIT}),
                    ("relaxed tolerance", self._default_guess(),
                     {"mu_init": RETRY_MU_INIT, "tol": s.retry_tol})]
        log: list[dict[str, Any]] = []
        iterations = 0
        results = None
        name = ""
        for name, guess, extra in attempts:
            rates, next_rates, dry_down_s = self._apply_fixed(guess, fixed)
            t_init = time.perf_counter()
            try:
                self._initialise(heads0, rates, next_rates, dry_down_s)
            except RuntimeError as error:
                logger.warning("horizon initialisation (%s) failed: %s", name, error)
                log.append({"attempt": name, "status": f"initialisation failed: {error}"})
                continue
            initialise_s = time.perf_counter() - t_init
            options = {**DEFAULT_SOLVER_OPTIONS, **s.solver_options, **extra}
            results = self._solver.solve(self.model, options=options)
            iterations += int(results.solver.iterations)
            ok = results.solver.termination_condition == TerminationCondition.optimal
            log.append({"attempt": name, "status": str(results.solver.message),
                        "iterations": int(results.solver.iterations),
                        "initialise_s": initialise_s,
                        "reused_build": bool(results.timing["reused_build"])})
            if ok:
                break
            logger.warning("horizon solve (%s) stopped with %s", name, results.solver.message)
        self._restore_bounds()
        success = bool(log) and results is not None and \
            results.solver.termination_condition == TerminationCondition.optimal
        status = f"{log[-1]['status']} ({name})" if log else "no attempt ran"
        plan = self._plan(success, status, iterations, results, log, time.perf_counter() - tic)
        if plan.success and all(f is None for f in fixed):
            self.last_plan = plan
        return plan

    def _check_heads(self, heads0: ArrayLike) -> FloatArray:
        heads = np.asarray(heads0, dtype=float)
        lower, upper = self._settings.head_bounds_m
        if heads.shape != (self.reduced_model.r,):
            raise InputError(f"need {self.reduced_model.r} cluster heads, got shape "
                             f"{heads.shape}", column="heads0")
        if not (np.isfinite(heads).all() and heads.min() > lower and heads.max() < upper):
            raise InputError(f"cluster heads must lie in ({lower}, {upper}) m, got "
                             f"[{heads.min():.4g}, {heads.max():.4g}]", column="heads0")
        return heads

    def _fix(self, rates: ArrayLike | None, next_rates: ArrayLike | None,
             dry_down_s: float | None) -> tuple[Any, Any, Any]:
        """Clamp the bounds of the given decisions; return the normalised fixed values."""
        m, s = self.model, self._settings
        nr = self.reduced_model.full_model.grid.nr
        out: list[Any] = []
        for var, values, name in ((m.v1, rates, "fix_rates_m_per_s"),
                                  (m.v3, next_rates, "fix_next_rates_m_per_s")):
            if values is None:
                out.append(None)
                continue
            v = np.asarray(values, dtype=float) / s.u_max_m_per_s
            if v.shape != (nr,) or v.min() < var[0].lb - 1e-12 or v.max() > 1 + 1e-12:
                raise InputError(f"need {nr} rates within the u bounds, got {values}",
                                 column=name)
            for i in var:
                var[i].setlb(float(v[i]))
                var[i].setub(float(v[i]))
            out.append(v * s.u_max_m_per_s)
        if dry_down_s is None:
            out.append(None)
        else:
            if not s.t_lb_s <= dry_down_s <= s.t_ub_s:
                raise InputError(f"must lie in [{s.t_lb_s}, {s.t_ub_s}] s, got {dry_down_s}",
                                 column="fix_dry_down_s")
            m.T_days.setlb(dry_down_s / SECONDS_PER_DAY)
            m.T_days.setub(dry_down_s / SECONDS_PER_DAY)
            out.append(float(dry_down_s))
        return out[0], out[1], out[2]

    @staticmethod
    def _apply_fixed(guess: tuple[FloatArray, FloatArray, float],
                     fixed: tuple[Any, Any, Any]) -> tuple[FloatArray, FloatArray, float]:
        return tuple(g if f is None else f for g, f in zip(guess, fixed, strict=True))  # type: ignore[return-value]

    def _restore_bounds(self) -> None:
        s = self._settings
        u_lb = s.u_min_m_per_s / s.u_max_m_per_s
        for var in (self.model.v1, self.model.v3):
            for i in var:
                var[i].setlb(u_lb)
                var[i].setub(1.0)
        self.model.T_days.setlb(s.t_lb_s / SECONDS_PER_DAY)
        self.model.T_days.setub(s.t_ub_s / SECONDS_PER_DAY)

    # -- plan --------------------------------------------------------------------------------
    def _plan(self, success: bool, status: str, iterations: int, results: Any,
              log: list[dict[str, Any]], wall_s: float) -> HorizonPlan:
        m, s = self.model, self._settings
        u_max = s.u_max_m_per_s
        rates = np.clip([pyo.value(m.v1[i]) for i in m.S], 0.0, 1.0) * u_max
        next_rates = np.clip([pyo.value(m.v3[i]) for i in m.S], 0.0, 1.0) * u_max
        dry_down_s = float(pyo.value(m.T_days)) * SECONDS_PER_DAY
        times, segment, keys = self._grid_times(dry_down_s)
        states = np.array([[pyo.value(m.seg[k].eta[tau, j]) for j in m.J] for k, tau in keys])
        outputs = states[:, m.outputs]
        slack_rows, dual_rows, binding_rows = [], [], []
        for k in SEGMENTS:
            b = m.seg[k]
            for tau in b.zone_points:
                t = float(self._segment_times_s(k, [tau], dry_down_s)[0])
                for q in m.Q:
                    lo, up = pyo.value(b.eps_lower[tau, q]), pyo.value(b.eps_upper[tau, q])
                    slack_rows.append({"time_s": t, "output": int(m.outputs[q]),
                                       "lower_slack": lo, "upper_slack": up})
                    for kind, con in (("lower", b.zone_lower[tau, q]),
                                      ("upper", b.zone_upper[tau, q])):
                        dual = float(m.dual.get(con, np.nan))
                        dual_rows.append({"constraint": f"zone_{kind}", "time_s": t,
                                          "index": int(m.outputs[q]), "value": dual})
                        body = pyo.value(con.body)
                        gap = body - pyo.value(con.lower if kind == "lower" else con.upper)
                        if abs(gap) <= s.binding_tol_m:
                            binding_rows.append({"constraint": kind, "time_s": t,
                                                 "output": int(m.outputs[q]), "dual": dual})
        for j in m.J:
            dual_rows.append({"constraint": "initial", "time_s": 0.0, "index": int(j),
                              "value": float(m.dual.get(m.initial[j], np.nan))})
        slacks = pd.DataFrame(slack_rows, columns=["time_s", "output", "lower_slack",
                                                   "upper_slack"])
        max_slack = float(slacks[["lower_slack", "upper_slack"]].to_numpy().max())
        zone_met = max_slack <= s.zone_tol_m
        if not zone_met:
            status += f"; zone not met (max slack {max_slack:.3g} m)"
        timing = dict(results.timing) if results is not None else {}
        timing["attempts"] = log
        objective = float(pyo.value(m.objective))
        return HorizonPlan(
            success=success, status=status, rates_m_per_s=rates,
            next_rates_m_per_s=next_rates, irrigation_s=s.irrigation_s, dry_down_s=dry_down_s,
            depth_mm=rates * s.irrigation_s * MM_PER_M, times_s=times, outputs_m=outputs,
            states_m=states, segment=segment, output_clusters=np.asarray(m.outputs),
            yield_deficiency=float(pyo.value(m.seg[3].Y[m.seg[3].tau.last()])),
            slacks=slacks,
            binding=pd.DataFrame(binding_rows, columns=["constraint", "time_s", "output",
                                                        "dual"]),
            duals=pd.DataFrame(dual_rows, columns=["constraint", "time_s", "index", "value"]),
            objective=objective, iterations=iterations, wall_s=wall_s, solver_timing=timing,
            zone_met=zone_met,
            report_zone_m=(s.report_zone_m[0], s.report_zone_m[1]),
        )
