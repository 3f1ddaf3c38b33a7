"""Shared small fixtures: a grid, a scenario file writer and small-model builders.

The writers and builders are session-scoped fixtures returning plain functions, so module-scoped
fixtures can use them to build one scenario or model per module.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from pyomo_irr.crop import get_crop
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.reduction import ReducedModel, split_by_layer
from pyomo_irr.richards import RichardsModel
from pyomo_irr.scheduler import HorizonScheduler, SchedulerSettings
from pyomo_irr.soil import SOILS, VanGenuchten

DATA = Path(__file__).resolve().parents[1] / "data"
CHAMPION_WEATHER = DATA / "weather" / "champion_climate.csv"

#: Soil names by layer for ``soil="layered"`` (repeating downwards).
LAYERED = ("loam", "sandy_clay_loam", "clay_loam")


def scenario_toml(*, days: int = 9, grid: tuple[int, int, int] = (3, 8, 6),
                  weather: Path | str = CHAMPION_WEATHER, dry: bool = True,
                  extra_toml: str = "") -> str:
    """A scenario on a 50 m × 0.30 m loam field under grass, root zone in layer 2, no plots.

    Parameters
    ----------
    days : int, default=9
        ``season_days``, from 2018-05-01.
    grid : (nr, ntheta, nz), default=(3, 8, 6)
        Rings, sectors and layers.
    weather : path or str, default=the Champion climate file
        The weather file as written into the config (a relative name is relative to the
        config file).
    dry : bool, default=True
        Constant ETo of 5 mm/day and no rain (``constant_eto_mm_per_day``, ``no_rain``).
    extra_toml : str, default=""
        Further sections, appended (sections other than field, soil, crop, weather, zone,
        output).
    """
    nr, ntheta, nz = grid
    dry_keys = "constant_eto_mm_per_day = 5.0\nno_rain = true\n" if dry else ""
    return (f"[field]\nradius_m = 50.0\ndepth_m = 0.30\nnr = {nr}\nntheta = {ntheta}\n"
            f"nz = {nz}\n[soil]\nuniform = \"loam\"\n[crop]\nname = \"grass\"\n"
            f"[weather]\nfile = \"{weather}\"\nseason_start = \"2018-05-01\"\n"
            f"season_days = {days}\n{dry_keys}[zone]\nroot_layers = [2]\n"
            f"[output]\nplots = false\n{extra_toml}")


def write_scenario_file(directory: Path, *, name: str = "scenario.toml", days: int = 9,
                        grid: tuple[int, int, int] = (3, 8, 6),
                        weather: Path | str = CHAMPION_WEATHER, dry: bool = True,
                        extra_toml: str = "") -> Path:
    """Write :func:`scenario_toml` to ``directory / name`` and return the path."""
    path = directory / name
    path.write_text(scenario_toml(days=days, grid=grid, weather=weather, dry=dry,
                                  extra_toml=extra_toml))
    return path


def richards_model(grid: CylindricalGrid, soil: str = "loam", crop: str | None = "grass",
                   bottom: str = "free_drainage", *, root_depth_m: float | None = None
                   ) -> RichardsModel:
    """A full model on ``grid``.

    ``soil`` is a soil name, ``"layered"`` (:data:`LAYERED` repeating by layer) or ``"mixed"``
    (the three soils scattered over the nodes, seed 1); ``crop`` a crop name or None (no
    uptake or evaporation).
    """
    soils: VanGenuchten | Sequence[VanGenuchten]
    if soil == "layered":
        soils = [SOILS[LAYERED[k % len(LAYERED)]] for k in grid.layer]
    elif soil == "mixed":
        picks = np.random.default_rng(1).integers(0, len(LAYERED), grid.n)
        soils = [SOILS[LAYERED[k]] for k in picks]
    else:
        soils = SOILS[soil]
    kwargs = {} if root_depth_m is None else {"root_depth_m": root_depth_m}
    plant = None if crop is None else get_crop(crop, **kwargs)
    return RichardsModel(grid, soils, crop=plant, bottom=bottom)


def ring_layer_reduced(model: RichardsModel) -> ReducedModel:
    """The reduced model with one cluster per (ring, layer): r = nr · nz."""
    return ReducedModel(model, split_by_layer(model.grid.ring, model.grid))


def ring_layer_scheduler(grid: tuple[int, int, int] = (3, 4, 4),
                         elements: tuple[int, int, int] = (3, 6, 3),
                         ensemble_members: int = 0) -> HorizonScheduler:
    """A horizon scheduler of uniform loam under grass, ``nr × ntheta × nz`` on a 50 m ×
    0.30 m field, one cluster per (ring, layer), root zone layer 2 (0-based 1);
    ``ensemble_members`` weather members (0: deterministic)."""
    nr, ntheta, nz = grid
    model = richards_model(CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=nr, ntheta=ntheta,
                                           nz=nz), "loam", "grass")
    return HorizonScheduler(ring_layer_reduced(model), None,
                            SchedulerSettings(output_layers=(1,), elements=elements,
                                              ensemble_members=ensemble_members))


@pytest.fixture(scope="session")
def make_scheduler() -> Callable[..., HorizonScheduler]:
    """:func:`ring_layer_scheduler`: ``make_scheduler(grid=(3, 4, 4), elements=(3, 6, 3),
    ensemble_members=0)``."""
    return ring_layer_scheduler


@pytest.fixture(scope="session")
def small_grid() -> CylindricalGrid:
    """A 3 ring × 8 sector × 4 layer grid (96 nodes) of a 50 m × 0.30 m field (shared: do not
    modify its arrays)."""
    return CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=8, nz=4)


@pytest.fixture(scope="session")
def write_scenario() -> Callable[..., Path]:
    """:func:`write_scenario_file`: ``write_scenario(directory, days=…, grid=…, …)``."""
    return write_scenario_file


@pytest.fixture(scope="session")
def make_model() -> Callable[..., RichardsModel]:
    """:func:`richards_model`: ``make_model(grid, soil="loam", crop="grass", bottom=…)``."""
    return richards_model


@pytest.fixture(scope="session")
def make_ring_layer_reduced() -> Callable[[RichardsModel], ReducedModel]:
    """:func:`ring_layer_reduced`: one cluster per (ring, layer) of a full model."""
    return ring_layer_reduced


#: The coarse field's baselines: a fixed calendar every 3 days, MAD at 40 % checked twice a day.
COARSE_BASELINES = """[initial]
head_m = -2.0
[baseline]
fixed_interval_days = 3.0
mad_fraction = 0.4
mad_check_h = 12.0
"""


@pytest.fixture(scope="session")
def coarse_config(write_scenario: Callable[..., Path]) -> Callable[..., Path]:
    """``coarse_config(directory, days=9, extra_toml="")``: the 144-node coarse field's config
    file, with :data:`COARSE_BASELINES`."""
    def write(directory: Path, days: int = 9, extra_toml: str = "") -> Path:
        return write_scenario(directory, name="coarse.toml", days=days,
                              extra_toml=COARSE_BASELINES + extra_toml)

    return write
