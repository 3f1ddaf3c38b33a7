"""Time integration of the full-order field model under the pivot and the weather.

The plant integrates the soil heads ``h`` (one per node) together with the ponded depth ``p``
(m, one per surface node). Under the arm the instantaneous rate is ``nθ`` times the
revolution-averaged rate, far above the soils' Ks, so water ponds and infiltrates after the arm
has passed (DESIGN §9). The surface store obeys

.. math::

    \\frac{dp}{dt} = s - q_\\mathrm{inf} - q_\\mathrm{off},\\qquad
    q_\\mathrm{inf} = \\operatorname{smin}\\Big(s + \\frac{p}{\\tau},\\;
        \\bar K\\,\\frac{p - h_\\mathrm{top} + \\Delta z/2}{\\Delta z/2}\\Big),\\qquad
    q_\\mathrm{off} = \\frac{\\max(p - p_\\max, 0)}{\\tau}

with ``s`` the supplied flux (irrigation + rain), ``K̄ = (Ks + K(h_top))/2`` the surface face's
conductivity with a saturated surface, ``τ`` (default 60 s) the time constant in which
unponded supply enters the soil, and ``smin`` the minimum smoothed over a width of
``10⁻² Ks`` so that Newton's method sees a differentiable switch. The second argument is the
flux of a Dirichlet condition ``h = p`` at the surface: while water stands, the top
condition is the ponding head, as in HYDRUS; when it is gone, the condition is the supplied
flux.

The default integrator (``method="bdf2"``) is the mass-conservative mixed form (Celia et al.
1990) of the variable-step BDF2 formula, started with implicit Euler,
``W(y_{k+1}) − W(y_k) = c ΔW_k + β Δt G(y_{k+1})`` with ``ω = Δt/Δt_{k−1}``,
``c = ω²/(1+2ω)``, ``β = (1+ω)/(1+2ω)`` (``c = 0``, ``β = 1`` for implicit Euler), the stored
water ``W = [V(θ(h) + Ss h), A p]`` and the fluxes ``G``, solved by Newton's method with the
analytic sparse Jacobian. Every flux entering or leaving the field is accumulated with the same
recursion, so the water balance closes to the Newton tolerance. The step is controlled by a
local-error estimate against an explicit predictor (½(y − y_pred) after a restart, Milne's
estimate against the quadratic predictor once three values exist), the step ratio is kept
below 2 (BDF2 is zero-stable below 1 + √2), and the formula restarts with implicit Euler at
every pivot sector switch, day boundary and synchronisation point, so no input is smeared.
The Newton matrix leaves out the weak azimuthal couplings, which makes it banded
(:class:`_SectorBandedMatrix`); its factorisation is reused across Newton iterations and
steps while ``β Δt`` is unchanged and Newton converges fast, and is refreshed when it does not.

**Sector multirate** (``multirate=True``, default). While the pivot waters or water stands,
only the sector under the arm and those it has just left need small steps. Between
synchronisation points (every ``multirate_sync_s``, day boundaries, event starts and ends) the
azimuthal exchange ``E(h)`` of every node is evaluated once, at the interval's start, and held
constant: the columns of the sectors decouple, and because the lagged exchange is the same face
flux with opposite signs on the two sides, it conserves water exactly. Every sector then steps
on its own clock, with its own step-size history, error test and input breakpoints (the arm's
arrival and departure); the sectors still stepping are solved together in one vectorised Newton
iteration per round, on the columns of just those sectors (a
:class:`~pyomo_irr.richards.Subdomain`), with the banded matrix, which is now the exact
Jacobian. The lag changes a node's balance by ``∫(E(h(t)) − E(h(t0))) dt``; the azimuthal
transmissibility is ``Δz²/(r Δθ)²`` of the vertical one (1e-2 at the centre ring of the default
grid, 1e-4 at the outer one), so the error is confined to the centre ring (docs/simulator.md);
after every interval it is estimated per node as ``½|E(t1) − E(t0)| L / V`` and an interval
beyond ``lag_tol_theta`` is redone shorter (:func:`_multirate_interval`).
Intervals without irrigation or ponding use one global step and run on to the next day
boundary or event start (the regular points only serve the lagged exchange). Every sector is
recorded at its own steps: an output time is filled in for a sector's unknowns (and its
share of the cumulative volumes and stored water) when its clock passes it, interpolating
linearly inside that step.

``method="scipy_bdf"`` and ``method="cvode"`` integrate the same ODE with scipy's
``solve_ivp(BDF)`` or SUNDIALS CVODE (scikit-sundae), restarted at every input change, with a
finite-difference Jacobian grouped by the known sparsity — the baselines of the benchmark.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.linalg.lapack import dgbtrf, dgbtrs

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import FACE_AZIMUTHAL
from pyomo_irr.pivot import IrrigationEvent, Pivot
from pyomo_irr.richards import RichardsModel, Subdomain
from pyomo_irr.units import SECONDS_PER_DAY

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

FLUX_NAMES = ("irrigation", "rain", "infiltration", "evaporation", "uptake", "drainage", "runoff")
"""Cumulative volumes (m³) recorded in :attr:`Trajectory.cumulative_m3`."""
METHODS = ("bdf2", "scipy_bdf", "cvode")
SMOOTH_MIN_FRACTION = 1e-2
"""Width of the smooth minimum between supply and infiltration capacity, as a fraction of Ks."""
NEWTON_REFRESH_RATE = 0.1
"""Newton contraction rate above which the factorised matrix is refreshed."""
MULTIRATE_PONDING_M = 1e-6
"""Ponded depth (m) above which an interval without irrigation is still stepped multirate."""
MAX_STEP_GROWTH = 2.0
"""Largest ratio of consecutive steps (variable-step BDF2 is zero-stable below 1 + √2)."""
MIN_LAG_WINDOW_S = 60.0
"""Shortest multirate interval the lag-error control will cut to (s)."""
BLOCK_CACHE_SIZE = 512
"""Sets of sector columns whose models and Newton matrices a simulation keeps."""


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of :func:`simulate`.

    Attributes
    ----------
    method : {"bdf2", "scipy_bdf", "cvode"}
        Integrator (see the module docstring).
    rtol, atol_m : float
        Local-error tolerances on heads (relative, m); ponded depth uses ``atol_m`` too.
    max_step_s, initial_step_s : float
        Largest step and the first step after each input change (s).
    newton_tol_theta : float
        Newton stops when the largest update, as water content ``W'(y) δy / V``, is below
        this (m³/m³): a mass tolerance, well defined also where the soil is saturated.
    theta_tol : float
        Local-error tolerance on water content (m³/m³); a node passes the error test if its
        head error is within ``atol_m + rtol |h|`` or its water-content error within this.
    max_newton_iterations : int
    ponding_release_s : float
        ``τ``: time constant in which unponded supplied water enters the soil (s).
    max_ponding_m : float or None
        Ponded depth beyond which water runs off (m); ``None`` keeps all water on the field.
    output_interval_s : float
        Spacing of the recorded trajectory (s); values between steps (a sector's own steps in
        the multirate scheme) are interpolated linearly.
    multirate : bool
        Step every sector on its own clock while the pivot waters or water is ponded, with the
        azimuthal exchange lagged (module docstring); ``False`` keeps one global step.
    multirate_sync_s : float
        Longest time the sectors' clocks run apart and the azimuthal exchange is held
        constant (s; default half a revolution); the clocks also meet at day boundaries and
        event starts and ends. Shorter is more accurate at the centre ring, longer cheaper
        (docs/simulator.md).
    lag_tol_theta : float
        Largest water-content error (m³/m³) a multirate interval may make by holding the
        azimuthal exchange ``E`` constant, estimated per node as ``½|E(t1) − E(t0)| L / V``;
        an interval beyond it is redone shorter and the next one starts shorter.
    """

    method: str = "bdf2"
    rtol: float = 1e-2
    atol_m: float = 1e-2
    max_step_s: float = 6 * 3600.0
    initial_step_s: float = 10.0
    newton_tol_theta: float = 1e-10
    theta_tol: float = 1e-4
    max_newton_iterations: int = 10
    ponding_release_s: float = 60.0
    max_ponding_m: float | None = None
    output_interval_s: float = 3600.0
    multirate: bool = True
    multirate_sync_s: float = 14400.0
    lag_tol_theta: float = 3e-2

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; use one of {METHODS}",
                             column="method")
        for name in ("rtol", "atol_m", "max_step_s", "initial_step_s", "newton_tol_theta",
                     "theta_tol", "ponding_release_s", "output_interval_s", "multirate_sync_s",
                     "lag_tol_theta"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"must be > 0, got {value!r}", column=name)
        if self.max_ponding_m is not None and not self.max_ponding_m >= 0:
            raise InputError(f"must be >= 0 m, got {self.max_ponding_m}", column="max_ponding_m")


@dataclass
class SolverStats:
    """Work done by the integrator.

    ``steps`` and ``rejected_steps`` count sector steps in the multirate scheme (one round of
    the vectorised Newton solve advances many sectors); Newton iterations, Jacobian
    evaluations and factorisations are whole-field.
    """

    steps: int = 0
    rejected_steps: int = 0
    rejected_intervals: int = 0
    """Multirate intervals redone shorter because the lagged exchange was too inaccurate."""
    newton_iterations: int = 0
    jacobian_evaluations: int = 0
    factorizations: int = 0
    rhs_evaluations: int = 0
    wall_s: float = 0.0


@dataclass
class Trajectory:
    """Result of :func:`simulate`.

    Attributes
    ----------
    times_s : ndarray, shape (T,)
    heads_m : ndarray, shape (T, n)
        Pressure head of every node (m).
    ponding_m : ndarray, shape (T, n_surface)
        Ponded depth on every surface node (m).
    cumulative_m3 : dict of str to ndarray, shape (T,)
        Cumulative volumes since the start, keys :data:`FLUX_NAMES` (m³).
    storage_m3 : ndarray, shape (T,)
        Water stored in the soil plus ponded on it (m³).
    stats : SolverStats
    """

    times_s: FloatArray
    heads_m: FloatArray
    ponding_m: FloatArray
    cumulative_m3: dict[str, FloatArray]
    storage_m3: FloatArray
    stats: SolverStats = field(default_factory=SolverStats)

    @property
    def final_heads_m(self) -> FloatArray:
        """Heads at the end (m)."""
        return self.heads_m[-1]

    @property
    def final_ponding_m(self) -> FloatArray:
        """Ponded depths at the end (m)."""
        return self.ponding_m[-1]

    def water_balance(self) -> dict[str, float]:
        """Storage change against the boundary fluxes over the whole run (m³).

        ``error = ΔS − (irrigation + rain − evaporation − uptake − drainage − runoff)``;
        ``relative_error`` divides by the sum of all the terms' magnitudes.
        """
        c = {k: float(v[-1] - v[0]) for k, v in self.cumulative_m3.items()}
        change = float(self.storage_m3[-1] - self.storage_m3[0])
        net_in = (c["irrigation"] + c["rain"] - c["evaporation"] - c["uptake"] - c["drainage"]
                  - c["runoff"])
        scale = abs(change) + sum(abs(c[k]) for k in FLUX_NAMES if k != "infiltration")
        error = change - net_in
        return {"storage_change": change, **c, "error": error,
                "relative_error": abs(error) / scale if scale > 0 else 0.0}

    def layer_heads(self, model: RichardsModel, layer: int) -> FloatArray:
        """Heads of one layer's nodes (T × nr·nθ, m; layer 0 at the surface)."""
        return self.heads_m[:, model.grid.layer_nodes(layer)]


class _PondedField:
    """Fluxes ``G(y)`` and storage ``W(y)`` of the soil + surface-store system of a
    subdomain: the whole field, or the columns of some sectors (azimuthal faces closed).

    The local unknowns are ``y = [h of the subdomain's nodes, p of its top nodes]``;
    :attr:`unknowns` maps them to the field's ``[h, p]`` and :attr:`surface` the top nodes to
    surface-node indices.
    """

    def __init__(self, model: RichardsModel, settings: SimulationSettings,
                 subdomain: Subdomain | None = None) -> None:
        self.model = model
        g = model.grid
        d = self.subdomain = subdomain or model.whole
        self.n, self.ns = d.n, d.top.size
        self.top = d.top
        self.surface = d.nodes[d.top]
        self.unknowns = np.concatenate([d.nodes, g.n + self.surface])
        self.area = d.surface_area
        self.half_dz = 0.5 * g.dz
        self.ks_top = model.saturated_conductivity()[self.surface]
        # Volume per unknown: node volumes, and the surface nodes' volumes for the surface
        # stores (so that a ponded depth change counts like the same water in the top node).
        self.unit_volume = np.concatenate([d.volumes, d.volumes[self.top]])
        self.tau = settings.ponding_release_s
        self.smooth_eps2 = (SMOOTH_MIN_FRACTION * self.ks_top) ** 2
        self.max_ponding = settings.max_ponding_m
        self.azimuthal = g.face_kind == FACE_AZIMUTHAL
        self.sector_of_unknown = g.sector[self.unknowns % g.n]

    def storage(self, y: FloatArray) -> FloatArray:
        """``W(y)`` per unknown (m³)."""
        return np.concatenate([self.model.storage_m3(y[: self.n], self.subdomain),
                               self.area * y[self.n:]])

    def storage_and_derivative(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``W(y)`` per unknown (m³) and ``dW/dy`` (diagonal; m², m³/m)."""
        w_soil, c = self.model.storage_and_capacity(y[: self.n], self.subdomain)
        return (np.concatenate([w_soil, self.area * y[self.n:]]),
                np.concatenate([self.subdomain.volumes * c, self.area]))

    @property
    def ponding_pattern(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Rows and columns (unknown indices) of the surface-store Jacobian entries."""
        ps = self.n + np.arange(self.ns)
        return (np.concatenate([self.top, self.top, ps, ps]),
                np.concatenate([self.top, ps, self.top, ps]))

    def azimuthal_exchange(self, y: FloatArray) -> FloatArray:
        """Net inflow of every node of the field (``y`` the field's unknowns) through its
        azimuthal faces (m³/s; sums to 0)."""
        g = self.model.grid
        q = self.model.face_flux(y[: g.n], self.azimuthal)
        a, b = g.face_a[self.azimuthal], g.face_b[self.azimuthal]
        exchange: FloatArray = (np.bincount(a, q, minlength=g.n)  # type: ignore[assignment]
                                - np.bincount(b, q, minlength=g.n))  # float weights: float64
        return exchange

    def surface_rates(
        self, y: FloatArray, supply: FloatArray,
        conductivity_top: tuple[FloatArray, FloatArray] | None = None,
    ) -> dict[str, FloatArray]:
        """Infiltration and runoff (m/s) of every surface store and their derivatives
        (``conductivity_top``: K and dK/dh of the top nodes, if already evaluated)."""
        n, top = self.n, self.top
        h_top, p = y[top], y[n:]
        k_top, dk_top = conductivity_top or self.model.conductivity(h_top, self.surface)
        k_face = 0.5 * (self.ks_top + k_top)
        head = (p - h_top + self.half_dz) / self.half_dz
        capacity = k_face * head
        release = supply + p / self.tau
        # Smooth minimum (a + b − sqrt((a − b)² + ε²))/2 with ε = SMOOTH_MIN_FRACTION·Ks.
        gap = capacity - release
        root = np.sqrt(gap * gap + self.smooth_eps2)
        w_capacity = 0.5 * (1.0 - gap / root)  # ∂q_inf/∂capacity; ∂q_inf/∂release = 1 − w
        if self.max_ponding is None:
            q_off = doff_dp = np.zeros_like(p)
        else:
            q_off = np.maximum(p - self.max_ponding, 0.0) / self.tau
            doff_dp = (p > self.max_ponding) / self.tau
        return {"infiltration": 0.5 * (capacity + release - root), "runoff": q_off,
                "dinf_dh": w_capacity * (0.5 * dk_top * head - k_face / self.half_dz),
                "dinf_dp": w_capacity * k_face / self.half_dz + (1.0 - w_capacity) / self.tau,
                "doff_dp": doff_dp}

    def fluxes(
        self, y: FloatArray, supply: FloatArray, tp: float, ev: float, jacobian: bool,
        lagged_m3_per_s: FloatArray | None = None,
    ) -> tuple[FloatArray, tuple[FloatArray, FloatArray] | None]:
        """``G(y)`` (m³/s) and, when asked, the entries of ``∂G/∂y``: the soil's at the
        subdomain's ``jacobian_pattern`` and the surface store's at :attr:`ponding_pattern`.

        ``lagged_m3_per_s`` (per node, constant) is the azimuthal exchange of a subdomain of
        sector columns, whose own azimuthal faces are closed.
        """
        n, top, area = self.n, self.top, self.area
        h = y[:n]
        k, dk = self.model.conductivity(h, self.subdomain.nodes)
        surface = self.surface_rates(y, supply, (k[top], dk[top]))
        q_inf = surface["infiltration"]
        if jacobian:
            q_soil, soil_entries = self.model.net_flux_and_jacobian_entries(
                h, 0.0, tp, ev, subdomain=self.subdomain, conductivity=(k, dk))
        else:
            q_soil = self.model.net_flux(h, 0.0, tp, ev, subdomain=self.subdomain,
                                         conductivity=(k, dk))
        if lagged_m3_per_s is not None:
            q_soil += lagged_m3_per_s
        q_soil[top] += area * q_inf
        g_y = np.concatenate([q_soil, area * (supply - q_inf - surface["runoff"])])
        if not jacobian:
            return g_y, None
        dq_dh, dq_dp = surface["dinf_dh"], surface["dinf_dp"]
        pond_entries = np.concatenate([area * dq_dh, area * dq_dp, -area * dq_dh,
                                       -area * (dq_dp + surface["doff_dp"])])
        return g_y, (soil_entries, pond_entries)

    def step_volumes(self, y: FloatArray, irrigation: FloatArray, rain: float, tp: float,
                     ev: float, dt_s: FloatArray) -> FloatArray:
        """Boundary volumes ``Δt·rate(y)`` of every unknown (m³; rows in the order of
        :data:`FLUX_NAMES`, shape ``(7, unknowns)``): the surface terms on the surface stores,
        the soil terms on the nodes.

        ``dt_s`` is the step of every unknown (one per sector in the multirate scheme).
        """
        n, area = self.n, self.area
        dt_soil, dt_surface = dt_s[:n], dt_s[n:] * area
        soil = self.model.node_boundary_fluxes(y[:n], 0.0, tp, ev, subdomain=self.subdomain)
        surface = self.surface_rates(y, irrigation + rain)
        volumes = np.zeros((len(FLUX_NAMES), y.size))
        volumes[[0, 1, 2, 6], n:] = dt_surface * np.array(
            [irrigation, np.full(self.ns, rain), surface["infiltration"], surface["runoff"]])
        volumes[3:6, :n] = dt_soil * np.array([soil["evaporation"], soil["uptake"],
                                               soil["drainage"]])
        return volumes


class _SectorBandedMatrix:
    """Newton matrix ``W'(y) − β Δt ∂G/∂y`` without the azimuthal couplings, as a band matrix.

    The unknowns are reordered sector by sector, each sector as ``[p(ring 0…nr−1),
    h(layer 0, rings), h(layer 1, rings), …]``, so that radial and axial neighbours and the
    surface store lie within ``nr`` of each other: the matrix is banded with half-width ``nr``
    and LAPACK's banded LU (``dgbtrf``/``dgbtrs``) costs O(n·nr²). Azimuthal exchange between
    sectors is orders of magnitude weaker than the vertical one (transmissibility ratio
    ``Δz²/(r Δθ)²``, below 1 % on the default grid), so leaving it out of the Newton matrix only
    turns Newton's quadratic convergence into a fast linear one; the residual keeps every flux,
    so the converged step and its water balance are exact. In the multirate scheme the
    azimuthal exchange is lagged and the matrix is exact. ``β Δt`` may differ by sector.
    """

    def __init__(self, system: _PondedField) -> None:
        g, d = system.model.grid, system.subdomain
        nr = g.nr
        block = nr * (g.nz + 1)
        sector = g.sector[d.nodes]
        rank = np.searchsorted(np.unique(sector), sector)  # the sector's place in the subdomain
        pos_h = rank * block + nr + g.layer[d.nodes] * nr + g.ring[d.nodes]
        pos_p = rank[d.top] * block + g.ring[system.surface]
        self.position = np.concatenate([pos_h, pos_p])
        self.size = self.position.size
        self.kl = self.ku = nr
        rows, cols = d.jacobian_pattern
        face_kind = np.concatenate([np.tile(d.face_kind, 4), np.full(d.n, -1)])
        self.keep = face_kind != FACE_AZIMUTHAL
        p_rows, p_cols = system.ponding_pattern
        self.entry_rows = np.concatenate([rows[self.keep], p_rows])
        cols = np.concatenate([cols[self.keep], p_cols])
        self.shape = (2 * self.kl + self.ku + 1, self.size)
        self.flat = np.concatenate([self._flat(self.position[self.entry_rows],
                                               self.position[cols]),
                                    self._flat(self.position, self.position)])
        self.lu: FloatArray | None = None
        self.pivots: NDArray[np.int32] | None = None
        self.dt_s: FloatArray | None = None

    def _flat(self, pr: NDArray[np.int64], pc: NDArray[np.int64]) -> NDArray[np.int64]:
        return (self.kl + self.ku + pr - pc) * self.size + pc

    def is_current(self, dt_s: FloatArray) -> bool:
        """Whether the factorisation exists and was made with these steps."""
        return self.lu is not None and self.dt_s is not None \
            and np.array_equal(self.dt_s, dt_s)

    def factor(self, storage_derivative: FloatArray, entries: tuple[FloatArray, FloatArray],
               dt_s: FloatArray) -> bool:
        """Assemble and factor with the step ``dt_s`` of every unknown; ``False`` if singular."""
        soil, pond = entries
        data = np.concatenate([-dt_s[self.entry_rows] * np.concatenate([soil[self.keep], pond]),
                               storage_derivative])
        ab = np.bincount(self.flat, data, minlength=self.shape[0] * self.size).reshape(self.shape)
        lu, pivots, info = dgbtrf(ab, self.kl, self.ku)
        if info != 0:
            self.lu = None
            return False
        self.lu, self.pivots, self.dt_s = lu, pivots, dt_s.copy()
        return True

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solve with the last factorisation (unknowns in the simulator's order)."""
        assert self.lu is not None and self.pivots is not None
        banded = np.empty(self.size)
        banded[self.position] = rhs
        x, info = dgbtrs(self.lu, self.kl, self.ku, banded, self.pivots)
        return x[self.position]


@dataclass
class _Recorder:
    """The unknowns, cumulative volumes and stored water at the output times, gathered
    unknown by unknown as each clock passes an output time (linear interpolation inside the
    step that crosses it), so that sectors on their own clocks are recorded at their own
    steps."""

    out_times: FloatArray
    n_unknowns: int
    values: FloatArray = field(init=False)
    cumulative: FloatArray = field(init=False)
    storage: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.values = np.full((self.out_times.size, self.n_unknowns), np.nan)
        self.cumulative = np.zeros((self.out_times.size, len(FLUX_NAMES)))
        self.storage = np.zeros(self.out_times.size)

    def rows(self, t_a: float, t_b: float) -> tuple[NDArray[np.int64], FloatArray, FloatArray,
                                                     FloatArray]:
        """A copy of the rows of the output times in ``(t_a, t_b]``, for :meth:`restore`."""
        rows = np.flatnonzero((self.out_times > t_a) & (self.out_times <= t_b))
        return rows, self.values[rows], self.cumulative[rows], self.storage[rows]

    def restore(self, saved: tuple[NDArray[np.int64], FloatArray, FloatArray,
                                   FloatArray]) -> None:
        """Put back rows saved by :meth:`rows` (an interval is redone)."""
        rows, values, cumulative, storage = saved
        self.values[rows], self.cumulative[rows], self.storage[rows] = values, cumulative, storage

    def due(self, t_a: float, t_b: float) -> bool:
        """Whether an output time lies in ``[t_a, t_b]``."""
        return bool(np.any((self.out_times >= t_a) & (self.out_times <= t_b)))

    def record(self, t_a: FloatArray, t_b: FloatArray, unknowns: NDArray[np.int64],
               y_a: FloatArray, y_b: FloatArray, cumulative_a: FloatArray,
               cumulative_b: FloatArray, stored_a: FloatArray, stored_b: FloatArray) -> None:
        """``unknowns`` went from ``y_a`` at ``t_a`` to ``y_b`` at ``t_b`` (per unknown):
        store them at every output time in ``(t_a, t_b]`` (at ``t_a`` if ``t_a == t_b``) and
        add their shares of the cumulative volumes (``(7, k)``) and stored water (m³)."""
        first, last = np.searchsorted(self.out_times, [t_a.min(), t_b.max()], side="left")
        for j in range(first, min(last + 1, self.out_times.size)):
            tau = self.out_times[j]
            at = ((t_a < tau) & (tau <= t_b)) | ((t_a == tau) & (t_b == tau))
            if not np.any(at):
                continue
            span = t_b[at] - t_a[at]
            w = np.where(span > 0, (tau - t_a[at]) / np.where(span > 0, span, 1.0), 1.0)
            self.values[j, unknowns[at]] = (1 - w) * y_a[at] + w * y_b[at]
            self.cumulative[j] += np.sum((1 - w) * cumulative_a[:, at] + w * cumulative_b[:, at],
                                         axis=1)
            self.storage[j] += float(np.sum((1 - w) * stored_a[at] + w * stored_b[at]))


def simulate(
    model: RichardsModel,
    h0: ArrayLike,
    events: Sequence[IrrigationEvent],
    forcing: Forcing,
    t_end_s: float,
    *,
    pivot: Pivot | None = None,
    settings: SimulationSettings | None = None,
    t_start_s: float = 0.0,
    ponding0_m: ArrayLike | None = None,
    **overrides: object,
) -> Trajectory:
    """Integrate the field from ``t_start_s`` to ``t_end_s``.

    Parameters
    ----------
    model : RichardsModel
    h0 : float or array of shape (n,)
        Initial heads (m).
    events : sequence of IrrigationEvent
        Pivot runs (revolution-averaged rates per ring); rain comes from ``forcing``.
    forcing : Forcing
        Daily rain, potential transpiration and evaporation; day 0 starts at time 0.
    t_end_s : float
    pivot : Pivot, optional
        Defaults to ``Pivot(model.grid)`` (8 h per revolution).
    settings : SimulationSettings, optional
        Keyword ``overrides`` replace fields of it (``simulate(..., rtol=1e-4)``).
    ponding0_m : array of shape (n_surface,), optional
        Initial ponded depths (m), default 0.

    Returns
    -------
    Trajectory
        Heads and ponded depths every ``output_interval_s`` (and at ``t_end_s``), cumulative
        fluxes, storage and solver statistics.
    """
    settings = replace(settings or SimulationSettings(), **overrides)  # type: ignore[arg-type]
    pivot = pivot or Pivot(model.grid)
    for event in events:
        pivot.check_event(event)
    if not t_end_s > t_start_s:
        raise InputError(f"t_end_s ({t_end_s}) must be after t_start_s ({t_start_s})",
                         column="t_end_s")
    h0 = np.broadcast_to(np.asarray(h0, dtype=float), (model.n,)).copy()
    if not np.all(np.isfinite(h0)):
        raise InputError("initial heads must be finite", column="h0")
    p0 = (np.zeros(model.grid.n_surface) if ponding0_m is None
          else np.broadcast_to(np.asarray(ponding0_m, float), (model.grid.n_surface,)).copy())
    system = _PondedField(model, settings)
    breakpoints = np.unique(np.concatenate([
        [t_start_s],
        pivot.switch_times(events, t_start_s, t_end_s),
        forcing.day_boundaries(t_start_s, t_end_s),
        [t_end_s],
    ]))
    out_times = np.unique(np.concatenate([
        np.arange(t_start_s, t_end_s, settings.output_interval_s), [t_end_s]]))
    recorder = _Recorder(out_times, model.n + model.grid.n_surface)
    stats = SolverStats()
    wall0 = time.perf_counter()
    integrate = _mixed_bdf2 if settings.method == "bdf2" else _library_ode
    integrate(system, np.concatenate([h0, p0]), breakpoints, events, pivot, forcing, settings,
              recorder, stats)
    stats.wall_s = time.perf_counter() - wall0
    if np.any(np.isnan(recorder.values)):
        raise SolverError("internal error: some output times were not recorded")
    n = model.n
    return Trajectory(
        times_s=out_times,
        heads_m=recorder.values[:, :n],
        ponding_m=recorder.values[:, n:],
        cumulative_m3={name: recorder.cumulative[:, k] for k, name in enumerate(FLUX_NAMES)},
        storage_m3=recorder.storage,
        stats=stats,
    )


def _segment_inputs(
    t_mid: float, events: Sequence[IrrigationEvent], pivot: Pivot, forcing: Forcing
) -> tuple[FloatArray, float, float, float]:
    """Irrigation per surface node, and rain, tp, ev (m/s) inside one input segment."""
    rain, tp, ev = forcing.at(t_mid)
    return pivot.surface_input(t_mid, events), rain, tp, ev


class _Groups:
    """A partition of the unknowns into groups that step on their own clocks.

    One group is the global scheme; one group per sector the multirate scheme.
    """

    def __init__(self, of_unknown: NDArray[np.int64]) -> None:
        self.of_unknown = of_unknown
        self.count = int(of_unknown.max()) + 1
        self.order = np.argsort(of_unknown, kind="stable")
        self.starts = np.searchsorted(of_unknown[self.order], np.arange(self.count))

    def max(self, values: FloatArray) -> FloatArray:
        """Largest value in every group."""
        return np.maximum.reduceat(values[self.order], self.starts)

    def expand(self, per_group: NDArray) -> NDArray:
        """Per-group values on every unknown."""
        return per_group[self.of_unknown]


@dataclass
class _State:
    """The integrator's state at the clocks' common time (the field's unknowns)."""

    y: FloatArray
    cumulative: FloatArray
    """Boundary volumes since the start, per unknown (m³, shape ``(7, unknowns)``)."""
    stored: FloatArray
    """``W(y)``, water stored per unknown (m³)."""
    ydot: FloatArray
    dt_s: FloatArray
    """Next step of every sector (s): a sector keeps its own step history."""

    def copy(self) -> _State:
        """An independent copy (to redo an interval from)."""
        return _State(self.y.copy(), self.cumulative.copy(), self.stored.copy(),
                      self.ydot.copy(), self.dt_s.copy())

    def restore(self, saved: _State) -> None:
        """Go back to ``saved``, in place."""
        for name in ("y", "cumulative", "stored", "ydot", "dt_s"):
            getattr(self, name)[...] = getattr(saved, name)


@dataclass
class _Block:
    """Unknowns solved together in one Newton iteration per round: a subdomain's system, its
    Newton matrix, and its groups of unknowns that keep their own clocks.

    ``members[g]`` is local group ``g``'s group in the interval (its sector in the multirate
    scheme, 0 in the global one).
    """

    system: _PondedField
    matrix: _SectorBandedMatrix
    groups: _Groups
    members: NDArray[np.int64]

    @classmethod
    def of(cls, model: RichardsModel, settings: SimulationSettings,
           sectors: NDArray[np.int64] | None) -> _Block:
        """The whole field as one group (``sectors=None``), or the columns of ``sectors``
        (increasing) with one group per sector."""
        if sectors is None:
            system = _PondedField(model, settings)
            return cls(system, _SectorBandedMatrix(system),
                       _Groups(np.zeros(system.unknowns.size, dtype=np.int64)),
                       np.zeros(1, dtype=np.int64))
        system = _PondedField(model, settings, Subdomain.sectors(model.grid, sectors))
        return cls(system, _SectorBandedMatrix(system),
                   _Groups(np.searchsorted(sectors, system.sector_of_unknown)), sectors)


class _Blocks:
    """The blocks an integration uses: the whole field, and the columns of the sectors still
    stepping in a multirate interval. That set shrinks within an interval and the same sets
    recur with every revolution, so blocks are kept (up to :data:`BLOCK_CACHE_SIZE`)."""

    def __init__(self, model: RichardsModel, settings: SimulationSettings) -> None:
        self.model, self.settings = model, settings
        self.field = _Block.of(model, settings, None)
        self.cache: dict[bytes, _Block] = {}
        self.last = self.field

    def refresh(self) -> None:
        """Drop the factorisations in use (the fluxes changed)."""
        self.field.matrix.lu = self.last.matrix.lu = None

    def columns(self, sectors: NDArray[np.int64]) -> _Block:
        """The block of the columns of ``sectors`` (increasing), without a factorisation
        when it was not the last one used."""
        key = sectors.tobytes()
        block = self.cache.get(key)
        if block is None:
            if len(self.cache) >= BLOCK_CACHE_SIZE:
                del self.cache[next(iter(self.cache))]
            block = self.cache[key] = _Block.of(self.model, self.settings, sectors)
        if block is not self.last:
            self.last.matrix.lu = None  # stale once another block steps; frees memory
            self.last = block
        return block


@dataclass
class _Formula:
    """One step of every unknown of a block in mixed form,
    ``W(y) − W(y_n) − carry_m3 − implicit_step_s · G(y) = 0``: implicit Euler
    (``carry = 0``, ``implicit_step = Δt``) or variable-step BDF2
    (``carry = ω²/(1+2ω) ΔW_{n−1}``, ``implicit_step = (1+ω)/(1+2ω) Δt``, ``ω = Δt/Δt_{n−1}``).
    """

    implicit_step_s: FloatArray
    carry_fraction: FloatArray
    carry_m3: FloatArray
    predicted: FloatArray
    """Explicit predictor: Newton's start and the reference of the error estimate."""
    error_coefficient: FloatArray
    """Local error ≈ coefficient × (y − predicted)."""


class _History:
    """Back values of every group's variable-step BDF2 formula within one interval.

    A group's first step after the interval's start or an input change is implicit Euler
    (error ½(y − y_n − Δt ẏ)); the next uses BDF2 with the same estimate; from then on the
    predictor is the quadratic through the last three values and the error estimate Milne's
    ``Δt/(Δt + Δt_{n−1} + Δt_{n−2}) · (1+ω)/(1+2ω) · (y − predicted)``. Stored water changes and
    boundary volumes follow the same recursion, so the water balance stays exact; the lagged
    exchange, constant over the interval, is integrated exactly (BDF2 is exact for linear
    solutions), so it stays conservative between sectors.
    """

    def __init__(self, n_groups: int, state: _State) -> None:
        self.count = np.zeros(n_groups, dtype=np.int64)
        self.step_1, self.step_2 = np.zeros(n_groups), np.zeros(n_groups)
        self.exponent = np.full(n_groups, 0.5)
        self.y_1, self.y_2 = state.y.copy(), state.y.copy()
        self.stored_change = np.zeros(state.y.size)
        self.volumes = np.zeros_like(state.cumulative)

    def formula(self, block: _Block, state: _State, step: FloatArray) -> _Formula:
        """The formula of ``block``'s groups for the steps ``step`` (per interval group)."""
        members, unknowns, expand = block.members, block.system.unknowns, block.groups.expand
        count, s = self.count[members], step[members]
        h1, h2 = self.step_1[members], self.step_2[members]
        bdf2, quadratic = count >= 1, count >= 2
        omega = np.where(bdf2, s / np.where(bdf2, h1, 1.0), 0.0)
        carry = omega**2 / (1.0 + 2.0 * omega)
        beta = np.where(bdf2, (1.0 + omega) / (1.0 + 2.0 * omega), 1.0)
        self.exponent[members] = np.where(quadratic, 1.0 / 3.0, 0.5)
        milne = s / np.where(quadratic, s + h1 + h2, 1.0) * beta
        step_u, h1_u, h2_u = expand(s), expand(h1), expand(h2)
        slope = state.ydot[unknowns]  # (y_n − y_{n−1}) / Δt_{n−1}
        linear = state.y[unknowns] + step_u * slope
        back_slope = (self.y_1[unknowns] - self.y_2[unknowns]) / np.where(h2_u > 0, h2_u, 1.0)
        curvature = (slope - back_slope) / np.where(h1_u + h2_u > 0, h1_u + h2_u, 1.0)
        predicted = np.where(expand(quadratic), linear + step_u * (step_u + h1_u) * curvature,
                             linear)
        carry_u = expand(carry)
        return _Formula(expand(beta) * step_u, carry_u, carry_u * self.stored_change[unknowns],
                        predicted, expand(np.where(quadratic, milne, 0.5)))

    def error_exponent(self) -> FloatArray:
        """``1/(p+1)`` of every group's last error estimate (p its order)."""
        return self.exponent

    def accept(self, block: _Block, accepted: NDArray[np.bool_], step: FloatArray,
               y_old: FloatArray, y_new: FloatArray, stored_change: FloatArray,
               volumes: FloatArray) -> None:
        """Shift the back values of ``block``'s accepted groups."""
        here = accepted[block.members]
        groups = block.members[here]
        on = block.groups.expand(here)
        unknowns = block.system.unknowns[on]
        self.y_2[unknowns] = self.y_1[unknowns]
        self.y_1[unknowns] = y_old[on]
        self.step_2[groups] = self.step_1[groups]
        self.step_1[groups] = step[groups]
        self.count[groups] += 1
        self.stored_change[unknowns] = stored_change[on]
        self.volumes[:, unknowns] = volumes[:, on]

    def restart(self, groups: NDArray[np.int64]) -> None:
        """Start ``groups`` again with implicit Euler (their input changed)."""
        self.count[groups] = 0


def _mixed_bdf2(
    system: _PondedField,
    y: FloatArray,
    breakpoints: FloatArray,
    events: Sequence[IrrigationEvent],
    pivot: Pivot,
    forcing: Forcing,
    settings: SimulationSettings,
    recorder: _Recorder,
    stats: SolverStats,
) -> None:
    """Mixed-form BDF2 over synchronisation intervals, multirate where the pivot or ponding
    makes some sectors fast (module docstring)."""
    stored = system.storage(y)
    state = _State(y.copy(), np.zeros((len(FLUX_NAMES), y.size)), stored, np.zeros_like(y),
                   np.full(system.model.grid.ntheta, settings.initial_step_s))
    start = np.full(y.size, breakpoints[0])
    recorder.record(start, start, np.arange(y.size), y, y, state.cumulative, state.cumulative,
                    stored, stored)
    blocks = _Blocks(system.model, settings)
    sync, regular = _sync_points(breakpoints, events, forcing, settings)
    window = settings.multirate_sync_s  # length of the next multirate interval
    t0, k = sync[0], 1  # sync[k] is the next synchronisation point after t0
    while k < sync.size:
        times, irrigation = _interval_inputs(pivot, events, breakpoints, t0, sync[k])
        multirate = settings.multirate and bool(
            np.any(irrigation > 0) or np.any(state.y[system.n:] > MULTIRATE_PONDING_M))
        if not multirate:
            # One global stretch to the next fixed point: the regular points only
            # re-evaluate the lagged exchange of the multirate scheme.
            end = k
            while end < sync.size - 1 and regular[end]:
                end += 1
            times, irrigation = _interval_inputs(pivot, events, breakpoints, t0, sync[end])
            _integrate_interval(blocks, None, state, times, irrigation,
                                forcing.at(0.5 * (t0 + sync[end])), settings, recorder, stats)
            t0, k = sync[end], end + 1
            continue
        t1, window = _multirate_interval(blocks, state, t0, min(sync[k], t0 + window), pivot,
                                         events, breakpoints, forcing, settings, recorder, stats)
        t0 = t1
        k += int(t1 >= sync[k])


def _multirate_interval(
    blocks: _Blocks, state: _State, t0: float, t1: float, pivot: Pivot,
    events: Sequence[IrrigationEvent], breakpoints: FloatArray, forcing: Forcing,
    settings: SimulationSettings, recorder: _Recorder, stats: SolverStats,
) -> tuple[float, float]:
    """One multirate interval from ``t0``, at most to ``t1``, under lag-error control.

    The lag error of node ``i`` is estimated as ``½|E_i(t1) − E_i(t0)| L / V_i`` (the
    trapezoid against the constant exchange). Beyond ``lag_tol_theta`` the interval is redone
    shorter, ``L·max(0.2, 0.9/√err)`` (the error grows as L²), from a copy of the state and of
    the recorder's rows. Returns the interval's end and the length proposed for the next one.
    """
    field = blocks.field.system
    volumes = field.model.grid.volumes
    lagged = field.azimuthal_exchange(state.y)
    while True:
        saved = state.copy(), recorder.rows(t0, t1)
        times, irrigation = _interval_inputs(pivot, events, breakpoints, t0, t1)
        _integrate_interval(blocks, lagged, state, times, irrigation,
                            forcing.at(0.5 * (t0 + t1)), settings, recorder, stats)
        change = np.abs(field.azimuthal_exchange(state.y) - lagged)
        error = float(np.max(0.5 * change * (t1 - t0) / volumes)) / settings.lag_tol_theta
        factor = 0.9 / np.sqrt(max(error, 1e-10))
        if error <= 1.0 or t1 - t0 <= MIN_LAG_WINDOW_S:
            return t1, min(settings.multirate_sync_s, (t1 - t0) * min(2.0, factor))
        stats.rejected_intervals += 1
        state.restore(saved[0])
        recorder.restore(saved[1])
        t1 = t0 + max(MIN_LAG_WINDOW_S, (t1 - t0) * max(0.2, factor))


def _interval_inputs(pivot: Pivot, events: Sequence[IrrigationEvent], breakpoints: FloatArray,
                     t0: float, t1: float) -> tuple[FloatArray, FloatArray]:
    """The input breakpoints in ``[t0, t1]`` and the irrigation of every surface node (m/s)
    between consecutive ones."""
    inside = breakpoints[(breakpoints > t0) & (breakpoints < t1)]
    times = np.concatenate([[t0], inside, [t1]])
    irrigation = np.array([pivot.surface_input(0.5 * (a + b), events)
                           for a, b in zip(times[:-1], times[1:], strict=True)])
    return times, irrigation


def _sync_points(breakpoints: FloatArray, events: Sequence[IrrigationEvent], forcing: Forcing,
                 settings: SimulationSettings) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Times at which every sector's clock meets: the run's ends, day boundaries, event
    starts and ends, and every ``multirate_sync_s`` from an event's start until a day after its
    end (where the azimuthal exchange is re-evaluated); and which of them are only those
    regular points."""
    t0, t1 = breakpoints[0], breakpoints[-1]
    fixed = np.concatenate([breakpoints[[0, -1]], forcing.day_boundaries(t0, t1)]
                           + [np.array([e.start_s, e.end_s]) for e in events])
    regular = np.concatenate([np.zeros(0)] + [
        np.arange(e.start_s, e.end_s + SECONDS_PER_DAY, settings.multirate_sync_s)
        for e in events])
    points = np.unique(np.concatenate([fixed, regular]))
    points = points[(points >= t0) & (points <= t1)]
    return points, ~np.isin(points, fixed)


def _integrate_interval(
    blocks: _Blocks,
    lagged: FloatArray | None,
    state: _State,
    times: FloatArray,
    irrigation: FloatArray,
    weather: tuple[float, float, float],
    settings: SimulationSettings,
    recorder: _Recorder,
    stats: SolverStats,
) -> None:
    """Advance ``state`` from ``times[0]`` to ``times[-1]``: the whole field on one clock, or
    every sector on its own with the azimuthal exchange held at ``lagged`` (m³/s per node).

    ``irrigation[k]`` (per surface node, m/s) holds in ``[times[k], times[k+1])``. A group
    stops at the times where its own input changes. In the multirate scheme the azimuthal
    exchange is lagged (evaluated at the start, held constant), so the sectors are
    independent and each accepts or rejects its own steps; the sectors still stepping are
    solved together in one vectorised Newton iteration per round.
    """
    rain, tp, ev = weather
    field = blocks.field.system
    grid = field.model.grid
    multirate = lagged is not None
    n_groups, n_seg = (grid.ntheta if multirate else 1), times.size - 1
    surface_group = (grid.sector[grid.surface_nodes] if multirate
                     else np.zeros(grid.n_surface, dtype=np.int64))
    surface_index = np.arange(grid.n_surface)
    # Own breakpoints: next_index[k, g] is the first k' > k at which group g's input changes.
    changed = np.zeros((n_seg + 1, n_groups), dtype=bool)
    changed[n_seg] = True
    for k in range(1, n_seg):
        changed[k, np.unique(surface_group[irrigation[k] != irrigation[k - 1]])] = True
    next_index = np.empty((n_seg, n_groups), dtype=np.int64)
    following = np.full(n_groups, n_seg)
    for k in range(n_seg - 1, -1, -1):
        next_index[k] = following
        following = np.where(changed[k], k, following)
    dt = (state.dt_s if multirate else np.array([state.dt_s.min()])).copy()
    t = np.full(n_groups, times[0])
    segment = np.zeros(n_groups, dtype=np.int64)
    every = np.arange(n_groups)
    _start_inputs(surface_group, state, dt, every, irrigation[0] + rain, settings)
    blocks.refresh()
    history = _History(n_groups, state)
    while True:
        active = t < times[-1]
        if not np.any(active):
            break
        target = times[next_index[segment, every]]
        remaining = target - t
        step = np.where(active, np.minimum(np.minimum(dt, remaining), settings.max_step_s), 0.0)
        snap = active & (remaining - step < 1e-3 * step)
        step = np.where(snap, remaining, step)
        block = blocks.columns(np.flatnonzero(active)) if multirate else blocks.field
        sub, members, unknowns = block.system, block.members, block.system.unknowns
        irr = irrigation[segment[surface_group], surface_index][sub.surface]
        y_old, w_old = state.y[unknowns], state.stored[unknowns]
        formula = history.formula(block, state, step)
        y_new, w_new, converged_here, error_here = _attempt(
            block, y_old, w_old, formula, irr + rain, tp, ev,
            None if lagged is None else lagged[sub.subdomain.nodes], settings, stats)
        converged = np.zeros(n_groups, dtype=bool)
        converged[members] = converged_here
        error = np.full(n_groups, np.inf)
        error[members] = error_here
        accepted = active & converged & ((error <= 1.0) | (step <= 1e-3))
        failed = active & ~converged
        stats.rejected_steps += int(np.sum(active & ~accepted))
        if np.any(failed & (step < 4e-6)):
            raise SolverError(f"the BDF2 step failed at t = {t[failed].min():.1f} s: Newton "
                              "does not converge even with a 1e-6 s step")
        dt = np.where(failed, step / 4.0, dt)
        shrink = active & converged & ~accepted
        factor = 0.9 * np.maximum(error, 1e-10) ** -history.error_exponent()
        dt = np.where(shrink, step * np.maximum(0.2, factor), dt)
        if not np.any(accepted):
            continue
        on_unknowns = block.groups.expand(accepted[members])
        step_taken = block.groups.expand(np.where(accepted, step, 0.0)[members])
        y_acc = np.where(on_unknowns, y_new, y_old)
        w_acc = np.where(on_unknowns, w_new, w_old)
        cumulative_old = state.cumulative[:, unknowns]
        volumes = np.where(on_unknowns, formula.carry_fraction * history.volumes[:, unknowns]
                           + sub.step_volumes(y_acc, irr, rain, tp, ev,
                                              formula.implicit_step_s * on_unknowns), 0.0)
        cumulative_new = cumulative_old + volumes
        state.cumulative[:, unknowns] = cumulative_new
        history.accept(block, accepted, step, y_old, y_acc, w_acc - w_old, volumes)
        state.ydot[unknowns] = np.where(on_unknowns,
                                        (y_acc - y_old) / np.maximum(step_taken, 1e-300),
                                        state.ydot[unknowns])
        state.y[unknowns], state.stored[unknowns] = y_acc, w_acc
        t_new = np.where(accepted, np.where(snap, target, t + step), t)
        if recorder.due(float(np.min(t[accepted])), float(np.max(t_new[accepted]))):
            on = np.flatnonzero(on_unknowns)
            recorder.record(block.groups.expand(t[members])[on],
                            block.groups.expand(t_new[members])[on], unknowns[on], y_old[on],
                            y_acc[on], cumulative_old[:, on], cumulative_new[:, on],
                            w_old[on], w_acc[on])
        t = t_new
        stats.steps += int(np.sum(accepted))
        growth = np.minimum(MAX_STEP_GROWTH, factor)
        # Keep the step (and the factorisation) unless it can grow by a useful factor.
        dt = np.where(accepted, np.where(growth > 1.5, step * growth, step), dt)
        crossed = np.flatnonzero(accepted & snap & (t < times[-1]))
        if crossed.size:
            history.restart(crossed)
            segment[crossed] = next_index[segment[crossed], crossed]
            _start_inputs(surface_group, state, dt, crossed,
                          irrigation[segment[surface_group], surface_index] + rain, settings)
            block.matrix.lu = None  # the fluxes changed: refresh the Newton matrix
    state.ydot[grid.n:] = 0.0
    state.dt_s = dt if multirate else np.full(state.dt_s.size, dt[0])


def _start_inputs(surface_group: NDArray[np.int64], state: _State, dt: FloatArray,
                  started: NDArray[np.int64], supply: FloatArray,
                  settings: SimulationSettings) -> None:
    """New inputs for the groups ``started``: forget their ponding rate and, where water is
    supplied, start again from at most ``initial_step_s``."""
    mine = np.isin(surface_group, started)
    n = state.y.size - surface_group.size
    state.ydot[n:][mine] = 0.0
    wet = np.unique(surface_group[mine & (supply > 0)])
    dt[wet] = np.minimum(dt[wet], settings.initial_step_s)


def _attempt(
    block: _Block,
    y_old: FloatArray,
    w_old: FloatArray,
    formula: _Formula,
    supply: FloatArray,
    tp: float,
    ev: float,
    lagged: FloatArray | None,
    settings: SimulationSettings,
    stats: SolverStats,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray]:
    """One step of every group of ``block`` from ``y_old`` (storing ``w_old``) by
    ``formula`` (implicit Euler or BDF2).

    Solves the formula's equation by Newton's method from its predictor and returns ``y``,
    ``W(y)``, whether each group converged and each group's local-error norm.
    """
    system, matrix, groups = block.system, block.matrix, block.groups
    rejected = np.zeros(groups.count, dtype=bool), np.full(groups.count, np.inf)
    y_pred, step_s = formula.predicted, formula.implicit_step_s

    y_new = y_pred.copy()
    w_new, w_prime = system.storage_and_derivative(y_new)
    converged = np.zeros(groups.count, dtype=bool)
    previous_norm = np.full(groups.count, np.inf)
    for _ in range(settings.max_newton_iterations):
        need_jac = not matrix.is_current(step_s)
        g, entries = system.fluxes(y_new, supply, tp, ev, need_jac, lagged)
        stats.rhs_evaluations += 1
        residual = w_new - w_old - formula.carry_m3 - step_s * g
        if entries is not None:
            stats.jacobian_evaluations += 1
            stats.factorizations += 1
            if not matrix.factor(w_prime, entries, step_s):
                return y_new, w_new, *rejected
        delta = matrix.solve(-residual)
        if not np.all(np.isfinite(delta)):
            matrix.lu = None
            return y_new, w_new, *rejected
        y_new += delta
        stats.newton_iterations += 1
        w_new, w_prime = system.storage_and_derivative(y_new)
        norm = groups.max(np.abs(delta) * w_prime / system.unit_volume)
        # Converged when the remaining error, estimated from the contraction rate
        # (Hairer & Wanner, IV.8), is below the tolerance; the first update must itself
        # be below it.
        rate = np.where(np.isfinite(previous_norm), norm / np.maximum(previous_norm, 1e-300),
                        1.0)
        converged |= norm * np.minimum(1.0, rate / np.maximum(1.0 - rate, 1e-12)) \
            < settings.newton_tol_theta
        if np.all(converged):
            break
        if np.max(rate[~converged]) > NEWTON_REFRESH_RATE:
            matrix.lu = None  # slow or diverging: a fresh Jacobian next time
        previous_norm = norm
    if matrix.lu is None:
        _, entries = system.fluxes(y_new, supply, tp, ev, True, lagged)
        assert entries is not None  # asked for with jacobian=True
        stats.jacobian_evaluations += 1
        stats.factorizations += 1
        if not matrix.factor(w_prime, entries, step_s):
            return y_new, w_new, *rejected
    # Local error, the formula's coefficient × (y − y_pred), filtered through the Newton matrix
    # (Shampine 1980) so that stiff, quickly equilibrating components do not count.
    # A node passes if its head error is within (atol + rtol |h|) or its water-content
    # error within theta_tol: near saturation the head is ill-defined (C → 0) and only
    # the stored water matters.
    estimate = formula.error_coefficient * np.abs(matrix.solve(w_prime * (y_new - y_pred)))
    head_error = estimate / (settings.atol_m + settings.rtol * np.abs(y_new))
    water_error = estimate * w_prime / system.unit_volume / settings.theta_tol
    return y_new, w_new, converged, groups.max(np.minimum(head_error, water_error))


def _library_ode(
    system: _PondedField,
    y: FloatArray,
    breakpoints: FloatArray,
    events: Sequence[IrrigationEvent],
    pivot: Pivot,
    forcing: Forcing,
    settings: SimulationSettings,
    recorder: _Recorder,
    stats: SolverStats,
) -> None:
    """scipy BDF or SUNDIALS CVODE on ``dy/dt = G(y)/W'(y)`` with the cumulative fluxes as
    extra states, restarted at every input change, the Jacobian by finite differences grouped
    by its sparsity."""
    m = y.size
    n_flux = len(FLUX_NAMES)
    base = system.model.jacobian_sparsity()
    ps = np.arange(system.n, m)
    coupling = sp.csr_matrix((np.ones(4 * system.ns),
                              (np.concatenate([system.top, system.top, ps, ps]),
                               np.concatenate([system.top, ps, system.top, ps]))), shape=(m, m))
    sparsity = sp.bmat([[sp.bmat([[base, None], [None, sp.identity(system.ns)]]) + coupling,
                         None],
                        [sp.csr_matrix(np.ones((n_flux, m))), sp.csr_matrix((n_flux, n_flux))]],
                       format="csr")
    solve_segment = _cvode_segment if settings.method == "cvode" else _scipy_bdf_segment
    state = np.concatenate([y, np.zeros(n_flux)])
    unit_step = np.ones(m)
    every = np.arange(m)

    def record(t_out: float, z: FloatArray) -> None:
        # These integrate the field totals; they are the first unknown's share.
        at, stored = np.full(m, t_out), system.storage(z[:m])
        shares = np.zeros((n_flux, m))
        shares[:, 0] = z[m:]
        recorder.record(at, at, every, z[:m], z[:m], shares, shares, stored, stored)

    record(breakpoints[0], state)
    for seg_start, seg_end in zip(breakpoints[:-1], breakpoints[1:], strict=True):
        irrigation, rain, tp, ev = _segment_inputs(0.5 * (seg_start + seg_end), events, pivot,
                                                   forcing)
        supply = irrigation + rain

        def rhs(_t: float, z: FloatArray) -> FloatArray:
            yy = z[:m]
            g, _ = system.fluxes(yy, supply, tp, ev, jacobian=False)  # noqa: B023
            stats.rhs_evaluations += 1
            rates = system.step_volumes(yy, irrigation, rain, tp, ev,  # noqa: B023
                                         unit_step).sum(axis=1)
            return np.concatenate([g / system.storage_and_derivative(yy)[1], rates])

        inside = recorder.out_times[(recorder.out_times > seg_start)
                                    & (recorder.out_times <= seg_end)]
        outputs, state = solve_segment(rhs, seg_start, seg_end, state, inside, sparsity,
                                       settings, stats)
        for t_out, z in zip(inside, outputs, strict=True):
            record(t_out, z)


def _scipy_bdf_segment(
    rhs: Callable[[float, FloatArray], FloatArray], t0: float, t1: float, z0: FloatArray,
    out_times: FloatArray, sparsity: sp.csr_matrix, settings: SimulationSettings,
    stats: SolverStats,
) -> tuple[list[FloatArray], FloatArray]:
    """``solve_ivp(BDF)`` over one input segment: the states at ``out_times`` and at ``t1``."""
    sol = solve_ivp(rhs, (t0, t1), z0, method="BDF", rtol=settings.rtol, atol=settings.atol_m,
                    jac_sparsity=sparsity, first_step=min(settings.initial_step_s, t1 - t0),
                    max_step=settings.max_step_s, dense_output=True)
    if not sol.success:
        raise SolverError(f"BDF failed between {t0} and {t1} s: {sol.message}")
    stats.steps += sol.t.size - 1
    stats.jacobian_evaluations += sol.njev
    stats.factorizations += sol.nlu
    return [sol.sol(t) for t in out_times], sol.y[:, -1]


def _cvode_segment(
    rhs: Callable[[float, FloatArray], FloatArray], t0: float, t1: float, z0: FloatArray,
    out_times: FloatArray, sparsity: sp.csr_matrix, settings: SimulationSettings,
    stats: SolverStats,
) -> tuple[list[FloatArray], FloatArray]:
    """SUNDIALS CVODE (BDF, orders 1–5) through scikit-sundae over one input segment, with its
    sparse direct solver and the sparsity-grouped finite-difference Jacobian."""
    try:
        from sksundae.cvode import CVODE
    except ImportError:  # pragma: no cover - the test extra installs it
        raise InputError("method 'cvode' needs scikit-sundae: pip install scikit-sundae",
                         column="method") from None

    def fill(t: float, z: FloatArray, zdot: FloatArray) -> None:
        zdot[:] = rhs(t, z)

    solver = CVODE(fill, method="BDF", rtol=settings.rtol, atol=settings.atol_m,
                   linsolver="sparse", sparsity=sparsity, max_num_steps=100_000,
                   first_step=min(settings.initial_step_s, t1 - t0),
                   max_step=settings.max_step_s)
    times = np.unique(np.concatenate([[t0], out_times, [t1]]))
    result = solver.solve(times, z0)
    if not result.success:
        raise SolverError(f"CVODE failed between {t0} and {t1} s: {result.message}")
    stats.jacobian_evaluations += int(result.njev)
    at = np.searchsorted(result.t, out_times)  # with two times, result.t are its own steps
    return [result.y[k].copy() for k in at], result.y[-1].copy()
