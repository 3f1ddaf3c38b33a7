"""The cluster-based reduced model (DESIGN §4, step 3): :class:`ReducedModel`.

The method of the seed paper (DESIGN §4) clusters the ``n`` node trajectories and projects
with the cluster indicator ``U`` (``U_ij = 1/√|C_j|`` for ``i ∈ C_j``, ``UᵀU = I``): every
node of cluster ``C_j`` takes the cluster head :math:`\\eta_j = \\xi_j/\\sqrt{|C_j|}`, so a
reduced state keeps its physical meaning (the head of a set of nodes) and zone constraints on
the root layer apply to reduced states directly.

Conservative cluster dynamics (DESIGN §4, "Revised after measurement")
----------------------------------------------------------------------
The cluster's water balance, not the plain mean of its nodes' rates, gives its head:

.. math::

    \\dot\\eta_j = \\frac{\\sum_{i\\in C_j} Q_i(U\\xi)}{\\sum_{i\\in C_j} V_i\\,c_i(\\eta_j)},
    \\qquad \\dot\\xi_j = \\sqrt{|C_j|}\\,\\dot\\eta_j ,

(``Q_i`` the net flux into node ``i``, m³/s; ``c = C + S_s`` its total capacity), so the full
model's storage of the lifted state, :math:`\\sum_i V_i(\\theta_i(\\eta_{c(i)}) +
S_s\\eta_{c(i)})`, changes at exactly the net boundary flux (inflow − evaporation − uptake −
drainage): the reduced model conserves water whatever its clusters mix (rings, soils,
volumes). For clusters of one soil and one node volume it equals the Galerkin form
:math:`U^\\top f(U\\xi)`; otherwise that plain mean loses or creates water.

The projection is conservative too: :meth:`ReducedModel.project` gives each cluster the head
whose storage equals the cluster's stored water,
:math:`\\sum_{i\\in C_j} V_i(\\theta_i(\\eta_j) + S_s\\eta_j) =
\\sum_{i\\in C_j} V_i(\\theta_i(h_i) + S_s h_i)` — the head of the cluster's volume-mean θ
(for one soil exactly that); it is nonlinear in ``h``, and ``project(lift(ξ)) = ξ``.

Aggregated evaluation
---------------------
Inside a *node group* ``g`` (cluster, soil) every head-dependent factor is the same, so the
geometry enters only through sums of coefficients fixed at construction. Faces inside one
cluster cancel in :math:`\\sum_{i\\in C_j} Q_i`; a *face group* ``e`` (node-group pair ``(a, b)``
of different clusters, one orientation) carries

.. math::

    \\phi_e = \\bar K_e\\,(W_e \\Delta_e + G_e), \\quad
    \\bar K_e = \\tfrac12 (K_a(\\eta_a) + K_b(\\eta_b)), \\quad \\Delta_e = \\eta_b - \\eta_a,
    \\quad W_e = \\sum_{f \\in e} T_f, \\quad G_e = \\sum_{f\\in e} T_f\\,\\Delta z_f

into ``a``'s cluster and out of ``b``'s (``T`` the transmissibility ``A/d``, ``Δz`` the gravity
term). The surface inflow, evaporation, drainage and root uptake become
``B u − β(η) E_p a_top − K(η) a_bot − α(η) (T_p/L) v_root`` with summed areas and volumes,
and the denominator is :math:`\\sum_{g\\in j} V_g c_g(\\eta_j)`. The cost of
:meth:`ReducedModel.rhs` therefore grows with the number of node and face groups, not with
``n``; it equals the same formula evaluated node by node through the full model
(:meth:`ReducedModel.literal_rhs`) to round-off (tested).

References
----------
Seed paper: structure-preserving model reduction of the 3-D Richards equation of a
centre-pivot field by hierarchical clustering of state trajectories, used in knowledge-based
optimal irrigation scheduling (DESIGN §4). The cluster-based projection follows the
clustering-based reduction of network systems: Cheng, X., Kawano, Y. & Scherpen, J. M. A.
(2017). Reduction of second-order network systems with structure preservation. IEEE Trans.
Autom. Control 62, 5026–5038.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from pyomo_irr.crop import DEFAULT_SMOOTHING_M
from pyomo_irr.errors import InputError
from pyomo_irr.reduction._types import FloatArray, IntArray
from pyomo_irr.richards import EVAPORATION_EXPONENT, EVAPORATION_H50_M, RichardsModel
from pyomo_irr.soil import (
    capacity_and_derivative,
    conductivity_and_derivative,
    effective_saturation,
)

_PROJECTION_BISECTIONS = 64
"""Bisection steps of :meth:`ReducedModel.project` (the bracket shrinks to round-off)."""


def _sum_by(index: IntArray, values: FloatArray, size: int) -> FloatArray:
    """``out[k] = Σ_{index_i = k} values_i`` (float64; numpy's stub types bincount as intp)."""
    return np.bincount(index, values, minlength=size)  # type: ignore[return-value]


@dataclass(frozen=True)
class _GroupWeights:
    """Summed geometric coefficients of the node and face groups (net fluxes, m³/s)."""

    face_a: IntArray  # node group of each face group's a end
    face_b: IntArray
    transmissibility: FloatArray  # W_e = Σ T (m)
    gravity: FloatArray  # G_e = Σ T Δz (m²)
    inflow: sp.csr_matrix  # (groups × surface nodes): surface areas (m²)
    inflow_ring: FloatArray  # (groups × nr): surface area per ring (m²)
    top: FloatArray  # Σ A over surface nodes (m²)
    bottom: FloatArray  # Σ A over bottom nodes (free drainage), else 0 (m²)
    root: FloatArray  # Σ V w / L over nodes (m²)


class ReducedModel:
    """Cluster-based structure-preserving reduced model with conservative dynamics (DESIGN §4).

    ``η̇_j = Σ_{i∈C_j} Q_i / Σ_{i∈C_j} V_i c_i(η_j)`` for the cluster heads, ``ξ_j =
    √|C_j| η_j`` (module docstring).

    Parameters
    ----------
    full_model : RichardsModel
        The field model being reduced.
    labels : array_like of int, shape (n,)
        Cluster index 0…r−1 of every node (e.g. from :func:`cluster_nodes`); every index must
        be used.

    Attributes
    ----------
    full_model : RichardsModel
    labels : ndarray of int, shape (n,)
    r : int
        Reduced order (number of clusters).
    cluster_size : ndarray of int, shape (r,)
        ``|C_j|``.
    U : scipy.sparse.csr_matrix, shape (n, r)
        ``U_ij = 1/sqrt(|C_j|)`` for ``i ∈ C_j``, orthonormal columns: ``lift(ξ) = Uξ``.
    n_node_groups, n_face_groups : int
        Number of (cluster, soil) node groups and of face groups the aggregated evaluation
        sums over (its cost).

    Notes
    -----
    ``u_surface`` arguments are the flux into each surface node (m/s, scalar or shape
    ``(nr·nθ,)``) like the full model's; use :func:`ring_to_surface` for per-ring rates.
    ``tp_m_per_s`` and ``ev_m_per_s`` are the potential transpiration and soil evaporation
    (m/s, uniform). Heads of the reduced model are the cluster heads
    :math:`\\eta = D^{-1}\\xi`, :math:`D = \\mathrm{diag}(\\sqrt{|C_j|})` (:meth:`head_of_cluster`);
    the head of a plant state is that of its stored water, :meth:`project`.
    """

    def __init__(self, full_model: RichardsModel, labels: ArrayLike) -> None:
        grid = full_model.grid
        labels = np.asarray(labels)
        if labels.shape != (grid.n,) or not np.issubdtype(labels.dtype, np.integer):
            raise InputError(f"need one integer label per node ({grid.n}), got shape "
                             f"{labels.shape} of {labels.dtype}", column="labels")
        r = int(labels.max()) + 1 if labels.size else 0
        if labels.min() < 0 or np.unique(labels).size != r:
            raise InputError(f"labels must use every index 0..{r - 1}", column="labels")
        self.full_model = full_model
        self.labels = labels.astype(np.int64)
        self.labels.setflags(write=False)
        self.r = r
        self.cluster_size = np.bincount(self.labels, minlength=r)
        self._sqrt_size = np.sqrt(self.cluster_size)
        self.U = sp.csr_matrix((1.0 / self._sqrt_size[self.labels],
                                (np.arange(grid.n), self.labels)), shape=(grid.n, r))

        soil = full_model.soil
        n_soils = len(soil.soils)
        keys, node_group = np.unique(self.labels * n_soils + soil.soil_index, return_inverse=True)
        self._node_group = node_group.ravel()
        self._group_cluster = keys // n_soils
        self._group_soil = keys % n_soils
        self._group_volume_m3 = _sum_by(self._node_group, grid.volumes, keys.size)
        params = {name: np.array([getattr(s, name) for s in soil.soils])[self._group_soil]
                  for name in ("theta_r", "theta_s", "alpha", "n", "Ks")}
        self._alpha_vg = params["alpha"]
        self._n_vg = params["n"]
        self._ks = params["Ks"]
        self._theta_r = params["theta_r"]
        self._delta_theta = params["theta_s"] - params["theta_r"]

        self._flux = self._weights()
        w = self._flux
        clusters = self._group_cluster
        n_groups = keys.size
        self._jac_rows = clusters[np.concatenate([w.face_a, w.face_a, w.face_b, w.face_b,
                                                  np.arange(n_groups)])]
        self._jac_cols = clusters[np.concatenate([w.face_a, w.face_b, w.face_a, w.face_b,
                                                  np.arange(n_groups)])]

    # -- construction --------------------------------------------------------------------------
    def _weights(self) -> _GroupWeights:
        """Group the faces between clusters and the boundary terms by node group."""
        m = self.full_model
        g = m.grid
        group = self._node_group
        n_groups = self._group_cluster.size
        ga, gb = group[g.face_a], group[g.face_b]
        dz = g.face_dz_m
        # One orientation per node-group pair: swapping the ends negates Δz.
        swap = ga > gb
        ga, gb = np.where(swap, gb, ga), np.where(swap, ga, gb)
        dz = np.where(swap, -dz, dz)
        # Faces inside one cluster cancel in its net flux.
        between = self._group_cluster[ga] != self._group_cluster[gb]
        pairs, inverse = np.unique(ga[between] * n_groups + gb[between], return_inverse=True)
        inverse = inverse.ravel()
        trans = g.face_transmissibility_m[between]

        top, bottom, area = g.surface_nodes, g.bottom_nodes, g.surface_area
        inflow = sp.csr_matrix((area, (group[top], np.arange(top.size))),
                               shape=(n_groups, top.size))
        ring_of_surface = sp.csr_matrix((np.ones(top.size), (np.arange(top.size), g.ring[top])),
                                        shape=(top.size, g.nr))
        bottom_area = np.zeros(n_groups)
        if m.bottom == "free_drainage":
            bottom_area = _sum_by(group[bottom], area, n_groups)
        root = np.zeros(n_groups)
        if m.crop is not None:
            root = _sum_by(group, g.volumes * m.root_fraction, n_groups) / m.crop.root_depth_m
        return _GroupWeights(
            face_a=pairs // n_groups, face_b=pairs % n_groups,
            transmissibility=_sum_by(inverse, trans, pairs.size),
            gravity=_sum_by(inverse, trans * dz[between], pairs.size),
            inflow=inflow, inflow_ring=(inflow @ ring_of_surface).toarray(),
            top=np.asarray(inflow.sum(axis=1)).ravel(), bottom=bottom_area, root=root,
        )

    @property
    def n_node_groups(self) -> int:
        """Number of (cluster, soil) node groups."""
        return self._group_cluster.size

    @property
    def n_face_groups(self) -> int:
        """Number of face groups between node groups of different clusters."""
        return self._flux.face_a.size

    # -- coordinates ---------------------------------------------------------------------------
    def _group_storage_m3(self, heads: FloatArray) -> FloatArray:
        """``V_g (θ_g(η) + S_s η)`` of every node group at its cluster's head (shape (G, …))."""
        eta = heads[self._group_cluster]
        shape = (-1,) + (1,) * (eta.ndim - 1)
        se = effective_saturation(eta, self._alpha_vg.reshape(shape), self._n_vg.reshape(shape))
        theta = self._theta_r.reshape(shape) + self._delta_theta.reshape(shape) * se
        return self._group_volume_m3.reshape(shape) * (
            theta + self.full_model.specific_storage_per_m * eta)

    def project(self, h_m: ArrayLike) -> FloatArray:
        """``ξ = D η`` with ``η_j`` the head of cluster ``j``'s stored water (m).

        ``Σ_{i∈C_j} V_i (θ_i(η_j) + S_s η_j) = Σ_{i∈C_j} V_i (θ_i(h_i) + S_s h_i)``: the head
        whose water content equals the cluster's volume-mean θ (with several soils, the head
        at which the cluster holds its water). Storage increases with the head, so ``η_j``
        lies between the cluster's smallest and largest node head and is found by bisection
        to round-off. For heads of shape (n,) or (n, N); ``project(lift(ξ)) = ξ``.
        """
        h = np.asarray(h_m, dtype=float)
        if h.shape[0] != self.full_model.n:
            raise InputError(f"need {self.full_model.n} node heads, got shape {h.shape}",
                             column="h_m")
        columns = h.reshape(h.shape[0], -1)
        stored = np.stack([_sum_by(self.labels, self.full_model.storage_m3(col), self.r)
                           for col in columns.T], axis=1)
        low = np.full((self.r, columns.shape[1]), np.inf)
        high = np.full_like(low, -np.inf)
        np.minimum.at(low, self.labels, columns)
        np.maximum.at(high, self.labels, columns)
        heads = self.heads_of_storage(stored, low, high)
        return self.xi_of_heads(heads.reshape((self.r,) + h.shape[1:]))

    def heads_of_storage(self, stored_m3: ArrayLike, low_m: ArrayLike,
                         high_m: ArrayLike) -> FloatArray:
        """Cluster heads (m) at which the clusters hold ``stored_m3`` (m³, shape (r, …)),
        the inverse of :meth:`storage_of_heads` by bisection within ``[low_m, high_m]`` (broadcast
        to the same shape; storage increases with the head, so the bracket need only hold the
        answer)."""
        stored = np.asarray(stored_m3, dtype=float)
        low = np.broadcast_to(np.asarray(low_m, dtype=float), stored.shape).copy()
        high = np.broadcast_to(np.asarray(high_m, dtype=float), stored.shape).copy()
        for _ in range(_PROJECTION_BISECTIONS):
            middle = 0.5 * (low + high)
            below = self.storage_of_heads(middle) < stored
            low = np.where(below, middle, low)
            high = np.where(below, high, middle)
        return 0.5 * (low + high)

    def lift(self, xi: ArrayLike) -> FloatArray:
        """``h̃ = U ξ`` (m): every node takes its cluster's head."""
        return self.U @ np.asarray(xi, dtype=float)

    def head_of_cluster(self, xi: ArrayLike) -> FloatArray:
        """Cluster heads ``η_j = ξ_j / sqrt(|C_j|)`` (m), for shape (r,) or (r, N)."""
        xi = np.asarray(xi, dtype=float)
        return xi / self._sqrt_size.reshape((-1,) + (1,) * (xi.ndim - 1))

    def xi_of_heads(self, heads_m: ArrayLike) -> FloatArray:
        """Inverse of :meth:`head_of_cluster`: ``ξ_j = sqrt(|C_j|) η_j``."""
        heads = np.asarray(heads_m, dtype=float)
        return heads * self._sqrt_size.reshape((-1,) + (1,) * (heads.ndim - 1))

    # -- aggregated dynamics -------------------------------------------------------------------
    def _group_balance(
        self,
        heads: FloatArray,
        u_surface: ArrayLike,
        tp: float,
        ev: float,
        jacobian: bool,
        smooth: bool = False,
        h3_m: float | None = None,
        width_m: float = DEFAULT_SMOOTHING_M,
    ) -> tuple[FloatArray, FloatArray | None]:
        """Net flux ``F_g`` (m³/s) of every node group (faces between clusters and boundary
        terms) and, optionally, the values of ``∂F/∂η`` at ``(_jac_rows, _jac_cols)``."""
        w = self._flux
        eta = heads[self._group_cluster]
        k, dk = conductivity_and_derivative(eta, self._alpha_vg, self._n_vg, self._ks)
        drop = eta[w.face_b] - eta[w.face_a]
        k_face = 0.5 * (k[w.face_a] + k[w.face_b])
        lever = w.transmissibility * drop + w.gravity
        phi = k_face * lever
        n_groups = eta.size
        balance = (_sum_by(w.face_a, phi, n_groups) - _sum_by(w.face_b, phi, n_groups)
                   - k * w.bottom)
        u = np.asarray(u_surface, dtype=float)
        balance += u * w.top if u.ndim == 0 else w.inflow @ u
        local = -dk * w.bottom
        crop = self.full_model.crop
        if crop is not None:
            beta, dbeta = RichardsModel.evaporation_reduction(eta)
            if smooth:
                alpha = crop.feddes_alpha_smooth(eta, self._h3(tp, h3_m), width_m)
                dalpha = np.zeros_like(alpha)
            else:
                alpha, dalpha = crop.feddes_alpha_and_derivative(eta, tp)
            balance -= ev * beta * w.top + tp * alpha * w.root
            local -= ev * dbeta * w.top + tp * dalpha * w.root
        if not jacobian:
            return balance, None
        dphi_a = 0.5 * dk[w.face_a] * lever - k_face * w.transmissibility
        dphi_b = 0.5 * dk[w.face_b] * lever + k_face * w.transmissibility
        return balance, np.concatenate([dphi_a, dphi_b, -dphi_a, -dphi_b, local])

    def _h3(self, tp: float, h3_m: float | None) -> float:
        crop = self.full_model.crop
        assert crop is not None, "_h3 is only called for a model with a crop"
        return float(crop.h3(tp)) if h3_m is None else float(h3_m)

    def _cluster_capacity(self, heads: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``S_j = Σ_{g∈j} V_g c_g(η_j)`` (m²) and ``dS_j/dη_j`` (m)."""
        c, dc = capacity_and_derivative(heads[self._group_cluster], self._delta_theta,
                                        self._alpha_vg, self._n_vg)
        volume = self._group_volume_m3
        total = _sum_by(self._group_cluster, volume * (c + self.full_model.specific_storage_per_m),
                        self.r)
        return total, _sum_by(self._group_cluster, volume * dc, self.r)

    def head_rhs(
        self,
        heads_m: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
        smooth: bool = False,
        h3_m: float | None = None,
        width_m: float = DEFAULT_SMOOTHING_M,
    ) -> FloatArray:
        """Cluster-head rates ``η̇_j = Σ_{i∈C_j} Q_i / Σ_{i∈C_j} V_i c_i(η_j)`` (m/s), shape (r,).

        Parameters
        ----------
        heads_m : array_like, shape (r,)
            Cluster heads ``η`` (m).
        u_surface, tp_m_per_s, ev_m_per_s
            Inputs as in :class:`ReducedModel`.
        smooth : bool, default=False
            Use the crop's smooth Feddes α (:meth:`~pyomo_irr.crop.Crop.feddes_alpha_smooth`)
            instead of the exact piecewise one — the numpy twin of :meth:`pyomo_rhs`.
        h3_m : float, optional
            Feddes ``h3`` of the smooth α (m); default ``crop.h3(tp_m_per_s)``.
        width_m : float, default=0.02
            Smoothing width of the smooth α (m of head).
        """
        heads = np.asarray(heads_m, dtype=float)
        balance, _ = self._group_balance(heads, u_surface, tp_m_per_s, ev_m_per_s, False,
                                         smooth, h3_m, width_m)
        capacity, _ = self._cluster_capacity(heads)
        return _sum_by(self._group_cluster, balance, self.r) / capacity

    def rhs(
        self,
        xi: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
        smooth: bool = False,
        h3_m: float | None = None,
        width_m: float = DEFAULT_SMOOTHING_M,
    ) -> FloatArray:
        """``dξ/dt`` (m/s), shape (r,): ``ξ̇_j = sqrt(|C_j|) η̇_j`` with :meth:`head_rhs`
        (same keywords)."""
        heads = self.head_of_cluster(xi)
        return self._sqrt_size * self.head_rhs(heads, u_surface, tp_m_per_s, ev_m_per_s,
                                               smooth, h3_m, width_m)

    def jacobian(
        self,
        xi: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> sp.csr_matrix:
        """Analytic ``∂ξ̇/∂ξ`` (1/s) of :meth:`rhs` (exact Feddes α), sparse (r × r).

        With ``F_j = Σ_{i∈C_j} Q_i`` and ``S_j = Σ_{i∈C_j} V_i c_i(η_j)``:

        .. math::

            \\frac{\\partial\\dot\\eta_j}{\\partial\\eta_k} = \\frac{1}{S_j}
            \\frac{\\partial F_j}{\\partial\\eta_k} - \\delta_{jk}\\frac{F_j S_j'}{S_j^2},
            \\qquad \\frac{\\partial\\dot\\xi}{\\partial\\xi} = D\\,
            \\frac{\\partial\\dot\\eta}{\\partial\\eta}\\,D^{-1} .
        """
        heads = self.head_of_cluster(xi)
        balance, values = self._group_balance(heads, u_surface, tp_m_per_s, ev_m_per_s, True)
        assert values is not None  # requested
        capacity, dcapacity = self._cluster_capacity(heads)
        flux = _sum_by(self._group_cluster, balance, self.r)
        rows = np.concatenate([self._jac_rows, np.arange(self.r)])
        cols = np.concatenate([self._jac_cols, np.arange(self.r)])
        values = np.concatenate([values, -flux * dcapacity / capacity]) / capacity[rows]
        values *= self._sqrt_size[rows] / self._sqrt_size[cols]
        return sp.csr_matrix((values, (rows, cols)), shape=(self.r, self.r))

    def literal_rhs(
        self,
        xi: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> FloatArray:
        """:meth:`rhs` evaluated node by node through the full model (for testing; cost grows
        with n): ``D (Σ_{i∈C_j} Q_i(Uξ)) / (Σ_{i∈C_j} V_i c_i)``."""
        model = self.full_model
        h = self.lift(xi)
        flux = _sum_by(self.labels, model.net_flux(h, u_surface, tp_m_per_s, ev_m_per_s),
                       self.r)
        capacity = _sum_by(self.labels, model.grid.volumes * model.capacity(h)[0], self.r)
        return self._sqrt_size * flux / capacity

    # -- water balance -------------------------------------------------------------------------
    def net_flux(
        self,
        xi: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> FloatArray:
        """Net water flux into every cluster ``Σ_{i∈C_j} Q_i(Uξ)`` (m³/s), aggregated form.

        Interior faces cancel in the sum over clusters, which therefore equals the boundary
        total inflow − evaporation − uptake − drainage; the cluster's storage changes at this
        rate (:meth:`head_rhs`).
        """
        balance, _ = self._group_balance(self.head_of_cluster(xi), u_surface, tp_m_per_s,
                                         ev_m_per_s, False)
        return _sum_by(self._group_cluster, balance, self.r)

    def storage_of_heads(self, heads_m: ArrayLike) -> FloatArray:
        """Water stored in every cluster at cluster heads ``heads_m`` (m, shape (r, …)),
        ``Σ_{i∈C_j} V_i (θ_i(η_j) + S_s η_j)`` (m³, the same shape)."""
        heads = np.asarray(heads_m, dtype=float)
        water = np.zeros_like(heads)
        np.add.at(water, self._group_cluster, self._group_storage_m3(heads))
        return water

    def storage_m3(self, xi: ArrayLike) -> FloatArray:
        """Water stored in every cluster ``Σ_{i∈C_j} V_i (θ_i(η_j) + S_s η_j)`` (m³)."""
        return self.storage_of_heads(self.head_of_cluster(xi))

    # -- outputs -------------------------------------------------------------------------------
    def output_clusters(self, layers: Sequence[int]) -> IntArray:
        """Clusters (ascending) that hold at least one node of the given layers (0 = top)."""
        grid = self.full_model.grid
        wanted = np.atleast_1d(np.asarray(layers, dtype=np.int64))
        if wanted.size == 0 or wanted.min() < 0 or wanted.max() >= grid.nz:
            raise InputError(f"layers must be in 0..{grid.nz - 1}, got {wanted.tolist()}",
                             column="layers")
        return np.unique(self.labels[np.isin(grid.layer, wanted)])

    def output_matrix(self, layers: Sequence[int]) -> sp.csr_matrix:
        """``C_r`` mapping ``ξ`` to the heads of the clusters in :meth:`output_clusters`.

        Row ``q`` gives ``η_{j_q} = ξ_{j_q}/sqrt(|C_{j_q}|)`` (m), the head of the cluster's
        stored water (:meth:`project`). A cluster that mixes layers
        is included when any of its nodes lies in ``layers``: the reduced model gives all its
        nodes the one head ``η_j``, which is then the reduced model's head of its nodes in
        those layers (clusters split by layer, :func:`split_by_layer`, avoid the mixing).
        """
        clusters = self.output_clusters(layers)
        return sp.csr_matrix((1.0 / self._sqrt_size[clusters],
                              (np.arange(clusters.size), clusters)),
                             shape=(clusters.size, self.r))

    # -- Pyomo ---------------------------------------------------------------------------------
    def pyomo_rhs(
        self,
        heads: Sequence[Any],
        u_ring: Sequence[Any],
        tp: Any = 0.0,
        ev: Any = 0.0,
        *,
        h3_m: float | None = None,
        width_m: float = DEFAULT_SMOOTHING_M,
        subexpression: Callable[[Any], Any] | None = None,
    ) -> list[Any]:
        """Cluster-head rates ``dη_j/dt = F_j / S_j`` (m/s) as Pyomo expressions.

        ``F_j`` the cluster's net flux (m³/s), ``S_j = Σ_{g∈j} V_g c_g(η_j)`` (m²), as in
        :meth:`head_rhs`: the horizon problem conserves water like the numpy model.

        The scheduler's states are the cluster heads ``η`` (O(1) m, the scaling best for
        IPOPT, and the quantity the zone constraints bound); ``ξ = D η`` if needed. The
        expressions are those of :meth:`head_rhs` with ``smooth=True``: the soil's Pyomo
        van Genuchten builders (valid for ``h < 0``, so bound the heads below 0) and the
        crop's smooth Feddes α (:meth:`~pyomo_irr.crop.Crop.pyomo_feddes_alpha`) with a fixed
        ``h3``. The number of expression nodes grows with the node and face groups.

        Parameters
        ----------
        heads : sequence of Pyomo Var/expression, length r
            Cluster heads (m).
        u_ring : sequence of Pyomo Var/Param/expression or float, length nr
            Revolution-averaged flux into each ring (m/s).
        tp, ev : Pyomo Param/expression or float
            Potential transpiration and soil evaporation (m/s); they enter linearly, so they
            can change between solves as mutable Params or fixed Vars.
        h3_m : float, optional
            Feddes ``h3`` (m), fixed in the expressions because ``h3(Tp)`` is piecewise;
            default ``crop.h3(value(tp))`` at build time.
        width_m : float, default=0.02
            Smoothing width of α (m of head).
        subexpression : callable, optional
            Applied to each shared per-group expression (K, c, β, α of a node group) before
            use, e.g. to register it as a named ``pyomo.environ.Expression`` so the NL writer
            emits it once; identity by default.

        Returns
        -------
        list of Pyomo expressions, length r
        """
        from pyomo.environ import quicksum, value

        if len(heads) != self.r or len(u_ring) != self.full_model.grid.nr:
            raise InputError(f"need {self.r} heads and {self.full_model.grid.nr} ring inputs, "
                             f"got {len(heads)} and {len(u_ring)}", column="heads/u_ring")
        share = subexpression if subexpression is not None else (lambda expr: expr)
        soils = self.full_model.soil.soils
        ss = self.full_model.specific_storage_per_m
        crop = self.full_model.crop
        w = self._flux
        clusters = self._group_cluster
        eta = [heads[j] for j in clusters]
        soil = [soils[s] for s in self._group_soil]
        n_groups = len(eta)
        needs_k = w.bottom != 0
        needs_k[w.face_a] = True
        needs_k[w.face_b] = True
        k = [share(soil[g].pyomo_conductivity(eta[g])) if needs_k[g] else None
             for g in range(n_groups)]
        terms: list[list[Any]] = [[] for _ in range(self.r)]
        for e in range(w.face_a.size):
            a, b = int(w.face_a[e]), int(w.face_b[e])
            k_a, k_b = k[a], k[b]
            assert k_a is not None and k_b is not None  # needs_k is set at every face's groups
            phi = 0.5 * (k_a + k_b) * (float(w.transmissibility[e]) * (eta[b] - eta[a])
                                       + float(w.gravity[e]))
            terms[clusters[a]].append(phi)
            terms[clusters[b]].append(-phi)
        h3 = None if crop is None else self._h3(value(tp), h3_m)
        capacity: list[list[Any]] = [[] for _ in range(self.r)]
        for g in range(n_groups):
            j = clusters[g]
            if w.bottom[g] != 0:
                k_g = k[g]
                assert k_g is not None  # needs_k is set where the bottom drains
                terms[j].append(-float(w.bottom[g]) * k_g)
            terms[j].extend(float(w.inflow_ring[g, i]) * u_ring[int(i)]
                            for i in np.flatnonzero(w.inflow_ring[g]))
            if crop is not None and w.top[g] != 0:
                beta = share(1.0 / (1.0 + (eta[g] / EVAPORATION_H50_M) ** EVAPORATION_EXPONENT))
                terms[j].append(-float(w.top[g]) * ev * beta)
            if crop is not None and w.root[g] != 0:
                assert h3 is not None  # set whenever there is a crop
                alpha = share(crop.pyomo_feddes_alpha(eta[g], h3, width_m))
                terms[j].append(-float(w.root[g]) * tp * alpha)
            capacity[j].append(float(self._group_volume_m3[g])
                               * share(soil[g].pyomo_capacity(eta[g]) + ss))
        return [quicksum(flux) / quicksum(storage) if flux else 0.0
                for flux, storage in zip(terms, capacity, strict=True)]
