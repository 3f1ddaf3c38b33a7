"""Proper orthogonal decomposition (POD) Galerkin model: the baseline of the reduction study.

From a snapshot matrix ``X`` (n × N) of heads, the thin SVD ``X − h̄ 1ᵀ = Φ Σ Wᵀ`` gives the
POD basis ``Φ_r`` (the first ``r`` left singular vectors, optimal in the least-squares sense for
the snapshots), and the Galerkin reduced model is

.. math::

    h \\approx \\bar h + \\Phi_r a, \\qquad \\dot a = \\Phi_r^\\top f(\\bar h + \\Phi_r a, u, d),
    \\qquad a(0) = \\Phi_r^\\top (h(0) - \\bar h),

with ``h̄ = 0`` (classic POD) or the snapshot mean (``center=True``). Unlike the clustering
projection, ``Φ_r`` is dense: a POD state has no physical meaning, the model keeps no
structure (no soil, no faces) and every evaluation of ``f`` costs a full-order one (evaluated
literally here, no hyper-reduction), which is why it serves only as the accuracy baseline.

References
----------
Antoulas, A. C. (2005). *Approximation of Large-Scale Dynamical Systems*. SIAM, ch. 9
(POD and the SVD of snapshots).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.errors import InputError
from pyomo_irr.richards import RichardsModel

FloatArray = NDArray[np.float64]

__all__ = ["PODModel"]


class PODModel:
    """POD–Galerkin reduced model of order ``r`` (same interface as the clustering model).

    Parameters
    ----------
    full_model : RichardsModel
    snapshots_m : array_like, shape (n, N)
        Snapshot heads (m), one column per snapshot.
    r : int
        Order, ``1 ≤ r ≤ min(n, N)``.
    center : bool, default=False
        Subtract the snapshot mean before the SVD (affine POD).

    Attributes
    ----------
    basis : ndarray, shape (n, r)
        ``Φ_r``, orthonormal columns.
    offset_m : ndarray, shape (n,)
        ``h̄`` (m), zeros unless ``center``.
    singular_values : ndarray
        All singular values of the (centred) snapshot matrix, descending.
    r : int
    """

    def __init__(self, full_model: RichardsModel, snapshots_m: ArrayLike, r: int,
                 center: bool = False) -> None:
        x = np.asarray(snapshots_m, dtype=float)
        if x.ndim != 2 or x.shape[0] != full_model.n:
            raise InputError(f"snapshots must have shape ({full_model.n}, N), got {x.shape}",
                             column="snapshots_m")
        if not (isinstance(r, (int, np.integer)) and 1 <= r <= min(x.shape)):
            raise InputError(f"order must be an integer in 1..{min(x.shape)}, got {r!r}",
                             column="r")
        self.full_model = full_model
        self.r = int(r)
        self.offset_m = x.mean(axis=1) if center else np.zeros(x.shape[0])
        phi, sigma, _ = np.linalg.svd(x - self.offset_m[:, None], full_matrices=False)
        self.basis = phi[:, :r]
        self.singular_values = sigma

    def project(self, h_m: ArrayLike) -> FloatArray:
        """``a = Φᵀ (h − h̄)`` for heads of shape (n,) or (n, N)."""
        h = np.asarray(h_m, dtype=float)
        return self.basis.T @ (h - self.offset_m.reshape((-1,) + (1,) * (h.ndim - 1)))

    def lift(self, a: ArrayLike) -> FloatArray:
        """``h = h̄ + Φ a`` (m)."""
        a = np.asarray(a, dtype=float)
        return self.offset_m.reshape((-1,) + (1,) * (a.ndim - 1)) + self.basis @ a

    def rhs(self, a: ArrayLike, u_surface: ArrayLike, tp_m_per_s: float = 0.0,
            ev_m_per_s: float = 0.0) -> FloatArray:
        """``ȧ = Φᵀ f(h̄ + Φ a, u, d)`` (m/s), shape (r,)."""
        return self.basis.T @ self.full_model.rhs(self.lift(a), u_surface, tp_m_per_s,
                                                  ev_m_per_s)

    def jacobian(self, a: ArrayLike, u_surface: ArrayLike, tp_m_per_s: float = 0.0,
                 ev_m_per_s: float = 0.0) -> FloatArray:
        """``Φᵀ (∂f/∂h) Φ`` (1/s), dense (r × r)."""
        jac = self.full_model.jacobian(self.lift(a), u_surface, tp_m_per_s, ev_m_per_s)
        return self.basis.T @ (jac @ self.basis)
