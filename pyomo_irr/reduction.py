"""Structure-preserving reduction of the field model by clustering state trajectories.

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

import logging
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from pyomo_irr.crop import DEFAULT_SMOOTHING_M
from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.richards import EVAPORATION_EXPONENT, EVAPORATION_H50_M, RichardsModel
from pyomo_irr.soil import capacity_and_derivative, conductivity_and_derivative
from pyomo_irr.units import SECONDS_PER_DAY

__all__ = [
    "DEFAULT_THRESHOLDS",
    "SECONDS_PER_DAY",
    "SNAPSHOT_QUANTITIES",
    "ReducedModel",
    "ReductionCase",
    "ReductionSettings",
    "ReductionStudy",
    "Snapshots",
    "cluster_nodes",
    "cluster_nodes_sweep",
    "grid_connectivity",
    "mean_squared_error_m2",
    "plot_clusters",
    "plot_sweep",
    "reduction_sweep",
    "robustness_table",
    "renumber_labels",
    "ring_to_surface",
    "run_reduction_study",
    "simulate_reduced",
    "simulate_snapshots",
    "snapshots_from_trajectory",
    "split_by_layer",
    "split_by_ring",
    "stack_snapshots",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
logger = logging.getLogger(__name__)

SNAPSHOT_KS_FRACTION = 0.5
"""Snapshot fluxes are capped at this fraction of the ring's smallest Ks."""

_GRAVITY_CANCEL_RTOL = 1e-12
"""Relative size below which a node group's internal gravity weight is round-off and dropped."""


# -- inputs ------------------------------------------------------------------------------------
def ring_to_surface(grid: CylindricalGrid, u_ring_m_per_s: ArrayLike) -> FloatArray:
    """Per-ring surface fluxes (m/s, length ``nr``) spread to every surface node of the ring.

    Parameters
    ----------
    grid : CylindricalGrid
    u_ring_m_per_s : array_like, shape (nr,) or scalar
        Water flux into the soil of each ring (revolution-averaged sprinkler rate + rain).

    Returns
    -------
    ndarray, shape (nr·nθ,)
        Flux of each surface node in state order.
    """
    u_ring = np.broadcast_to(np.asarray(u_ring_m_per_s, dtype=float), (grid.nr,))
    return u_ring[grid.ring[grid.surface_nodes]].copy()


# -- snapshots ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Snapshots:
    """Head trajectories of the nodes, one column per snapshot.

    Attributes
    ----------
    times_s : ndarray, shape (N,)
        Snapshot times (s) within their case.
    heads_m : ndarray, shape (n, N)
        Pressure heads (m); row ``i`` is node ``i``'s trajectory.
    case : ndarray of int, shape (N,)
        Index of the simulation case each snapshot comes from (see :func:`stack_snapshots`).
    """

    times_s: FloatArray
    heads_m: FloatArray
    case: IntArray

    @property
    def n_snapshots(self) -> int:
        """Number of snapshots ``N``."""
        return self.times_s.size

    def matrix(self, model: RichardsModel, quantity: str = "head") -> FloatArray:
        """Snapshot matrix ``X`` (n × N) of a quantity of :data:`SNAPSHOT_QUANTITIES`."""
        if quantity not in SNAPSHOT_QUANTITIES:
            raise InputError(f"unknown quantity {quantity!r}; use one of "
                             f"{', '.join(SNAPSHOT_QUANTITIES)}", column="quantity")
        return SNAPSHOT_QUANTITIES[quantity](model, self.heads_m)


SNAPSHOT_QUANTITIES: dict[str, Callable[[RichardsModel, FloatArray], FloatArray]] = {
    "head": lambda model, heads: heads,
    "theta": lambda model, heads: model.theta(heads.T).T,
}
"""Quantities that can be clustered: ``"head"`` (m, the paper's choice) or ``"theta"``
(water content, m³/m³; thresholds then are in m³/m³ and much smaller)."""


def snapshots_from_trajectory(times_s: ArrayLike, heads_m: ArrayLike, case: int = 0) -> Snapshots:
    """Wrap any simulated trajectory (e.g. the pivot simulator's) as :class:`Snapshots`.

    Parameters
    ----------
    times_s : array_like, shape (N,)
        Times (s).
    heads_m : array_like, shape (n, N)
        Heads (m), one column per time (``solve_ivp``'s ``y`` layout).
    case : int, default=0
        Case index stored with every snapshot.
    """
    times = np.asarray(times_s, dtype=float).ravel()
    heads = np.asarray(heads_m, dtype=float)
    if heads.ndim != 2 or heads.shape[1] != times.size:
        raise InputError(f"heads_m must have shape (n, {times.size}), got {heads.shape}",
                         column="heads_m")
    if not np.isfinite(heads).all():
        raise InputError("heads_m contains non-finite values", column="heads_m")
    return Snapshots(times, heads, np.full(times.size, case, dtype=np.int64))


def stack_snapshots(cases: Sequence[Snapshots]) -> Snapshots:
    """Stack several cases (initial conditions, inputs) in time: ``X = [X_1 … X_k]``.

    The case index of the ``k``-th argument is ``k``.
    """
    if not cases:
        raise InputError("need at least one snapshot case", column="cases")
    return Snapshots(
        np.concatenate([c.times_s for c in cases]),
        np.concatenate([c.heads_m for c in cases], axis=1),
        np.concatenate([np.full(c.n_snapshots, k, dtype=np.int64) for k, c in enumerate(cases)]),
    )


def _integrate(
    fun: Callable[[float, FloatArray], FloatArray],
    jac: Callable[[float, FloatArray], Any],
    y0: FloatArray,
    times_s: FloatArray,
    rtol: float,
    atol: float,
) -> FloatArray:
    """``solve_ivp(BDF)`` over ``[0, times_s[-1]]``, states at ``times_s`` (columns)."""
    solution = solve_ivp(fun, (0.0, float(times_s[-1])), y0, method="BDF", t_eval=times_s,
                         jac=jac, rtol=rtol, atol=atol)
    if solution.status != 0:
        raise SolverError(f"BDF integration failed: {solution.message}")
    return solution.y


def _case_times(days: float, n_snapshots: int) -> FloatArray:
    if not (days > 0 and n_snapshots >= 2):
        raise InputError(f"need days > 0 and n_snapshots >= 2, got {days}, {n_snapshots}",
                         column="days")
    return np.linspace(0.0, days * SECONDS_PER_DAY, n_snapshots)


def simulate_snapshots(
    model: RichardsModel,
    h0_m: ArrayLike,
    u_surface_m_per_s: ArrayLike,
    days: float,
    n_snapshots: int = 61,
    tp_m_per_s: float = 0.0,
    ev_m_per_s: float = 0.0,
    rtol: float = 1e-6,
    atol: float = 1e-8,
) -> Snapshots:
    """Snapshots of the full model under constant inputs (scipy BDF, analytic Jacobian).

    Constant revolution-averaged inputs are the scheduler's view of the pivot (DESIGN §3); a
    trajectory of the pivot simulator can be used instead through
    :func:`snapshots_from_trajectory`.

    Parameters
    ----------
    model : RichardsModel
    h0_m : float or array_like, shape (n,)
        Initial heads (m).
    u_surface_m_per_s : float or array_like, shape (nr·nθ,)
        Constant flux into each surface node (m/s); see :func:`ring_to_surface`.
    days : float
        Horizon (days).
    n_snapshots : int, default=61
        Equally spaced snapshots including ``t = 0``.
    tp_m_per_s, ev_m_per_s : float, default=0
        Constant potential transpiration and soil evaporation (m/s).
    rtol, atol : float
        Integrator tolerances (atol in m).
    """
    times = _case_times(days, n_snapshots)
    h0 = np.broadcast_to(np.asarray(h0_m, dtype=float), (model.n,)).copy()
    args = (u_surface_m_per_s, tp_m_per_s, ev_m_per_s)
    heads = _integrate(lambda t, h: model.rhs(h, *args), lambda t, h: model.jacobian(h, *args),
                       h0, times, rtol, atol)
    return snapshots_from_trajectory(times, heads)


def simulate_reduced(
    reduced: Any,
    h0_m: ArrayLike,
    u_surface_m_per_s: ArrayLike,
    times_s: ArrayLike,
    tp_m_per_s: float = 0.0,
    ev_m_per_s: float = 0.0,
    rtol: float = 1e-6,
    atol: float = 1e-8,
) -> Snapshots:
    """Simulate a reduced model from the projected initial state; return lifted heads.

    ``reduced`` is any model with ``project``, ``lift``, ``rhs`` and ``jacobian`` in the
    reduced coordinates (:class:`ReducedModel`, :class:`pyomo_irr.pod.PODModel`):
    ``ξ(0) = project(h0)``, heads ``h̃(t) = lift(ξ(t))``.
    """
    times = np.asarray(times_s, dtype=float)
    h0 = np.broadcast_to(np.asarray(h0_m, dtype=float), (reduced.full_model.n,))
    args = (u_surface_m_per_s, tp_m_per_s, ev_m_per_s)
    xi = _integrate(lambda t, x: reduced.rhs(x, *args), lambda t, x: reduced.jacobian(x, *args),
                    reduced.project(h0), times, rtol, atol)
    return snapshots_from_trajectory(times, reduced.lift(xi))


def mean_squared_error_m2(reference: Snapshots, approximation: Snapshots) -> float:
    """MSE of heads over all nodes and snapshots, ``mean((h − h̃)²)`` (m²)."""
    return float(np.mean((reference.heads_m - approximation.heads_m) ** 2))


# -- clustering --------------------------------------------------------------------------------
def grid_connectivity(grid: CylindricalGrid) -> sp.csr_matrix:
    """Symmetric node adjacency (n × n, sparse) of the grid's faces, for connected clusters."""
    n = grid.n
    ones = np.ones(grid.face_a.size)
    adjacency = sp.coo_matrix((ones, (grid.face_a, grid.face_b)), shape=(n, n))
    return sp.csr_matrix(((adjacency + adjacency.T) > 0).astype(float))


def renumber_labels(labels: ArrayLike) -> IntArray:
    """Renumber cluster labels 0…r−1 in the order of each cluster's first (lowest) node."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(first.size, dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.size)
    return rank[inverse.ravel()]


def split_by_layer(labels: ArrayLike, grid: CylindricalGrid) -> IntArray:
    """Split every cluster into its per-layer parts, so each reduced state lies in one layer."""
    labels = np.asarray(labels, dtype=np.int64)
    return renumber_labels(labels * grid.nz + grid.layer)


def split_by_ring(labels: ArrayLike, grid: CylindricalGrid, layers: Sequence[int]) -> IntArray:
    """Split the clusters' parts in ``layers`` by ring, so that in those layers every reduced
    state lies in one ring (the other layers keep their clusters)."""
    labels = np.asarray(labels, dtype=np.int64)
    in_layers = np.isin(grid.layer, np.asarray(layers, dtype=np.int64))
    return renumber_labels(labels * (grid.nr + 1) + np.where(in_layers, grid.ring + 1, 0))


def cluster_nodes(
    snapshots: ArrayLike,
    distance_threshold: float,
    connectivity: sp.spmatrix | None = None,
) -> IntArray:
    """Cluster the node trajectories (rows of ``X``) by average-linkage agglomeration.

    Two clusters merge while the average Euclidean distance between their trajectories,

    .. math:: d(A, B) = \\frac{1}{|A||B|}\\sum_{i\\in A}\\sum_{k\\in B}
              \\lVert X_{i,:} - X_{k,:}\\rVert_2 ,

    is below ``distance_threshold`` — scikit-learn ``AgglomerativeClustering(n_clusters=None,
    distance_threshold=…, linkage="average", metric="euclidean")``, which keeps
    ``1 + #{merges with d ≥ threshold}`` clusters. The distance grows with the number of
    snapshots ``N`` (as ``√N`` for a fixed per-snapshot difference), so a threshold is
    meaningful for a given snapshot set.

    Parameters
    ----------
    snapshots : array_like, shape (n, N)
        Snapshot matrix (see :meth:`Snapshots.matrix`).
    distance_threshold : float
        Linkage distance at and above which clusters are not merged (units of ``X`` × √N).
    connectivity : sparse matrix, shape (n, n), optional
        Only neighbours may merge (e.g. :func:`grid_connectivity`), so clusters are
        spatially connected. scikit-learn then knows distances only along the graph's edges
        and updates them by the size-weighted average where both merged clusters neighbour a
        third (the other's value is kept otherwise), so the linkage distance is an average
        over neighbouring node pairs, not all pairs, and thresholds are not comparable with
        the unconstrained clustering.

    Returns
    -------
    ndarray of int, shape (n,)
        Cluster index of every node, 0…r−1 numbered by first node.
    """
    return cluster_nodes_sweep(snapshots, [distance_threshold], connectivity)[0]


def cluster_nodes_sweep(
    snapshots: ArrayLike,
    thresholds: Sequence[float],
    connectivity: sp.spmatrix | None = None,
) -> list[IntArray]:
    """:func:`cluster_nodes` at several thresholds from one fit of the full merge tree.

    The tree is built once (``n_clusters=1, compute_distances=True``) and cut at each
    threshold by applying its first ``n − r`` merges, ``r = 1 + #{d ≥ threshold}``: the same
    partition scikit-learn returns for ``distance_threshold=threshold`` (tested), at the cost
    of one fit.
    """
    from sklearn.cluster import AgglomerativeClustering

    x = np.asarray(snapshots, dtype=float)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise InputError(f"snapshots must be a finite (n, N) array, got shape {x.shape}",
                         column="snapshots")
    thresholds = [float(t) for t in thresholds]
    if not thresholds or min(thresholds) <= 0:
        raise InputError(f"must be > 0, got {thresholds}", column="distance_threshold")
    tree = AgglomerativeClustering(n_clusters=1, linkage="average", metric="euclidean",
                                   connectivity=connectivity, compute_full_tree=True,
                                   compute_distances=True)
    with warnings.catch_warnings():
        # The grid adjacency is connected; sklearn warns only when it is not.
        warnings.simplefilter("ignore", UserWarning)
        tree.fit(x)
    return [_cut_tree(tree.children_, tree.distances_, x.shape[0], t) for t in thresholds]


def _cut_tree(children: IntArray, distances: FloatArray, n: int, threshold: float) -> IntArray:
    """Leaf labels after the first ``n − r`` merges of a scikit-learn merge tree."""
    n_merges = n - (1 + int(np.count_nonzero(distances >= threshold)))
    parent = np.full(2 * n - 1, -1, dtype=np.int64)
    for step in range(n_merges):
        parent[children[step]] = n + step
    root = np.arange(2 * n - 1)
    for node in range(2 * n - 2, -1, -1):  # parents have larger ids than their children
        if parent[node] >= 0:
            root[node] = root[parent[node]]
    return renumber_labels(root[:n])


# -- reduced model -----------------------------------------------------------------------------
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


# -- study: sweep, choice, robustness ----------------------------------------------------------
DEFAULT_THRESHOLDS = tuple(np.round(np.arange(0.3, 3.5 + 1e-9, 0.2), 10).tolist())
"""The paper's threshold sweep 0.3, 0.5, …, 3.5 (DESIGN §4)."""


@dataclass(frozen=True)
class ReductionCase:
    """One simulation of the study: initial head, constant surface flux, horizon.

    Attributes
    ----------
    h0_m : float
        Uniform initial head (m).
    u_m_per_s : float or tuple of float
        Constant flux into the soil (m/s): one value for every surface node, or one per ring.
    days : float
        Horizon (days).
    tp_m_per_s, ev_m_per_s : float
        Constant potential transpiration and soil evaporation (m/s).
    """

    h0_m: float = -4.0
    u_m_per_s: float | tuple[float, ...] = 2e-6
    days: float = 5.0
    tp_m_per_s: float = 0.0
    ev_m_per_s: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.h0_m) and self.days > 0):
            raise InputError(f"need a finite h0_m and days > 0, got {self.h0_m}, {self.days}",
                             column="ReductionCase")

    def u_surface(self, grid: CylindricalGrid) -> FloatArray:
        """Flux of every surface node (m/s)."""
        u = np.asarray(self.u_m_per_s, dtype=float)
        if u.ndim == 0:
            return np.full(grid.n_surface, float(u))
        if u.shape != (grid.nr,):
            raise InputError(f"need one flux or {grid.nr} per-ring fluxes, got {u.shape}",
                             column="u_m_per_s")
        return ring_to_surface(grid, u)

    def simulate(self, model: RichardsModel, n_snapshots: int) -> Snapshots:
        """Full-model snapshots of this case (:func:`simulate_snapshots`)."""
        return simulate_snapshots(model, self.h0_m, self.u_surface(model.grid), self.days,
                                  n_snapshots, self.tp_m_per_s, self.ev_m_per_s)

    def simulate_reduced(self, reduced: Any, times_s: FloatArray) -> Snapshots:
        """Lifted heads of a reduced model in this case (:func:`simulate_reduced`)."""
        return simulate_reduced(reduced, self.h0_m, self.u_surface(reduced.full_model.grid),
                                times_s, self.tp_m_per_s, self.ev_m_per_s)


def _reduced_mse(reduced: Any, case: ReductionCase, reference: Snapshots) -> float:
    """MSE (m²) of a reduced model against the full one in ``case``; NaN if it fails."""
    try:
        return mean_squared_error_m2(reference, case.simulate_reduced(reduced, reference.times_s))
    except RuntimeError as error:
        warnings.warn(f"reduced model of order {reduced.r} failed: {error}", stacklevel=3)
        return float("nan")


def _labels(model: RichardsModel, x: FloatArray, thresholds: Sequence[float], connectivity: bool,
            split_layers: bool) -> list[IntArray]:
    """Clusterings of the snapshot matrix ``x`` at every threshold, as the settings ask."""
    adjacency = grid_connectivity(model.grid) if connectivity else None
    labels = cluster_nodes_sweep(x, thresholds, adjacency)
    return [split_by_layer(lab, model.grid) for lab in labels] if split_layers else labels


def reduction_sweep(
    model: RichardsModel,
    train: Snapshots,
    test: ReductionCase,
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    *,
    n_snapshots: int = 61,
    connectivity: bool = False,
    split_layers: bool = False,
    quantity: str = "head",
    pod: bool = False,
    reference: Snapshots | None = None,
) -> pd.DataFrame:
    """Order and accuracy of the clustering reduced model over a threshold sweep.

    For each threshold: cluster the training snapshots (:func:`cluster_nodes`), build
    :class:`ReducedModel`, simulate it in ``test`` and compare with the full model,

    .. math:: \\mathrm{MSE} = \\frac{1}{nN}\\sum_{t}\\sum_{i}(h_i(t) - \\tilde h_i(t))^2 .

    Parameters
    ----------
    model : RichardsModel
    train : Snapshots
        Snapshots to cluster (one or several stacked cases).
    test : ReductionCase
        The test simulation.
    thresholds : sequence of float, default 0.3, 0.5, …, 3.5
    n_snapshots : int, default=61
        Output times of the test simulation.
    connectivity : bool, default=False
        Restrict merges to grid neighbours (:func:`grid_connectivity`).
    split_layers : bool, default=False
        Split clusters by layer (:func:`split_by_layer`).
    quantity : {"head", "theta"}, default="head"
        Clustered quantity (:data:`SNAPSHOT_QUANTITIES`).
    pod : bool, default=False
        Add the MSE of a POD–Galerkin model of the same order built from ``train``.
    reference : Snapshots, optional
        Full-model run of ``test`` if already computed.

    Returns
    -------
    pandas.DataFrame
        One row per threshold: ``threshold``, ``order``, ``n_node_groups``, ``n_face_groups``,
        ``mse_m2``, ``max_abs_error_m`` and, with ``pod``, ``pod_mse_m2``.
    """
    from pyomo_irr.pod import PODModel

    reference = test.simulate(model, n_snapshots) if reference is None else reference
    clusterings = _labels(model, train.matrix(model, quantity), thresholds, connectivity,
                          split_layers)
    rows = []
    for threshold, labels in zip(thresholds, clusterings, strict=True):
        reduced = ReducedModel(model, labels)
        try:
            lifted = test.simulate_reduced(reduced, reference.times_s)
            mse = mean_squared_error_m2(reference, lifted)
            max_error = float(np.max(np.abs(reference.heads_m - lifted.heads_m)))
        except RuntimeError as error:
            warnings.warn(f"threshold {threshold}: reduced model failed: {error}", stacklevel=2)
            mse = max_error = float("nan")
        row = {"threshold": float(threshold), "order": reduced.r,
               "n_node_groups": reduced.n_node_groups, "n_face_groups": reduced.n_face_groups,
               "mse_m2": mse, "max_abs_error_m": max_error}
        if pod:
            r = min(reduced.r, train.n_snapshots)
            row["pod_mse_m2"] = _reduced_mse(PODModel(model, train.heads_m, r), test, reference)
        logger.info("threshold %.2f: order %d, MSE %.3g m²", threshold, reduced.r, mse)
        rows.append(row)
    return pd.DataFrame(rows)


def robustness_table(
    model: RichardsModel,
    labels: ArrayLike,
    cases: Sequence[ReductionCase],
    *,
    n_snapshots: int = 61,
    pod_snapshots: Snapshots | None = None,
) -> pd.DataFrame:
    """MSE of one fixed clustering (and optionally a POD of its order) in other cases.

    Returns one row per case: ``h0_m``, ``u_m_per_s``, ``days``, ``order``, ``mse_m2`` and,
    when ``pod_snapshots`` is given, ``pod_mse_m2`` of the POD–Galerkin model built from them.
    """
    from pyomo_irr.pod import PODModel

    reduced = ReducedModel(model, labels)
    pod = None
    if pod_snapshots is not None:
        pod = PODModel(model, pod_snapshots.heads_m, min(reduced.r, pod_snapshots.n_snapshots))
    rows = []
    for case in cases:
        reference = case.simulate(model, n_snapshots)
        row = {"h0_m": case.h0_m, "u_m_per_s": case.u_m_per_s, "days": case.days,
               "order": reduced.r, "mse_m2": _reduced_mse(reduced, case, reference)}
        if pod is not None:
            row["pod_mse_m2"] = _reduced_mse(pod, case, reference)
        rows.append(row)
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class ReductionSettings:
    """Settings of a reduction study (:func:`run_reduction_study`).

    Attributes
    ----------
    train_cases : tuple of ReductionCase
        Cases whose snapshots are stacked and clustered; default the paper's IC −4.0 m under
        a constant 2e-6 m/s surface flux for 5 days.
    test_case : ReductionCase
        Case of the MSE sweep; default IC −3.0 m, same input.
    thresholds : tuple of float
        Distance thresholds (default 0.3 … 3.5 step 0.2).
    n_snapshots : int, default=61
        Snapshots per case.
    connectivity, split_layers : bool, default=False
        See :func:`reduction_sweep`.
    quantity : {"head", "theta"}, default="head"
    target_order : int or None, default=30
        Choose the threshold whose order is nearest this (the paper's choice); ``None`` picks
        the smallest order whose MSE is at most ``mse_factor`` × the sweep's minimum.
    mse_factor : float, default=2.0
    pod : bool, default=True
        Add the POD baseline to the sweep.
    """

    train_cases: tuple[ReductionCase, ...] = (ReductionCase(),)
    test_case: ReductionCase = ReductionCase(h0_m=-3.0)
    thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS
    n_snapshots: int = 61
    connectivity: bool = False
    split_layers: bool = False
    quantity: str = "head"
    target_order: int | None = 30
    mse_factor: float = 2.0
    pod: bool = True

    def __post_init__(self) -> None:
        if not self.train_cases:
            raise InputError("need at least one training case", column="train_cases")
        if not self.thresholds or min(self.thresholds) <= 0:
            raise InputError(f"thresholds must be positive, got {self.thresholds}",
                             column="thresholds")
        if self.quantity not in SNAPSHOT_QUANTITIES:
            raise InputError(f"unknown quantity {self.quantity!r}", column="quantity")
        if self.target_order is not None and self.target_order < 1:
            raise InputError(f"must be >= 1, got {self.target_order}", column="target_order")
        if not self.mse_factor >= 1:
            raise InputError(f"must be >= 1, got {self.mse_factor}", column="mse_factor")


@dataclass(frozen=True)
class ReductionStudy:
    """Result of :func:`run_reduction_study`.

    Attributes
    ----------
    settings : ReductionSettings
    sweep : pandas.DataFrame
        :func:`reduction_sweep` table.
    threshold : float
        Chosen threshold.
    labels : ndarray of int, shape (n,)
        Clustering at the chosen threshold.
    order : int
        Its reduced order.
    train : Snapshots
        Stacked training snapshots.
    wall_s : float
        Wall time of the study (s).
    """

    settings: ReductionSettings
    sweep: pd.DataFrame
    threshold: float
    labels: IntArray = field(repr=False)
    order: int
    train: Snapshots = field(repr=False)
    wall_s: float


def _choose_row(sweep: pd.DataFrame, settings: ReductionSettings) -> int:
    valid = sweep[np.isfinite(sweep["mse_m2"])]
    if valid.empty:
        raise SolverError("every reduced model of the sweep failed")
    if settings.target_order is not None:
        return int((valid["order"] - settings.target_order).abs().idxmin())
    good = valid[valid["mse_m2"] <= settings.mse_factor * valid["mse_m2"].min()]
    return int(good["order"].idxmin())


def run_reduction_study(model: RichardsModel,
                        settings: ReductionSettings | None = None) -> ReductionStudy:
    """Snapshots, threshold sweep and choice of the clustering (DESIGN §4).

    Parameters
    ----------
    model : RichardsModel
    settings : ReductionSettings, optional
        Defaults as documented there.
    """
    import time

    settings = ReductionSettings() if settings is None else settings
    start = time.perf_counter()
    train = stack_snapshots([case.simulate(model, settings.n_snapshots)
                             for case in settings.train_cases])
    sweep = reduction_sweep(model, train, settings.test_case, settings.thresholds,
                            n_snapshots=settings.n_snapshots, connectivity=settings.connectivity,
                            split_layers=settings.split_layers, quantity=settings.quantity,
                            pod=settings.pod)
    row = _choose_row(sweep, settings)
    threshold = float(sweep.loc[row, "threshold"])
    labels = _labels(model, train.matrix(model, settings.quantity), [threshold],
                     settings.connectivity, settings.split_layers)[0]
    return ReductionStudy(settings, sweep, threshold, labels, int(labels.max()) + 1, train,
                          time.perf_counter() - start)


# -- plots -------------------------------------------------------------------------------------
def plot_sweep(sweep: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Plot MSE (log scale) against order of a :func:`reduction_sweep` table to ``path``."""
    import matplotlib.pyplot as plt

    from pyomo_irr.plots import save_figure

    table = sweep.sort_values("order")
    figure, axes = plt.subplots(figsize=(6, 4))
    axes.semilogy(table["order"], table["mse_m2"], "o-", label="clustering")
    if "pod_mse_m2" in table:
        axes.semilogy(table["order"], table["pod_mse_m2"], "s--", label="POD (same order)")
    axes.set_xlabel("reduced order r")
    axes.set_ylabel("MSE of heads (m²)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    return save_figure(figure, path)


def plot_clusters(grid: CylindricalGrid, labels: ArrayLike, path: str | os.PathLike[str]) -> Path:
    """Cluster map of every layer on polar axes (one panel per layer), saved to ``path``."""
    import matplotlib.pyplot as plt

    from pyomo_irr.plots import save_figure

    labels = np.asarray(labels).reshape(grid.nz, grid.nr, grid.ntheta)
    theta_edges = np.linspace(0.0, 2.0 * np.pi, grid.ntheta + 1)
    r_edges = np.linspace(0.0, grid.radius_m, grid.nr + 1)
    columns = min(grid.nz, 3)
    rows = -(-grid.nz // columns)
    figure, axes = plt.subplots(rows, columns, subplot_kw={"projection": "polar"},
                                figsize=(3.2 * columns, 3.2 * rows), squeeze=False)
    r_max = int(labels.max()) + 1
    for k, ax in enumerate(axes.ravel()):
        if k >= grid.nz:
            ax.set_visible(False)
            continue
        ax.pcolormesh(theta_edges, r_edges, labels[k] % 20, cmap="tab20", vmin=0, vmax=19)
        ax.set_title(f"layer {k} (z = {grid.z[grid.layer_nodes(k)[0]]:.3f} m)", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    figure.suptitle(f"{r_max} clusters")
    return save_figure(figure, path)


def build_reduced_model(scenario: Any) -> ReducedModel:
    """The scenario's reduced model, from a snapshot run of its full model (DESIGN §4).

    Snapshots: the config's ``[reduction]`` initial head under a constant surface flux of
    ``snapshot_u_m_per_s`` scaled per ring by ``snapshot_ring_profile`` (unequal rates, so that
    the rings, which the pivot waters separately, separate into clusters) with the season's
    mean transpiration and evaporation. The flux is capped at half the field's smallest surface Ks:
    the snapshot run has no ponding (revolution-averaged inputs stay below Ks, DESIGN §3).
    Clusters by :func:`cluster_nodes` at the config's distance threshold, split by layer when
    ``split_layers`` is set, and split by ring in the surface and root-zone layers when
    ``split_rings`` is set: every sprinkler's input then enters a state of its own and every
    ring's root zone is constrained on its own. Without it a surface cluster spanning rings
    sees only the area-weighted sum of their inputs, and the optimiser can move water between
    those rings for free (it starved the outer rings of scenario 1 in one horizon).
    """
    config = scenario.config.reduction
    grid = scenario.grid
    profile = np.interp(np.linspace(0.0, 1.0, grid.nr),
                        np.linspace(0.0, 1.0, len(config.snapshot_ring_profile)),
                        config.snapshot_ring_profile)
    ks_min = float(scenario.model.saturated_conductivity()[grid.surface_nodes].min())
    u_base = min(config.snapshot_u_m_per_s, SNAPSHOT_KS_FRACTION * ks_min)
    if u_base < config.snapshot_u_m_per_s:
        logger.warning("snapshot flux capped at %.1f x the smallest surface Ks (no ponding in "
                       "the snapshot run): %.3g m/s", SNAPSHOT_KS_FRACTION, u_base)
    u_surface = ring_to_surface(grid, u_base * profile)
    forcing = scenario.forcing
    snapshots = simulate_snapshots(
        scenario.model, config.snapshot_head_m, u_surface, config.snapshot_days,
        tp_m_per_s=float(np.mean(forcing.tp_m_per_s)),
        ev_m_per_s=float(np.mean(forcing.ev_m_per_s)))
    labels = cluster_nodes(snapshots.matrix(scenario.model, config.cluster_quantity),
                           config.distance_threshold)
    if config.split_layers:
        labels = split_by_layer(labels, grid)
    if config.split_rings:
        labels = split_by_ring(labels, grid, (0, *scenario.root_layers))
    return ReducedModel(scenario.model, labels)
