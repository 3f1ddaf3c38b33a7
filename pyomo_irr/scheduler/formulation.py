"""The three-segment Pyomo collocation model of one horizon (DESIGN §5) and its time grid.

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
        + \\frac{Q_u}{2}\\sum_{k \\in\\{1,3\\}}\\sum_s a_s \\frac{u^{(k)}_s}{u_{max}}
        - Q_T\\,\\frac{T}{T_{ub}}
        + \\frac{1}{N_\\epsilon}\\sum_{i,q}\\big(\\underline Q\\,\\underline\\epsilon_{iq}
            + \\bar Q\\,\\bar\\epsilon_{iq} + Q_a\\,\\epsilon^a_{iq}\\big)
    \\quad\\text{s.t.}\\quad
    V_{lb} - \\underline\\epsilon_{iq} \\le y_q(t_i) \\le V_{ub} + \\bar\\epsilon_{iq},
    \\; y_q(t_i) \\ge A_{lb} - \\epsilon^a_{iq},
    \\; \\epsilon \\ge 0,\\; u_{min} \\le u \\le u_{max}

over every collocation point :math:`t_i` after the initial state and every output
(:math:`N_\\epsilon` of each), with :math:`[V_{lb}, V_{ub}]` the conservative zone,
:math:`A_{lb}` the actual zone's lower limit (the stress threshold; per output, raised by the
closed loop's measured margins, and where the second irrigation starts by a margin that grows
with ``T``: :mod:`pyomo_irr.margins`) and :math:`a_s` ring
``s``'s share of the field area. The slack penalties are linear, so they are exact: for weights
above the constraints' multipliers the optimum meets every limit it can meet, with slack
exactly 0 (a quadratic penalty always leaves a violation at which its marginal cost balances
the time reward). The actual zone has the highest priority (:math:`Q_a \\gg \\underline Q`):
the plan gives up the conservative margin before it lets the crop into stress; the actual upper
limit is not imposed (only rain can exceed it, which no plan can undo). Normalisations, so
that weights of order one (scenario 1: :math:`Q_y, Q_u, Q_T, \\underline Q, \\bar Q, Q_a =
1, 1, 1, 100, 1, 10^4`) trade comparable terms: the water term is the field depth applied in
both decided segments (area-weighted over the rings) as a fraction of the most they can apply,
in [0, 1], as is the time term (so :math:`Q_u = Q_T` prices a full-rate irrigation of both
segments like the longest dry-down, and irrigating pays while the stored water lengthens
``T``); the slack terms are means over points, so :math:`\\underline Q = 100` prices a
violation of 1 cm held over the whole horizon like the whole time reward. :math:`Y` is the
FAO-33 relative yield loss of the horizon as a fraction of the season (small, so
:math:`Q_y Y^2` only breaks ties unless :math:`Q_y` is large).

Discretisation: pyomo.dae collocation on finite elements (Radau IIA by default, Biegler 2010
ch. 10), ``ncp`` points per element. The ODEs are written on the collocation polynomial's
derivative itself,
:math:`\\sum_l \\dot\\ell_l(\\tau_i)\\,\\eta_{e,l} / h_e = \\Delta_k g(\\eta_{e,i})`
(``DerivativeVar.get_derivative_expression``), and pyomo.dae's ``*_disc_eq`` constraints are
deactivated, so the derivative variables ``deta``, ``dY`` are in no active constraint and not
in the NLP: per point and state one variable and one equality fewer than the textbook form
(scenario 1, 30 states: 1 612 variables and 1 121 equalities instead of 2 604 and 2 113),
which halves IPOPT's time per iteration (measured in docs/scheduler.md). States are the
cluster heads (O(1) m), rates are normalised by :math:`u_{max}`, ``T`` is in days and weather
in mm/day, so every variable is O(1). Data that changes between horizons — initial heads,
daily weather, time-of-day phase, bounds, zone limits, weights — are mutable Params or
variable bounds, never structure, so the ``cyipopt_nl`` solver reuses its compiled
derivatives on every re-solve.

Weather ensembles (``settings.ensemble_members = N`` ≥ 1, multi-stage MPC with a shared first
stage): segment 1 and its rates :math:`u^{(1)}` are shared (non-anticipative: its 24 h lie in
the forecast days, the same in every member); member :math:`k` has its own segments 2 and 3,
:math:`T_k`, :math:`u^{(3)}_k` and daily weather, starting from the end of segment 1. The
objective keeps the segment-1 terms once and averages the member terms,

.. math::

    Q_y \\overline{Y_k^2} + \\frac{Q_u}{2}\\sum_s a_s \\frac{u^{(1)}_s
        + \\overline{u^{(3)}_{k,s}}}{u_{max}} - Q_T \\frac{\\overline{T_k}}{T_{ub}}
        + \\frac{1}{N_\\epsilon}\\Big(\\sum_{\\text{seg 1}}
        + \\overline{\\sum_{\\text{seg 2, 3 of }k}}\\Big)
        (\\underline Q\\,\\underline\\epsilon + \\bar Q\\,\\bar\\epsilon + Q_a\\,\\epsilon^a),

with :math:`\\overline{\\,\\cdot\\,}` the mean over members, so one member is the problem above.

Weather enters as element averages of a smooth cumulative daily forcing, exact in ``T``
(:mod:`pyomo_irr.scheduler.cumulative`). :class:`HorizonProblem` carries
the built model with the reduced model, crop and settings it was built from: the shared context
of the data writers, the initialisation and the plan.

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

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyomo.environ as pyo
from numpy.typing import NDArray
from pyomo.dae import ContinuousSet, DerivativeVar

from pyomo_irr.crop import Crop
from pyomo_irr.errors import InputError
from pyomo_irr.reduction import ReducedOrderModel
from pyomo_irr.scheduler.cumulative import cumulative, element_averages, ramps
from pyomo_irr.scheduler.settings import COLLOCATION_SCHEMES, SchedulerSettings
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S, SECONDS_PER_DAY

__all__ = ["MEMBER_SEGMENTS", "SEGMENTS", "WEIGHT_NAMES", "WEATHER_NAMES", "HorizonProblem",
           "build_horizon_model", "collocation_points", "element_of_points", "member_blocks",
           "model_crop", "segment_block"]

FloatArray = NDArray[np.float64]

WEIGHT_NAMES = ("yield", "water", "time", "lower", "upper", "actual")
"""Objective weights: Params ``Q_<name>`` of the model, ``weight_<name>`` of the settings."""
MIN_DRIFT_M_PER_DAY = 1e-6
"""Smallest ``next_start_drift_m_per_day`` (m/day): 12 µm over the longest dry-down."""
SEGMENTS = (1, 2, 3)
"""Segment numbers: 1 irrigate, 2 dry-down (free duration T), 3 next irrigation."""
MEMBER_SEGMENTS = (2, 3)
"""Segments every weather member holds a copy of; segment 1 is shared (non-anticipative)."""
WEATHER_NAMES = ("tp", "ev", "rain")
"""Weather of the model: potential transpiration, soil evaporation and rain (mm/day)."""


def model_crop(reduced_model: ReducedOrderModel, crop: Crop | None = None) -> Crop:
    """The crop of ``reduced_model``'s full model, which the uptake in its rhs uses.

    The yield deficiency must use the same crop, so a ``crop`` given beside the reduced model
    must equal it (one crop per scenario); ``None`` takes it.

    Raises
    ------
    InputError
        Naming ``crop``: the full model has no crop, or ``crop`` is another one.
    """
    own = reduced_model.full_model.crop
    if own is None:
        raise InputError("the reduced model's full model has no crop; root uptake and the "
                         "yield deficiency need one", column="crop")
    if crop is not None and crop != own:
        detail = " (same name, other parameters)" if crop.name == own.name else ""
        raise InputError(f"must be the crop of the reduced model's full model ({own.name!r}), "
                         f"got {crop.name!r}{detail}", column="crop")
    return own


def member_blocks(m: pyo.ConcreteModel) -> list[Any]:
    """The blocks of the model's weather members, in member order.

    Member 0 is the model itself (its ``seg[2]``, ``seg[3]``, ``v3``, ``T_days`` and daily
    weather ``<name>_day``, the components of the deterministic model); members 1 … N − 1 of
    an ensemble are ``m.member[i]`` with components of the same names (``seg`` indexed by
    :data:`MEMBER_SEGMENTS`).
    """
    extra = m.component("member")
    return [m] + ([] if extra is None else [extra[i] for i in extra])


def segment_block(m: pyo.ConcreteModel, member: Any, k: int) -> Any:
    """Segment ``k``'s block of the member block ``member``: the shared ``m.seg[1]`` for
    ``k = 1``."""
    return m.seg[1] if k == 1 else member.seg[k]


def collocation_points(tau: Any, scheme: str) -> list[float]:
    """Points of a discretised ``tau`` where the ODE holds (Radau: all but 0; Legendre: the
    interior collocation points)."""
    points = list(tau)
    if scheme == "radau":
        return points[1:]
    elements = set(tau.get_finite_elements())
    return [t for t in points if t not in elements]


@dataclass
class _Build:
    """What every segment's equations share while :func:`build_horizon_model` runs."""

    m: pyo.ConcreteModel
    reduced_model: ReducedOrderModel
    crop: Crop
    settings: SchedulerSettings
    outputs: NDArray[np.int64]
    output_weight: FloatArray
    h3_m: float
    durations_days: dict[int, Any] = field(default_factory=dict)
    """Segment → duration (days): a number, or the variable ``T_days`` for segment 2."""
    starts_days: dict[int, Any] = field(default_factory=dict)
    """Segment → start from the horizon start (days), an expression in ``T_days``."""
    keys: itertools.count[int] = field(default_factory=itertools.count)
    member: Any = None
    """Block of the member being built (:func:`member_blocks`), set by :meth:`for_member`."""

    def segment(self, k: int) -> Any:
        """Segment ``k``'s block of the member being built."""
        return segment_block(self.m, self.member, k)

    def for_member(self, member: Any) -> _Build:
        """The build context of another member: its block, its ``T`` in the durations."""
        irrigation_days = self.settings.irrigation_s / SECONDS_PER_DAY
        return dataclasses.replace(
            self, member=member,
            durations_days={1: irrigation_days, 2: member.T_days, 3: irrigation_days},
            starts_days={1: 0.0, 2: irrigation_days, 3: irrigation_days + member.T_days})

    def share(self, expression: Any) -> Any:
        """``expression`` as a named subexpression ``m.shared[key]`` (written once in NL)."""
        key = next(self.keys)
        self.m.shared[key] = expression
        return self.m.shared[key]


def build_horizon_model(reduced_model: ReducedOrderModel, crop: Crop | None,
                        settings: SchedulerSettings) -> pyo.ConcreteModel:
    """Build the three-segment horizon NLP once (see the module notes for the formulation).

    Parameters
    ----------
    reduced_model : ReducedOrderModel
        Cluster model of the field (``labels = np.arange(n)`` gives the full-order problem).
    crop : Crop or None
        Feddes α and ``Ky`` of the yield deficiency: the crop of
        ``reduced_model.full_model`` (``None`` takes it; another crop raises
        :class:`~pyomo_irr.errors.InputError`).
    settings : SchedulerSettings

    Returns
    -------
    pyomo.environ.ConcreteModel
        Components: ``seg[k]`` blocks (``tau``, ``eta[τ, j]`` cluster heads m, ``Y``, the
        derivative variables ``deta``, ``dY`` and their deactivated ``*_disc_eq``,
        element-average weather ``tp_avg``, ``ev_avg``, ``rain_avg`` in mm/day (Params in
        segment 1, variables held by ``<name>_avg_definition`` to the cumulative
        forcing, which depends on ``T``, in 2 and 3), slacks ``eps_lower``,
        ``eps_upper``, ``eps_actual`` m, constraints ``ode``, ``yield_ode``, ``zone_lower``,
        ``zone_upper``, ``zone_actual``), ``v1``/``v3`` (rates / u_max per sprinkler),
        ``T_days``, mutable Params ``h0`` (m), ``tp_day``, ``ev_day``, ``rain_day`` (mm/day),
        ``clock_days``, ``zone_lower_m``, ``zone_upper_m``, ``actual_floor_m[q]``,
        ``next_start_floor_m[q]`` and ``next_start_drift_m_per_day[q]`` (the actual lower
        limit everywhere, and at the last point of segment 2 ``floor + drift · T_days``),
        the weights
        ``Q_<name>`` of :data:`WEIGHT_NAMES`, constraints ``initial``,
        ``continuity``, ``yield_start``, ``yield_continuity``; objective ``objective`` and
        ``dual``, ``ipopt_zL_out``, ``ipopt_zU_out`` import suffixes. Attributes ``outputs``
        (cluster of each output), ``output_weight`` and ``h3_m``. With
        ``settings.ensemble_members`` ≥ 2, blocks ``member[i]``, i = 1 … N − 1, each with its
        own ``seg[2]``, ``seg[3]``, ``v3``, ``T_days``, ``<name>_day``, ``continuity`` and
        ``yield_continuity`` (the model's own are member 0's; :func:`member_blocks`).
    """
    crop = model_crop(reduced_model, crop)
    grid = reduced_model.full_model.grid
    if max(settings.output_layers) >= grid.nz:
        raise InputError(f"output layers {settings.output_layers} outside 0..{grid.nz - 1}",
                         column="output_layers")
    r = reduced_model.r
    outputs = reduced_model.output_clusters(settings.output_layers)
    in_root = np.isin(grid.layer, settings.output_layers)
    root_count = np.bincount(reduced_model.labels[in_root], minlength=r)[outputs]
    output_weight = root_count / root_count.sum()
    h3 = crop.feddes_h3_high_m if settings.feddes_h3_m is None else float(settings.feddes_h3_m)
    m = pyo.ConcreteModel(name="irrigation_horizon")
    m.outputs = outputs
    m.output_weight = output_weight
    m.h3_m = h3
    _declare_data_and_decisions(m, r, grid.nr, outputs.size, settings)
    _discretise_segments(m, m, SEGMENTS, settings)
    if settings.n_members > 1:
        m.member = pyo.Block(pyo.RangeSet(1, settings.n_members - 1))
        for i in m.member:
            _declare_member(m, m.member[i], settings)
            _discretise_segments(m, m.member[i], MEMBER_SEGMENTS, settings)

    build = _Build(m, reduced_model, crop, settings, outputs, output_weight, h3).for_member(m)
    n_slack = sum(_add_segment_equations(build, k) for k in SEGMENTS)
    _link_start(m)
    _link_member(m, m)
    for member in member_blocks(m)[1:]:
        for k in MEMBER_SEGMENTS:
            _add_segment_equations(build.for_member(member), k)
        _link_member(m, member)
    ring_area = np.bincount(grid.ring[grid.surface_nodes], grid.surface_area, minlength=grid.nr)
    _add_objective(m, ring_area / ring_area.sum(), n_slack, settings)
    return m


def _declare_data_and_decisions(m: pyo.ConcreteModel, r: int, nr: int, n_outputs: int,
                                settings: SchedulerSettings) -> None:
    """Index sets, the mutable data Params, the decisions ``v1, v3, T_days``, the suffixes."""
    n_days = settings.n_weather_days
    m.J = pyo.RangeSet(0, r - 1)
    m.S = pyo.RangeSet(0, nr - 1)
    m.Q = pyo.RangeSet(0, n_outputs - 1)
    m.D = pyo.RangeSet(0, n_days - 1)
    m.h0 = pyo.Param(m.J, mutable=True, initialize=-1.0)
    _declare_member_weather(m, m)
    # Clock of the horizon start: the fraction of its day elapsed (days).
    m.clock_days = pyo.Param(mutable=True, initialize=0.0)
    m.zone_lower_m = pyo.Param(mutable=True, initialize=settings.zone_m[0])
    m.zone_upper_m = pyo.Param(mutable=True, initialize=settings.zone_m[1])
    # The actual zone's lower limit per output: everywhere, and where the second irrigation
    # starts (each raised by the closed loop's measured margins, pyomo_irr.margins).
    m.actual_floor_m = pyo.Param(m.Q, mutable=True, initialize=settings.report_zone_m[0])
    m.next_start_floor_m = pyo.Param(m.Q, mutable=True, initialize=settings.report_zone_m[0])
    # ... plus this much per day of dry-down there; kept positive (MIN_DRIFT_M_PER_DAY), so the
    # NL writer never drops the term and a new value needs no rebuild.
    m.next_start_drift_m_per_day = pyo.Param(m.Q, mutable=True, initialize=MIN_DRIFT_M_PER_DAY)
    for name in WEIGHT_NAMES:
        m.add_component(f"Q_{name}", pyo.Param(mutable=True,
                                               initialize=getattr(settings, f"weight_{name}")))
    u_lb = settings.u_min_m_per_s / settings.u_max_m_per_s
    m.v1 = pyo.Var(m.S, bounds=(u_lb, 1.0), initialize=0.5)
    _declare_member_decisions(m, m, settings)
    m.shared = pyo.Expression(pyo.Any)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zL_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zU_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)


def _declare_member_weather(m: pyo.ConcreteModel, member: Any) -> None:
    """A member's daily weather Params ``<name>_day[d]`` (mm/day) of :data:`WEATHER_NAMES`."""
    for name in WEATHER_NAMES:
        member.add_component(f"{name}_day", pyo.Param(m.D, mutable=True, initialize=0.0))


def _declare_member_decisions(m: pyo.ConcreteModel, member: Any,
                              settings: SchedulerSettings) -> None:
    """A member's own decisions: segment-3 rates ``v3`` (/ u_max) and ``T_days``."""
    u_lb = settings.u_min_m_per_s / settings.u_max_m_per_s
    member.v3 = pyo.Var(m.S, bounds=(u_lb, 1.0), initialize=0.5)
    member.T_days = pyo.Var(bounds=(settings.t_lb_s / SECONDS_PER_DAY,
                                    settings.t_ub_s / SECONDS_PER_DAY),
                            initialize=0.5 * (settings.t_lb_s + settings.t_ub_s)
                            / SECONDS_PER_DAY)


def _declare_member(m: pyo.ConcreteModel, member: Any, settings: SchedulerSettings) -> None:
    """Weather Params and decisions of an ensemble member ``m.member[i]``."""
    _declare_member_weather(m, member)
    _declare_member_decisions(m, member, settings)


def _discretise_segments(m: pyo.ConcreteModel, holder: Any, segments: Sequence[int],
                         settings: SchedulerSettings) -> None:
    """Blocks ``holder.seg[k]`` with the states ``eta``, ``Y`` on ``tau``, discretised by
    collocation."""
    holder.seg = pyo.Block(segments)
    for k in segments:
        b = holder.seg[k]
        b.tau = ContinuousSet(bounds=(0.0, 1.0))
        b.eta = pyo.Var(b.tau, m.J, bounds=settings.head_bounds_m, initialize=-1.0)
        b.deta = DerivativeVar(b.eta, wrt=b.tau)
        b.Y = pyo.Var(b.tau, initialize=0.0)
        b.dY = DerivativeVar(b.Y, wrt=b.tau)
        pyo.TransformationFactory("dae.collocation").apply_to(
            m, wrt=b.tau, nfe=settings.elements[k - 1], ncp=settings.collocation_points,
            scheme=COLLOCATION_SCHEMES[settings.scheme])
        b.deta_disc_eq.deactivate()
        b.dY_disc_eq.deactivate()


def element_of_points(tau: Any, points: Sequence[float]) -> list[int]:
    """Finite element of each point of a discretised ``tau`` (element ``e`` covers
    ``(τ_e, τ_{e+1}]``; τ = 0 belongs to the first)."""
    boundaries = np.asarray(tau.get_finite_elements(), dtype=float)
    index = np.searchsorted(boundaries, np.asarray(points, dtype=float), side="left") - 1
    return [int(e) for e in np.clip(index, 0, boundaries.size - 2)]


def _element_weather(build: _Build, k: int) -> None:
    """Element-average weather ``tp_avg[e], ev_avg[e], rain_avg[e]`` (mm/day) of segment ``k``.

    Segment 1 (known times): mutable Params written with the data. Segments 2 and 3:
    variables, each held by one equality ``avg_e Δ_e = F(t_{e+1}) − F(t_e)`` to the smooth
    cumulative forcing at the element boundaries (:mod:`~pyomo_irr.scheduler.cumulative`),
    which depends on ``T``. Written as Expressions inside every ODE equation instead, the
    ``T``-dependence of the forcing multiplied the derivative build's cost (measured 4× on
    a 12-state model; out of memory at 54 states).
    """
    m, settings = build.m, build.settings
    b = build.segment(k)
    b.E = pyo.RangeSet(0, len(b.tau.get_finite_elements()) - 2)
    if k == 1:
        for name in WEATHER_NAMES:
            b.add_component(f"{name}_avg", pyo.Param(b.E, mutable=True, initialize=0.0))
        return
    width_days = settings.weather_width_s / SECONDS_PER_DAY
    taus = list(b.tau.get_finite_elements())
    times = [m.clock_days + build.starts_days[k] + tau * build.durations_days[k]
             for tau in taus]
    terms = [[build.share(r) for r in ramps(t, settings.n_weather_days, width_days, pyo.sqrt)]
             for t in times]
    for name in WEATHER_NAMES:
        daily = [getattr(build.member, f"{name}_day")[d] for d in m.D]
        total = [build.share(cumulative(daily, t, r))
                 for t, r in zip(times, terms, strict=True)]
        average = pyo.Var(b.E, initialize=1.0)
        b.add_component(f"{name}_avg", average)
        b.add_component(f"{name}_avg_definition", pyo.Constraint(
            b.E, rule=lambda b, e, total=total, average=average:
            average[e] * ((taus[e + 1] - taus[e]) * build.durations_days[k])
            == total[e + 1] - total[e]))


def _add_segment_equations(build: _Build, k: int) -> int:
    """Reduced-model and yield ODEs and the soft zone of segment ``k``.

    Returns the number of (zone point, output) slack pairs of the segment.
    """
    m, settings, outputs = build.m, build.settings, build.outputs
    b = build.segment(k)
    rates = {1: m.v1, 2: None, 3: build.member.v3}[k]
    points = collocation_points(b.tau, settings.scheme)
    zone_points = list(b.tau)[1:]
    b.ode_points = pyo.Set(initialize=points, ordered=True)
    b.zone_points = pyo.Set(initialize=zone_points, ordered=True)
    b.eps_lower = pyo.Var(b.zone_points, m.Q, bounds=(0.0, None), initialize=0.0)
    b.eps_upper = pyo.Var(b.zone_points, m.Q, bounds=(0.0, None), initialize=0.0)
    b.eps_actual = pyo.Var(b.zone_points, m.Q, bounds=(0.0, None), initialize=0.0)
    duration_s = SECONDS_PER_DAY * build.durations_days[k]
    _element_weather(build, k)
    b.ode = pyo.ConstraintList()
    b.yield_ode = pyo.ConstraintList()
    deta = b.deta.get_derivative_expression()
    dY = b.dY.get_derivative_expression()
    for tau, e in zip(points, element_of_points(b.tau, points), strict=True):
        rain = b.rain_avg[e] * MM_PER_DAY_TO_M_PER_S
        u_ring = [rain if rates is None
                  else rates[s] * settings.u_max_m_per_s + rain for s in m.S]
        heads = [b.eta[tau, j] for j in m.J]
        rhs = build.reduced_model.pyomo_rhs(
            heads, u_ring, b.tp_avg[e] * MM_PER_DAY_TO_M_PER_S,
            b.ev_avg[e] * MM_PER_DAY_TO_M_PER_S,
            h3_m=build.h3_m, width_m=settings.feddes_width_m, subexpression=build.share)
        for j in m.J:
            b.ode.add(deta(tau, j) == duration_s * rhs[j])
        stress = sum(float(build.output_weight[q])
                     * (1.0 - build.crop.pyomo_feddes_alpha(b.eta[tau, int(outputs[q])],
                                                            build.h3_m, settings.feddes_width_m))
                     for q in m.Q)
        b.yield_ode.add(dY(tau) == duration_s * build.crop.ky / settings.season_s * stress)
    b.zone_lower = pyo.Constraint(
        b.zone_points, m.Q,
        rule=lambda b, t, q: b.eta[t, int(outputs[q])] + b.eps_lower[t, q] >= m.zone_lower_m)
    b.zone_upper = pyo.Constraint(
        b.zone_points, m.Q,
        rule=lambda b, t, q: b.eta[t, int(outputs[q])] - b.eps_upper[t, q] <= m.zone_upper_m)
    next_start = b.tau.last() if k == 2 else None
    dry_down_days = build.member.T_days
    b.zone_actual = pyo.Constraint(
        b.zone_points, m.Q,
        rule=lambda b, t, q: b.eta[t, int(outputs[q])] + b.eps_actual[t, q]
        >= (m.next_start_floor_m[q] + m.next_start_drift_m_per_day[q] * dry_down_days
            if t == next_start else m.actual_floor_m[q]))
    return len(zone_points) * outputs.size


def _link_start(m: pyo.ConcreteModel) -> None:
    """Initial state and zero initial yield loss of the shared segment 1."""
    first = m.seg[1].tau.first()
    m.initial = pyo.Constraint(m.J, rule=lambda m, j: m.seg[1].eta[first, j] == m.h0[j])
    m.yield_start = pyo.Constraint(expr=m.seg[1].Y[first] == 0.0)


def _link_member(m: pyo.ConcreteModel, member: Any) -> None:
    """Continuity of heads and ``Y`` at a member's joins: from the shared segment 1's end into
    its segment 2, and from its segment 2 into its segment 3."""
    first, last = m.seg[1].tau.first(), m.seg[1].tau.last()

    def seg(k: int) -> Any:
        return segment_block(m, member, k)

    member.continuity = pyo.Constraint(
        list(MEMBER_SEGMENTS), m.J,
        rule=lambda _, k, j: seg(k).eta[first, j] == seg(k - 1).eta[last, j])
    member.yield_continuity = pyo.Constraint(
        list(MEMBER_SEGMENTS), rule=lambda _, k: seg(k).Y[first] == seg(k - 1).Y[last])


def _add_objective(m: pyo.ConcreteModel, ring_fraction: FloatArray, n_slack: int,
                   settings: SchedulerSettings) -> None:
    """The objective of the module notes: yield, field water, time and mean linear slacks,
    each member's terms averaged over the members (the shared segment 1's counted once)."""
    last = m.seg[1].tau.last()
    members = member_blocks(m)

    def mean(terms: list[Any]) -> Any:
        return terms[0] if len(terms) == 1 else pyo.quicksum(terms) / len(terms)

    def slacks(blocks: list[Any]) -> Any:
        return pyo.quicksum(m.Q_lower * b.eps_lower[i] + m.Q_upper * b.eps_upper[i]
                            + m.Q_actual * b.eps_actual[i] for b in blocks for i in b.eps_lower)

    water = pyo.quicksum(float(ring_fraction[s]) * (m.v1[s] + mean([b.v3[s] for b in members]))
                         for s in m.S) / 2.0
    slack = (slacks(list(m.seg.values())) if len(members) == 1 else
             slacks([m.seg[1]]) + mean([slacks([b.seg[k] for k in MEMBER_SEGMENTS])
                                        for b in members])) / n_slack
    m.objective = pyo.Objective(
        expr=m.Q_yield * mean([b.seg[3].Y[last] ** 2 for b in members]) + m.Q_water * water
        - m.Q_time * mean([b.T_days for b in members]) * SECONDS_PER_DAY / settings.t_ub_s
        + slack)


@dataclass(frozen=True)
class HorizonProblem:
    """A built horizon model with what it was built from (the scheduler's shared context).

    Attributes
    ----------
    model : pyomo.environ.ConcreteModel
        The model of :func:`build_horizon_model`.
    reduced_model : ReducedOrderModel
    crop : Crop
        The crop of ``reduced_model.full_model``.
    settings : SchedulerSettings
        The current settings: structural fields as built, data fields as last assigned.
    """

    model: pyo.ConcreteModel
    reduced_model: ReducedOrderModel
    crop: Crop
    settings: SchedulerSettings

    @property
    def nr(self) -> int:
        """Sprinklers (rings) of the field."""
        return int(self.reduced_model.full_model.grid.nr)

    def segment_times_s(self, k: int, taus: Sequence[float], dry_down_s: float) -> FloatArray:
        """Horizon times (s) of the points ``taus`` of segment ``k``: ``t = t_k + τ Δ_k``."""
        d = self.settings.irrigation_s
        start = {1: 0.0, 2: d, 3: d + dry_down_s}[k]
        duration = dry_down_s if k == 2 else d
        return start + duration * np.asarray(taus, dtype=float)

    def grid_times(self, dry_down_s: float) -> tuple[FloatArray, NDArray[np.int64],
                                                     list[tuple[int, float]]]:
        """Times (s), segment and (segment, τ) of the collocation grid, joins once."""
        times: list[float] = []
        segments: list[int] = []
        keys: list[tuple[int, float]] = []
        for k in SEGMENTS:
            taus = list(self.model.seg[k].tau)
            if k > 1:
                taus = taus[1:]
            times.extend(self.segment_times_s(k, taus, dry_down_s))
            segments.extend([k] * len(taus))
            keys.extend((k, tau) for tau in taus)
        return np.asarray(times), np.asarray(segments, dtype=np.int64), keys

    @property
    def members(self) -> list[Any]:
        """The member blocks of the model (:func:`member_blocks`)."""
        return member_blocks(self.model)

    def clip_dry_down_s(self, dry_down_s: float) -> float:
        """``dry_down_s`` within the bounds the model's ``T`` holds now (s): the settings'
        unless a solve has narrowed them (held or bounded ``T``)."""
        lower, upper = self.members[0].T_days.bounds
        return float(np.clip(dry_down_s, lower * SECONDS_PER_DAY, upper * SECONDS_PER_DAY))

    def element_forcing(self, dry_down_s: float, member: int = 0
                        ) -> dict[int, tuple[FloatArray, FloatArray]]:
        """Segment → element boundaries (s, horizon time) and element-average ``tp, ev,
        rain`` (m/s, shape (N_k, 3)), weather member ``member``'s (model index) from its
        Params (numpy twin)."""
        m, s = self.model, self.settings
        clock = float(pyo.value(m.clock_days))
        block = self.members[member]
        daily = [[pyo.value(getattr(block, f"{name}_day")[d]) for d in m.D]
                 for name in WEATHER_NAMES]
        out = {}
        for k in SEGMENTS:
            bounds_s = self.segment_times_s(k, list(m.seg[k].tau.get_finite_elements()),
                                            dry_down_s)
            t_days = clock + bounds_s / SECONDS_PER_DAY
            rates = np.column_stack([
                element_averages(v, t_days, s.weather_width_s / SECONDS_PER_DAY)
                for v in daily]) * MM_PER_DAY_TO_M_PER_S
            out[k] = (bounds_s, rates)
        return out
