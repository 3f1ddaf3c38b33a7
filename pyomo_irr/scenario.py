"""Assembly of a scenario: the one field model that simulator, reducer and scheduler share.

:func:`build_scenario` turns a validated :class:`~pyomo_irr.config.ScenarioConfig` into a
:class:`Scenario`: the grid, the per-node soils (uniform or kriged from samples), the crop, the
Richards model, the pivot, the season's weather table and its daily forcing, the initial heads
and the zones. Everything downstream takes this object (do-mpc's "one model, several users").
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pyomo_irr.config import (
    HorizonConfig,
    PivotConfig,
    ScenarioConfig,
    SimulationConfig,
    WeightsConfig,
    ZoneConfig,
)
from pyomo_irr.crop import Crop, get_crop
from pyomo_irr.errors import InputError
from pyomo_irr.forcing import Forcing
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.kriging import krige_soil_parameters, load_soil_samples
from pyomo_irr.pivot import Pivot
from pyomo_irr.richards import RichardsModel
from pyomo_irr.simulate import SimulationSettings
from pyomo_irr.soil import VanGenuchten, get_soil
from pyomo_irr.units import SECONDS_PER_DAY, SECONDS_PER_HOUR
from pyomo_irr.weather import load_weather

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from pyomo_irr.reduction.study import ReductionSettings
    from pyomo_irr.scheduler.settings import SchedulerSettings

KRIGED_SIGNIFICANT_DIGITS = 3
"""Kriged parameters are rounded to this many digits so that similar nodes share one soil."""


# -- config -> settings: the one mapping of each settings object -----------------------------
def irrigation_duration_s(horizon: HorizonConfig, pivot: PivotConfig) -> float:
    """Duration of one irrigation event (s): ``irrigation_revolutions`` × ``revolution_h``."""
    return horizon.irrigation_revolutions * pivot.revolution_h * SECONDS_PER_HOUR


def scheduler_fields(horizon: HorizonConfig, weights: WeightsConfig, pivot: PivotConfig,
                     zone: ZoneConfig, season_days: int,
                     ensemble_members: int) -> dict[str, Any]:
    """The :class:`~pyomo_irr.scheduler.SchedulerSettings` fields a config decides.

    The conservative zone is imposed and the actual one reported; root layers become 0-based.
    Applied to the sections' declared defaults, this gives the settings' own defaults.
    """
    return dict(
        irrigation_s=irrigation_duration_s(horizon, pivot),
        t_lb_s=horizon.t_min_h * SECONDS_PER_HOUR,
        t_ub_s=horizon.t_max_days * SECONDS_PER_DAY,
        elements=tuple(horizon.elements),
        collocation_points=horizon.collocation_points,
        scheme=horizon.scheme,
        weight_yield=weights.yield_, weight_water=weights.water, weight_time=weights.time,
        weight_lower=weights.lower, weight_upper=weights.upper, weight_actual=weights.actual,
        zone_m=tuple(zone.conservative_m), report_zone_m=tuple(zone.actual_m),
        u_min_m_per_s=pivot.u_min_m_per_s, u_max_m_per_s=pivot.u_max_m_per_s,
        output_layers=tuple(k - 1 for k in zone.root_layers),
        season_s=season_days * SECONDS_PER_DAY,
        ensemble_members=ensemble_members,
    )


def scheduler_settings(config: ScenarioConfig, **overrides: Any) -> SchedulerSettings:
    """The horizon problem's settings from a config; ``overrides`` replace any field."""
    from pyomo_irr.scheduler.settings import SchedulerSettings

    values = scheduler_fields(config.horizon, config.weights, config.pivot, config.zone,
                              config.weather.season_days, config.weather.ensemble_members)
    values.update(overrides)
    return SchedulerSettings(**values)


def simulation_fields(simulation: SimulationConfig) -> dict[str, Any]:
    """The :class:`~pyomo_irr.simulate.SimulationSettings` fields a config decides."""
    return dict(rtol=simulation.rtol, atol_m=simulation.atol_m,
                max_ponding_m=simulation.max_ponding_m,
                multirate_sync_s=simulation.multirate_sync_s)


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs, built once from a config.

    Attributes
    ----------
    config : ScenarioConfig
    grid : CylindricalGrid
    crop : Crop
    model : RichardsModel
        The full-order field model (the plant).
    pivot : Pivot
    weather : pandas.DataFrame
        The whole weather table (history for climatology included), with the config's
        constant-ETo and no-rain options applied.
    forcing : Forcing
        Daily forcing of the season (day 0 = ``config.weather.season_start``).
    h0_m : ndarray, shape (n,)
        Initial heads (m).
    root_layers : tuple of int
        0-based layers of the root zone.
    """

    config: ScenarioConfig
    grid: CylindricalGrid
    crop: Crop
    model: RichardsModel
    pivot: Pivot
    weather: pd.DataFrame
    forcing: Forcing
    h0_m: NDArray[np.float64]
    root_layers: tuple[int, ...]

    @property
    def season_start(self) -> pd.Timestamp:
        """First day of the season."""
        return pd.Timestamp(self.config.weather.season_start)

    @property
    def season_s(self) -> float:
        """Season length (s)."""
        return self.config.weather.season_days * SECONDS_PER_DAY

    @property
    def irrigation_s(self) -> float:
        """Duration of one irrigation event (s), whole revolutions of the pivot."""
        return irrigation_duration_s(self.config.horizon, self.config.pivot)

    def simulation_settings(self) -> SimulationSettings:
        """The plant integrator's settings from the config's ``[simulation]`` section."""
        return SimulationSettings(**simulation_fields(self.config.simulation))

    def scheduler_settings(self, **overrides: Any) -> SchedulerSettings:
        """The horizon problem's settings (:func:`scheduler_settings` of the config)."""
        return scheduler_settings(self.config, **overrides)

    def reduction_settings(self) -> ReductionSettings:
        """The reduction's snapshot cases and clustering, from the ``[reduction]`` section.

        Training cases cover the operating range: two runs from ``snapshot_head_m`` for
        ``snapshot_days`` under revolution-averaged ring inputs of ``snapshot_ring_profile``
        (resampled to the field's rings) and of 1 − profile, times the top input
        ``snapshot_u_m_per_s`` (default the pivot's ``u_max``), so that every ring sees 0 … top;
        the input stops half-way and the soil dries down; the season's mean transpiration
        and evaporation throughout. The top is capped at
        :data:`~pyomo_irr.reduction.build.SNAPSHOT_KS_FRACTION` × the field's smallest
        surface Ks: the snapshot runs have no ponding (revolution-averaged inputs stay below
        Ks, DESIGN §3). Test case of the sweep: the first run from the season's initial head.
        Clustering of ``cluster_quantity``: the config's distance threshold (a fixed choice,
        added to the feature's sweep), layer a key when ``split_layers`` is set, ring a key in
        every layer from the surface down to the deepest root layer (the layers water reaches
        within a horizon) and, below it, the keys of ``deep_key`` (default ring and layer).
        The POD baseline is in the sweep.
        """
        from pyomo_irr.reduction.build import SNAPSHOT_KS_FRACTION
        from pyomo_irr.reduction.study import ReductionCase, ReductionSettings

        config = self.config.reduction
        grid = self.grid
        profile = np.interp(np.linspace(0.0, 1.0, grid.nr),
                            np.linspace(0.0, 1.0, len(config.snapshot_ring_profile)),
                            config.snapshot_ring_profile)
        top = (self.config.pivot.u_max_m_per_s if config.snapshot_u_m_per_s is None
               else config.snapshot_u_m_per_s)
        ks_min = float(self.model.saturated_conductivity()[grid.surface_nodes].min())
        u_top = min(top, SNAPSHOT_KS_FRACTION * ks_min)
        if u_top < top:
            log.warning("snapshot flux capped at %.1f x the smallest surface Ks (no ponding "
                        "in the snapshot run): %.3g m/s", SNAPSHOT_KS_FRACTION, u_top)
        train = tuple(
            ReductionCase(h0_m=config.snapshot_head_m,
                          u_m_per_s=tuple(float(u) for u in u_top * fractions),
                          days=config.snapshot_days,
                          tp_m_per_s=float(np.mean(self.forcing.tp_m_per_s)),
                          ev_m_per_s=float(np.mean(self.forcing.ev_m_per_s)),
                          input_off_days=0.5 * config.snapshot_days)
            for fractions in (profile, 1.0 - profile))
        return ReductionSettings(
            train_cases=train,
            test_case=replace(train[0], h0_m=self.config.initial.head_m),
            split_layers=config.split_layers,
            ring_layers=tuple(range(max(self.root_layers) + 1)),
            deep_key=config.deep_key,
            soil_layers=self._soil_key_layers(config.soil_key),
            quantity=config.cluster_quantity,
            threshold=config.distance_threshold,
            pod=True,
        )

    def _soil_key_layers(self, soil_key: str) -> tuple[int, ...]:
        """0-based layers in which the soil class is a clustering key (``[reduction]
        soil_key``)."""
        return {"root": tuple(self.root_layers),
                "surface": tuple(range(max(self.root_layers) + 1)),
                "all": tuple(range(self.grid.nz)), "none": ()}[soil_key]

    def root_nodes(self) -> NDArray[np.int64]:
        """State indices of the root-zone layers."""
        return np.concatenate([self.grid.layer_nodes(k) for k in self.root_layers])

    def describe(self) -> str:
        """A few lines for people: field, soils, crop and weather."""
        g, c = self.grid, self.config
        soils = self.model.soil.soils
        w = self.weather.loc[self.season_start:].iloc[: c.weather.season_days]
        lines = [
            f"field: radius {g.radius_m:g} m, depth {g.depth_m:g} m, grid {g.nr}x{g.ntheta}x"
            f"{g.nz} = {g.n} nodes",
            f"soils: {len(soils)} distinct"
            + (f" ({c.soil.uniform})" if c.soil.uniform else f" kriged from {c.soil.samples}")
            + f", Ks {min(s.Ks for s in soils):.3g}-{max(s.Ks for s in soils):.3g} m/s",
            f"crop: {self.crop.name}, root depth {self.crop.root_depth_m:g} m, "
            f"root layers {[k + 1 for k in self.root_layers]} (1-based)",
            f"weather: {c.weather.file.name}, season {self.season_start.date()} + "
            f"{c.weather.season_days} days, ETo {w['eto_mm'].mean():.2f} mm/day mean, "
            f"rain {w['rain_mm'].sum():.0f} mm",
            f"pivot: {c.pivot.revolution_h:g} h per revolution, "
            f"u in [{c.pivot.u_min_m_per_s:g}, {c.pivot.u_max_m_per_s:g}] m/s per sprinkler",
            f"zone: actual {list(c.zone.actual_m)} m, conservative {list(c.zone.conservative_m)} m",
        ]
        return "\n".join(lines)


def field_soils(config: ScenarioConfig, grid: CylindricalGrid) -> VanGenuchten | list[VanGenuchten]:
    """The uniform soil, or one kriged soil per node (in plan: uniform with depth), optionally
    grouped into ``[soil] n_classes`` classes."""
    if config.soil.uniform is not None:
        return get_soil(config.soil.uniform)
    assert config.soil.samples is not None
    samples = load_soil_samples(config.soil.samples, field_radius_m=grid.radius_m)
    x = grid.r * np.cos(grid.theta)
    y = grid.r * np.sin(grid.theta)
    kriged = krige_soil_parameters(samples, x, y, -grid.z,
                                   variogram_model=config.soil.variogram_model)
    if config.soil.n_classes is not None:
        return kriged.to_soil_classes(config.soil.n_classes,
                                      source=f"{config.source_path} [soil]")
    return kriged.to_soil_list(significant_digits=KRIGED_SIGNIFICANT_DIGITS)


def season_weather(config: ScenarioConfig) -> pd.DataFrame:
    """The weather table with the config's overrides, checked to cover the season."""
    w = config.weather
    weather = load_weather(w.file, latitude_deg=w.latitude_deg, elevation_m=w.elevation_m,
                           wind_height_m=w.wind_height_m)
    if w.constant_eto_mm_per_day is not None:
        weather = weather.assign(eto_mm=w.constant_eto_mm_per_day)
    if w.no_rain:
        weather = weather.assign(rain_mm=0.0)
    start = pd.Timestamp(w.season_start)
    end = start + pd.Timedelta(days=w.season_days - 1)
    if start < weather.index[0] or end > weather.index[-1]:
        raise InputError(
            f"season {start.date()} to {end.date()} is not covered by the weather "
            f"({weather.index[0].date()} to {weather.index[-1].date()})",
            source=w.file, column="season_start/season_days")
    return weather


def build_scenario(config: ScenarioConfig) -> Scenario:
    """Build the field model and its inputs from a validated config."""
    f = config.field
    grid = CylindricalGrid(radius_m=f.radius_m, depth_m=f.depth_m, nr=f.nr, ntheta=f.ntheta,
                           nz=f.nz)
    crop = get_crop(config.crop.name, root_depth_m=config.crop.root_depth_m)
    model = RichardsModel(grid, field_soils(config, grid), crop=crop,
                          specific_storage_per_m=config.simulation.specific_storage_per_m)
    weather = season_weather(config)
    start = pd.Timestamp(config.weather.season_start)
    season = weather.loc[start:].iloc[: config.weather.season_days]
    return Scenario(
        config=config,
        grid=grid,
        crop=crop,
        model=model,
        pivot=Pivot(grid, revolution_s=config.pivot.revolution_h * SECONDS_PER_HOUR),
        weather=weather,
        forcing=Forcing.from_weather(season, crop),
        h0_m=np.full(grid.n, config.initial.head_m),
        root_layers=tuple(k - 1 for k in config.zone.root_layers),
    )
