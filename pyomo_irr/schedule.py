"""Irrigation schedules as tables: the ``schedule.csv`` format of DESIGN §7.

One row per irrigation event: ``event`` (1-based), ``start_day`` (days from the season start),
``duration_h``, ``depth_mm_1 … depth_mm_<nr>`` (depth applied by each sprinkler over the event,
mm) and ``next_event_in_days`` (the planned dry-down before the next event, or empty for none).
A sprinkler's revolution-averaged rate is ``depth / duration``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import pandas as pd

from pyomo_irr.errors import InputError
from pyomo_irr.io import atomic_write_csv, read_csv_strict, require_range
from pyomo_irr.pivot import IrrigationEvent
from pyomo_irr.units import MM_PER_M, SECONDS_PER_DAY, SECONDS_PER_HOUR


def depth_columns(n_sprinklers: int) -> list[str]:
    """``["depth_mm_1", …]`` for ``n_sprinklers`` sprinklers."""
    return [f"depth_mm_{k + 1}" for k in range(n_sprinklers)]


def schedule_frame(events: Sequence[IrrigationEvent], n_sprinklers: int,
                   next_event_in_days: Sequence[float | None] | None = None) -> pd.DataFrame:
    """The table of ``events`` in the ``schedule.csv`` layout."""
    columns = ["event", "start_day", "duration_h", *depth_columns(n_sprinklers),
               "next_event_in_days"]
    rows = []
    for k, event in enumerate(events):
        depth_mm = event.depth_m() * MM_PER_M
        nxt = None if next_event_in_days is None else next_event_in_days[k]
        rows.append([k + 1, event.start_s / SECONDS_PER_DAY, event.duration_s / SECONDS_PER_HOUR,
                     *depth_mm, np.nan if nxt is None else nxt])
    return pd.DataFrame(rows, columns=columns).astype({"event": int})


def write_schedule(path: str | os.PathLike[str], events: Sequence[IrrigationEvent],
                   n_sprinklers: int,
                   next_event_in_days: Sequence[float | None] | None = None) -> None:
    """Write ``schedule.csv`` atomically."""
    atomic_write_csv(path, schedule_frame(events, n_sprinklers, next_event_in_days),
                     index=False, float_format="%.6g")


#: Relative slack on the pivot's rate bound: the CSV keeps 6 significant digits of depth and
#: duration, so a schedule written at the bound may read back a few parts in a million above it.
RATE_BOUND_RTOL = 1e-5


def load_schedule(path: str | os.PathLike[str], n_sprinklers: int, *,
                  season_days: float | None = None,
                  u_max_m_per_s: float | None = None) -> list[IrrigationEvent]:
    """Read a ``schedule.csv`` (strictly) into irrigation events.

    Every cell must be a finite number except ``next_event_in_days``, which is optional and
    may be empty (no planned interval, as the MAD baseline writes); ``event`` numbers are whole,
    ≥ 1 and increasing; ``start_day`` ≥ 0, ``duration_h`` > 0, depths ≥ 0; events are in order
    and do not overlap.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    n_sprinklers : int
        Sprinklers on the arm: the file has ``depth_mm_1 … depth_mm_<n_sprinklers>``.
    season_days : float, optional
        Length of the simulation (days); every event must start before its end (an event may
        run past it and is then applied in part).
    u_max_m_per_s : float, optional
        The pivot's rate bound (``[pivot] u_max_m_per_s``): every depth must satisfy
        ``depth / duration ≤ u_max``.

    Raises
    ------
    InputError
        Naming the file, the data row and the column of the first bad cell.
    """
    depths = depth_columns(n_sprinklers)
    required = ["event", "start_day", "duration_h", *depths]
    frame = read_csv_strict(path, required, [*required, "next_event_in_days"],
                            optional_columns=["next_event_in_days"],
                            blank_allowed=["next_event_in_days"])
    _check_event_numbers(frame["event"].to_numpy(), path)
    require_range(frame, "start_day", path, lower=0.0, unit="days")
    if season_days is not None:
        require_range(frame, "start_day", path, upper=season_days, upper_inclusive=False,
                      unit=f"days (the simulation ends on day {season_days:g})")
    require_range(frame, "duration_h", path, lower=0.0, lower_inclusive=False, unit="h")
    for column in depths:
        require_range(frame, column, path, lower=0.0, unit="mm")
    require_range(frame, "next_event_in_days", path, lower=0.0, unit="days")
    events = []
    for k, row in frame.iterrows():
        duration_s = row["duration_h"] * SECONDS_PER_HOUR
        rates = row[depths].to_numpy(float) / MM_PER_M / duration_s
        if u_max_m_per_s is not None:
            _check_rates(rates, u_max_m_per_s, row["duration_h"], path, int(k) + 1)
        events.append(IrrigationEvent(row["start_day"] * SECONDS_PER_DAY, duration_s,
                                      tuple(rates)))
        if k == 0:
            continue
        previous = events[-2]
        if events[-1].start_s < previous.start_s:
            raise InputError(f"events must be in order of start_day; this one starts before "
                             f"the previous one (day {previous.start_s / SECONDS_PER_DAY:g})",
                             source=path, row=int(k) + 1, column="start_day")
        if events[-1].start_s < previous.end_s - 1e-6:
            raise InputError(f"event starts before the previous one ends (day "
                             f"{previous.end_s / SECONDS_PER_DAY:g})", source=path,
                             row=int(k) + 1, column="start_day")
    return events


def _check_event_numbers(numbers: np.ndarray, path: str | os.PathLike[str]) -> None:
    """``event`` must be whole numbers ≥ 1, increasing."""
    bad = (numbers < 1) | (numbers != np.round(numbers))
    bad[1:] |= numbers[1:] <= numbers[:-1]
    if bad.any():
        row = int(np.argmax(bad))
        raise InputError(f"event number {numbers[row]:g}; events are numbered 1, 2, … in "
                         "increasing order", source=path, row=row + 1, column="event")


def _check_rates(rates_m_per_s: np.ndarray, u_max_m_per_s: float, duration_h: float,
                 path: str | os.PathLike[str], row: int) -> None:
    """Every sprinkler's rate ``depth / duration`` within the pivot's bound."""
    above = rates_m_per_s > u_max_m_per_s * (1.0 + RATE_BOUND_RTOL)
    if above.any():
        k = int(np.argmax(above))
        depth_mm = rates_m_per_s[k] * duration_h * SECONDS_PER_HOUR * MM_PER_M
        max_mm = u_max_m_per_s * duration_h * SECONDS_PER_HOUR * MM_PER_M
        raise InputError(f"{depth_mm:g} mm in {duration_h:g} h is {rates_m_per_s[k]:.3g} m/s, "
                         f"above the pivot's bound [pivot] u_max_m_per_s = {u_max_m_per_s:g} "
                         f"m/s (at most {max_mm:.4g} mm in this event)", source=path, row=row,
                         column=depth_columns(k + 1)[-1])
