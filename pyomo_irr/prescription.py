"""Variable-rate prescriptions of a season's schedule, for a pivot controller to take.

Every irrigation event becomes one prescription cell per (ring, sector) of the grid: the
annular sector ``r_in ≤ r ≤ r_out``, ``θ_0 ≤ θ ≤ θ_1`` with the depth its ring's sprinkler
applies. Three files (``docs/prescription.md``):

* ``prescription.csv`` — one row per (event, ring, sector): ``event, start_day, ring, sector,
  start_angle_deg, end_angle_deg, inner_radius_m, outer_radius_m, depth_mm,
  percent_of_max_rate``, for a zone-control (nozzle) pivot;
* ``prescription_speed.csv`` — one row per (event, sector): the sector's field-mean depth, the
  ``percent_timer`` of a speed-control pivot and ``needs_zone_control`` for events whose rings
  differ by more than the tolerance;
* ``prescription.geojson`` — the cells of ``prescription.csv`` as RFC 7946 polygons (WGS84,
  ``[longitude, latitude]``, exterior rings counter-clockwise) around ``[field] centre_lon``,
  ``centre_lat``, arcs with a vertex at least every degree, placed with pyproj's geodesic
  ``Geod.fwd`` on the WGS84 ellipsoid.

Plans decide one rate per ring, so all sectors of a ring carry the same depth; the format holds
a value per sector. Angles in the tables are compass bearings (degrees clockwise from north) of
the sector's edges, from ``start_angle_deg`` clockwise to ``end_angle_deg``; the grid's ``θ`` is
counter-clockwise from east (x east, y north), so bearing = 90° − θ.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from pyproj import Geod

from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.io import atomic_write_csv, atomic_write_text
from pyomo_irr.pivot import IrrigationEvent
from pyomo_irr.scenario import Scenario
from pyomo_irr.units import MM_PER_M, SECONDS_PER_DAY

__all__ = [
    "PRESCRIPTION_COLUMNS",
    "SPEED_COLUMNS",
    "ZONE_CONTROL_TOLERANCE_MM",
    "ZONE_CONTROL_TOLERANCE_REL",
    "prescription_frame",
    "prescription_geojson",
    "speed_frame",
    "write_prescription",
]

FloatArray = NDArray[np.float64]

PRESCRIPTION_COLUMNS = ["event", "start_day", "ring", "sector", "start_angle_deg",
                        "end_angle_deg", "inner_radius_m", "outer_radius_m", "depth_mm",
                        "percent_of_max_rate"]
"""Columns of ``prescription.csv`` (and the properties of each GeoJSON feature)."""
SPEED_COLUMNS = ["event", "start_day", "sector", "start_angle_deg", "end_angle_deg",
                 "depth_mm", "percent_timer", "ring_spread_mm", "needs_zone_control"]
"""Columns of ``prescription_speed.csv``."""

ZONE_CONTROL_TOLERANCE_REL = 0.10
"""A speed-control pivot suffices while every ring's depth is within this fraction of the
field-mean depth (a pivot's uniformity coefficient is about 90 %) …"""
ZONE_CONTROL_TOLERANCE_MM = 0.5
"""… or within this many millimetres of it, whichever is larger."""

MAX_VERTEX_SPACING_DEG = 1.0
"""Arcs of the GeoJSON polygons have a vertex at least this often (degrees of θ)."""
COORDINATE_DECIMALS = 9
"""Decimals of the GeoJSON coordinates (1e-9° ≈ 0.1 mm)."""
_GEOD = Geod(ellps="WGS84")
_PERCENT = 100.0
_FULL_TURN_DEG = 360.0
_EAST_BEARING_DEG = 90.0


def _ring_radii_m(grid: CylindricalGrid) -> tuple[FloatArray, FloatArray]:
    """Inner and outer radius of every ring (m)."""
    edges: FloatArray = np.arange(grid.nr + 1, dtype=np.float64) * grid.dr
    return edges[:-1], edges[1:]


def _sector_bearings_deg(grid: CylindricalGrid) -> tuple[FloatArray, FloatArray]:
    """Compass bearings of every sector's edges, start (clockwise) to end, in [0, 360)."""
    width = math.degrees(grid.dtheta)
    theta1 = (np.arange(grid.ntheta) + 1) * width  # the sector's counter-clockwise edge
    start: FloatArray = np.mod(_EAST_BEARING_DEG - theta1, _FULL_TURN_DEG)
    end: FloatArray = np.mod(start + width, _FULL_TURN_DEG)
    return start, end


def _event_depths_mm(events: Sequence[IrrigationEvent]) -> FloatArray:
    """Depth of every ring's sprinkler in every event (mm), shape (events, nr)."""
    return np.array([e.depth_m() * MM_PER_M for e in events], dtype=float)


def prescription_frame(scenario: Scenario, events: Sequence[IrrigationEvent]) -> pd.DataFrame:
    """The ``prescription.csv`` table: one row per (event, ring, sector).

    ``depth_mm`` is the ring's depth over the event; ``percent_of_max_rate`` the depth relative
    to the most the pivot can apply in the event, :math:`100\\,d / (u_{max} D)` with ``D`` the
    event's duration. ``event``, ``ring`` and ``sector`` are 1-based; ``start_day`` is in days
    from the season start.
    """
    grid = scenario.grid
    if not events:
        return pd.DataFrame(columns=PRESCRIPTION_COLUMNS)
    n_ev, nr, nt = len(events), grid.nr, grid.ntheta
    event, ring, sector = (a.ravel() for a in np.meshgrid(np.arange(n_ev), np.arange(nr),
                                                          np.arange(nt), indexing="ij"))
    depth_mm = _event_depths_mm(events)[event, ring]
    max_mm = np.array([scenario.config.pivot.u_max_m_per_s * e.duration_s * MM_PER_M
                       for e in events])[event]
    inner, outer = _ring_radii_m(grid)
    start, end = _sector_bearings_deg(grid)
    start_day = np.array([e.start_s / SECONDS_PER_DAY for e in events])[event]
    return pd.DataFrame({
        "event": event + 1, "start_day": start_day, "ring": ring + 1, "sector": sector + 1,
        "start_angle_deg": start[sector], "end_angle_deg": end[sector],
        "inner_radius_m": inner[ring], "outer_radius_m": outer[ring], "depth_mm": depth_mm,
        "percent_of_max_rate": _PERCENT * depth_mm / max_mm,
    }, columns=PRESCRIPTION_COLUMNS)


def speed_frame(scenario: Scenario, events: Sequence[IrrigationEvent], *,
                tolerance_rel: float = ZONE_CONTROL_TOLERANCE_REL,
                tolerance_mm: float = ZONE_CONTROL_TOLERANCE_MM) -> pd.DataFrame:
    """The ``prescription_speed.csv`` table: one row per (event, sector).

    A speed-control pivot has fixed nozzles and sets the depth by its speed, so it can vary
    only by sector. ``depth_mm`` is the sector's field-mean (area-weighted over the rings)
    depth, :math:`\\bar d_j = \\sum_i A_{ij} d_{ij} / \\sum_i A_{ij}`; the depth is inversely
    proportional to the speed, so ``percent_timer`` :math:`= 100\\, \\min_k \\bar d_k / \\bar d_j`
    is the sector's speed relative to the event's fastest sector (100 %; a dry sector also
    runs at 100 %). ``ring_spread_mm`` is the largest minus the smallest ring depth;
    ``needs_zone_control`` flags events where a ring departs from the field-mean depth by more
    than :math:`\\max(\\text{tolerance\\_rel}\\,\\bar d, \\text{tolerance\\_mm})`: a speed-only
    pivot would apply the mean instead.
    """
    grid = scenario.grid
    if not events:
        return pd.DataFrame(columns=SPEED_COLUMNS)
    n_ev, nt = len(events), grid.ntheta
    ring_depth = _event_depths_mm(events)  # (events, nr)
    area = grid.surface_area.reshape(grid.nr, nt)  # surface nodes are ring-major
    sector_depth = ring_depth @ area / area.sum(axis=0)  # (events, ntheta)
    field_mean = ring_depth @ area.sum(axis=1) / area.sum()
    wet = sector_depth > 0
    fastest = np.where(wet, sector_depth, np.inf).min(axis=1, keepdims=True)
    timer = np.where(wet, _PERCENT * fastest / np.where(wet, sector_depth, 1.0), _PERCENT)
    departure = np.abs(ring_depth - field_mean[:, None]).max(axis=1)
    needs_zone = departure > np.maximum(tolerance_rel * field_mean, tolerance_mm)
    start, end = _sector_bearings_deg(grid)
    event, sector = (a.ravel() for a in np.meshgrid(np.arange(n_ev), np.arange(nt),
                                                    indexing="ij"))
    start_day = np.array([e.start_s / SECONDS_PER_DAY for e in events])
    return pd.DataFrame({
        "event": event + 1, "start_day": start_day[event], "sector": sector + 1,
        "start_angle_deg": start[sector], "end_angle_deg": end[sector],
        "depth_mm": sector_depth[event, sector], "percent_timer": timer[event, sector],
        "ring_spread_mm": np.ptp(ring_depth, axis=1)[event],
        "needs_zone_control": needs_zone[event],
    }, columns=SPEED_COLUMNS)


def _arc(lon0: float, lat0: float, radius_m: float, theta_deg: FloatArray
         ) -> list[list[float]]:
    """``[lon, lat]`` of the points at ``radius_m`` from the centre at grid angles
    ``theta_deg`` (counter-clockwise from east), by the WGS84 geodesic."""
    if radius_m == 0.0:
        return [[lon0, lat0]] * len(theta_deg)
    n = len(theta_deg)
    lon, lat, _ = _GEOD.fwd(np.full(n, lon0), np.full(n, lat0),
                            _EAST_BEARING_DEG - theta_deg, np.full(n, radius_m))
    return [[round(float(x), COORDINATE_DECIMALS), round(float(y), COORDINATE_DECIMALS)]
            for x, y in zip(lon, lat, strict=True)]


def _angles_deg(theta0_deg: float, theta1_deg: float) -> FloatArray:
    """Grid angles from ``theta0`` to ``theta1``, strictly less than
    :data:`MAX_VERTEX_SPACING_DEG` apart (so rounded coordinates keep the bound)."""
    segments = math.floor((theta1_deg - theta0_deg) / MAX_VERTEX_SPACING_DEG) + 1
    return np.linspace(theta0_deg, theta1_deg, segments + 1)


def _cell_rings(lon0: float, lat0: float, r_in: float, r_out: float, theta0_deg: float,
                theta1_deg: float) -> list[list[list[float]]]:
    """The linear rings of one annular-sector polygon: exterior counter-clockwise (outer arc
    by increasing θ, then the inner arc back, or the centre), closed. A full annulus (one
    sector) is the outer circle with the inner circle as a clockwise hole."""
    angles = _angles_deg(theta0_deg, theta1_deg)
    outer = _arc(lon0, lat0, r_out, angles)
    if theta1_deg - theta0_deg >= _FULL_TURN_DEG:
        outer[-1] = outer[0]
        if r_in == 0.0:
            return [outer]
        hole = _arc(lon0, lat0, r_in, angles[::-1])
        hole[-1] = hole[0]
        return [outer, hole]
    back = _arc(lon0, lat0, r_in, angles[::-1]) if r_in > 0.0 else [[lon0, lat0]]
    exterior = outer + back
    return [exterior + [exterior[0]]]


def prescription_geojson(scenario: Scenario, frame: pd.DataFrame) -> dict[str, Any]:
    """The cells of a :func:`prescription_frame` table as an RFC 7946 FeatureCollection.

    One Polygon per row, with the row's columns as properties, around the pivot point
    ``[field] centre_lon``, ``centre_lat``.
    """
    field = scenario.config.field
    grid = scenario.grid
    width = math.degrees(grid.dtheta)
    inner, outer = _ring_radii_m(grid)
    cells: dict[tuple[int, int], list[list[list[float]]]] = {}
    features = []
    for row in frame.to_dict(orient="records"):
        key = (int(row["ring"]) - 1, int(row["sector"]) - 1)
        if key not in cells:
            ring, sector = key
            cells[key] = _cell_rings(field.centre_lon, field.centre_lat, float(inner[ring]),
                                     float(outer[ring]), sector * width, (sector + 1) * width)
        properties = {k: (int(v) if k in ("event", "ring", "sector") else float(v))
                      for k, v in row.items()}
        features.append({"type": "Feature", "properties": properties,
                         "geometry": {"type": "Polygon", "coordinates": cells[key]}})
    return {"type": "FeatureCollection", "features": features}


def write_prescription(out_dir: Path, scenario: Scenario,
                       events: Sequence[IrrigationEvent]) -> None:
    """Write ``prescription.csv``, ``prescription_speed.csv`` and ``prescription.geojson``
    atomically into ``out_dir`` (headers only and an empty FeatureCollection without events)."""
    frame = prescription_frame(scenario, events)
    atomic_write_csv(out_dir / "prescription.csv", frame, index=False, float_format="%.6g")
    atomic_write_csv(out_dir / "prescription_speed.csv", speed_frame(scenario, events),
                     index=False, float_format="%.6g")
    atomic_write_text(out_dir / "prescription.geojson",
                      json.dumps(prescription_geojson(scenario, frame)))
