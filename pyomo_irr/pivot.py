"""The centre pivot: which surface nodes the arm waters at each moment (DESIGN §3).

The arm carries one sprinkler per ring and turns once every ``revolution_s`` seconds
(8 h by default), sweeping the ``nθ`` sectors in order, so each sector is under the arm for
``revolution_s / nθ``. The scheduler decides a revolution-averaged rate ``u_s`` (m/s) per
sprinkler; while the arm is over a sector, the plant applies ``nθ·u_s`` to that sector's node of
the ring, so every node of the ring gets the depth ``u_s·revolution_s`` per revolution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.units import SECONDS_PER_HOUR

FloatArray = NDArray[np.float64]

DEFAULT_REVOLUTION_S = 8.0 * SECONDS_PER_HOUR


@dataclass(frozen=True)
class IrrigationEvent:
    """One pivot run.

    Parameters
    ----------
    start_s : float
        Start time (s from the simulation origin).
    duration_s : float
        Length of the run (s); a whole number of revolutions waters every sector equally.
    rate_m_per_s : sequence of float
        Revolution-averaged application rate of each sprinkler (m/s), one per ring.
    """

    start_s: float
    duration_s: float
    rate_m_per_s: tuple[float, ...]

    def __post_init__(self) -> None:
        rates = tuple(float(r) for r in np.atleast_1d(self.rate_m_per_s))
        object.__setattr__(self, "rate_m_per_s", rates)
        if not (np.isfinite(self.start_s) and np.isfinite(self.duration_s)):
            raise InputError("start and duration must be finite", column="start_s/duration_s")
        if self.duration_s <= 0:
            raise InputError(f"duration must be > 0 s, got {self.duration_s}", column="duration_s")
        if any(not np.isfinite(r) or r < 0 for r in rates):
            raise InputError(f"rates must be finite and >= 0 m/s, got {rates}",
                             column="rate_m_per_s")

    @property
    def end_s(self) -> float:
        """End time (s)."""
        return self.start_s + self.duration_s

    def depth_m(self) -> FloatArray:
        """Depth applied by each sprinkler over the event (m), ``u_s · duration``."""
        return np.asarray(self.rate_m_per_s) * self.duration_s


@dataclass(frozen=True)
class Pivot:
    """The rotating arm over a grid.

    Parameters
    ----------
    grid : CylindricalGrid
        Its ``nr`` rings are the sprinklers and ``nθ`` sectors the arm's positions.
    revolution_s : float, default=28800
        Time of one revolution (s).
    """

    grid: CylindricalGrid
    revolution_s: float = DEFAULT_REVOLUTION_S

    def __post_init__(self) -> None:
        if not self.revolution_s > 0:
            raise InputError(f"must be > 0 s, got {self.revolution_s}", column="revolution_s")

    @property
    def sector_s(self) -> float:
        """Time the arm spends over one sector (s)."""
        return self.revolution_s / self.grid.ntheta

    def check_event(self, event: IrrigationEvent) -> None:
        """Raise :class:`InputError` unless the event has one rate per ring."""
        if len(event.rate_m_per_s) != self.grid.nr:
            raise InputError(
                f"event at {event.start_s} s has {len(event.rate_m_per_s)} rates, the pivot has "
                f"{self.grid.nr} sprinklers",
                column="rate_m_per_s",
            )

    def active_sector(self, t_s: float, event: IrrigationEvent) -> int | None:
        """Sector under the arm at ``t_s`` during ``event``, or ``None`` outside it."""
        if not event.start_s <= t_s < event.end_s:
            return None
        return int(np.floor((t_s - event.start_s) / self.sector_s + 1e-9)) % self.grid.ntheta

    def surface_input(self, t_s: float, events: Sequence[IrrigationEvent]) -> FloatArray:
        """Instantaneous irrigation flux into every surface node at ``t_s`` (m/s)."""
        g = self.grid
        u = np.zeros(g.n_surface)
        for event in events:
            sector = self.active_sector(t_s, event)
            if sector is None:
                continue
            nodes = np.arange(g.nr) * g.ntheta + sector
            u[nodes] += g.ntheta * np.asarray(event.rate_m_per_s)
        return u

    def bounds(
        self, t_s: float, event: IrrigationEvent, u_max_m_per_s: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Time-varying bounds ``U_lb(t) ≤ u(t) ≤ U_ub(t)`` on every surface node (m/s).

        Zero outside the active sector; ``nθ·u_max`` of each ring on it.
        """
        g = self.grid
        lower = np.zeros(g.n_surface)
        upper = np.zeros(g.n_surface)
        sector = self.active_sector(t_s, event)
        if sector is not None:
            nodes = np.arange(g.nr) * g.ntheta + sector
            upper[nodes] = g.ntheta * np.broadcast_to(np.asarray(u_max_m_per_s, float), (g.nr,))
        return lower, upper

    def switch_times(
        self, events: Sequence[IrrigationEvent], t0_s: float, t1_s: float
    ) -> FloatArray:
        """Every time in ``(t0, t1)`` at which the pivot's input changes (s), sorted."""
        times: list[FloatArray] = []
        for event in events:
            n_switch = int(np.ceil(event.duration_s / self.sector_s - 1e-9))
            ts = event.start_s + self.sector_s * np.arange(n_switch + 1, dtype=np.float64)
            ts[-1] = event.end_s
            times.append(ts)
        if not times:
            return np.empty(0)
        all_t = np.unique(np.concatenate(times))
        return all_t[(all_t > t0_s) & (all_t < t1_s)]
