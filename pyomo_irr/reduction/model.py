"""The cluster-based reduced model (DESIGN §4, step 3): :class:`ReducedModel`.

The method of the seed paper (DESIGN §4): simulate the full model, cluster the ``n`` node
trajectories (rows of the snapshot matrix) by agglomerative hierarchical clustering with
average linkage and a Euclidean distance threshold, and project with the cluster indicator

.. math::

    U_{ij} = \\begin{cases} 1/\\sqrt{|C_j|} & i \\in C_j \\\\ 0 & \\text{otherwise}\\end{cases},
    \\qquad U^\\top U = I_r,

    \\dot\\xi = U^\\top f(U\\xi, u, d), \\qquad \\xi(0) = U^\\top h(0), \\qquad \\tilde h = U\\xi .

Every node of cluster ``C_j`` takes the cluster head :math:`\\eta_j = \\xi_j/\\sqrt{|C_j|}`, so a
reduced state keeps its physical meaning (the head of a set of nodes) and zone constraints on
the root layer apply to reduced states directly.

Aggregated evaluation
---------------------
With :math:`h_i = \\eta_{c(i)}` the full right-hand side of node ``i`` is
:math:`f_i = Q_i / (V_i c_{s(i)}(\\eta_{c(i)}))` (``s(i)`` its soil, ``c = C + S_s``), and

.. math::

    \\dot\\eta_j = \\frac{1}{|C_j|}\\sum_{i \\in C_j} f_i
      = \\frac{1}{|C_j|}\\sum_{g \\in j} \\frac{R_g(\\eta)}{c_{s(g)}(\\eta_j)},
    \\qquad \\dot\\xi_j = \\sqrt{|C_j|}\\,\\dot\\eta_j,

where a *node group* ``g`` is a (cluster, soil) pair and :math:`R_g = \\sum_{i \\in g} Q_i/V_i`.
Inside a node group every head-dependent factor is the same, so the geometry enters only
through sums of coefficients fixed at construction: a *face group* ``e`` (node-group pair
``(a, b)``, one orientation) contributes

.. math::

    R_a \\mathrel{+}= \\bar K_e\\,(W_a \\Delta_e + G_a), \\quad
    R_b \\mathrel{-}= \\bar K_e\\,(W_b \\Delta_e + G_b), \\quad
    \\bar K_e = \\tfrac12 (K_a(\\eta_a) + K_b(\\eta_b)), \\quad \\Delta_e = \\eta_b - \\eta_a,

    W_a = \\sum_{f \\in e} \\frac{T_f}{V_{a(f)}},\\quad
    G_a = \\sum_{f\\in e}\\frac{T_f\\,\\Delta z_f}{V_{a(f)}}

(likewise ``W_b, G_b`` with the volume of the face's ``b`` node; ``T`` the transmissibility
``A/d``, ``Δz`` the gravity term). This is the design's grouping of faces by (cluster pair, soil
pair, transmissibility, Δz, end-node volume) with multiplicities, with the multiplicities
folded into the weights. Faces inside one node group have ``Δ = 0``: with ``Δz = 0`` they
cancel, the others (axial faces of a cluster spanning layers) leave the gravity weight
``Σ T Δz (1/V_a − 1/V_b)``, which is zero when both ends have the same volume and is then
dropped. The surface inflow, evaporation, drainage and root uptake become
``B u − β(η) E_p w_top − K(η) w_bot − α(η) (T_p/L) w_root`` with summed coefficients. The cost
of :meth:`ReducedModel.rhs` therefore grows with the number of node and face groups, not
with ``n``, and it equals the literal :math:`U^\\top f(U\\xi)` to round-off (tested).

Water balance: the per-cluster net fluxes :math:`\\sum_{i\\in C_j} Q_i` sum to the boundary
fluxes exactly; the storage of the reduced model, :math:`\\sum_i V_i(\\theta_i(\\eta_{c(i)}) +
S_s\\eta_{c(i)})`, changes at exactly that rate when every cluster is homogeneous in
``V·c`` (one soil, one volume, e.g. clusters within one ring), otherwise only approximately —
the Galerkin projection with an orthonormal (unweighted) ``U`` is not mass-weighted.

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
from pyomo_irr.soil import capacity_and_derivative, conductivity_and_derivative

_GRAVITY_CANCEL_RTOL = 1e-12
"""Relative size below which a node group's internal gravity weight is round-off and dropped."""


@dataclass(frozen=True)
class _GroupWeights:
    """Summed geometric coefficients of node and face groups for one per-node scaling.

    With ``scale = 1/V`` they give the rates ``Σ_{i∈g} Q_i/V_i``; with ``scale = 1`` the net
    fluxes ``Σ_{i∈g} Q_i`` (m³/s).
    """

    face_a: IntArray  # node group of each face group's a end
    face_b: IntArray
    w_a: FloatArray  # Σ T scale_a
    g_a: FloatArray  # Σ T Δz scale_a
    w_b: FloatArray
    g_b: FloatArray
    gravity: FloatArray  # per node group: Σ T Δz (scale_a − scale_b) of internal faces
    inflow: sp.csr_matrix  # (groups × surface nodes): A scale
    inflow_ring: FloatArray  # (groups × nr)
    top: FloatArray  # Σ A scale over surface nodes
    bottom: FloatArray  # Σ A scale over bottom nodes (free drainage), else 0
    root: FloatArray  # Σ V w scale / L over nodes


class ReducedModel:
    """Cluster-based structure-preserving reduced model ``ξ̇ = Uᵀ f(Uξ, u, d)`` (DESIGN §4, §7).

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
        ``U_ij = 1/sqrt(|C_j|)`` for ``i ∈ C_j``, orthonormal columns.
    n_node_groups, n_face_groups : int
        Number of (cluster, soil) node groups and of face groups the aggregated evaluation
        sums over (its cost).

    Notes
    -----
    ``u_surface`` arguments are the flux into each surface node (m/s, scalar or shape
    ``(nr·nθ,)``) like the full model's; use :func:`ring_to_surface` for per-ring rates.
    ``tp_m_per_s`` and ``ev_m_per_s`` are the potential transpiration and soil evaporation
    (m/s, uniform). Heads of the reduced model are the cluster heads
    :math:`\\eta = D^{-1}\\xi`, :math:`D = \\mathrm{diag}(\\sqrt{|C_j|})` (:meth:`head_of_cluster`).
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
        self._group_volume_m3 = np.bincount(self._node_group, grid.volumes)
        params = {name: np.array([getattr(s, name) for s in soil.soils])[self._group_soil]
                  for name in ("theta_r", "theta_s", "alpha", "n", "Ks")}
        self._alpha_vg = params["alpha"]
        self._n_vg = params["n"]
        self._ks = params["Ks"]
        self._delta_theta = params["theta_s"] - params["theta_r"]

        self._rate = self._weights(1.0 / grid.volumes)
        self._flux = self._weights(np.ones(grid.n))
        w = self._rate
        clusters = self._group_cluster
        n_groups = keys.size
        self._jac_rows = np.concatenate([w.face_a, w.face_a, w.face_b, w.face_b,
                                         np.arange(n_groups)])
        self._jac_cols = clusters[np.concatenate([w.face_a, w.face_b, w.face_a, w.face_b,
                                                  np.arange(n_groups)])]

    # -- construction --------------------------------------------------------------------------
    def _weights(self, scale: FloatArray) -> _GroupWeights:
        """Group the grid's faces and boundary terms with per-node scaling ``scale``."""
        m = self.full_model
        g = m.grid
        group = self._node_group
        n_groups = self._group_cluster.size
        a, b = g.face_a, g.face_b
        ga, gb = group[a], group[b]
        trans, dz = g.face_transmissibility_m, g.face_dz_m
        sa, sb = scale[a], scale[b]
        # One orientation per node-group pair: swapping the ends negates Δz.
        swap = ga > gb
        ga, gb = np.where(swap, gb, ga), np.where(swap, ga, gb)
        sa, sb = np.where(swap, sb, sa), np.where(swap, sa, sb)
        dz = np.where(swap, -dz, dz)
        internal = ga == gb
        gi = ga[internal]
        ti, dzi = trans[internal], dz[internal]
        # numpy's stub types bincount as intp, but with float weights it returns float64
        gravity: FloatArray = np.bincount(  # type: ignore[assignment]
            gi, ti * dzi * (sa[internal] - sb[internal]), minlength=n_groups)
        gravity_size = np.bincount(gi, np.abs(ti * dzi) * (sa[internal] + sb[internal]),
                                   minlength=n_groups)
        gravity[np.abs(gravity) <= _GRAVITY_CANCEL_RTOL * gravity_size] = 0.0

        ext = ~internal
        pairs, inverse = np.unique(ga[ext] * n_groups + gb[ext], return_inverse=True)
        inverse = inverse.ravel()
        te, dze = trans[ext], dz[ext]

        def total(values: FloatArray) -> FloatArray:
            # float64 (float weights); numpy's stub says intp
            return np.bincount(inverse, values, minlength=pairs.size)  # type: ignore[return-value]

        top, bottom, area = g.surface_nodes, g.bottom_nodes, g.surface_area
        inflow = sp.csr_matrix((area * scale[top], (group[top], np.arange(top.size))),
                               shape=(n_groups, top.size))
        ring_of_surface = sp.csr_matrix((np.ones(top.size), (np.arange(top.size), g.ring[top])),
                                        shape=(top.size, g.nr))
        bottom_weight = np.zeros(n_groups)
        if m.bottom == "free_drainage":
            bottom_weight = np.bincount(group[bottom], area * scale[bottom], minlength=n_groups)
        root = np.zeros(n_groups)
        if m.crop is not None:
            root = np.bincount(group, g.volumes * m.root_fraction * scale,
                               minlength=n_groups) / m.crop.root_depth_m
        return _GroupWeights(
            face_a=pairs // n_groups, face_b=pairs % n_groups,
            w_a=total(te * sa[ext]), g_a=total(te * dze * sa[ext]),
            w_b=total(te * sb[ext]), g_b=total(te * dze * sb[ext]),
            gravity=gravity, inflow=inflow,
            inflow_ring=(inflow @ ring_of_surface).toarray(),
            top=np.asarray(inflow.sum(axis=1)).ravel(), bottom=bottom_weight, root=root,
        )

    @property
    def n_node_groups(self) -> int:
        """Number of (cluster, soil) node groups."""
        return self._group_cluster.size

    @property
    def n_face_groups(self) -> int:
        """Number of face groups between different node groups."""
        return self._rate.face_a.size

    # -- coordinates ---------------------------------------------------------------------------
    def project(self, h_m: ArrayLike) -> FloatArray:
        """``ξ = Uᵀ h`` (m), for heads of shape (n,) or (n, N)."""
        return self.U.T @ np.asarray(h_m, dtype=float)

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
        weights: _GroupWeights,
        heads: FloatArray,
        u_surface: ArrayLike,
        tp: float,
        ev: float,
        jacobian: bool,
        smooth: bool = False,
        h3_m: float | None = None,
        width_m: float = DEFAULT_SMOOTHING_M,
    ) -> tuple[FloatArray, FloatArray | None]:
        """``R_g`` of every node group and (optionally) the values of ``∂R_g/∂η``."""
        w = weights
        eta = heads[self._group_cluster]
        k, dk = conductivity_and_derivative(eta, self._alpha_vg, self._n_vg, self._ks)
        drop = eta[w.face_b] - eta[w.face_a]
        k_face = 0.5 * (k[w.face_a] + k[w.face_b])
        lever_a = w.w_a * drop + w.g_a
        lever_b = w.w_b * drop + w.g_b
        n_groups = eta.size
        balance = (np.bincount(w.face_a, k_face * lever_a, minlength=n_groups)
                   - np.bincount(w.face_b, k_face * lever_b, minlength=n_groups)
                   + k * (w.gravity - w.bottom))
        u = np.asarray(u_surface, dtype=float)
        balance += u * w.top if u.ndim == 0 else w.inflow @ u
        local = dk * (w.gravity - w.bottom)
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
        half_a, half_b = 0.5 * dk[w.face_a], 0.5 * dk[w.face_b]
        values = np.concatenate([
            half_a * lever_a - k_face * w.w_a, half_b * lever_a + k_face * w.w_a,
            -(half_a * lever_b - k_face * w.w_b), -(half_b * lever_b + k_face * w.w_b), local,
        ])
        return balance, values

    def _h3(self, tp: float, h3_m: float | None) -> float:
        crop = self.full_model.crop
        assert crop is not None, "_h3 is only called for a model with a crop"
        return float(crop.h3(tp)) if h3_m is None else float(h3_m)

    def _capacity(self, heads: FloatArray) -> tuple[FloatArray, FloatArray]:
        c, dc = capacity_and_derivative(heads[self._group_cluster], self._delta_theta,
                                        self._alpha_vg, self._n_vg)
        return c + self.full_model.specific_storage_per_m, dc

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
        """Cluster-head rates ``η̇_j = |C_j|⁻¹ Σ_{g∈j} R_g / c_g`` (m/s), shape (r,).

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
        balance, _ = self._group_balance(self._rate, heads, u_surface, tp_m_per_s, ev_m_per_s,
                                         False, smooth, h3_m, width_m)
        c, _ = self._capacity(heads)
        return np.bincount(self._group_cluster, balance / c, minlength=self.r) / self.cluster_size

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
        """``dξ/dt = Uᵀ f(Uξ, u, d)`` in aggregated form (m/s), shape (r,).

        ``ξ̇_j = sqrt(|C_j|) η̇_j`` with :meth:`head_rhs` (same keywords).
        """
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

        .. math::

            \\frac{\\partial\\dot\\eta_j}{\\partial\\eta_k} = \\frac{1}{|C_j|}\\sum_{g\\in j}
            \\Big(\\frac{1}{c_g}\\frac{\\partial R_g}{\\partial\\eta_k}
            - \\delta_{jk}\\frac{R_g c_g'}{c_g^2}\\Big), \\qquad
            \\frac{\\partial\\dot\\xi}{\\partial\\xi} = D\\,\\frac{\\partial\\dot\\eta}
            {\\partial\\eta}\\,D^{-1} .
        """
        heads = self.head_of_cluster(xi)
        balance, values = self._group_balance(self._rate, heads, u_surface, tp_m_per_s,
                                              ev_m_per_s, True)
        c, dc = self._capacity(heads)
        clusters = self._group_cluster
        rows = clusters[self._jac_rows]
        values = values / c[self._jac_rows]
        values[-clusters.size:] -= balance * dc / c**2
        values *= self._sqrt_size[rows] / (self.cluster_size[rows]
                                           * self._sqrt_size[self._jac_cols])
        return sp.csr_matrix((values, (rows, self._jac_cols)), shape=(self.r, self.r))

    def literal_rhs(
        self,
        xi: ArrayLike,
        u_surface: ArrayLike,
        tp_m_per_s: float = 0.0,
        ev_m_per_s: float = 0.0,
    ) -> FloatArray:
        """``Uᵀ f(Uξ)`` evaluated through the full model (for testing; cost grows with n)."""
        return self.U.T @ self.full_model.rhs(self.lift(xi), u_surface, tp_m_per_s, ev_m_per_s)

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
        total inflow − evaporation − uptake − drainage.
        """
        balance, _ = self._group_balance(self._flux, self.head_of_cluster(xi), u_surface,
                                         tp_m_per_s, ev_m_per_s, False)
        # float64 (float weights); numpy's stub says intp
        return np.bincount(self._group_cluster, balance,  # type: ignore[return-value]
                           minlength=self.r)

    def storage_m3(self, xi: ArrayLike) -> FloatArray:
        """Water stored in every cluster ``Σ_{i∈C_j} V_i (θ_i(η_j) + S_s η_j)`` (m³)."""
        heads = self.head_of_cluster(xi)[self._group_cluster]
        theta = np.empty_like(heads)
        for index, soil in enumerate(self.full_model.soil.soils):
            members = self._group_soil == index
            theta[members] = soil.theta(heads[members])
        water = self._group_volume_m3 * (theta + self.full_model.specific_storage_per_m * heads)
        # float64 (float weights); numpy's stub says intp
        return np.bincount(self._group_cluster, water,  # type: ignore[return-value]
                           minlength=self.r)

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

        Row ``q`` gives ``η_{j_q} = ξ_{j_q}/sqrt(|C_{j_q}|)`` (m). A cluster that mixes layers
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
        """Cluster-head rates ``dη_j/dt`` (m/s) as Pyomo expressions, aggregated form.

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
        w = self._rate
        eta = [heads[j] for j in self._group_cluster]
        soil = [soils[s] for s in self._group_soil]
        n_groups = len(eta)
        needs_k = (w.gravity != 0) | (w.bottom != 0)
        needs_k[w.face_a] = True
        needs_k[w.face_b] = True
        k = [share(soil[g].pyomo_conductivity(eta[g])) if needs_k[g] else None
             for g in range(n_groups)]
        terms: list[list[Any]] = [[] for _ in range(n_groups)]
        for e in range(w.face_a.size):
            a, b = int(w.face_a[e]), int(w.face_b[e])
            k_a, k_b = k[a], k[b]
            assert k_a is not None and k_b is not None  # needs_k is set at every face's groups
            k_face = 0.5 * (k_a + k_b)
            if self._group_cluster[a] == self._group_cluster[b]:
                terms[a].append(k_face * w.g_a[e])
                terms[b].append(-k_face * w.g_b[e])
            else:
                drop = eta[b] - eta[a]
                terms[a].append(k_face * (w.w_a[e] * drop + w.g_a[e]))
                terms[b].append(-k_face * (w.w_b[e] * drop + w.g_b[e]))
        h3 = None if crop is None else self._h3(value(tp), h3_m)
        for g in range(n_groups):
            if w.gravity[g] != 0 or w.bottom[g] != 0:
                k_g = k[g]
                assert k_g is not None  # needs_k is set where gravity or bottom is non-zero
                terms[g].append(k_g * float(w.gravity[g] - w.bottom[g]))
            terms[g].extend(float(w.inflow_ring[g, i]) * u_ring[int(i)]
                            for i in np.flatnonzero(w.inflow_ring[g]))
            if crop is not None and w.top[g] != 0:
                beta = share(1.0 / (1.0 + (eta[g] / EVAPORATION_H50_M) ** EVAPORATION_EXPONENT))
                terms[g].append(-float(w.top[g]) * ev * beta)
            if crop is not None and w.root[g] != 0:
                assert h3 is not None  # set whenever there is a crop
                alpha = share(crop.pyomo_feddes_alpha(eta[g], h3, width_m))
                terms[g].append(-float(w.root[g]) * tp * alpha)
        rates: list[list[Any]] = [[] for _ in range(self.r)]
        for g in range(n_groups):
            if terms[g]:
                capacity = share(soil[g].pyomo_capacity(eta[g]) + ss)
                rates[self._group_cluster[g]].append(quicksum(terms[g])
                                                     / capacity)
        return [quicksum(r_j) / float(size)
                for r_j, size in zip(rates, self.cluster_size, strict=True)]
