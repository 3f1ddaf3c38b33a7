"""Clustering of node trajectories (DESIGN §4, step 2) and the fit-style reducer.

:class:`ClusteringReducer` is the one entry point every caller uses — the scenario glue
(:func:`~pyomo_irr.reduction.build.build_reduced_model`), the study and the scripts:
``ClusteringReducer(threshold, ...).fit(model, snapshots).labels_``. Underneath,
:func:`cluster_nodes` / :func:`cluster_nodes_sweep` are scikit-learn's average-linkage
agglomeration (one merge tree cut at one or several thresholds), :func:`clustering_keys` and
:func:`cluster_within_keys` keep clusters inside one layer and/or ring (nodes of different
keys are clustered apart), :func:`thresholds_for_orders` finds the thresholds at which the
keyed clustering has given orders, :func:`split_by_layer` and :func:`split_by_ring` split a
given partition the same way, and :func:`grid_connectivity` restricts merges to grid
neighbours.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction._types import FloatArray, IntArray
from pyomo_irr.reduction.snapshots import SNAPSHOT_QUANTITIES, Snapshots
from pyomo_irr.richards import RichardsModel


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
    thresholds = _positive(thresholds)
    children, distances = _merge_tree(_snapshot_matrix(snapshots), connectivity)
    return [_cut_tree(children, distances, children.shape[0] + 1, t) for t in thresholds]


def _snapshot_matrix(snapshots: ArrayLike) -> FloatArray:
    x = np.asarray(snapshots, dtype=float)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise InputError(f"snapshots must be a finite (n, N) array, got shape {x.shape}",
                         column="snapshots")
    return x


def _positive(thresholds: Sequence[float]) -> list[float]:
    values = [float(t) for t in thresholds]
    if not values or min(values) <= 0:
        raise InputError(f"must be > 0, got {values}", column="distance_threshold")
    return values


def _merge_tree(x: FloatArray, connectivity: sp.spmatrix | None) -> tuple[IntArray, FloatArray]:
    """scikit-learn's full average-linkage merge tree of the rows of ``x``: ``children_``
    (n − 1 merges, in order) and their linkage ``distances_`` (non-decreasing)."""
    from sklearn.cluster import AgglomerativeClustering

    tree = AgglomerativeClustering(n_clusters=1, linkage="average", metric="euclidean",
                                   connectivity=connectivity, compute_full_tree=True,
                                   compute_distances=True)
    with warnings.catch_warnings():
        # The grid adjacency is connected; sklearn warns only when it is not.
        warnings.simplefilter("ignore", UserWarning)
        tree.fit(x)
    return tree.children_, tree.distances_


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


ROUND_OFF_DISTANCE = 1e-9
"""Merge distances below this × the largest feature value × √N join trajectories equal to
round-off (:func:`thresholds_for_orders` does not count them as orders)."""

DEEP_KEYS = ("layer", "ring_layer", "ring")
"""What the key holds below the deepest ring-keyed layer (:func:`clustering_keys`)."""


def clustering_keys(grid: CylindricalGrid, split_layers: bool, ring_layers: Sequence[int],
                    deep_key: str = "ring_layer") -> IntArray:
    """Key of every node: nodes of different keys never share a cluster.

    The key holds the layer when ``split_layers`` and the ring in the 0-based ``ring_layers``.
    Below the deepest of ``ring_layers`` (none when it is empty) ``deep_key`` says what it
    holds: ``"ring_layer"`` the ring, and the layer when ``split_layers``; ``"layer"`` the
    layer when ``split_layers`` (clusters may span rings there); or ``"ring"`` the ring
    only (each ring's deep soil is one key, a column whose layers may merge). Keys are
    numbered 0…K−1 by first node.
    """
    if deep_key not in DEEP_KEYS:
        raise InputError(f"unknown deep key {deep_key!r}; use one of {', '.join(DEEP_KEYS)}",
                         column="deep_key")
    rings = np.asarray(ring_layers, dtype=np.int64)
    deep = grid.layer > rings.max() if rings.size else np.zeros(grid.n, dtype=bool)
    layer = grid.layer if split_layers else np.zeros(grid.n, dtype=np.int64)
    if deep_key == "ring":
        layer = np.where(deep, -1, layer)
    ringed = np.isin(grid.layer, rings) | (deep & (deep_key != "layer"))
    return renumber_labels((layer + 1) * (grid.nr + 1) + np.where(ringed, grid.ring + 1, 0))


def _key_trees(x: FloatArray, keys: IntArray, connectivity: sp.spmatrix | None
               ) -> list[tuple[IntArray, IntArray, FloatArray]]:
    """Rows, merge children and merge distances of every key's own tree (a one-row key has
    no merges)."""
    adjacency = None if connectivity is None else sp.csr_matrix(connectivity)
    trees = []
    for key in np.unique(keys):
        rows = np.flatnonzero(keys == key)
        if rows.size == 1:
            trees.append((rows, np.zeros((0, 2), dtype=np.int64), np.zeros(0)))
            continue
        sub = None if adjacency is None else adjacency[rows][:, rows]
        trees.append((rows, *_merge_tree(x[rows], sub)))
    return trees


def cluster_within_keys(
    snapshots: ArrayLike,
    keys: ArrayLike,
    thresholds: Sequence[float],
    connectivity: sp.spmatrix | None = None,
) -> list[IntArray]:
    """:func:`cluster_nodes_sweep` of each key's rows on their own, labels joined (0…r−1).

    Every cluster lies inside one key, and the partition inside a key is the one its rows
    alone give (with ``connectivity`` restricted to them).
    """
    x = _snapshot_matrix(snapshots)
    thresholds = _positive(thresholds)
    trees = _key_trees(x, np.asarray(keys), connectivity)
    joined = [np.empty(x.shape[0], dtype=np.int64) for _ in thresholds]
    for k, threshold in enumerate(thresholds):
        offset = 0
        for rows, children, distances in trees:
            part = _cut_tree(children, distances, rows.size, threshold)
            joined[k][rows] = offset + part
            offset += int(part.max()) + 1
    return [renumber_labels(labels) for labels in joined]


def thresholds_for_orders(
    snapshots: ArrayLike,
    keys: ArrayLike,
    orders: Sequence[int],
    connectivity: sp.spmatrix | None = None,
) -> list[float]:
    """Thresholds at which :func:`cluster_within_keys` has (about) each of ``orders``.

    With ``K`` keys and every key's merge distances pooled in descending order
    :math:`d_1 \\ge d_2 \\ge \\dots`, the threshold :math:`d_m` leaves the ``m`` largest merges
    undone (average linkage has no inversions, so they are each tree's last merges) and gives
    order ``K + m``; ties give a larger order. Orders are clamped to ``K`` … ``K`` + the number
    of merges of distinct trajectories (distances above :data:`ROUND_OFF_DISTANCE` × the
    largest feature value × √N; trajectories equal to round-off, such as the sectors of a
    uniform field, always merge): an order below ``K`` gives a threshold above every merge,
    one above the range the smallest distinct distance. The sweep of the scenarios compares
    features and POD at equal orders this way.
    """
    x = _snapshot_matrix(snapshots)
    trees = _key_trees(x, np.asarray(keys), connectivity)
    merges = np.concatenate([distances for _, _, distances in trees])
    scale = float(np.abs(x).max()) * np.sqrt(x.shape[1])
    round_off = ROUND_OFF_DISTANCE * scale if scale > 0 else np.finfo(float).tiny
    merges = np.sort(merges[merges > round_off])[::-1]
    n_keys = len(trees)
    thresholds = []
    for order in orders:
        extra = int(order) - n_keys
        if extra <= 0 or merges.size == 0:
            top = float(merges[0]) if merges.size else 2.0 * round_off
            thresholds.append(float(np.nextafter(top, np.inf)))
        else:
            thresholds.append(float(merges[min(extra, merges.size) - 1]))
    return thresholds


class ClusteringReducer:
    """Clustering of a model's node trajectories into reduced states, in scikit-learn's manner.

    ``ClusteringReducer(threshold, ...).fit(model, snapshots)`` clusters the rows of the
    snapshot matrix of ``quantity`` (:func:`cluster_nodes`) within each key of
    :func:`clustering_keys`: the layer when ``split_layers``, the ring in the layers
    ``ring_layers`` and, with ``deep_key="ring_layer"`` (the default), in every layer below
    them. Nodes of different keys never share a cluster, so in ``ring_layers`` every reduced
    state lies in one ring — every sprinkler's input and every ring's root zone has states of
    its own — and below them no cluster carries water from one ring's column to another's.
    The learned partition is ``labels_``; build the reduced model with
    ``ReducedModel(model, reducer.labels_)``.

    Parameters
    ----------
    threshold : float, default=1.5
        Average-linkage distance threshold (units of the clustered quantity × √N).
    split_layers : bool, default=False
        Layer is a key: each reduced state lies in one layer.
    ring_layers : sequence of int, default=()
        0-based layers in which ring is a key (none by default; a scenario uses every layer
        from the surface down to its deepest root layer).
    deep_key : {"ring_layer", "layer", "ring"}, default="ring_layer"
        What the key holds below the deepest of ``ring_layers`` (:func:`clustering_keys`):
        ring and layer (layer only when ``split_layers``), the layer only (clusters may span
        rings there) or the ring only (ring columns: the smallest orders, at least ``nr``
        states below the ring layers). Below the root zone, a
        cluster spanning rings joins a watered ring's deep soil to a dry one's and carries
        water between them (docs/reduction.md).
    quantity : str, default="head"
        Clustered quantity, a key of
        :data:`~pyomo_irr.reduction.snapshots.SNAPSHOT_QUANTITIES`.
    connectivity : bool, default=False
        Merge only grid neighbours (:func:`grid_connectivity`).
    soil_layers : sequence of int, default=()
        0-based layers in which the soil class is a key too: each of their reduced states
        lies in one soil, so a zone constraint on its head holds for every node of it (a
        cluster of several soils has one head where the plant's soils have several).

    Attributes
    ----------
    labels_ : ndarray of int, shape (n,)
        Cluster index 0…r−1 of every node, numbered by first node (after :meth:`fit`).
    n_clusters_ : int
        Reduced order ``r``.
    """

    labels_: IntArray
    n_clusters_: int

    def __init__(self, threshold: float = 1.5, *, split_layers: bool = False,
                 ring_layers: Sequence[int] = (), deep_key: str = "ring_layer",
                 quantity: str = "head", connectivity: bool = False,
                 soil_layers: Sequence[int] = ()) -> None:
        if not threshold > 0:
            raise InputError(f"must be > 0, got {threshold}", column="threshold")
        if deep_key not in DEEP_KEYS:
            raise InputError(f"unknown deep key {deep_key!r}; use one of "
                             f"{', '.join(DEEP_KEYS)}", column="deep_key")
        if quantity not in SNAPSHOT_QUANTITIES:
            raise InputError(f"unknown quantity {quantity!r}; use one of "
                             f"{', '.join(SNAPSHOT_QUANTITIES)}", column="quantity")
        self.threshold = threshold
        self.split_layers = split_layers
        self.ring_layers = tuple(ring_layers)
        self.deep_key = deep_key
        self.quantity = quantity
        self.connectivity = connectivity
        self.soil_layers = tuple(soil_layers)

    def __repr__(self) -> str:
        return (f"ClusteringReducer(threshold={self.threshold!r}, split_layers="
                f"{self.split_layers!r}, ring_layers={self.ring_layers!r}, deep_key="
                f"{self.deep_key!r}, quantity={self.quantity!r}, connectivity="
                f"{self.connectivity!r}, soil_layers={self.soil_layers!r})")

    def with_threshold(self, threshold: float) -> ClusteringReducer:
        """An unfitted reducer with the same settings at another threshold."""
        return ClusteringReducer(threshold, split_layers=self.split_layers,
                                 ring_layers=self.ring_layers, deep_key=self.deep_key,
                                 quantity=self.quantity, connectivity=self.connectivity,
                                 soil_layers=self.soil_layers)

    def fit(self, model: RichardsModel, snapshots: Snapshots) -> ClusteringReducer:
        """Cluster ``snapshots`` of ``model``'s nodes; sets ``labels_`` and returns ``self``."""
        return self._learn(self._labels(model, snapshots, [self.threshold])[0])

    def fit_thresholds(self, model: RichardsModel, snapshots: Snapshots,
                       thresholds: Sequence[float]) -> list[ClusteringReducer]:
        """Fitted reducers at each of ``thresholds`` (same settings), from one merge tree.

        Each equals ``self.with_threshold(t).fit(model, snapshots)`` (each key's tree is cut at
        every threshold, :func:`cluster_nodes_sweep`) at the cost of one fit.
        """
        labels = self._labels(model, snapshots, thresholds)
        return [self.with_threshold(t)._learn(lab)
                for t, lab in zip(thresholds, labels, strict=True)]

    def thresholds_for_orders(self, model: RichardsModel, snapshots: Snapshots,
                              orders: Sequence[int]) -> list[float]:
        """Thresholds at which these settings give (about) each of ``orders``
        (:func:`thresholds_for_orders`, clamped to the orders the keys allow)."""
        adjacency, keys, x = self._inputs(model, snapshots)
        return thresholds_for_orders(x, keys, orders, adjacency)

    def _learn(self, labels: IntArray) -> ClusteringReducer:
        self.labels_ = labels
        self.n_clusters_ = int(labels.max()) + 1
        return self

    def _labels(self, model: RichardsModel, snapshots: Snapshots,
                thresholds: Sequence[float]) -> list[IntArray]:
        """Clusterings of the snapshot matrix within the keys, at every threshold."""
        adjacency, keys, x = self._inputs(model, snapshots)
        return cluster_within_keys(x, keys, thresholds, adjacency)

    def _inputs(self, model: RichardsModel, snapshots: Snapshots
                ) -> tuple[sp.csr_matrix | None, IntArray, FloatArray]:
        """Grid adjacency (or None), keys and feature matrix of the clustering."""
        grid = model.grid
        adjacency = grid_connectivity(grid) if self.connectivity else None
        keys = clustering_keys(grid, self.split_layers, self.ring_layers, self.deep_key)
        if self.soil_layers:
            soil = np.where(np.isin(grid.layer, self.soil_layers), model.soil.soil_index, 0)
            keys = renumber_labels(keys * (int(soil.max()) + 1) + soil)
        return adjacency, keys, snapshots.matrix(model, self.quantity)
