"""The MSE-vs-order study of the clustering reduction (DESIGN §4, "Reported").

A :class:`ReductionCase` is one simulation (initial head, constant input, horizon);
:func:`reduction_sweep` clusters training snapshots at every threshold of a sweep (given, the
feature's default, or those of target orders) with one
:class:`~pyomo_irr.reduction.clustering.ClusteringReducer`, simulates each reduced model in a
test case and tabulates order and MSE against the full model (with the POD baseline of the
same order beside it, :func:`pod_sweep`); :func:`robustness_table` tests one clustering in
other cases;
:func:`run_reduction_study` runs snapshots, sweep and the choice of a clustering from
:class:`ReductionSettings`.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from pyomo_irr.errors import InputError, SolverError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction._types import FloatArray, IntArray
from pyomo_irr.reduction.clustering import DEEP_KEYS, ClusteringReducer
from pyomo_irr.reduction.model import ReducedModel
from pyomo_irr.reduction.pod import PODModel
from pyomo_irr.reduction.protocols import ReducedDynamics
from pyomo_irr.reduction.snapshots import (
    SNAPSHOT_QUANTITIES,
    Snapshots,
    mean_squared_error_m2,
    mean_squared_theta_error,
    ring_to_surface,
    simulate_reduced,
    simulate_snapshots,
    stack_snapshots,
)
from pyomo_irr.richards import RichardsModel

logger = logging.getLogger(__name__)

DEFAULT_THRESHOLDS = tuple(np.round(np.arange(0.3, 3.5 + 1e-9, 0.2), 10).tolist())
"""The paper's threshold sweep 0.3, 0.5, …, 3.5 (DESIGN §4): Euclidean distances of head
trajectories (m × √N), the default sweep of the ``"head"`` feature."""

FEATURE_THRESHOLDS: dict[str, tuple[float, ...]] = {
    "head": DEFAULT_THRESHOLDS,
    "log_suction": tuple(np.round(np.geomspace(1.0, 16.0, 9), 3).tolist()),
    "theta": tuple(np.round(np.geomspace(0.01, 0.5, 9), 4).tolist()),
}
"""Default threshold sweep of each clustered quantity (its units × √N): the paper's
0.3 … 3.5 for heads; geometric ranges for ``ln(−h)`` (1 … 16) and θ (0.01 … 0.5), which span
orders from about the number of keys to 150–180 on scenario 2's field (N = 122)."""

SCENARIO_SWEEP_ORDERS = (20, 24, 27, 30, 36, 45, 54, 66, 80, 100, 120)
"""Target orders of a scenario's sweep (:func:`~pyomo_irr.reduction.build.reduction_study`),
clamped to the orders its keys allow: the thresholds follow the feature."""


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
    input_off_days : float or None
        The input stops at this time (days; ``0 < input_off_days < days``) and the soil dries
        down for the rest of the case; None: input throughout.
    """

    h0_m: float = -4.0
    u_m_per_s: float | tuple[float, ...] = 2e-6
    days: float = 5.0
    tp_m_per_s: float = 0.0
    ev_m_per_s: float = 0.0
    input_off_days: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.h0_m) and self.days > 0):
            raise InputError(f"need a finite h0_m and days > 0, got {self.h0_m}, {self.days}",
                             column="ReductionCase")
        if self.input_off_days is not None and not 0 < self.input_off_days < self.days:
            raise InputError(f"must be in (0, {self.days}), got {self.input_off_days}",
                             column="input_off_days")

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
                                  n_snapshots, self.tp_m_per_s, self.ev_m_per_s,
                                  input_off_days=self.input_off_days)

    def simulate_reduced(self, reduced: ReducedDynamics, times_s: FloatArray) -> Snapshots:
        """Lifted heads of a reduced model in this case (:func:`simulate_reduced`)."""
        return simulate_reduced(reduced, self.h0_m, self.u_surface(reduced.full_model.grid),
                                times_s, self.tp_m_per_s, self.ev_m_per_s,
                                input_off_days=self.input_off_days)


def _reduced_mse(reduced: ReducedDynamics, case: ReductionCase,
                 reference: Snapshots) -> tuple[float, float]:
    """MSE of heads (m²) and of θ of a reduced model against the full one in ``case``; NaN if
    it fails."""
    try:
        lifted = case.simulate_reduced(reduced, reference.times_s)
    except SolverError as error:
        warnings.warn(f"reduced model of order {reduced.r} failed: {error}", stacklevel=3)
        return float("nan"), float("nan")
    return (mean_squared_error_m2(reference, lifted),
            mean_squared_theta_error(reduced.full_model, reference, lifted))


def pod_sweep(
    model: RichardsModel,
    train: Snapshots,
    test: ReductionCase,
    orders: Sequence[int],
    *,
    n_snapshots: int = 61,
    reference: Snapshots | None = None,
) -> pd.DataFrame:
    """MSE of the POD–Galerkin model of every order (at most ``N``) built from ``train``.

    Returns one row per distinct order: ``order``, ``pod_mse_m2``, ``pod_theta_mse`` (NaN
    where the POD model failed to integrate, with a warning).
    """
    reference = test.simulate(model, n_snapshots) if reference is None else reference
    rows = []
    for r in sorted({min(int(order), train.n_snapshots) for order in orders}):
        mse, theta_mse = _reduced_mse(PODModel(model, train.heads_m, r), test, reference)
        rows.append({"order": r, "pod_mse_m2": mse, "pod_theta_mse": theta_mse})
    return pd.DataFrame(rows, columns=["order", "pod_mse_m2", "pod_theta_mse"])


def reduction_sweep(
    model: RichardsModel,
    train: Snapshots,
    test: ReductionCase,
    thresholds: Sequence[float] | None = None,
    *,
    orders: Sequence[int] | None = None,
    reducer: ClusteringReducer | None = None,
    n_snapshots: int = 61,
    pod: bool = False,
    reference: Snapshots | None = None,
) -> pd.DataFrame:
    """Order and accuracy of the clustering reduced model over a threshold sweep.

    For each threshold: cluster the training snapshots with ``reducer`` at that threshold
    (:meth:`ClusteringReducer.fit_thresholds`), build :class:`ReducedModel`, simulate it in
    ``test`` and compare with the full model,

    .. math:: \\mathrm{MSE} = \\frac{1}{nN}\\sum_{t}\\sum_{i}(h_i(t) - \\tilde h_i(t))^2 .

    Parameters
    ----------
    model : RichardsModel
    train : Snapshots
        Snapshots to cluster (one or several stacked cases).
    test : ReductionCase
        The test simulation.
    thresholds : sequence of float, optional
        Default :data:`FEATURE_THRESHOLDS` of the reducer's quantity (for heads the paper's
        0.3, 0.5, …, 3.5).
    orders : sequence of int, optional
        Sweep these target orders instead: the thresholds are those at which the reducer
        gives them (:meth:`ClusteringReducer.thresholds_for_orders`, clamped to the orders
        its keys allow), so the sweep follows the feature. Not with ``thresholds``.
        Clustering settings (split by layer or ring, quantity, connectivity); its own
        threshold is replaced by each of ``thresholds``. Default ``ClusteringReducer()``.
    n_snapshots : int, default=61
        Output times of the test simulation.
    pod : bool, default=False
        Add the MSE of a POD–Galerkin model of the same order built from ``train``
        (:func:`pod_sweep`).
    reference : Snapshots, optional
        Full-model run of ``test`` if already computed.

    Returns
    -------
    pandas.DataFrame
        One row per threshold: ``threshold``, ``order``, ``n_node_groups``, ``n_face_groups``,
        ``mse_m2``, ``max_abs_error_m``, ``theta_mse`` (MSE of θ,
        :func:`~pyomo_irr.reduction.snapshots.mean_squared_theta_error`) and, with ``pod``,
        ``pod_mse_m2`` and ``pod_theta_mse``.
    """
    reducer = ClusteringReducer() if reducer is None else reducer
    if orders is not None:
        if thresholds is not None:
            raise InputError("give thresholds or orders, not both", column="orders")
        thresholds = reducer.thresholds_for_orders(model, train, orders)
    elif thresholds is None:
        thresholds = FEATURE_THRESHOLDS[reducer.quantity]
    reference = test.simulate(model, n_snapshots) if reference is None else reference
    # Neighbouring thresholds often give the same clustering (and POD order): evaluate each once.
    by_labels: dict[bytes, dict[str, float]] = {}
    rows = []
    for threshold, fitted in zip(thresholds, reducer.fit_thresholds(model, train, thresholds),
                                 strict=True):
        key = fitted.labels_.tobytes()
        if key not in by_labels:
            by_labels[key] = _sweep_row(model, fitted.labels_, test, reference, threshold)
        row = {"threshold": float(threshold), **by_labels[key]}
        logger.info("threshold %.3g: order %d, MSE %.3g m²", threshold, row["order"],
                    row["mse_m2"])
        rows.append(row)
    table = pd.DataFrame(rows)
    if not pod:
        return table
    baseline = pod_sweep(model, train, test, table["order"], n_snapshots=n_snapshots,
                         reference=reference)
    by_order = baseline.set_index("order")
    capped = table["order"].clip(upper=train.n_snapshots)
    for column in ("pod_mse_m2", "pod_theta_mse"):
        table[column] = by_order.loc[capped, column].to_numpy()
    return table


def _sweep_row(model: RichardsModel, labels: IntArray, test: ReductionCase,
               reference: Snapshots, threshold: float) -> dict[str, float]:
    """Order, group counts and errors of the reduced model of ``labels`` in ``test``."""
    reduced = ReducedModel(model, labels)
    try:
        lifted = test.simulate_reduced(reduced, reference.times_s)
        mse = mean_squared_error_m2(reference, lifted)
        max_error = float(np.max(np.abs(reference.heads_m - lifted.heads_m)))
        theta_mse = mean_squared_theta_error(model, reference, lifted)
    except SolverError as error:
        warnings.warn(f"threshold {threshold}: reduced model failed: {error}", stacklevel=3)
        mse = max_error = theta_mse = float("nan")
    return {"order": reduced.r, "n_node_groups": reduced.n_node_groups,
            "n_face_groups": reduced.n_face_groups, "mse_m2": mse, "max_abs_error_m": max_error,
            "theta_mse": theta_mse}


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
    reduced = ReducedModel(model, labels)
    pod = None
    if pod_snapshots is not None:
        pod = PODModel(model, pod_snapshots.heads_m, min(reduced.r, pod_snapshots.n_snapshots))
    rows = []
    for case in cases:
        reference = case.simulate(model, n_snapshots)
        row = {"h0_m": case.h0_m, "u_m_per_s": case.u_m_per_s, "days": case.days,
               "order": reduced.r, "mse_m2": _reduced_mse(reduced, case, reference)[0]}
        if pod is not None:
            row["pod_mse_m2"] = _reduced_mse(pod, case, reference)[0]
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
    thresholds : tuple of float or None, default=None
        Distance thresholds of the sweep; None: :data:`FEATURE_THRESHOLDS` of ``quantity``
        (for heads the paper's 0.3 … 3.5 step 0.2).
    orders : tuple of int or None, default=None
        Sweep these target orders instead of ``thresholds``
        (:meth:`ClusteringReducer.thresholds_for_orders`).
    n_snapshots : int, default=61
        Snapshots per case.
    connectivity, split_layers : bool, default=False
        See :class:`~pyomo_irr.reduction.clustering.ClusteringReducer`.
    ring_layers : tuple of int, default=()
        0-based layers in which ring is a clustering key (:class:`ClusteringReducer`).
    deep_key : {"ring_layer", "layer", "ring"}, default="ring_layer"
        The key below the deepest of ``ring_layers`` (:class:`ClusteringReducer`).
    soil_layers : tuple of int, default=()
        0-based layers in which the soil class is a clustering key (:class:`ClusteringReducer`).
    quantity : {"head", "log_suction", "theta"}, default="head"
    target_order : int or None, default=30
        Choose the threshold whose order is nearest this (the paper's choice); ``None`` picks
        the smallest order whose MSE is at most ``mse_factor`` × the sweep's minimum.
    mse_factor : float, default=2.0
    pod : bool, default=True
        Add the POD baseline to the sweep.
    threshold : float or None, default=None
        A fixed choice: the study's clustering is at this threshold (added to the sweep when
        missing) and ``target_order`` and ``mse_factor`` are not used.
    """

    train_cases: tuple[ReductionCase, ...] = (ReductionCase(),)
    test_case: ReductionCase = ReductionCase(h0_m=-3.0)
    thresholds: tuple[float, ...] | None = None
    orders: tuple[int, ...] | None = None
    n_snapshots: int = 61
    connectivity: bool = False
    split_layers: bool = False
    ring_layers: tuple[int, ...] = ()
    deep_key: str = "ring_layer"
    soil_layers: tuple[int, ...] = ()
    quantity: str = "head"
    target_order: int | None = 30
    mse_factor: float = 2.0
    pod: bool = True
    threshold: float | None = None

    def __post_init__(self) -> None:
        if not self.train_cases:
            raise InputError("need at least one training case", column="train_cases")
        if self.thresholds is not None and (not self.thresholds or min(self.thresholds) <= 0):
            raise InputError(f"thresholds must be positive, got {self.thresholds}",
                             column="thresholds")
        if self.orders is not None:
            if self.thresholds is not None:
                raise InputError("give thresholds or orders, not both", column="orders")
            if not self.orders or min(self.orders) < 1:
                raise InputError(f"orders must be >= 1, got {self.orders}", column="orders")
        if self.quantity not in SNAPSHOT_QUANTITIES:
            raise InputError(f"unknown quantity {self.quantity!r}", column="quantity")
        if self.deep_key not in DEEP_KEYS:
            raise InputError(f"unknown deep key {self.deep_key!r}; use one of "
                             f"{', '.join(DEEP_KEYS)}", column="deep_key")
        if self.target_order is not None and self.target_order < 1:
            raise InputError(f"must be >= 1, got {self.target_order}", column="target_order")
        if not self.mse_factor >= 1:
            raise InputError(f"must be >= 1, got {self.mse_factor}", column="mse_factor")
        if self.threshold is not None and not self.threshold > 0:
            raise InputError(f"must be > 0, got {self.threshold}", column="threshold")

    def sweep_thresholds(self, model: RichardsModel, train: Snapshots) -> tuple[float, ...]:
        """The sweep's thresholds (ascending): :attr:`thresholds`, the feature's default or
        those of :attr:`orders` for ``train``, with the fixed :attr:`threshold` added if set."""
        if self.orders is not None:
            base = tuple(self.reducer(1.0).thresholds_for_orders(model, train, self.orders))
        else:
            base = (FEATURE_THRESHOLDS[self.quantity] if self.thresholds is None
                    else self.thresholds)
        extra = () if self.threshold is None else (float(self.threshold),)
        return tuple(sorted(set(base) | set(extra)))

    def reducer(self, threshold: float) -> ClusteringReducer:
        """The unfitted :class:`ClusteringReducer` of these settings at ``threshold``."""
        return ClusteringReducer(threshold, split_layers=self.split_layers,
                                 ring_layers=self.ring_layers, deep_key=self.deep_key,
                                 quantity=self.quantity, connectivity=self.connectivity,
                                 soil_layers=self.soil_layers)

    def train_snapshots(self, model: RichardsModel) -> Snapshots:
        """Full-model snapshots of every training case, stacked in time."""
        return stack_snapshots([case.simulate(model, self.n_snapshots)
                                for case in self.train_cases])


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


def _choose_threshold(sweep: pd.DataFrame, settings: ReductionSettings) -> float:
    """The fixed threshold, else the one of the order nearest the target or of the smallest
    order within ``mse_factor`` of the best MSE."""
    if settings.threshold is not None:
        return float(settings.threshold)
    valid = sweep[np.isfinite(sweep["mse_m2"])]
    if valid.empty:
        raise SolverError("every reduced model of the sweep failed")
    if settings.target_order is not None:
        row = int((valid["order"] - settings.target_order).abs().idxmin())
    else:
        good = valid[valid["mse_m2"] <= settings.mse_factor * valid["mse_m2"].min()]
        row = int(good["order"].idxmin())
    return float(sweep.loc[row, "threshold"])


def run_reduction_study(model: RichardsModel,
                        settings: ReductionSettings | None = None) -> ReductionStudy:
    """Snapshots, threshold sweep and choice of the clustering (DESIGN §4).

    Parameters
    ----------
    model : RichardsModel
    settings : ReductionSettings, optional
        Defaults as documented there.
    """
    settings = ReductionSettings() if settings is None else settings
    start = time.perf_counter()
    train = settings.train_snapshots(model)
    thresholds = settings.sweep_thresholds(model, train)
    sweep = reduction_sweep(model, train, settings.test_case, thresholds,
                            reducer=settings.reducer(thresholds[0]),
                            n_snapshots=settings.n_snapshots, pod=settings.pod)
    threshold = _choose_threshold(sweep, settings)
    chosen = settings.reducer(threshold).fit(model, train)
    return ReductionStudy(settings, sweep, threshold, chosen.labels_, chosen.n_clusters_, train,
                          time.perf_counter() - start)
