"""Scenario configuration: a TOML file validated into frozen dataclasses.

A scenario file has the sections ``[field]``, ``[soil]``, ``[crop]`` and ``[weather]`` (required)
and ``[initial]``, ``[pivot]``, ``[zone]``, ``[weights]``, ``[horizon]``, ``[reduction]``,
``[simulation]``, ``[output]`` (optional; defaults below). Every key is declared once, with its
type, default, unit, bounds and description, in the field metadata of the section dataclasses;
the loader, the class docstrings and :func:`schema_table` are all generated from that one
declaration. Units are SI unless the key's name says otherwise (``_h``, ``_days``,
``_mm_per_day``). Paths are relative to the directory of the config file.

Any unknown section or key, wrong type, out-of-range value or missing file raises
:class:`~pyomo_irr.errors.InputError` naming the file, the section and the key. Per-run changes
are made with :func:`dataclasses.replace`, which returns a copy.

Example
-------
>>> cfg = load_config("runs/scenario1.toml")  # doctest: +SKIP
>>> cfg.pivot.u_max_m_per_s, cfg.weather.season_start  # doctest: +SKIP
(4e-07, datetime.date(2018, 5, 1))
"""

from __future__ import annotations

import datetime as dt
import math
import os
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from pyomo_irr.errors import InputError
from pyomo_irr.io import require_file, suggest
from pyomo_irr.units import HOURS_PER_DAY

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "BaselineConfig",
    "ClosedLoopConfig",
    "CropConfig",
    "FieldConfig",
    "HorizonConfig",
    "InitialConfig",
    "OutputConfig",
    "PivotConfig",
    "ReductionConfig",
    "ScenarioConfig",
    "SimulationConfig",
    "SoilConfig",
    "WeatherConfig",
    "WeightsConfig",
    "ZoneConfig",
    "declared_default",
    "load_config",
    "with_overrides",
    "schema_table",
]

#: Values of ``[reduction] soil_key``: where the soil class is a clustering key.
SOIL_KEYS = ("root", "surface", "all", "none")

#: Upper plausibility bound on water fluxes (m/s): 1e-4 m/s = 360 mm/h; catches mm/h given as m/s.
_MAX_FLUX_M_PER_S = 1e-4


# --------------------------------------------------------------------------------------------
# Key declarations


def _key(
    default: Any = MISSING,
    *,
    kind: str,
    doc: str,
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    choices: tuple[str, ...] | Callable[[], tuple[str, ...]] | None = None,
    length: int | None = None,
    name: str | None = None,
) -> Any:
    """Declare one config key as a dataclass field.

    Parameters
    ----------
    default : object, optional
        Default value; absent means the key is required. ``None`` means optional, no value.
    kind : {"float", "int", "bool", "str", "date", "path", "floats", "ints"}
        Value type; "floats"/"ints" are arrays (stored as tuples), "path" a file that must exist.
    doc : str
        Description.
    unit : str, default=""
        Unit shown in docs and messages.
    low, high : float, optional
        Inclusive bounds (``low`` exclusive if ``low_open``), applied to each array element.
    choices : tuple of str or callable returning one, optional
        Allowed string values (a callable is evaluated lazily, for names owned by other modules).
    length : int, optional
        Required array length.
    name : str, optional
        TOML key when it differs from the field name (``yield`` is a Python keyword).
    """
    meta = {
        "kind": kind,
        "doc": doc,
        "unit": unit,
        "low": low,
        "high": high,
        "low_open": low_open,
        "choices": choices,
        "length": length,
        "name": name,
    }
    return field(default=default, metadata=meta)


def declared_default(section: type, name: str) -> Any:
    """The declared default of key ``name`` (field name) of a section dataclass."""
    for f in fields(section):
        if f.name == name:
            if f.default is MISSING:
                raise KeyError(f"{section.__name__}.{name} has no default")
            return f.default
    raise KeyError(f"{section.__name__} has no key {name!r}")


def _toml_name(f: Any) -> str:
    """The TOML key of a dataclass field."""
    return f.metadata["name"] or f.name


def _documented(cls: type) -> type:
    """Class decorator: append the section's keys, generated from the metadata, to its docstring."""
    lines = ["", "    Attributes", "    ----------"]
    for f in fields(cls):
        meta = f.metadata
        unit = f" ({meta['unit']})" if meta["unit"] else ""
        default = "required" if f.default is MISSING else f"default={f.default!r}"
        key = "" if _toml_name(f) == f.name else f"TOML key ``{_toml_name(f)}``: "
        lines.append(f"    {f.name} : {meta['kind']}, {default}")
        lines.append(f"        {key}{meta['doc']}{unit}.")
    cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + "\n".join(lines) + "\n"
    return cls


def _soil_names() -> tuple[str, ...]:
    from pyomo_irr.soil import SOILS

    return tuple(SOILS)


def _crop_names() -> tuple[str, ...]:
    from pyomo_irr.crop import load_crops

    return tuple(load_crops())


def _variogram_names() -> tuple[str, ...]:
    from pyomo_irr.kriging import VARIOGRAM_MODELS

    return tuple(VARIOGRAM_MODELS)


# --------------------------------------------------------------------------------------------
# Sections


@_documented
@dataclass(frozen=True)
class FieldConfig:
    """Geometry and grid of the cylindrical field (DESIGN §2)."""

    radius_m: float = _key(50.0, kind="float", doc="field radius", unit="m", low=0.0,
                           low_open=True, high=2000.0)
    depth_m: float = _key(0.30, kind="float", doc="modelled soil depth", unit="m", low=0.0,
                          low_open=True, high=10.0)
    nr: int = _key(5, kind="int", doc="number of rings (radial cells)", low=1)
    ntheta: int = _key(64, kind="int", doc="number of sectors (azimuthal cells)", low=1)
    nz: int = _key(6, kind="int", doc="number of layers (axial cells)", low=1)
    centre_lon: float = _key(-101.7, kind="float", doc="longitude of the pivot point, WGS84, "
                             "for prescription.geojson (default: a placeholder, the Champion "
                             "NE weather station's town)", unit="degrees east", low=-180.0,
                             high=180.0)
    centre_lat: float = _key(40.5, kind="float", doc="latitude of the pivot point, WGS84, for "
                             "prescription.geojson (default: a placeholder, as centre_lon)",
                             unit="degrees north", low=-89.0, high=89.0)


@_documented
@dataclass(frozen=True)
class SoilConfig:
    """Soil of the field: one reference soil everywhere, or samples kriged over the field."""

    uniform: str | None = _key(None, kind="str", doc="reference soil name for a uniform field",
                               choices=_soil_names)
    samples: Path | None = _key(None, kind="path", doc="soil-sample CSV to krige "
                                "(see docs/inputs.md)")
    variogram_model: str = _key("spherical", kind="str", doc="variogram model for kriging",
                                choices=_variogram_names)
    n_classes: int | None = _key(None, kind="int", doc="group the kriged parameters into this "
                                 "many soil classes (k-means); default: point-wise parameters",
                                 low=1)


@_documented
@dataclass(frozen=True)
class CropConfig:
    """The crop (from the package's crops.toml)."""

    name: str = _key(kind="str", doc="crop name", choices=_crop_names)
    root_depth_m: float | None = _key(None, kind="float", doc="override of the rooting depth",
                                      unit="m", low=0.0, low_open=True, high=10.0)


@_documented
@dataclass(frozen=True)
class WeatherConfig:
    """Weather file, season and forecast settings (DESIGN §6)."""

    file: Path = _key(kind="path", doc="daily weather CSV (see docs/inputs.md)")
    season_start: dt.date = _key(kind="date", doc="first day of the season, YYYY-MM-DD")
    season_days: int = _key(100, kind="int", doc="season length", unit="days", low=1)
    constant_eto_mm_per_day: float | None = _key(
        None, kind="float", doc="replace ETo by this constant", unit="mm/day", low=0.0, high=30.0
    )
    no_rain: bool = _key(False, kind="bool", doc="set rain to zero")
    forecast_days: int = _key(7, kind="int", doc="days of accurate forecast; the optimiser "
                              "decides again at least this often", unit="days", low=1)
    forecast_noise_rel: float = _key(0.0, kind="float", doc="relative std of forecast noise on "
                                     "ETo and rain", low=0.0)
    ensemble_members: int = _key(0, kind="int", doc="weather members the optimiser plans "
                                 "against: member k takes the forecast days, then the same "
                                 "calendar days of the k-th year before the season from the "
                                 "weather file; 0 plans against the forecast then climatology",
                                 low=0)
    member_forecast_spread_rel: float = _key(
        0.0, kind="float", doc="s: ensemble members 2 to N see the forecast days drier or "
        "wetter, ETo times 1 + s z and rain times 1 - s z, z from +1 (member 2, the driest) to "
        "-1 (member N) evenly; member 1 keeps the forecast; 0 gives every member the same "
        "forecast days", low=0.0, high=1.0)
    latitude_deg: float | None = _key(None, kind="float", doc="station latitude (for ETo)",
                                      unit="degrees north", low=-90.0, high=90.0)
    elevation_m: float | None = _key(None, kind="float", doc="station elevation (for ETo)",
                                     unit="m", low=-500.0, high=9000.0)
    wind_height_m: float = _key(2.0, kind="float", doc="wind-sensor height", unit="m", low=0.1,
                                low_open=True)


@_documented
@dataclass(frozen=True)
class InitialConfig:
    """Initial state of the field."""

    head_m: float = _key(-2.0, kind="float", doc="uniform initial pressure head", unit="m",
                         low=-1000.0, high=0.0)


@_documented
@dataclass(frozen=True)
class PivotConfig:
    """Centre pivot and the bounds on its revolution-averaged application rates (DESIGN §3)."""

    revolution_h: float = _key(8.0, kind="float", doc="time of one revolution", unit="h",
                               low=0.0, low_open=True, high=1000.0)
    n_sprinklers: int | None = _key(None, kind="int", doc="sprinklers on the arm; must equal "
                                    "field.nr (default: field.nr)", low=1)
    u_min_m_per_s: float = _key(0.0, kind="float", doc="lower bound on each sprinkler's rate",
                                unit="m/s", low=0.0, high=_MAX_FLUX_M_PER_S)
    u_max_m_per_s: float = _key(4e-7, kind="float", doc="upper bound on each sprinkler's rate",
                                unit="m/s", low=0.0, low_open=True, high=_MAX_FLUX_M_PER_S)


@_documented
@dataclass(frozen=True)
class ZoneConfig:
    """Root layers and the stress-free zones of their pressure head (DESIGN §5)."""

    root_layers: tuple[int, ...] = _key((2,), kind="ints", doc="root layers, 1-based, 1 = top",
                                        low=1)
    actual_m: tuple[float, ...] = _key((-3.1, -0.25), kind="floats", doc="[lower, upper] head "
                                       "of the actual stress-free zone", unit="m", length=2)
    conservative_m: tuple[float, ...] = _key((-2.8, -1.0), kind="floats", doc="[lower, upper] "
                                             "head of the conservative zone, inside the actual "
                                             "one", unit="m", length=2)


@_documented
@dataclass(frozen=True)
class WeightsConfig:
    """Objective weights Qy, Qu, QT, Q_r, Q̄r, Q_a (DESIGN §5); all ≥ 0."""

    yield_: float = _key(1.0, kind="float", doc="weight of the squared yield deficiency",
                         low=0.0, name="yield")
    water: float = _key(1.0, kind="float", doc="weight of the applied water", low=0.0)
    time: float = _key(1.0, kind="float", doc="weight of the dry-down duration", low=0.0)
    lower: float = _key(100.0, kind="float", doc="weight of slack below the conservative zone",
                        low=0.0)
    upper: float = _key(1.0, kind="float", doc="weight of slack above the conservative zone",
                        low=0.0)
    actual: float = _key(1e4, kind="float", doc="weight of slack below the actual zone (the "
                         "highest priority)", low=0.0)


@_documented
@dataclass(frozen=True)
class HorizonConfig:
    """The three-segment horizon problem and its collocation (DESIGN §5)."""

    irrigation_revolutions: int = _key(3, kind="int", doc="revolutions in the irrigation "
                                       "segment", low=1)
    t_min_h: float = _key(0.5, kind="float", doc="lower bound of the dry-down duration T",
                          unit="h", low=0.0, low_open=True)
    t_max_days: float = _key(16.0, kind="float", doc="upper bound of the dry-down duration T",
                             unit="days", low=0.0, low_open=True)
    elements: tuple[int, ...] = _key((4, 8, 4), kind="ints", doc="finite elements per segment",
                                     low=1, length=3)
    collocation_points: int = _key(2, kind="int", doc="collocation points per element", low=1)
    scheme: str = _key("radau", kind="str", doc="pyomo.dae collocation scheme",
                       choices=("radau", "legendre"))


@_documented
@dataclass(frozen=True)
class ReductionConfig:
    """Snapshot simulation and clustering for the reduced model (DESIGN §4)."""

    distance_threshold: float = _key(30.0, kind="float", doc="agglomerative-clustering "
                                     "distance threshold (units of cluster_quantity x "
                                     "sqrt(snapshots))", low=0.0, low_open=True)
    snapshot_head_m: float = _key(-4.0, kind="float", doc="initial head of the snapshot runs",
                                  unit="m", low=-1000.0, high=0.0)
    snapshot_u_m_per_s: float | None = _key(None, kind="float", doc="top of the snapshot runs' "
                                            "input range (default: the pivot's u_max)",
                                            unit="m/s", low=0.0, high=_MAX_FLUX_M_PER_S)
    snapshot_days: float = _key(20.0, kind="float", doc="length of each snapshot run; the "
                                "input stops half-way (dry-down)", unit="days", low=0.0,
                                low_open=True)
    cluster_quantity: str = _key("head", kind="str", doc="state whose trajectories are "
                                 "clustered", choices=("head", "theta", "log_suction"))
    snapshot_ring_profile: tuple[float, ...] = _key(
        (1.0, 0.75, 0.5, 0.25, 0.0), kind="floats", doc="input of each ring in the first "
        "snapshot run as a fraction of snapshot_u_m_per_s; the second run has 1 - fraction, so "
        "every ring sees the range; resampled to field.nr rings", low=0.0, high=1.0)
    split_layers: bool = _key(True, kind="bool", doc="layer is a clustering key, so each reduced "
                              "state lies in one layer (zone constraints then mean a layer)")
    split_rings: bool | None = _key(None, kind="bool", doc="deprecated and ignored: ring is "
                                    "always a clustering key in every layer "
                                    "(docs/reduction.md)")
    deep_key: str = _key("ring_layer", kind="str", doc="clustering key below the root zone: "
                         "ring and layer, layer only (clusters may span rings), or ring only "
                         "(a ring's deep layers may merge)", choices=("ring_layer", "layer",
                                                                      "ring"))
    soil_key: str = _key("root", kind="str", doc="layers in which the soil class is a "
                         "clustering key: the root layers (each root-zone state lies in one "
                         "soil, so its zone constraint holds for every node of it), the "
                         "layers from the surface through the root layers (the water a "
                         "sprinkler applies reaches the root-zone states of the soil it falls "
                         "on), all layers (no state spans soils: on a field of soil classes "
                         "the exact lumping of equivalent nodes) or none", choices=SOIL_KEYS)

    def __post_init__(self) -> None:
        if self.split_rings is not None:
            warnings.warn("[reduction] split_rings is deprecated and ignored: ring is always a "
                          "clustering key in every layer",
                          DeprecationWarning, stacklevel=2)


@_documented
@dataclass(frozen=True)
class ClosedLoopConfig:
    """Receding-horizon season settings (DESIGN §6)."""

    measurement_noise_m: float = _key(0.0, kind="float", doc="std of the noise added to the "
                                      "measured heads (the sensors' accuracy, which the "
                                      "measured margins discount)", unit="m", low=0.0)
    seed: int = _key(0, kind="int", doc="seed of forecast and measurement noise", low=0)
    fallback_check_h: float = _key(24.0, kind="float", doc="after a failed solve, hours until "
                                   "the next decision", unit="h", low=0.0, low_open=True)
    min_event_depth_mm: float = _key(1.0, kind="float", doc="planned depths below this are no "
                                     "irrigation: a pivot run is not worth less than the "
                                     "canopy holds (about 1 mm)", unit="mm", low=0.0)
    measured_margins: bool = _key(True, kind="bool", doc="hold each root-zone cluster above "
                                  "the stress threshold by its measured margins: the spread "
                                  "to its driest node everywhere, and, where the next "
                                  "irrigation starts, also that node's fall in the last event "
                                  "and the model's drift from the field over the next "
                                  "irrigation and dry-down (pyomo_irr.margins)")
    decide_when_behind: bool = _key(False, kind="bool", doc="decide again during a dry-down, "
                                    "at the first output of the field's record where a "
                                    "root-zone cluster's driest measured node is so far behind "
                                    "the plan check's prediction for the cluster that, the "
                                    "same water short, it would reach stress before the next "
                                    "decision")


@_documented
@dataclass(frozen=True)
class BaselineConfig:
    """The rule-based schedules the optimiser is compared with."""

    fixed_interval_days: float = _key(7.0, kind="float", doc="fixed calendar: days between "
                                      "events", unit="days", low=0.0, low_open=True)
    fixed_depth_mm: float | None = _key(None, kind="float", doc="fixed calendar: depth per "
                                        "event (default: the mean crop ET over the interval)",
                                        unit="mm", low=0.0, low_open=True)
    mad_fraction: float = _key(0.5, kind="float", doc="MAD trigger: irrigate when this fraction "
                               "of the water between the conservative zone limits is used",
                               low=0.0, low_open=True, high=1.0)
    mad_check_h: float = _key(8.0, kind="float", doc="MAD trigger: hours between checks",
                              unit="h", low=0.0, low_open=True)


@_documented
@dataclass(frozen=True)
class SimulationConfig:
    """Full-order simulator settings."""

    rtol: float = _key(1e-2, kind="float", doc="relative tolerance", low=0.0, low_open=True,
                       high=1.0)
    atol_m: float = _key(1e-2, kind="float", doc="absolute tolerance on head", unit="m",
                         low=0.0, low_open=True)
    max_ponding_m: float = _key(0.02, kind="float", doc="surface storage before runoff",
                                unit="m", low=0.0, high=1.0)
    specific_storage_per_m: float = _key(1e-5, kind="float", doc="specific storage Ss",
                                         unit="1/m", low=0.0)
    multirate_sync_s: float = _key(14400.0, kind="float",
                                   doc="longest time the sectors step apart while watered, "
                                   "with the exchange between them lagged (docs/simulator.md)",
                                   unit="s", low=0.0, low_open=True)


@_documented
@dataclass(frozen=True)
class OutputConfig:
    """What the command line writes."""

    plots: bool = _key(True, kind="bool", doc="write plots")


#: TOML section name -> its dataclass, in file order.
_SECTIONS: dict[str, type] = {
    "field": FieldConfig,
    "soil": SoilConfig,
    "crop": CropConfig,
    "weather": WeatherConfig,
    "initial": InitialConfig,
    "pivot": PivotConfig,
    "zone": ZoneConfig,
    "weights": WeightsConfig,
    "horizon": HorizonConfig,
    "reduction": ReductionConfig,
    "simulation": SimulationConfig,
    "closedloop": ClosedLoopConfig,
    "baseline": BaselineConfig,
    "output": OutputConfig,
}
#: Sections that must be present (possibly empty, as ``[field]`` may be).
_REQUIRED_SECTIONS = ("field", "soil", "crop", "weather")


@dataclass(frozen=True)
class ScenarioConfig:
    """A validated scenario: one attribute per TOML section, plus where it was read from.

    Attributes
    ----------
    field, soil, crop, weather, initial, pivot, zone, weights, horizon, reduction, simulation,
    closedloop, baseline, output : section dataclasses
        See :class:`FieldConfig` … :class:`OutputConfig`.
    source_path : pathlib.Path
        The TOML file (absolute).
    """

    field: FieldConfig
    soil: SoilConfig
    crop: CropConfig
    weather: WeatherConfig
    initial: InitialConfig
    pivot: PivotConfig
    zone: ZoneConfig
    weights: WeightsConfig
    horizon: HorizonConfig
    reduction: ReductionConfig
    simulation: SimulationConfig
    closedloop: ClosedLoopConfig
    baseline: BaselineConfig
    output: OutputConfig
    source_path: Path


# --------------------------------------------------------------------------------------------
# Loading


def load_config(path: str | os.PathLike[str]) -> ScenarioConfig:
    """Read and validate a scenario TOML file.

    Parameters
    ----------
    path : str or path-like
        The TOML file. Relative paths inside it are resolved against its directory.

    Returns
    -------
    ScenarioConfig
        Frozen, validated settings.

    Raises
    ------
    InputError
        Missing or unparsable file; unknown, missing or misspelt section or key (with the nearest
        valid name); wrong type; value out of range (with its unit); missing referenced file;
        inconsistent values (zones, horizon bounds, pivot bounds, root layers, soil choice).
    """
    path = Path(path).absolute()
    if not path.is_file():
        raise InputError("config file not found" if not path.exists() else
                         "is a directory, not a config file" if path.is_dir() else
                         "is not a regular file", source=path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid TOML: {exc}", source=path) from None
    for name in table:
        if name not in _SECTIONS:
            raise InputError(
                f"unknown section [{name}]{suggest(name, _SECTIONS)}; sections: "
                f"{', '.join(_SECTIONS)}",
                source=path,
            )
    sections = {}
    for name, cls in _SECTIONS.items():
        if name not in table and name in _REQUIRED_SECTIONS:
            raise InputError(f"required section [{name}] is missing", source=path)
        values = table.get(name, {})
        if not isinstance(values, Mapping):
            raise InputError(f"[{name}] must be a table of keys", source=path)
        sections[name] = _build_section(name, cls, values, path)
    _check_consistency(sections, path)
    return ScenarioConfig(**sections, source_path=path)


def with_overrides(config: ScenarioConfig, overrides: Mapping[str, Any]) -> ScenarioConfig:
    """``config`` with ``{"section.key": value}`` replaced, validated as :func:`load_config` does.

    Keys and values are written as in the TOML file (``"weights.water": 0.5``,
    ``"horizon.irrigation_revolutions": 6``, ``"zone.actual_m": [-3.1, -0.25]``); relative
    paths resolve against the config file's directory.

    Raises
    ------
    InputError
        Naming the key: an unknown section or key, a wrong type, a value out of range, or values
        that together are inconsistent.
    """
    path = config.source_path
    sections = {name: getattr(config, name) for name in _SECTIONS}
    for dotted, value in overrides.items():
        name, _, key = dotted.partition(".")
        if name not in _SECTIONS:
            raise InputError(f"unknown section [{name}]{suggest(name, _SECTIONS)}",
                             column=dotted)
        declared = {_toml_name(f): f for f in fields(_SECTIONS[name])}
        if key not in declared:
            raise InputError(f"unknown key{suggest(key, declared)} in [{name}]", column=dotted)
        f = declared[key]
        converted = _convert(value, f.metadata, path.parent, f"override [{name}]", key)
        sections[name] = replace(sections[name], **{f.name: converted})
    _check_consistency(sections, path)
    return replace(config, **sections)


def _build_section(name: str, cls: type, values: Mapping[str, Any], path: Path) -> Any:
    """Validate the keys of section ``name`` into its dataclass ``cls``."""
    source = f"{path} [{name}]"
    declared = {_toml_name(f): f for f in fields(cls)}
    for key in values:
        if key not in declared:
            raise InputError(
                f"unknown key{suggest(key, declared)}; valid keys: {', '.join(declared)}",
                source=source,
                column=key,
            )
    kwargs = {}
    for key, f in declared.items():
        if key not in values:
            if f.default is MISSING:
                raise InputError("required key is missing", source=source, column=key)
            continue
        kwargs[f.name] = _convert(values[key], f.metadata, path.parent, source, key)
    return cls(**kwargs)


_TYPE_NAMES = {"float": "a number", "int": "an integer", "bool": "true or false",
               "str": "a string", "date": "a date YYYY-MM-DD", "path": "a file path string"}


def _convert(value: Any, meta: Mapping[str, Any], base: Path, source: str, key: str) -> Any:
    """Type-check, convert and range-check one value."""
    kind = meta["kind"]
    if kind in ("floats", "ints"):
        if not isinstance(value, list) or not value:
            raise InputError(f"must be a non-empty array, got {value!r}", source=source,
                             column=key)
        if meta["length"] is not None and len(value) != meta["length"]:
            raise InputError(f"must have {meta['length']} elements, got {len(value)}",
                             source=source, column=key)
        scalar = dict(meta, kind=kind[:-1])
        return tuple(_convert(item, scalar, base, source, key) for item in value)
    converted = _SCALAR_CONVERTERS[kind](value, base)
    choices = meta["choices"]
    allowed = choices() if callable(choices) else choices
    if converted is None:
        hint = f"; allowed: {', '.join(allowed)}" if allowed else ""
        raise InputError(f"must be {_TYPE_NAMES[kind]}, got {value!r}{hint}", source=source,
                         column=key)
    if kind == "path":
        require_file(converted, source=source, column=key)
    if kind in ("float", "int"):
        _check_bounds(converted, meta, source, key)
    if allowed is not None and converted not in allowed:
        raise InputError(f"unknown value {converted!r}{suggest(converted, allowed)}; "
                         f"allowed: {', '.join(allowed)}", source=source, column=key)
    return converted


def _as_float(value: Any, base: Path) -> float | None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    return float(value) if ok and math.isfinite(value) else None


def _as_int(value: Any, base: Path) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _as_date(value: Any, base: Path) -> dt.date | None:
    if isinstance(value, dt.datetime):
        return None
    if isinstance(value, dt.date):
        return value
    try:
        return dt.date.fromisoformat(value) if isinstance(value, str) else None
    except ValueError:
        return None


def _as_path(value: Any, base: Path) -> Path | None:
    return (base / value).resolve() if isinstance(value, str) and value else None


_SCALAR_CONVERTERS: dict[str, Callable[[Any, Path], Any]] = {
    "float": _as_float,
    "int": _as_int,
    "bool": lambda value, base: value if isinstance(value, bool) else None,
    "str": lambda value, base: value if isinstance(value, str) else None,
    "date": _as_date,
    "path": _as_path,
}


def _check_bounds(value: float, meta: Mapping[str, Any], source: str, key: str) -> None:
    """Raise if ``value`` is outside the declared bounds."""
    low, high, unit = meta["low"], meta["high"], meta["unit"]
    below = low is not None and (value <= low if meta["low_open"] else value < low)
    above = high is not None and value > high
    if below or above:
        lower = "" if low is None else f"{'>' if meta['low_open'] else '>='} {low:g}"
        upper = "" if high is None else f"<= {high:g}"
        rule = " and ".join(part for part in (lower, upper) if part)
        unit = f" {unit}" if unit else ""
        raise InputError(f"{value:g}{unit} is out of range; must be {rule}{unit}",
                         source=source, column=key)


def _check_consistency(sections: dict[str, Any], path: Path) -> None:
    """Checks that involve several keys or sections."""
    soil, zone, pivot, horizon = (sections[name] for name in ("soil", "zone", "pivot", "horizon"))
    nr, nz = sections["field"].nr, sections["field"].nz

    def fail(section: str, key: str, message: str) -> None:
        raise InputError(message, source=f"{path} [{section}]", column=key)

    if (soil.uniform is None) == (soil.samples is None):
        fail("soil", "uniform", "give exactly one of 'uniform' (a soil name) or 'samples' "
             "(a CSV file)")
    if pivot.n_sprinklers is not None and pivot.n_sprinklers != nr:
        fail("pivot", "n_sprinklers", f"{pivot.n_sprinklers} sprinklers but field.nr = {nr} "
             "rings; there is one sprinkler per ring")
    if pivot.u_min_m_per_s > pivot.u_max_m_per_s:
        fail("pivot", "u_min_m_per_s", f"{pivot.u_min_m_per_s:g} m/s is above u_max_m_per_s "
             f"{pivot.u_max_m_per_s:g} m/s")
    irrigation_h = horizon.irrigation_revolutions * pivot.revolution_h
    if sections["baseline"].fixed_interval_days * HOURS_PER_DAY < irrigation_h:
        fail("baseline", "fixed_interval_days", f"{sections['baseline'].fixed_interval_days:g} "
             f"days is shorter than one irrigation ([horizon] irrigation_revolutions x [pivot] "
             f"revolution_h = {irrigation_h:g} h), so the events would overlap")
    weather = sections["weather"]
    if weather.member_forecast_spread_rel > 0 and weather.ensemble_members < 2:
        fail("weather", "member_forecast_spread_rel", f"{weather.member_forecast_spread_rel:g} "
             f"spreads members 2 to N, but ensemble_members = {weather.ensemble_members}; "
             "set ensemble_members >= 2 or member_forecast_spread_rel = 0")
    if horizon.t_min_h >= horizon.t_max_days * HOURS_PER_DAY:
        fail("horizon", "t_min_h", f"{horizon.t_min_h:g} h is not below t_max_days = "
             f"{horizon.t_max_days:g} days")
    bad_layers = [layer for layer in zone.root_layers if layer > nz]
    if bad_layers:
        fail("zone", "root_layers", f"layer {bad_layers[0]} is outside 1…{nz} (field.nz)")
    if len(set(zone.root_layers)) != len(zone.root_layers):
        fail("zone", "root_layers", f"{list(zone.root_layers)} repeats a layer")
    for key in ("actual_m", "conservative_m"):
        lower, upper = getattr(zone, key)
        if not lower < upper:
            fail("zone", key, f"lower bound {lower:g} m must be below upper bound {upper:g} m")
    (a_low, a_up), (c_low, c_up) = zone.actual_m, zone.conservative_m
    if not a_low <= c_low < c_up <= a_up:
        fail("zone", "conservative_m", f"[{c_low:g}, {c_up:g}] m is not inside the actual "
             f"zone [{a_low:g}, {a_up:g}] m")


def schema_table() -> str:
    """The config schema as a Markdown table (section, key, type, default, unit, description)."""
    rows = ["| section | key | type | default | unit | description |",
            "|---|---|---|---|---|---|"]
    for name, cls in _SECTIONS.items():
        for f in fields(cls):
            meta = f.metadata
            default = "required" if f.default is MISSING else f"`{f.default!r}`"
            bounds = [f"{'>' if meta['low_open'] else '≥'} {meta['low']:g}"
                      if meta["low"] is not None else "",
                      f"≤ {meta['high']:g}" if meta["high"] is not None else ""]
            limits = ", ".join(part for part in bounds if part)
            doc = meta["doc"] + (f" ({limits})" if limits else "")
            rows.append(f"| [{name}] | `{_toml_name(f)}` | {meta['kind']} | {default} | "
                        f"{meta['unit']} | {doc} |")
    return "\n".join(rows) + "\n"
