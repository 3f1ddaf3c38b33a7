"""Variable-rate prescriptions: read back and checked against the schedule and the geometry."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyproj import Geod

from pyomo_irr.cli import main
from pyomo_irr.config import load_config
from pyomo_irr.pivot import IrrigationEvent
from pyomo_irr.prescription import (
    MAX_VERTEX_SPACING_DEG,
    PRESCRIPTION_COLUMNS,
    SPEED_COLUMNS,
    prescription_frame,
    prescription_geojson,
    speed_frame,
)
from pyomo_irr.scenario import Scenario, build_scenario
from pyomo_irr.schedule import depth_columns

GEOD = Geod(ellps="WGS84")
DAY_S = 86400.0
U_MAX = 4e-7  # the config's default [pivot] u_max_m_per_s
EVENT_S = 24 * 3600.0


def _scenario(directory: Path, write_scenario: Callable[..., Path], **kwargs: object
              ) -> Scenario:
    return build_scenario(load_config(write_scenario(directory, **kwargs)))


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory,
             write_scenario: Callable[..., Path]) -> Scenario:
    """3 rings × 8 sectors, the default centre (Champion, NE)."""
    return _scenario(tmp_path_factory.mktemp("rx"), write_scenario)


#: Uniform at u_max; rings differing by more than the tolerance; a dry first ring.
EVENTS = [IrrigationEvent(0.0, EVENT_S, (U_MAX,) * 3),
          IrrigationEvent(3 * DAY_S, EVENT_S, (1e-7, 2e-7, 3e-7)),
          IrrigationEvent(6 * DAY_S, EVENT_S, (0.0, 1e-7, 1.02e-7))]


def _ring(coordinates: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(coordinates)
    return points[:, 0], points[:, 1]


def test_csv_rows_hold_each_rings_depth_and_percent_of_max(scenario: Scenario) -> None:
    frame = prescription_frame(scenario, EVENTS)
    assert list(frame.columns) == PRESCRIPTION_COLUMNS
    assert len(frame) == 3 * 3 * 8
    first = frame[frame.event == 1]
    assert np.allclose(first.depth_mm, U_MAX * EVENT_S * 1000.0)  # 34.56 mm
    assert np.allclose(first.percent_of_max_rate, 100.0)
    second = frame[frame.event == 2]
    assert np.allclose(second.groupby("ring").depth_mm.first(), [8.64, 17.28, 25.92])
    assert np.allclose(second.groupby("ring").percent_of_max_rate.first(), [25, 50, 75])
    assert (second.groupby("ring").depth_mm.nunique() == 1).all()  # one rate per ring
    assert np.allclose(frame.start_day.unique(), [0.0, 3.0, 6.0])
    assert np.allclose(frame.groupby("ring").outer_radius_m.first(), [50 / 3, 100 / 3, 50])
    # Sector 1 spans θ 0…45° counter-clockwise from east: bearings 45…90° clockwise from north.
    s1 = frame[(frame.sector == 1)].iloc[0]
    assert (s1.start_angle_deg, s1.end_angle_deg) == (45.0, 90.0)
    assert np.allclose((frame.end_angle_deg - frame.start_angle_deg) % 360.0, 45.0)


def test_speed_table_mean_depth_timer_and_zone_flag(scenario: Scenario) -> None:
    speed = speed_frame(scenario, EVENTS)
    assert list(speed.columns) == SPEED_COLUMNS
    assert len(speed) == 3 * 8
    by_event = speed.groupby("event")
    # Ring areas 1 : 3 : 5 for equal ring widths: the field mean is (d1 + 3 d2 + 5 d3) / 9.
    d2 = np.array([8.64, 17.28, 25.92])
    d3 = np.array([0.0, 8.64, 8.8128])
    expected = [34.56, d2 @ [1, 3, 5] / 9, d3 @ [1, 3, 5] / 9]
    assert np.allclose(by_event.depth_mm.first(), expected)
    assert np.allclose(speed.percent_timer, 100.0)  # every sector of an event alike
    assert by_event.needs_zone_control.first().tolist() == [False, True, True]
    assert np.allclose(by_event.ring_spread_mm.first(), [0.0, 17.28, 8.8128])


def test_zone_flag_tolerance_is_relative_to_the_mean_or_half_a_millimetre(
        scenario: Scenario) -> None:
    within = IrrigationEvent(0.0, EVENT_S, (2.0e-7, 2.1e-7, 2.0e-7))  # 5 % apart
    beyond = IrrigationEvent(0.0, EVENT_S, (2.0e-7, 2.6e-7, 2.0e-7))  # 30 % apart
    tiny = IrrigationEvent(0.0, EVENT_S, (1e-9, 4e-9, 1e-9))  # 0.26 mm apart
    flags = [bool(speed_frame(scenario, [e]).needs_zone_control.iloc[0])
             for e in (within, beyond, tiny)]
    assert flags == [False, True, False]


def test_geojson_polygons_closed_ccw_fine_arcs_and_cover_the_field(scenario: Scenario) -> None:
    frame = prescription_frame(scenario, EVENTS)
    collection = json.loads(json.dumps(prescription_geojson(scenario, frame)))
    assert collection["type"] == "FeatureCollection"
    features = collection["features"]
    assert len(features) == len(frame)
    lon0, lat0 = scenario.config.field.centre_lon, scenario.config.field.centre_lat
    assert (lon0, lat0) == (-101.7, 40.5)
    area_by_event: dict[int, float] = {}
    for feature, row in zip(features, frame.to_dict(orient="records"), strict=True):
        assert feature["type"] == "Feature"
        assert feature["properties"] == pytest.approx(row)
        geometry = feature["geometry"]
        assert geometry["type"] == "Polygon" and len(geometry["coordinates"]) == 1
        exterior = geometry["coordinates"][0]
        assert exterior[0] == exterior[-1]
        lon, lat = _ring(exterior)
        # [longitude, latitude] order: the field is 50 m around (-101.7, 40.5).
        assert np.all(np.abs(lon - lon0) < 1e-3) and np.all(np.abs(lat - lat0) < 1e-3)
        shoelace = np.sum(lon[:-1] * lat[1:] - lon[1:] * lat[:-1])
        assert shoelace > 0  # counter-clockwise exterior
        az, _, dist = GEOD.inv(np.full(lon.size, lon0), np.full(lon.size, lat0), lon, lat)
        r_in, r_out = row["inner_radius_m"], row["outer_radius_m"]
        on_arc = np.isclose(dist, r_out, atol=1e-3) | ((r_in > 0) & np.isclose(dist, r_in,
                                                                               atol=1e-3))
        assert np.all(on_arc | (dist < 1e-3))  # vertices on the arcs or at the centre
        same_arc = np.isclose(dist[1:], dist[:-1], atol=1e-3) & (dist[1:] > 1e-3)
        step = np.abs((np.diff(az) + 180.0) % 360.0 - 180.0)
        assert np.all(step[same_arc] <= MAX_VERTEX_SPACING_DEG + 1e-6)
        # Its arc runs between the sector's bearings.
        span = (az[on_arc & (dist > 1e-3)] - row["start_angle_deg"]) % 360.0
        assert np.all((span < 45.0 + 1e-3) | (span > 360.0 - 1e-3))  # to the rounding
        area, _ = GEOD.polygon_area_perimeter(lon, lat)
        cell = 0.5 * (r_out**2 - r_in**2) * math.radians(45.0)
        assert area == pytest.approx(cell, rel=2e-3)
        area_by_event[row["event"]] = area_by_event.get(row["event"], 0.0) + area
    field_area = math.pi * 50.0**2
    for area in area_by_event.values():
        assert area == pytest.approx(field_area, rel=5e-3)


def test_one_sector_annulus_has_a_clockwise_hole_and_a_chosen_centre(
        tmp_path: Path, write_scenario: Callable[..., Path]) -> None:
    path = write_scenario(tmp_path, grid=(2, 1, 4))
    text = path.read_text().replace("[field]\n", "[field]\ncentre_lon = 10.0\n"
                                    "centre_lat = -30.0\n")
    path.write_text(text)
    scenario = build_scenario(load_config(path))
    event = IrrigationEvent(0.0, EVENT_S, (U_MAX, U_MAX / 2))
    features = prescription_geojson(scenario, prescription_frame(scenario, [event]))["features"]
    assert len(features) == 2
    total = 0.0
    for feature in features:
        rings = feature["geometry"]["coordinates"]
        for k, ring in enumerate(rings):
            assert ring[0] == ring[-1]
            lon, lat = _ring(ring)
            assert np.all(np.abs(lon - 10.0) < 1e-3) and np.all(np.abs(lat + 30.0) < 1e-3)
            area, _ = GEOD.polygon_area_perimeter(lon, lat)
            assert (area > 0) == (k == 0)  # exterior counter-clockwise, hole clockwise
            total += area
        assert len(rings) == (1 if feature["properties"]["ring"] == 1 else 2)
    assert total == pytest.approx(math.pi * 50.0**2, rel=5e-3)


def test_season_writes_prescription_matching_the_schedule(
        tmp_path: Path, write_scenario: Callable[..., Path]) -> None:
    config = write_scenario(tmp_path, days=8, grid=(3, 4, 4))
    assert main(["season", str(config), "--out", str(tmp_path / "out"), "--baseline", "fixed",
                 "-q"]) == 0
    out = tmp_path / "out"
    schedule = pd.read_csv(out / "schedule.csv")
    rx = pd.read_csv(out / "prescription.csv")
    assert len(schedule) == 2 and len(rx) == 2 * 3 * 4
    for ring, column in enumerate(depth_columns(3), start=1):
        depths = rx[rx.ring == ring].groupby("event").depth_mm
        assert (depths.nunique() == 1).all()
        assert depths.first().tolist() == schedule[column].tolist()  # same digits
    assert rx.groupby("event").start_day.first().tolist() == schedule.start_day.tolist()
    speed = pd.read_csv(out / "prescription_speed.csv")
    assert len(speed) == 2 * 4 and not speed.needs_zone_control.any()
    geojson = json.loads((out / "prescription.geojson").read_text())
    assert len(geojson["features"]) == len(rx)


def test_season_without_events_writes_headers_and_an_empty_collection(
        tmp_path: Path, write_scenario: Callable[..., Path]) -> None:
    config = write_scenario(tmp_path, days=1, grid=(2, 4, 4),
                            extra_toml="[initial]\nhead_m = -0.6\n")
    out = tmp_path / "out"
    assert main(["season", str(config), "--out", str(out), "--baseline", "mad", "-q"]) == 0
    assert pd.read_csv(out / "schedule.csv").empty
    rx = pd.read_csv(out / "prescription.csv")
    assert rx.empty and list(rx.columns) == PRESCRIPTION_COLUMNS
    speed = pd.read_csv(out / "prescription_speed.csv")
    assert speed.empty and list(speed.columns) == SPEED_COLUMNS
    assert json.loads((out / "prescription.geojson").read_text()) == {
        "type": "FeatureCollection", "features": []}
