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


def load_schedule(path: str | os.PathLike[str], n_sprinklers: int) -> list[IrrigationEvent]:
    """Read a ``schedule.csv`` (strictly) into irrigation events.

    ``next_event_in_days`` is optional and may be empty; every other cell must be a finite
    number, depths ≥ 0, durations > 0, and events may not overlap.
    """
    depths = depth_columns(n_sprinklers)
    required = ["event", "start_day", "duration_h", *depths]
    frame = read_csv_strict(path, required, ["event", "start_day", "duration_h", *depths],
                            optional_columns=["next_event_in_days"])
    require_range(frame, "start_day", path, lower=0.0, unit="days")
    require_range(frame, "duration_h", path, lower=0.0, lower_inclusive=False, unit="h")
    for column in depths:
        require_range(frame, column, path, lower=0.0, unit="mm")
    events = []
    for k, row in frame.iterrows():
        duration_s = row["duration_h"] * SECONDS_PER_HOUR
        rates = row[depths].to_numpy(float) / MM_PER_M / duration_s
        events.append(IrrigationEvent(row["start_day"] * SECONDS_PER_DAY, duration_s,
                                      tuple(rates)))
        if k > 0 and events[-1].start_s < events[-2].end_s - 1e-6:
            raise InputError("event starts before the previous one ends", source=path,
                             row=int(k) + 1, column="start_day")
    return events
