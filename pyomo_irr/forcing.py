"""Daily atmospheric forcing of the field: rain, potential transpiration and soil evaporation.

Built from a weather table (``eto_mm``, ``rain_mm`` per day) and a crop: crop ET
``ETp = Kc(day)·ETo`` (FAO-56 eq. 56), split into ``Tp`` and ``EV`` by the canopy's LAI
(:meth:`pyomo_irr.crop.Crop.partition_et`). Values are piecewise constant per day, in m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.crop import Crop
from pyomo_irr.errors import InputError
from pyomo_irr.units import MM_PER_DAY_TO_M_PER_S, SECONDS_PER_DAY

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Forcing:
    """Daily forcing, day ``d`` covering ``[d, d+1)·86400 s`` from the simulation origin.

    Attributes
    ----------
    rain_m_per_s, tp_m_per_s, ev_m_per_s : ndarray, shape (n_days,)
        Rain reaching the soil, potential transpiration and potential soil evaporation (m/s).
    """

    rain_m_per_s: FloatArray
    tp_m_per_s: FloatArray
    ev_m_per_s: FloatArray

    def __post_init__(self) -> None:
        arrays = [np.atleast_1d(np.asarray(a, dtype=float)) for a in
                  (self.rain_m_per_s, self.tp_m_per_s, self.ev_m_per_s)]
        if len({a.size for a in arrays}) != 1:
            raise InputError("rain, tp and ev need one value per day each", column="forcing")
        for name, a in zip(("rain_m_per_s", "tp_m_per_s", "ev_m_per_s"), arrays, strict=True):
            if not np.all(np.isfinite(a)) or np.any(a < 0):
                raise InputError("must be finite and >= 0", column=name)
            object.__setattr__(self, name, a)

    @property
    def n_days(self) -> int:
        """Number of days covered."""
        return int(self.rain_m_per_s.size)

    @classmethod
    def constant(cls, n_days: int, *, rain_m_per_s: float = 0.0, tp_m_per_s: float = 0.0,
                 ev_m_per_s: float = 0.0) -> Forcing:
        """The same forcing every day."""
        ones = np.ones(n_days)
        return cls(rain_m_per_s * ones, tp_m_per_s * ones, ev_m_per_s * ones)

    @classmethod
    def from_weather(cls, weather: pd.DataFrame, crop: Crop, *,
                     crop_day0: int = 0) -> Forcing:
        """Forcing from daily ``eto_mm`` and ``rain_mm`` (one row per day, in order).

        ``crop_day0`` is the crop's age (days after planting) on the first row.
        """
        for column in ("eto_mm", "rain_mm"):
            if column not in weather:
                raise InputError("column missing from the weather table", column=column)
        days = crop_day0 + np.arange(len(weather))
        etp = crop.kc(days) * weather["eto_mm"].to_numpy(float) * MM_PER_DAY_TO_M_PER_S
        tp, ev = crop.partition_et(etp, crop.lai(days))
        rain = weather["rain_mm"].to_numpy(float) * MM_PER_DAY_TO_M_PER_S
        return cls(rain, tp, ev)

    def day_index(self, t_s: ArrayLike) -> NDArray[np.int64]:
        """Day of ``t_s``, clipped to the covered range (the last day repeats)."""
        day = np.floor(np.asarray(t_s, dtype=float) / SECONDS_PER_DAY).astype(np.int64)
        return np.clip(day, 0, self.n_days - 1)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """``(rain, tp, ev)`` in m/s at time ``t_s``."""
        d = int(self.day_index(t_s))
        return float(self.rain_m_per_s[d]), float(self.tp_m_per_s[d]), float(self.ev_m_per_s[d])

    def slice(self, first_day: int, n_days: int) -> Forcing:
        """Days ``first_day … first_day + n_days − 1`` as a new forcing starting at day 0."""
        d = np.clip(np.arange(first_day, first_day + n_days), 0, self.n_days - 1)
        return Forcing(self.rain_m_per_s[d], self.tp_m_per_s[d], self.ev_m_per_s[d])

    def total_m(self, name: str, t0_s: float, t1_s: float) -> float:
        """``∫ name dt`` over ``[t0_s, t1_s]`` (m), day by day; ``name`` one of
        ``rain_m_per_s``, ``tp_m_per_s``, ``ev_m_per_s``."""
        if name not in ("rain_m_per_s", "tp_m_per_s", "ev_m_per_s"):
            raise InputError("not a forcing series", column=name)
        if not t1_s > t0_s:
            return 0.0
        edges = np.concatenate([[t0_s], self.day_boundaries(t0_s, t1_s), [t1_s]])
        rates = getattr(self, name)[self.day_index(0.5 * (edges[:-1] + edges[1:]))]
        return float(np.dot(rates, np.diff(edges)))

    def day_boundaries(self, t0_s: float, t1_s: float) -> FloatArray:
        """Day boundaries strictly inside ``(t0, t1)`` (s), where the forcing changes."""
        first = np.floor(t0_s / SECONDS_PER_DAY) + 1
        last = np.ceil(t1_s / SECONDS_PER_DAY) - 1
        return np.arange(first, last + 1) * SECONDS_PER_DAY
