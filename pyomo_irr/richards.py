"""Full-order 3-D Richards model of the field (finite volumes on a cylindrical grid).

For every control volume ``i`` the conservative balance (DESIGN §2)

.. math::

    V_i\\,(C(h_i) + S_s)\\,\\frac{dh_i}{dt} = Q_i(h, u)
      = \\sum_{f \\ni i} \\bar K_f\\,\\frac{A_f}{d_f}\\,\\big[(h_j - h_i) + (z_j - z_i)\\big]
      + A_i\\,[u_i - \\beta(h_i) E_p]\\,[i \\in \\text{top}]
      - A_i K(h_i)\\,[i \\in \\text{bottom}]
      - V_i\\,\\alpha(h_i) \\frac{T_p}{L} w_i

holds, where ``K̄_f`` is the arithmetic mean of the two nodes' conductivities, ``A_f/d_f`` the
face transmissibility of :class:`~pyomo_irr.grid.CylindricalGrid`, ``S_s`` a specific storage
that keeps the equation defined at saturation (DESIGN §9), ``u`` the water flux into each
surface node (irrigation + rain), ``E_p`` the potential soil evaporation reduced by
``β(h) = 1/(1 + (h/h_{50})^3)`` (van Genuchten 1987's S-shape, ``h50 = −10 m``) as the surface
dries, ``α`` the Feddes reduction, ``T_p`` the potential transpiration spread uniformly over the
rooting depth ``L`` (``w_i`` is the fraction of the node's layer inside it). The bottom is free
drainage (unit gradient, outflow ``K(h)``) or impermeable; the centre and outer radius are
no-flux, θ is periodic.

Stored water is ``W(h) = V (θ(h) + S_s h)``, whose time derivative is exactly the left side, so
the water balance closes to the integrator's tolerance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.crop import Crop
from pyomo_irr.errors import InputError
from pyomo_irr.grid import FACE_AZIMUTHAL, CylindricalGrid
from pyomo_irr.soil import (
    VanGenuchten,
    capacity_and_derivative,
    conductivity_and_derivative,
    effective_saturation,
    head_of_saturation,
    saturation_and_capacity,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BOTTOM_CONDITIONS = ("free_drainage", "no_flux")
EVAPORATION_H50_M = -10.0
"""Head (m) at which soil evaporation is halved, ``β(h50) = 1/2``."""
EVAPORATION_EXPONENT = 3.0
"""Exponent of the S-shaped evaporation reduction ``β``."""
DEFAULT_SPECIFIC_STORAGE_PER_M = 1e-5
"""Default specific storage ``S_s`` (1/m)."""


@dataclass(frozen=True)
class SoilField:
    """Van Genuchten parameters of every node, as arrays in state order.

    ``soil_index[i]`` is the index of node ``i``'s soil in ``soils`` (distinct soils only), which
    the reduction uses to group nodes that share a soil.
    """

    soils: tuple[VanGenuchten, ...]
    soil_index: NDArray[np.int64]

    @classmethod
    def from_soils(cls, soil: VanGenuchten | Sequence[VanGenuchten], n: int) -> SoilField:
        """One soil for every node, or one per node (``len(soil) == n``)."""
        if isinstance(soil, VanGenuchten):
            return cls((soil,), np.zeros(n, dtype=np.int64))
        soil = list(soil)
        if len(soil) != n:
            raise InputError(f"need one soil per node ({n}), got {len(soil)}", column="soil")
        for i, s in enumerate(soil):
            if not isinstance(s, VanGenuchten):
                raise InputError(f"node {i}: expected VanGenuchten, got {type(s).__name__}",
                                 column="soil")
        distinct = list(dict.fromkeys(soil))
        lookup = {s: k for k, s in enumerate(distinct)}
        return cls(tuple(distinct), np.array([lookup[s] for s in soil], dtype=np.int64))

    def parameter(self, name: str) -> FloatArray:
        """Per-node array of one parameter (``"theta_r"``, ``"theta_s"``, ``"alpha"``, …)."""
        return np.array([getattr(s, name) for s in self.soils])[self.soil_index]


@dataclass(frozen=True)
class Subdomain:
    """Some nodes of the field and the faces between them, in a local numbering.

    :meth:`whole` is the field itself (local = state order); :meth:`sectors` the soil columns
    of some sectors with their azimuthal faces closed, which the simulator's multirate scheme
    steps on their own while the exchange between sectors is lagged. Arrays indexed by local
    node hold that node's values; ``nodes`` maps local to state index.
    """

    nodes: IntArray
    """State index of every local node (increasing)."""
    face_a: IntArray
    face_b: IntArray
    """Local nodes of every face (flux from ``face_b`` into ``face_a``)."""
    face_transmissibility_m: FloatArray
    face_dz_m: FloatArray
    face_kind: IntArray
    top: IntArray
    """Local indices of the surface nodes, in state order (ring, sector)."""
    bottom: IntArray
    """Local indices of the bottom nodes, in the same (ring, sector) order as ``top``."""
    surface_area: FloatArray
    """Plan area of every top (and bottom) node (m²)."""
    volumes: FloatArray

    @classmethod
    def whole(cls, grid: CylindricalGrid) -> Subdomain:
        """The whole field with all its faces."""
        return cls._of(grid, np.arange(grid.n), np.ones(grid.face_a.size, dtype=bool))

    @classmethod
    def sectors(cls, grid: CylindricalGrid, sectors: ArrayLike) -> Subdomain:
        """The columns of ``sectors`` with their radial and axial faces (azimuthal closed)."""
        chosen = np.zeros(grid.ntheta, dtype=bool)
        chosen[np.asarray(sectors, dtype=np.int64)] = True
        faces = (grid.face_kind != FACE_AZIMUTHAL) & chosen[grid.sector[grid.face_a]]
        return cls._of(grid, np.flatnonzero(chosen[grid.sector]), faces)

    @classmethod
    def _of(cls, grid: CylindricalGrid, nodes: IntArray, faces: NDArray[np.bool_]) -> Subdomain:
        local = np.full(grid.n, -1, dtype=np.int64)
        local[nodes] = np.arange(nodes.size)
        layer = grid.layer[nodes]
        top = np.flatnonzero(layer == 0)
        return cls(nodes=nodes, face_a=local[grid.face_a[faces]], face_b=local[grid.face_b[faces]],
                   face_transmissibility_m=grid.face_transmissibility_m[faces],
                   face_dz_m=grid.face_dz_m[faces], face_kind=grid.face_kind[faces], top=top,
                   bottom=np.flatnonzero(layer == grid.nz - 1),
                   surface_area=grid.surface_area[nodes[top]], volumes=grid.volumes[nodes])

    @property
    def n(self) -> int:
        """Number of local nodes."""
        return self.nodes.size

    @cached_property
    def jacobian_pattern(self) -> tuple[IntArray, IntArray]:
        """Local row and column of every flux-Jacobian entry: per face (a,a), (a,b), (b,a),
        (b,b) in blocks of the number of faces, then the diagonal node terms."""
        a, b, diagonal = self.face_a, self.face_b, np.arange(self.n)
        return (np.concatenate([a, a, b, b, diagonal]), np.concatenate([a, b, a, b, diagonal]))


class RichardsModel:
    """The field's soil-water dynamics ``dh/dt = f(h, u, d)``.

    Parameters
    ----------
    grid : CylindricalGrid
    soil : VanGenuchten or sequence of VanGenuchten
        One soil for the whole field or one per node (state order).
    crop : Crop, optional
        Root uptake and evaporation reduction; ``None`` means no uptake (``tp`` and ``ev``
        arguments are then ignored).
    bottom : {"free_drainage", "no_flux"}, default="free_drainage"
    specific_storage_per_m : float, default=1e-5
        ``S_s`` (1/m) added to the capacity.

    Notes
    -----
    All methods take heads ``h`` (m, shape ``(n,)``), the surface flux ``u_surface`` (m/s, one
    per surface node, irrigation + rain into the soil), the potential transpiration
    ``tp_m_per_s`` and potential soil evaporation ``ev_m_per_s`` (m/s, scalars: uniform over the
    field).
    """

    def __init__(
        self,
        grid: CylindricalGrid,
        soil: VanGenuchten | Sequence[VanGenuchten],
        crop: Crop | None = None,
        bottom: str = "free_drainage",
        specific_storage_per_m: float = DEFAULT_SPECIFIC_STORAGE_PER_M,
    ) -> None:
        if bottom not in BOTTOM_CONDITIONS:
            raise InputError(f"unknown bottom condition {bottom!r}; use one of {BOTTOM_CONDITIONS}",
                             column="bottom")
        if not specific_storage_per_m > 0:
            raise InputError(f"must be > 0 1/m, got {specific_storage_per_m}",
                             column="specific_storage_per_m")
        self.grid = grid
        self.soil = SoilField.from_soils(soil, grid.n)
        self.crop = crop
        self.bottom = bottom
        self.specific_storage_per_m = float(specific_storage_per_m)
        self._theta_r = self.soil.parameter("theta_r")
        self._delta_theta = self.soil.parameter("theta_s") - self._theta_r
        self._alpha = self.soil.parameter("alpha")
        self._n = self.soil.parameter("n")
        self._ks = self.soil.parameter("Ks")
        self.root_fraction = self._root_fraction()
        self.whole = Subdomain.whole(grid)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.grid.n

    def jacobian_sparsity(self) -> sp.csr_matrix:
        """Boolean sparsity pattern of :meth:`jacobian` (for finite-difference baselines)."""
        rows, cols = self.jacobian_pattern
        pattern = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(self.n, self.n))
        return pattern.astype(bool)

    # -- constitutive helpers ------------------------------------------------------------------
    def _nodes(self, subdomain: Subdomain | None) -> slice | IntArray:
        """Selector of the per-node parameter arrays for ``subdomain`` (default: all)."""
        return slice(None) if subdomain is None or subdomain is self.whole else subdomain.nodes

    def theta(self, h: ArrayLike, subdomain: Subdomain | None = None) -> FloatArray:
        """Water content of every node, or of ``subdomain``'s with ``h`` given there (m³/m³)."""
        return self.theta_at(h, self._nodes(subdomain))

    def head_of_theta(self, theta: ArrayLike, nodes: IntArray) -> FloatArray:
        """Inverse of :meth:`theta` at ``nodes``: the head (m) at which each holds ``theta``
        (clipped to its residual and saturated contents)."""
        se = (np.asarray(theta, dtype=float) - self._theta_r[nodes]) / self._delta_theta[nodes]
        return head_of_saturation(se, self._alpha[nodes], self._n[nodes])

    def theta_at(self, h: ArrayLike, nodes: slice | IntArray) -> FloatArray:
        """Water content (m³/m³) of ``nodes`` at the heads ``h`` (one per node)."""
        se = effective_saturation(np.asarray(h, dtype=float), self._alpha[nodes], self._n[nodes])
        return self._water_content(se, nodes)

    def _water_content(self, se: FloatArray, sel: slice | IntArray) -> FloatArray:
        """``θ = θr + (θs − θr) Se`` of the nodes ``sel``."""
        return self._theta_r[sel] + self._delta_theta[sel] * se

    def storage_m3(self, h: ArrayLike, subdomain: Subdomain | None = None) -> FloatArray:
        """Stored water per node ``V (θ(h) + S_s h)`` (m³)."""
        h = np.asarray(h, dtype=float)
        return self._stored(h, self.theta(h, subdomain), subdomain)

    def _stored(self, h: FloatArray, theta: FloatArray,
                subdomain: Subdomain | None) -> FloatArray:
        """``V (θ + S_s h)`` of the nodes of ``subdomain`` (m³)."""
        volumes = (subdomain or self.whole).volumes
        return volumes * (theta + self.specific_storage_per_m * h)

    def storage_and_capacity(
        self, h: ArrayLike, subdomain: Subdomain | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`storage_m3` and the total capacity of :meth:`capacity` in one pass."""
        h = np.asarray(h, dtype=float)
        sel = self._nodes(subdomain)
        se, c, _ = saturation_and_capacity(h, self._delta_theta[sel], self._alpha[sel],
                                           self._n[sel])
        return (self._stored(h, self._water_content(se, sel), subdomain),
                c + self.specific_storage_per_m)

    def conductivity(
        self, h: ArrayLike, nodes: NDArray[np.int64] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """K(h) and dK/dh (m/s, 1/s) of every node, or of ``nodes`` with ``h`` given there."""
        sel = slice(None) if nodes is None else nodes
        return conductivity_and_derivative(np.asarray(h, dtype=float), self._alpha[sel],
                                           self._n[sel], self._ks[sel])

    def saturated_conductivity(self) -> FloatArray:
        """Ks of every node (m/s)."""
        return self._ks

    def capacity(self, h: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Total capacity ``C(h) + S_s`` and its derivative (1/m, 1/m²)."""
        c, dc = capacity_and_derivative(np.asarray(h, dtype=float), self._delta_theta,
                                        self._alpha, self._n)
        return c + self.specific_storage_per_m, dc

    def _root_fraction(self) -> FloatArray:
        """Fraction ``w_i`` of each node's layer that lies inside the rooting depth."""
        if self.crop is None:
            return np.zeros(self.n)
        g = self.grid
        top_depth = g.layer * g.dz
        return np.clip((self.crop.root_depth_m - top_depth) / g.dz, 0.0, 1.0)

    @staticmethod
    def evaporation_reduction(h: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``β(h) = 1/(1 + (h/h50)^3)`` for h < 0 (1 above) and dβ/dh."""
        x = np.minimum(h, 0.0) / EVAPORATION_H50_M
        p = EVAPORATION_EXPONENT
        beta = 1.0 / (1.0 + x**p)
        dbeta = -p * x ** (p - 1.0) / EVAPORATION_H50_M * beta**2
        return beta, dbeta

    # -- fluxes --------------------------------------------------------------------------------
    def net_flux(
        self,
        h: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
        *,
        subdomain: Subdomain | None = None,
        conductivity: tuple[FloatArray, FloatArray] | None = None,
    ) -> FloatArray:
        """Net water flux into every control volume ``Q_i`` (m³/s).

        With ``subdomain``, ``h`` and the result are its nodes' (and ``u_surface`` its top
        nodes'): only its faces exchange water, the others are closed. ``conductivity`` is
        :meth:`conductivity` at ``h`` if the caller has it already.
        """
        return self._fluxes(np.asarray(h, dtype=float), u_surface, tp_m_per_s, ev_m_per_s,
                            jacobian=False, subdomain=subdomain, conductivity=conductivity)[0]

    def net_flux_and_jacobian(
        self,
        h: ArrayLike,
        u_surface: ArrayLike = 0.0,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> tuple[FloatArray, sp.csr_matrix]:
        """``Q`` (m³/s) and ``∂Q/∂h`` (m²/s) in one pass."""
        q, entries = self.net_flux_and_jacobian_entries(h, u_surface, tp_m_per_s, ev_m_per_s)
        rows, cols = self.jacobian_pattern
        return q, sp.csr_matrix((entries, (rows, cols)), shape=(self.n, self.n))

    def net_flux_and_jacobian_entries(
        self,
        h: ArrayLike,
        u_surface: ArrayLike = 0.0,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
        *,
        subdomain: Subdomain | None = None,
        conductivity: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``Q`` and the entries of ``∂Q/∂h`` at :attr:`jacobian_pattern` (duplicates add up).

        For callers that assemble their own matrix format (the simulator's banded solver).
        With ``subdomain`` and ``conductivity`` as in :meth:`net_flux`, at the subdomain's
        :attr:`Subdomain.jacobian_pattern`.
        """
        q, entries = self._fluxes(np.asarray(h, dtype=float), u_surface, tp_m_per_s, ev_m_per_s,
                                  jacobian=True, subdomain=subdomain, conductivity=conductivity)
        assert entries is not None
        return q, entries

    @property
    def jacobian_pattern(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Row and column of every Jacobian entry: per face (a,a), (a,b), (b,a), (b,b) in
        blocks of ``n_faces``, then the ``n`` diagonal node terms."""
        return self.whole.jacobian_pattern

    def net_flux_jacobian(
        self,
        h: ArrayLike,
        u_surface: ArrayLike = 0.0,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> sp.csr_matrix:
        """``∂Q/∂h`` (m²/s), sparse CSR with the grid's neighbour pattern."""
        return self.net_flux_and_jacobian(h, u_surface, tp_m_per_s, ev_m_per_s)[1]

    def boundary_fluxes(
        self,
        h: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> dict[str, float]:
        """Field totals (m³/s) of inflow, evaporation, uptake and drainage at heads ``h``."""
        per_node = self.node_boundary_fluxes(h, u_surface, tp_m_per_s, ev_m_per_s)
        return {name: float(np.sum(value)) for name, value in per_node.items()}

    def node_boundary_fluxes(
        self,
        h: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
        *,
        subdomain: Subdomain | None = None,
    ) -> dict[str, FloatArray]:
        """:meth:`boundary_fluxes` node by node (m³/s, each shape ``(n,)``, ≥ 0).

        ``inflow`` and ``evaporation`` are non-zero on surface nodes only, ``drainage`` on
        bottom nodes only; their sums are the field totals. ``subdomain`` as in
        :meth:`net_flux`.
        """
        h = np.asarray(h, dtype=float)
        d = subdomain or self.whole
        k_bottom = self.conductivity(h[d.bottom], d.nodes[d.bottom])
        return self._boundary_terms(h, u_surface, tp_m_per_s, ev_m_per_s, d, k_bottom)[0]

    def _boundary_terms(
        self, h: FloatArray, u_surface: ArrayLike, tp: float, ev: float, d: Subdomain,
        conductivity_bottom: tuple[FloatArray, FloatArray],
    ) -> tuple[dict[str, FloatArray], FloatArray]:
        """Inflow, evaporation, uptake and drainage of every node of ``d`` (m³/s, ≥ 0) and the
        derivative of its net source ``inflow − evaporation − uptake − drainage`` by its own
        head (m²/s); ``conductivity_bottom`` is K and dK/dh of the bottom nodes."""
        top, bottom, area = d.top, d.bottom, d.surface_area
        flows = {name: np.zeros(d.n) for name in ("inflow", "evaporation", "uptake", "drainage")}
        derivative = np.zeros(d.n)
        flows["inflow"][top] = area * np.asarray(u_surface, dtype=float)
        if self.crop is not None:
            beta, dbeta = self.evaporation_reduction(h[top])
            flows["evaporation"][top] = area * beta * ev
            derivative[top] -= area * dbeta * ev
            alpha, dalpha = self.crop.feddes_alpha_and_derivative(h, tp)
            sink_scale = (d.volumes * self.root_fraction[self._nodes(d)] * tp
                          / self.crop.root_depth_m)
            flows["uptake"] = alpha * sink_scale
            derivative -= dalpha * sink_scale
        if self.bottom == "free_drainage":
            k_bottom, dk_bottom = conductivity_bottom
            flows["drainage"][bottom] = area * k_bottom
            derivative[bottom] -= area * dk_bottom
        return flows, derivative

    def face_flux(self, h: ArrayLike, faces: NDArray[np.bool_] | None = None) -> FloatArray:
        """Darcy flux through each face, from ``face_b`` into ``face_a`` (m³/s).

        .. math:: q_f = \\bar K_f \\frac{A_f}{d_f}\\,[(h_b - h_a) + (z_b - z_a)]

        Parameters
        ----------
        h : array of shape (n,)
            Heads (m).
        faces : bool array of shape (n_faces,), optional
            Only these faces (default all); the result has one value per selected face.
        """
        h = np.asarray(h, dtype=float)
        g = self.grid
        sel = slice(None) if faces is None else faces
        a, b = g.face_a[sel], g.face_b[sel]
        k, _ = self.conductivity(h)
        return (0.5 * (k[a] + k[b]) * g.face_transmissibility_m[sel]
                * (h[b] - h[a] + g.face_dz_m[sel]))

    def _fluxes(
        self,
        h: FloatArray,
        u_surface: ArrayLike,
        tp: float,
        ev: float,
        jacobian: bool,
        subdomain: Subdomain | None = None,
        conductivity: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray | None]:
        d = subdomain or self.whole
        sel = self._nodes(subdomain)
        a, b, trans = d.face_a, d.face_b, d.face_transmissibility_m
        k, dk = conductivity or self.conductivity(h, None if isinstance(sel, slice) else d.nodes)
        k_face = 0.5 * (k[a] + k[b])
        head_drop = h[b] - h[a] + d.face_dz_m
        q_face = k_face * trans * head_drop  # into a, out of b
        # numpy's stub types bincount as intp, but with float weights it returns float64
        q: FloatArray = (np.bincount(a, q_face, minlength=d.n)  # type: ignore[assignment]
                         - np.bincount(b, q_face, minlength=d.n))
        flows, diag = self._boundary_terms(h, u_surface, tp, ev, d,
                                           (k[d.bottom], dk[d.bottom]))
        q += flows["inflow"] - flows["evaporation"] - flows["uptake"] - flows["drainage"]
        if not jacobian:
            return q, None
        # dq_face/dh_a, dq_face/dh_b
        dqa = 0.5 * dk[a] * trans * head_drop - k_face * trans
        dqb = 0.5 * dk[b] * trans * head_drop + k_face * trans
        return q, np.concatenate([dqa, dqb, -dqa, -dqb, diag])

    # -- ODE right-hand side -------------------------------------------------------------------
    def rhs(
        self,
        h: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> FloatArray:
        """``dh/dt = Q(h, u) / (V (C(h) + S_s))`` (m/s), shape ``(n,)``."""
        h = np.asarray(h, dtype=float)
        q, _ = self._fluxes(h, u_surface, tp_m_per_s, ev_m_per_s, jacobian=False)
        c, _ = self.capacity(h)
        return q / (self.grid.volumes * c)

    def jacobian(
        self,
        h: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> sp.csr_matrix:
        """Analytic ``∂f/∂h`` of :meth:`rhs` (1/s), sparse CSR.

        ``∂f_i/∂h_j = (∂Q_i/∂h_j − δ_ij Q_i C'_i / C_i) / (V_i C_i)``.
        """
        h = np.asarray(h, dtype=float)
        q, dq = self.net_flux_and_jacobian(h, u_surface, tp_m_per_s, ev_m_per_s)
        c, dc = self.capacity(h)
        scale = 1.0 / (self.grid.volumes * c)
        jac = sp.diags(scale) @ dq - sp.diags(q * dc / c * scale)
        return sp.csr_matrix(jac)
