"""Van Genuchten–Mualem soil hydraulic functions.

The retention curve and conductivity of van Genuchten (1980) with Mualem's (1976) pore
connectivity model (``l = 0.5``, ``m = 1 - 1/n``):

.. math::

    a(h) = (-\\alpha h)^n,\\qquad S_e(h) = (1 + a)^{-m},\\qquad
    \\theta(h) = \\theta_r + (\\theta_s - \\theta_r) S_e,

    K(h) = K_s S_e^{l}\\left[1 - \\left(1 - S_e^{1/m}\\right)^m\\right]^2
         = K_s S_e^{l}\\left[1 - \\left(\\tfrac{a}{1+a}\\right)^m\\right]^2,

    C(h) = \\frac{d\\theta}{dh} = -(\\theta_s-\\theta_r)\\,\\frac{m n a S_e}{(1+a)\\,h}

for ``h < 0``; for ``h >= 0`` the soil is saturated: ``θ = θs``, ``K = Ks``, ``C = 0``.
Heads are in metres of water (negative when unsaturated), conductivities in m/s.

References
----------
van Genuchten, M. Th. (1980). A closed-form equation for predicting the hydraulic conductivity
of unsaturated soils. Soil Sci. Soc. Am. J. 44, 892–898.
Mualem, Y. (1976). A new model for predicting the hydraulic conductivity of unsaturated porous
media. Water Resour. Res. 12, 513–522.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.errors import InputError

MUALEM_L = 0.5
"""Mualem pore-connectivity parameter ``l`` (dimensionless)."""

FloatArray = NDArray[np.float64]

MIN_SATURATION = 1e-12
"""Lowest effective saturation :func:`head_of_saturation` inverts (a finite, very dry head)."""


@dataclass(frozen=True)
class VanGenuchten:
    """Van Genuchten–Mualem parameters of one soil.

    Parameters
    ----------
    theta_r : float
        Residual water content (m³/m³).
    theta_s : float
        Saturated water content (m³/m³), ``theta_r < theta_s <= 1``.
    alpha : float
        Inverse air-entry scale (1/m), ``> 0``.
    n : float
        Pore-size distribution index (dimensionless), ``> 1``; ``m = 1 - 1/n``.
    Ks : float
        Saturated hydraulic conductivity (m/s), ``> 0``.
    """

    theta_r: float
    theta_s: float
    alpha: float
    n: float
    Ks: float

    def __post_init__(self) -> None:
        for name in ("theta_r", "theta_s", "alpha", "n", "Ks"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(
                float(value)
            ):
                raise InputError(f"must be a finite number, got {value!r}", column=name)
        if self.Ks <= 0:
            raise InputError(f"saturated conductivity must be > 0 m/s, got {self.Ks}", column="Ks")
        if self.alpha <= 0:
            raise InputError(f"alpha must be > 0 1/m, got {self.alpha}", column="alpha")
        if self.n <= 1:
            raise InputError(f"n must be > 1, got {self.n}", column="n")
        if not 0 <= self.theta_r < self.theta_s <= 1:
            raise InputError(
                f"need 0 <= theta_r < theta_s <= 1, got theta_r={self.theta_r}, "
                f"theta_s={self.theta_s}",
                column="theta_r",
            )

    @property
    def m(self) -> float:
        """Van Genuchten ``m = 1 - 1/n`` (Mualem restriction)."""
        return 1.0 - 1.0 / self.n

    # -- numpy (vectorised) -------------------------------------------------------------------
    def effective_saturation(self, h: ArrayLike) -> FloatArray:
        """Effective saturation ``Se = (1 + (-αh)^n)^(-m)`` (dimensionless)."""
        return effective_saturation(np.asarray(h, dtype=float), self.alpha, self.n)

    def theta(self, h: ArrayLike) -> FloatArray:
        """Volumetric water content θ(h) (m³/m³)."""
        return self.theta_r + (self.theta_s - self.theta_r) * self.effective_saturation(h)

    def capacity(self, h: ArrayLike) -> FloatArray:
        """Specific moisture capacity C(h) = dθ/dh (1/m), 0 for h >= 0."""
        return self.capacity_and_derivative(h)[0]

    def conductivity(self, h: ArrayLike) -> FloatArray:
        """Unsaturated conductivity K(h) (m/s), Mualem with l = 0.5."""
        return self.conductivity_and_derivative(h)[0]

    def capacity_and_derivative(self, h: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """C(h) and dC/dh (1/m, 1/m²); see :func:`capacity_and_derivative`."""
        return capacity_and_derivative(
            np.asarray(h, dtype=float), self.theta_s - self.theta_r, self.alpha, self.n
        )

    def conductivity_and_derivative(self, h: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """K(h) and dK/dh (m/s, 1/s); see :func:`conductivity_and_derivative`."""
        return conductivity_and_derivative(np.asarray(h, dtype=float), self.alpha, self.n, self.Ks)

    # -- Pyomo expressions ---------------------------------------------------------------------
    def pyomo_theta(self, h: Any) -> Any:
        """θ(h) as a Pyomo expression, valid for h < 0 (see :meth:`pyomo_conductivity`)."""
        return self.theta_r + (self.theta_s - self.theta_r) * self._pyomo_se(h)

    def pyomo_capacity(self, h: Any) -> Any:
        """C(h) = dθ/dh as a Pyomo expression, valid for h < 0."""
        from pyomo.environ import exp, log

        a = exp(self.n * log(-self.alpha * h))
        return (
            -(self.theta_s - self.theta_r)
            * self.m
            * self.n
            * a
            * (1.0 + a) ** (-self.m - 1.0)
            / h
        )

    def pyomo_conductivity(self, h: Any) -> Any:
        """K(h) as a Pyomo expression.

        Written with ``a = exp(n log(−α h))`` so it is smooth (infinitely differentiable) for
        every ``h < 0``; it is undefined at and above saturation, so Pyomo models that use it
        bound the head strictly below zero (IPOPT keeps iterates inside bounds). Near
        saturation Mualem's ``dK/dh`` grows without bound for ``n < 2``; the scheduler's zones
        keep heads below −0.1 m, where it is finite.
        """
        from pyomo.environ import exp, log

        a = exp(self.n * log(-self.alpha * h))
        se = (1.0 + a) ** (-self.m)
        one_minus_b = 1.0 - (a / (1.0 + a)) ** self.m
        return self.Ks * se**MUALEM_L * one_minus_b**2

    def _pyomo_se(self, h: Any) -> Any:
        from pyomo.environ import exp, log

        return (1.0 + exp(self.n * log(-self.alpha * h))) ** (-self.m)


def _a_of_h(
    h: FloatArray, alpha: ArrayLike, n: ArrayLike
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """``(unsaturated mask, a = (−α h)^n)``, with ``h`` replaced by −1 where ``h >= 0``."""
    unsat = h < 0
    h_neg = np.where(unsat, h, -1.0)
    return unsat, h_neg, (-np.asarray(alpha) * h_neg) ** np.asarray(n)


def effective_saturation(h: FloatArray, alpha: ArrayLike, n: ArrayLike) -> FloatArray:
    """Van Genuchten ``Se = (1 + (−αh)^n)^(−m)`` (1 at and above saturation), vectorised over
    heads and parameters."""
    unsat, _, a = _a_of_h(h, alpha, n)
    return np.where(unsat, (1.0 + a) ** (-(1.0 - 1.0 / np.asarray(n))), 1.0)


def head_of_saturation(se: ArrayLike, alpha: ArrayLike, n: ArrayLike) -> FloatArray:
    """Inverse of :func:`effective_saturation`, ``h = −(Se^(−1/m) − 1)^(1/n) / α`` (m), with
    ``Se`` clipped to [:data:`MIN_SATURATION`, 1] (0 m at saturation), vectorised over
    saturations and parameters."""
    n = np.asarray(n, dtype=float)
    se = np.clip(np.asarray(se, dtype=float), MIN_SATURATION, 1.0)
    return -np.maximum(se ** (-1.0 / (1.0 - 1.0 / n)) - 1.0, 0.0) ** (1.0 / n) / np.asarray(alpha)


def capacity_and_derivative(
    h: FloatArray, delta_theta: ArrayLike, alpha: ArrayLike, n: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Van Genuchten C(h) = dθ/dh and dC/dh, vectorised over heads and parameters.

    ``C = −Δθ m n a Se / ((1 + a) h)`` and
    ``dC/dh = C · [(n − 1) − n (m + 1) a / (1 + a)] / h`` for ``h < 0``; both 0 for ``h >= 0``.
    ``delta_theta = θs − θr``; parameters broadcast against ``h``.
    """
    _, c, dc = saturation_and_capacity(h, delta_theta, alpha, n)
    return c, dc


def saturation_and_capacity(
    h: FloatArray, delta_theta: ArrayLike, alpha: ArrayLike, n: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``Se``, ``C`` and ``dC/dh`` in one pass (:func:`effective_saturation`,
    :func:`capacity_and_derivative`), for callers that need the water content and the
    capacity at the same heads."""
    unsat, h_neg, a = _a_of_h(h, alpha, n)
    n = np.asarray(n)
    m = 1.0 - 1.0 / n
    se = (1.0 + a) ** (-m)
    c = -np.asarray(delta_theta) * m * n * a * se / ((1.0 + a) * h_neg)
    dc = c * ((n - 1.0) - n * (m + 1.0) * a / (1.0 + a)) / h_neg
    return np.where(unsat, se, 1.0), np.where(unsat, c, 0.0), np.where(unsat, dc, 0.0)


def conductivity_and_derivative(
    h: FloatArray, alpha: ArrayLike, n: ArrayLike, ks: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Mualem–van Genuchten K(h) and dK/dh, vectorised over heads and parameters.

    With ``b = (a/(1+a))^m``: ``K = Ks Se^l (1 − b)²`` and
    ``dK/dh = −K m n [l a + 2 b/(1 − b)] / ((1 + a) h)`` for ``h < 0``; ``K = Ks``, ``dK/dh = 0``
    at and above saturation. ``1 − b`` is evaluated as ``−expm1(−m log1p(1/a))`` to keep
    precision in dry soil.
    """
    unsat, h_neg, a = _a_of_h(h, alpha, n)
    n = np.asarray(n)
    ks = np.asarray(ks)
    m = 1.0 - 1.0 / n
    se = (1.0 + a) ** (-m)
    one_minus_b = -np.expm1(-m * np.log1p(1.0 / np.maximum(a, 1e-300)))
    b = 1.0 - one_minus_b
    k = ks * se**MUALEM_L * one_minus_b**2
    dk = -k * m * n * (MUALEM_L * a + 2.0 * b / np.maximum(one_minus_b, 1e-300)) / (
        (1.0 + a) * h_neg
    )
    return np.where(unsat, k, ks), np.where(unsat, dk, 0.0)


SOILS: dict[str, VanGenuchten] = {
    # Carsel & Parrish (1988) class averages, as used in the seed paper (DESIGN §2).
    "loam": VanGenuchten(theta_r=0.078, theta_s=0.43, alpha=3.6, n=1.56, Ks=2.889e-6),
    "sandy_clay_loam": VanGenuchten(theta_r=0.10, theta_s=0.39, alpha=5.9, n=1.48, Ks=3.6388e-6),
    "clay_loam": VanGenuchten(theta_r=0.095, theta_s=0.41, alpha=1.9, n=1.31, Ks=7.2223e-7),
}
"""Reference soils by name (Carsel & Parrish 1988 class means; Ks in m/s, α in 1/m)."""


def get_soil(name: str) -> VanGenuchten:
    """Return the reference soil ``name`` or raise :class:`InputError` listing the known ones."""
    try:
        return SOILS[name]
    except KeyError:
        raise InputError(
            f"unknown soil {name!r}; known soils: {', '.join(sorted(SOILS))}", column="soil"
        ) from None
