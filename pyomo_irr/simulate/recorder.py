"""The simulator's output recorder (:class:`Recorder`): unknowns, cumulative volumes and
stored water at the output times, filled in unknown by unknown as each clock passes them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.simulate.results import FLUX_NAMES

FloatArray = NDArray[np.float64]
SavedRows = tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray]
"""Output rows copied by :meth:`Recorder.rows`: their indices, values, volumes and storage."""


@dataclass(frozen=True)
class Sample:
    """Some unknowns at one end of a step, for :meth:`Recorder.record`.

    Attributes
    ----------
    t_s : ndarray, shape (k,)
        Time of every unknown (its sector's clock, s).
    y : ndarray, shape (k,)
        Heads (m) and ponded depths (m).
    cumulative_m3 : ndarray, shape (7, k)
        Each unknown's share of the cumulative volumes, rows :data:`FLUX_NAMES` (m³).
    stored_m3 : ndarray, shape (k,)
        Water stored per unknown (m³).
    """

    t_s: FloatArray
    y: FloatArray
    cumulative_m3: FloatArray
    stored_m3: FloatArray


@dataclass
class Recorder:
    """The unknowns, cumulative volumes and stored water at the output times, gathered
    unknown by unknown as each clock passes an output time (linear interpolation inside the
    step that crosses it), so that sectors on their own clocks are recorded at their own
    steps."""

    out_times: FloatArray
    n_unknowns: int
    values: FloatArray = field(init=False)
    cumulative: FloatArray = field(init=False)
    storage: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.values = np.full((self.out_times.size, self.n_unknowns), np.nan)
        self.cumulative = np.zeros((self.out_times.size, len(FLUX_NAMES)))
        self.storage = np.zeros(self.out_times.size)

    def rows(self, t_a: float, t_b: float) -> SavedRows:
        """A copy of the rows of the output times in ``(t_a, t_b]``, for :meth:`restore`."""
        rows = np.flatnonzero((self.out_times > t_a) & (self.out_times <= t_b))
        return rows, self.values[rows], self.cumulative[rows], self.storage[rows]

    def restore(self, saved: SavedRows) -> None:
        """Put back rows saved by :meth:`rows` (an interval is redone)."""
        rows, values, cumulative, storage = saved
        self.values[rows], self.cumulative[rows], self.storage[rows] = values, cumulative, storage

    def due(self, t_a: float, t_b: float) -> bool:
        """Whether an output time lies in ``[t_a, t_b]``."""
        return bool(np.any((self.out_times >= t_a) & (self.out_times <= t_b)))

    def record(self, unknowns: NDArray[np.int64], a: Sample, b: Sample) -> None:
        """``unknowns`` went from sample ``a`` to sample ``b``: store them at every output
        time in ``(a.t_s, b.t_s]`` (at ``a.t_s`` if the two times are equal), interpolated
        linearly, and add their shares of the cumulative volumes and stored water."""
        t_a, t_b = a.t_s, b.t_s
        first, last = np.searchsorted(self.out_times, [t_a.min(), t_b.max()], side="left")
        for j in range(first, min(last + 1, self.out_times.size)):
            tau = self.out_times[j]
            at = ((t_a < tau) & (tau <= t_b)) | ((t_a == tau) & (t_b == tau))
            if not np.any(at):
                continue
            span = t_b[at] - t_a[at]
            w = np.where(span > 0, (tau - t_a[at]) / np.where(span > 0, span, 1.0), 1.0)
            self.values[j, unknowns[at]] = (1 - w) * a.y[at] + w * b.y[at]
            self.cumulative[j] += np.sum((1 - w) * a.cumulative_m3[:, at]
                                         + w * b.cumulative_m3[:, at], axis=1)
            self.storage[j] += float(np.sum((1 - w) * a.stored_m3[at] + w * b.stored_m3[at]))
