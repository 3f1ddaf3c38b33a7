"""Structure-preserving reduction of the field model by clustering state trajectories.

The method of the seed paper (DESIGN §4): simulate the full model, cluster the ``n`` node
trajectories (rows of the snapshot matrix) by average-linkage agglomeration with a distance
threshold, and project with the cluster indicator ``U`` (``U_ij = 1/√|C_j|`` for ``i ∈ C_j``),
so that every reduced state is the head of a set of nodes. One module per step:

- :mod:`~pyomo_irr.reduction.snapshots` — snapshot runs of the full model (and of reduced
  models), stacking, MSE;
- :mod:`~pyomo_irr.reduction.clustering` — :class:`ClusteringReducer`
  (``fit(model, snapshots).labels_``), the agglomeration within layer/ring keys;
- :mod:`~pyomo_irr.reduction.model` — :class:`ReducedModel`, its conservative aggregated
  dynamics, Jacobian and Pyomo right-hand side;
- :mod:`~pyomo_irr.reduction.protocols` — :class:`ReducedOrderModel`, what the scheduler and
  the closed loop use of a reduced model;
- :mod:`~pyomo_irr.reduction.pod` — the POD–Galerkin baseline;
- :mod:`~pyomo_irr.reduction.study` — the MSE-vs-order sweep (by thresholds or target orders,
  POD beside), robustness, choice of threshold;
- :mod:`~pyomo_irr.reduction.build` — a scenario's settings, reduced model and study;
- :mod:`~pyomo_irr.reduction.plots` — sweep and cluster-map figures.
"""

from pyomo_irr.reduction.build import (
    SNAPSHOT_KS_FRACTION,
    build_reduced_model,
    reduction_study,
)
from pyomo_irr.reduction.clustering import (
    DEEP_KEYS,
    ClusteringReducer,
    cluster_nodes,
    cluster_nodes_sweep,
    cluster_within_keys,
    clustering_keys,
    grid_connectivity,
    renumber_labels,
    split_by_layer,
    split_by_ring,
    thresholds_for_orders,
)
from pyomo_irr.reduction.model import ReducedModel
from pyomo_irr.reduction.plots import plot_clusters, plot_sweep
from pyomo_irr.reduction.pod import PODModel
from pyomo_irr.reduction.protocols import ReducedDynamics, ReducedOrderModel
from pyomo_irr.reduction.snapshots import (
    SNAPSHOT_QUANTITIES,
    Snapshots,
    mean_squared_error_m2,
    mean_squared_theta_error,
    ring_to_surface,
    simulate_reduced,
    simulate_reduced_forcing,
    simulate_snapshots,
    snapshots_from_trajectory,
    stack_snapshots,
)
from pyomo_irr.reduction.study import (
    DEFAULT_THRESHOLDS,
    FEATURE_THRESHOLDS,
    SCENARIO_SWEEP_ORDERS,
    ReductionCase,
    ReductionSettings,
    ReductionStudy,
    pod_sweep,
    reduction_sweep,
    robustness_table,
    run_reduction_study,
)
from pyomo_irr.units import SECONDS_PER_DAY

__all__ = [
    "DEEP_KEYS",
    "DEFAULT_THRESHOLDS",
    "FEATURE_THRESHOLDS",
    "SCENARIO_SWEEP_ORDERS",
    "SECONDS_PER_DAY",
    "SNAPSHOT_KS_FRACTION",
    "SNAPSHOT_QUANTITIES",
    "ClusteringReducer",
    "PODModel",
    "ReducedDynamics",
    "ReducedModel",
    "ReducedOrderModel",
    "ReductionCase",
    "ReductionSettings",
    "ReductionStudy",
    "Snapshots",
    "build_reduced_model",
    "cluster_nodes",
    "cluster_nodes_sweep",
    "cluster_within_keys",
    "clustering_keys",
    "grid_connectivity",
    "mean_squared_error_m2",
    "mean_squared_theta_error",
    "plot_clusters",
    "plot_sweep",
    "pod_sweep",
    "reduction_study",
    "reduction_sweep",
    "robustness_table",
    "renumber_labels",
    "ring_to_surface",
    "run_reduction_study",
    "simulate_reduced",
    "simulate_reduced_forcing",
    "simulate_snapshots",
    "snapshots_from_trajectory",
    "split_by_layer",
    "split_by_ring",
    "stack_snapshots",
    "thresholds_for_orders",
]
