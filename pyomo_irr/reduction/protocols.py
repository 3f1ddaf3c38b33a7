"""What the rest of the package uses of a reduced model, as typing Protocols.

:class:`ReducedDynamics` is the part every reduced model has (the clustering model and the
POD baseline): coordinates and the reduced right-hand side, enough to simulate it
(:func:`~pyomo_irr.reduction.snapshots.simulate_reduced`). :class:`ReducedOrderModel` adds what
the scheduler and the closed loop use of a structure-preserving model, whose states are heads
of sets of nodes (each the head at which its cluster holds the plant's water): the clusters,
the cluster heads, the root-zone outputs and the Pyomo right-hand side.
:class:`~pyomo_irr.reduction.model.ReducedModel` satisfies both; both are
``runtime_checkable`` (``isinstance`` checks that the members exist).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import scipy.sparse as sp
from numpy.typing import ArrayLike

from pyomo_irr.crop import DEFAULT_SMOOTHING_M
from pyomo_irr.reduction._types import FloatArray, IntArray
from pyomo_irr.richards import RichardsModel


@runtime_checkable
class ReducedDynamics(Protocol):
    """A reduced model ``ξ̇ = g(ξ, u, d)`` of a full model with ``h ≈ lift(ξ)``.

    Attributes
    ----------
    full_model : RichardsModel
        The model it reduces.
    r : int
        Reduced order.
    """

    full_model: RichardsModel
    r: int

    def project(self, h_m: ArrayLike) -> FloatArray:
        """Reduced state of heads ``h`` (m), shape (n,) or (n, N)."""
        ...

    def lift(self, xi: ArrayLike) -> FloatArray:
        """Node heads (m) of a reduced state."""
        ...

    def rhs(self, xi: ArrayLike, u_surface: ArrayLike, tp_m_per_s: float = 0.0,
            ev_m_per_s: float = 0.0) -> FloatArray:
        """``dξ/dt`` under surface fluxes ``u_surface`` (m/s) and potential Tp, EV (m/s)."""
        ...

    def jacobian(self, xi: ArrayLike, u_surface: ArrayLike, tp_m_per_s: float = 0.0,
                 ev_m_per_s: float = 0.0) -> FloatArray | sp.csr_matrix:
        """``∂ξ̇/∂ξ`` (1/s), dense or sparse (r × r)."""
        ...


@runtime_checkable
class ReducedOrderModel(ReducedDynamics, Protocol):
    """A structure-preserving reduced model: every state is the head of a cluster of nodes.

    What :mod:`pyomo_irr.scheduler` and :mod:`pyomo_irr.closedloop` use of it.

    Attributes
    ----------
    labels : ndarray of int, shape (n,)
        Cluster of every node.
    U : scipy.sparse matrix, shape (n, r)
        Projection, ``ξ = Uᵀ h``, ``h̃ = U ξ``.
    """

    labels: IntArray
    U: sp.csr_matrix

    def head_of_cluster(self, xi: ArrayLike) -> FloatArray:
        """Cluster heads ``η`` (m) of a reduced state; of ``project(h)``, the head of each
        cluster's stored water (its volume-mean θ)."""
        ...

    def xi_of_heads(self, heads_m: ArrayLike) -> FloatArray:
        """Reduced state of cluster heads ``η`` (m)."""
        ...

    def storage_of_heads(self, heads_m: ArrayLike) -> FloatArray:
        """Water stored in every cluster at cluster heads (m³, shape of ``heads_m``,
        (r, …))."""
        ...

    def heads_of_storage(self, stored_m3: ArrayLike, low_m: ArrayLike,
                         high_m: ArrayLike) -> FloatArray:
        """Inverse of :meth:`storage_of_heads` within the bracket ``[low_m, high_m]``."""
        ...

    def head_rhs(self, heads_m: ArrayLike, u_surface: ArrayLike, tp_m_per_s: float = 0.0,
                 ev_m_per_s: float = 0.0, smooth: bool = False, h3_m: float | None = None,
                 width_m: float = DEFAULT_SMOOTHING_M) -> FloatArray:
        """Cluster-head rates ``dη/dt`` (m/s), water-conserving (net flux over the cluster's
        ``Σ V c``); ``smooth`` uses the smooth Feddes α."""
        ...

    def output_clusters(self, layers: Sequence[int]) -> IntArray:
        """Clusters holding nodes of the 0-based ``layers`` (ascending)."""
        ...

    def output_matrix(self, layers: Sequence[int]) -> sp.csr_matrix:
        """``C_r``: reduced state → heads of :meth:`output_clusters`."""
        ...

    def pyomo_rhs(self, heads: Sequence[Any], u_ring: Sequence[Any], tp: Any = 0.0,
                  ev: Any = 0.0, *, h3_m: float | None = None, width_m: float = DEFAULT_SMOOTHING_M,
                  subexpression: Callable[[Any], Any] | None = None) -> list[Any]:
        """:meth:`head_rhs` (smooth α) as Pyomo expressions of heads and ring inputs (m/s)."""
        ...
