"""Crop: Feddes root-water-uptake reduction, FAO-56 crop coefficients, ET partition, yield.

* Feddes et al. (1978) reduction α(h): 0 above ``h1`` (anaerobiosis), rising linearly to 1 at
  ``h2``, 1 down to ``h3``, falling linearly to 0 at ``h4`` (wilting). ``h3`` depends on the
  potential transpiration ``Tp`` between ``h3_high`` (at ``Tp ≥ Tp_high``) and ``h3_low``
  (at ``Tp ≤ Tp_low``), linearly in between (Wesseling et al. 1991).
* Crop ET ``ETp = Kc·ETo`` with the FAO-56 single crop coefficient curve (Allen et al. 1998,
  §6, Fig. 25): ``Kc_ini`` over the initial stage, linear to ``Kc_mid`` over development,
  ``Kc_mid`` over mid season, linear to ``Kc_end`` over the late stage.
* Partition (Belmans et al. 1983): ``EV = ETp·exp(−0.623·LAI)``, ``Tp = ETp − EV``.
* Yield (FAO-33, Doorenbos & Kassam 1979):
  ``1 − Ya/Yp = Σ_k Ky·(1 − α(h_root(k)))·Δt_k / t_season``.

Parameters are read from ``pyomo_irr/data/crops.toml`` where every value names its source.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.errors import InputError
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the tomli backport (a declared dependency there)
    import tomli as tomllib

FloatArray = NDArray[np.float64]

EXTINCTION_COEFFICIENT = 0.623
"""Radiation extinction coefficient in ``EV = ETp·exp(−0.623·LAI)`` (Belmans et al. 1983)."""
DEFAULT_SMOOTHING_M = 0.02
"""Width (m of head) of the smooth Feddes corners used by the optimiser."""


@dataclass(frozen=True)
class Crop:
    """Crop parameters (heads in m, durations in days, depths in m).

    Attributes
    ----------
    name, description : str
    kc_ini, kc_mid, kc_end : float
        FAO-56 crop coefficients of the initial, mid-season and end stages.
    stage_days : tuple of 4 int
        Lengths of the initial, development, mid-season and late stages (days).
    lai_ini, lai_max : float
        Leaf area index at planting and at full cover (m²/m²), linear over development.
    ky : float
        Yield response factor (FAO-33).
    root_depth_m : float
        Rooting depth ``L``; uptake is uniform over ``0 ≥ z ≥ −L``.
    feddes_h1_m … feddes_h4_m : float
        Feddes thresholds, ``h1 > h2 > h3_high ≥ h3_low > h4``.
    feddes_tp_high_mm_per_day, feddes_tp_low_mm_per_day : float
        Potential transpiration rates between which ``h3`` is interpolated.
    """

    name: str
    description: str
    kc_ini: float
    kc_mid: float
    kc_end: float
    stage_days: tuple[int, int, int, int]
    lai_ini: float
    lai_max: float
    ky: float
    root_depth_m: float
    feddes_h1_m: float
    feddes_h2_m: float
    feddes_h3_high_m: float
    feddes_h3_low_m: float
    feddes_h4_m: float
    feddes_tp_high_mm_per_day: float
    feddes_tp_low_mm_per_day: float

    def __post_init__(self) -> None:
        h = (self.feddes_h1_m, self.feddes_h2_m, self.feddes_h3_high_m, self.feddes_h4_m)
        if not (h[0] > h[1] > h[2] >= self.feddes_h3_low_m > h[3]) or h[0] > 0:
            raise InputError(
                f"Feddes thresholds must satisfy 0 >= h1 > h2 > h3_high >= h3_low > h4, got "
                f"{h[0]}, {h[1]}, {h[2]}, {self.feddes_h3_low_m}, {h[3]}",
                source=f"crop {self.name}",
                column="feddes_h*_m",
            )
        if not self.root_depth_m > 0:
            raise InputError(
                f"must be > 0 m, got {self.root_depth_m}",
                source=f"crop {self.name}",
                column="root_depth_m",
            )
        if len(self.stage_days) != 4 or min(self.stage_days) < 0:
            raise InputError(
                f"need 4 non-negative stage lengths, got {self.stage_days}",
                source=f"crop {self.name}",
                column="stage_days",
            )

    # -- FAO-56 crop coefficient and LAI -------------------------------------------------------
    def kc(self, day: ArrayLike) -> FloatArray:
        """FAO-56 single crop coefficient on days after planting (Allen et al. 1998, eq. 66)."""
        ini, dev, mid, late = self.stage_days
        knots = np.cumsum([0, ini, dev, mid, late]).astype(float)
        values = [self.kc_ini, self.kc_ini, self.kc_mid, self.kc_mid, self.kc_end]
        return np.interp(np.asarray(day, dtype=float), knots, values)

    def lai(self, day: ArrayLike) -> FloatArray:
        """Leaf area index, ``lai_ini`` over the initial stage, linear to ``lai_max``."""
        ini, dev, _, _ = self.stage_days
        return np.interp(np.asarray(day, dtype=float), [ini, ini + dev],
                         [self.lai_ini, self.lai_max])

    # -- Feddes --------------------------------------------------------------------------------
    def h3(self, tp_m_per_s: ArrayLike) -> FloatArray:
        """Tp-dependent threshold ``h3`` (m) of Feddes et al. (1978)."""
        tp_mm_day = np.asarray(tp_m_per_s, dtype=float) / MM_PER_DAY_TO_M_PER_S
        return np.interp(
            tp_mm_day,
            [self.feddes_tp_low_mm_per_day, self.feddes_tp_high_mm_per_day],
            [self.feddes_h3_low_m, self.feddes_h3_high_m],
        )

    def feddes_alpha(self, h: ArrayLike, tp_m_per_s: ArrayLike = 0.0) -> FloatArray:
        """Exact piecewise-linear Feddes reduction α(h) ∈ [0, 1]."""
        return self.feddes_alpha_and_derivative(h, tp_m_per_s)[0]

    def feddes_alpha_and_derivative(
        self, h: ArrayLike, tp_m_per_s: ArrayLike = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """α(h) and dα/dh (1/m) of the exact piecewise form (one-sided at the kinks)."""
        h = np.asarray(h, dtype=float)
        h1, h2, h4 = self.feddes_h1_m, self.feddes_h2_m, self.feddes_h4_m
        h3 = self.h3(tp_m_per_s)
        wet = (h > h2) & (h <= h1)
        dry = (h < h3) & (h >= h4)
        optimal = ((h <= h2) & (h >= h3)).astype(float)
        alpha = np.where(wet, (h1 - h) / (h1 - h2), np.where(dry, (h - h4) / (h3 - h4), optimal))
        dalpha = np.where(wet, -1.0 / (h1 - h2), np.where(dry, 1.0 / (h3 - h4), 0.0))
        return alpha, dalpha

    def feddes_alpha_smooth(self, h: ArrayLike, h3_m: float,
                            width_m: float = DEFAULT_SMOOTHING_M) -> FloatArray:
        """Smooth Feddes α for the optimiser (numpy twin of :meth:`pyomo_feddes_alpha`)."""
        return np.asarray(
            _smooth_feddes(np.asarray(h, dtype=float), self, h3_m, width_m, np.sqrt), dtype=float
        )

    def pyomo_feddes_alpha(self, h: Any, h3_m: float, width_m: float = DEFAULT_SMOOTHING_M) -> Any:
        """Smooth Feddes α(h) as a Pyomo expression.

        Each ramp is clipped to [0, 1] with the smooth clip
        ``clip(x) = (sqrt(x² + w²) − sqrt((x − 1)² + w²) + 1)/2`` with ``w`` the smoothing
        width divided by the ramp's length; α is the product of the wet and dry ramps. Away from
        the kinks by more than a few widths it equals the exact α to within ``w²/4``
        (relative to the ramp length).
        """
        from pyomo.environ import sqrt

        return _smooth_feddes(h, self, h3_m, width_m, sqrt)

    # -- ET partition and yield ----------------------------------------------------------------
    def partition_et(self, etp_m_per_s: ArrayLike, lai: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Split crop ET into potential transpiration and soil evaporation (m/s).

        ``EV = ETp·exp(−0.623·LAI)``, ``Tp = ETp − EV`` (Belmans et al. 1983).
        """
        etp = np.asarray(etp_m_per_s, dtype=float)
        ev = etp * np.exp(-EXTINCTION_COEFFICIENT * np.asarray(lai, dtype=float))
        return etp - ev, ev

    def yield_deficiency(self, alpha: ArrayLike, dt_s: ArrayLike, season_s: float) -> float:
        """FAO-33 relative yield loss ``1 − Ya/Yp = Ky Σ (1 − α_k) Δt_k / t_season``."""
        alpha = np.asarray(alpha, dtype=float)
        return float(self.ky * np.sum((1.0 - alpha) * np.asarray(dt_s, dtype=float)) / season_s)


def _smooth_feddes(h: Any, crop: Crop, h3: float, width: float, sqrt: Any) -> Any:
    def clip01(x: Any, w: float) -> Any:
        return 0.5 * (sqrt(x * x + w * w) - sqrt((x - 1.0) * (x - 1.0) + w * w) + 1.0)

    wet_len = crop.feddes_h1_m - crop.feddes_h2_m
    dry_len = h3 - crop.feddes_h4_m
    wet = clip01((crop.feddes_h1_m - h) / wet_len, width / wet_len)
    dry = clip01((h - crop.feddes_h4_m) / dry_len, width / dry_len)
    return wet * dry


def load_crops() -> dict[str, Crop]:
    """All crops of the package data file ``crops.toml``, by name."""
    text = resources.files("pyomo_irr").joinpath("data/crops.toml").read_text(encoding="utf-8")
    table = tomllib.loads(text)
    names = {f.name for f in fields(Crop)}
    crops = {}
    for name, values in table.items():
        unknown = set(values) - names
        if unknown:
            raise InputError(f"unknown keys {sorted(unknown)}", source="crops.toml", column=name)
        values = dict(values, name=name, stage_days=tuple(values["stage_days"]))
        crops[name] = Crop(**values)
    return crops


def get_crop(name: str, **overrides: Any) -> Crop:
    """The crop ``name`` from ``crops.toml`` with optional field overrides."""
    crops = load_crops()
    if name not in crops:
        raise InputError(f"unknown crop {name!r}; known crops: {', '.join(sorted(crops))}",
                         column="crop.name")
    crop = crops[name]
    if overrides:
        values = {f.name: getattr(crop, f.name) for f in fields(Crop)}
        values.update({k: v for k, v in overrides.items() if v is not None})
        crop = Crop(**values)
    return crop


__all__ = ["Crop", "get_crop", "load_crops", "MM_PER_DAY_TO_M_PER_S"]
