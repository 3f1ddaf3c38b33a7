"""Daily weather: strict loading, FAO-56 reference evapotranspiration, forecast and climatology.

The daily table is a :class:`pandas.DataFrame` indexed by a contiguous daily
:class:`~pandas.DatetimeIndex` named ``date`` with at least the columns

=========  =============================================  ========
column     meaning                                        unit
=========  =============================================  ========
tmin_c     minimum air temperature                        °C
tmax_c     maximum air temperature                        °C
rain_mm    rainfall depth over the day                    mm/day
eto_mm     FAO-56 grass reference evapotranspiration ETo  mm/day
=========  =============================================  ========

followed by whichever raw columns the file gave (see :data:`RAW_COLUMNS`). Depths per day are
kept in mm/day, the unit stations report; the models use m/s, obtained with
:data:`MM_PER_DAY_TO_M_PER_S`.

When the file has no ``eto_mm`` column, ETo is computed with :func:`pyet.pm_fao56` (the FAO-56
Penman–Monteith equation, Allen et al. 1998, eq. 6) from the raw variables; this module never
re-implements Penman–Monteith.

References
----------
Allen, R. G., Pereira, L. S., Raes, D. & Smith, M. (1998). *Crop evapotranspiration: guidelines
for computing crop water requirements*. FAO Irrigation and Drainage Paper 56. Rome: FAO.

Vremec, M., Collenteur, R. A. & Birk, S. (2024). Technical note: Improved handling of potential
evapotranspiration in hydrological studies with PyEt. *Hydrol. Earth Syst. Sci.* 28, 2195–2210.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyet

from pyomo_irr.errors import InputError
from pyomo_irr.io import read_csv_strict, require_range
from pyomo_irr.units import HOURS_PER_DAY, MM_PER_DAY_TO_M_PER_S, MM_PER_M, SECONDS_PER_DAY

__all__ = [
    "BASE_COLUMNS",
    "MM_PER_DAY_TO_M_PER_S",
    "MM_PER_M",
    "RAW_COLUMNS",
    "SECONDS_PER_DAY",
    "climatology",
    "forecast",
    "forecast_span_days",
    "horizon_weather",
    "load_weather",
    "mm_per_day_to_m_per_s",
    "past_year_weather",
    "wind_speed_at_2m",
]

#: Wind-sensor height FAO-56 Penman–Monteith expects (m).
STANDARD_WIND_HEIGHT_M = 2.0

#: Columns of every daily weather table, in this order.
BASE_COLUMNS = ("tmin_c", "tmax_c", "rain_mm", "eto_mm")

#: Optional raw columns accepted by :func:`load_weather` and their meaning (unit).
RAW_COLUMNS = {
    "rh_mean": "mean daily relative humidity (%)",
    "rhmin": "minimum daily relative humidity (%)",
    "rhmax": "maximum daily relative humidity (%)",
    "tdew_c": "dew-point temperature (°C)",
    "ea_kpa": "actual vapour pressure (kPa)",
    "wind_ms": "mean wind speed at wind_height_m (m/s)",
    "rs_mj": "incoming solar radiation (MJ m-2 day-1)",
    "sunshine_h": "actual duration of bright sunshine n (h)",
    "soil_heat_flux_mj": "soil heat flux density G (MJ m-2 day-1); 0 when absent (FAO-56 eq. 42)",
}

_REQUIRED = ("date", "tmin_c", "tmax_c", "rain_mm")
_NUMERIC = (*BASE_COLUMNS, *RAW_COLUMNS)
_OPTIONAL = ("eto_mm", *RAW_COLUMNS)

#: Humidity inputs in FAO-56's order of preference (ch. 3, "Actual vapour pressure"):
#: measured ea, dew point (eq. 14), RHmax and RHmin (eq. 17), mean RH (eq. 19).
_HUMIDITY_OPTIONS = (("ea_kpa",), ("tdew_c",), ("rhmax", "rhmin"), ("rh_mean",))
#: Radiation inputs in order of preference: measured Rs, else Angström from sunshine (eq. 35).
_RADIATION_OPTIONS = (("rs_mj",), ("sunshine_h",))

#: Plausible bounds (inclusive) that catch unit mistakes such as °F or K, mm vs m.
_TEMPERATURE_RANGE_C = (-90.0, 60.0)
_PERCENT_MAX = 100.0
#: FAO-56 eq. 47 needs ln(67.8 z − 5.42) > 0, i.e. a sensor above about 0.095 m.
_MIN_WIND_HEIGHT_M = 0.1


def mm_per_day_to_m_per_s(values: float | np.ndarray | pd.Series) -> float | np.ndarray | pd.Series:
    """Convert a depth rate from mm/day to a flux in m/s (multiplies by MM_PER_DAY_TO_M_PER_S)."""
    return values * MM_PER_DAY_TO_M_PER_S


def wind_speed_at_2m(wind_ms: np.ndarray | pd.Series, height_m: float) -> np.ndarray | pd.Series:
    """Convert wind speed measured at ``height_m`` to 2 m with the FAO-56 log profile.

    .. math:: u_2 = u_z \\frac{4.87}{\\ln(67.8 z - 5.42)}

    (Allen et al. 1998, eq. 47), with :math:`u_z` the wind speed (m/s) measured at height
    :math:`z` (m) above the ground surface.

    Parameters
    ----------
    wind_ms : array_like
        Wind speed at ``height_m`` (m/s).
    height_m : float
        Sensor height (m), > 0.1.

    Returns
    -------
    array_like
        Wind speed at 2 m (m/s).
    """
    return wind_ms * 4.87 / math.log(67.8 * height_m - 5.42)


def load_weather(
    path: str | os.PathLike[str],
    *,
    latitude_deg: float | None = None,
    elevation_m: float | None = None,
    wind_height_m: float = STANDARD_WIND_HEIGHT_M,
) -> pd.DataFrame:
    """Load a daily weather CSV, validate it and make sure it has ETo.

    Required columns: ``date`` (ISO ``YYYY-MM-DD``), ``tmin_c``, ``tmax_c``, ``rain_mm``; and
    either ``eto_mm`` or the raw variables of FAO-56 Penman–Monteith:

    - humidity: ``ea_kpa``, or ``tdew_c`` (ea by eq. 14), or ``rhmax`` and ``rhmin`` (eq. 17), or
      ``rh_mean`` (eq. 19) -- the first available in that order is used;
    - ``wind_ms`` measured at ``wind_height_m`` (converted to 2 m by eq. 47);
    - radiation: ``rs_mj``, or ``sunshine_h`` (Angström, eq. 35, as = 0.25, bs = 0.50);
    - optionally ``soil_heat_flux_mj``; absent, G = 0 (the daily approximation, eq. 42; for
      monthly data give G from eq. 43);

    plus ``latitude_deg`` and ``elevation_m``. ETo is then

    .. math:: ET_o = \\frac{0.408\\,\\Delta (R_n - G) + \\gamma \\frac{900}{T + 273} u_2
              (e_s - e_a)}{\\Delta + \\gamma (1 + 0.34 u_2)}

    (Allen et al. 1998, eq. 6; ETo in mm/day, :math:`R_n, G` in MJ m⁻² day⁻¹, :math:`T` the
    mean of Tmax and Tmin in °C (eq. 9), :math:`u_2` in m/s, :math:`e_s, e_a` in kPa,
    :math:`\\Delta` and :math:`\\gamma` in kPa/°C), evaluated by :func:`pyet.pm_fao56`. If
    ``eto_mm`` is given it is used as is and the raw columns are only validated and passed
    through.

    Parameters
    ----------
    path : str or path-like
        The CSV file, one row per day, dates contiguous and increasing.
    latitude_deg : float, optional
        Station latitude (degrees north, −90…90); required when ETo is computed.
    elevation_m : float, optional
        Station elevation above sea level (m); required when ETo is computed.
    wind_height_m : float, default=2.0
        Height of the wind sensor above ground (m).

    Returns
    -------
    pandas.DataFrame
        Indexed by a daily ``DatetimeIndex`` named ``date``; columns :data:`BASE_COLUMNS` then the
        raw columns of the file. ``attrs["source"]`` is the file and ``attrs["eto_method"]`` is
        ``"file"`` or ``"pyet.pm_fao56"``.

    Raises
    ------
    InputError
        Bad file or cell (see :func:`pyomo_irr.io.read_csv_strict`), unparsable, duplicated,
        out-of-order or missing dates, tmin_c > tmax_c, negative rain, ETo, wind, radiation or
        sunshine, relative humidity outside 0–100 %, implausible temperature, missing inputs for
        ETo, or a bad ``latitude_deg``/``elevation_m``/``wind_height_m``.
    """
    path = Path(path)
    frame = read_csv_strict(path, _REQUIRED, _NUMERIC, optional_columns=_OPTIONAL)
    frame.index = _parse_dates(frame["date"], path)
    frame = frame.drop(columns="date")
    _validate_values(frame, path)
    if "eto_mm" in frame:
        method = "file"
    else:
        frame["eto_mm"] = _penman_monteith(frame, path, latitude_deg, elevation_m, wind_height_m)
        method = "pyet.pm_fao56"
    raw = [name for name in frame.columns if name not in BASE_COLUMNS]
    weather = frame[[*BASE_COLUMNS, *raw]]
    weather.attrs.update(source=str(path), eto_method=method)
    return weather


def _parse_dates(column: pd.Series, path: Path) -> pd.DatetimeIndex:
    """Parse ISO dates and require them to be unique, increasing and one day apart."""
    dates = pd.to_datetime(column, format="%Y-%m-%d", errors="coerce")
    bad = dates.isna().to_numpy()
    if bad.any():
        row = int(np.argmax(bad))
        raise InputError(
            f"not a date in YYYY-MM-DD form: {column.iloc[row]!r}",
            source=path,
            row=row + 1,
            column="date",
        )
    step = dates.diff().dt.days.to_numpy()[1:]
    # Order first: two swapped dates also leave a gap, and the swap is what to report.
    for kind, mask in (("duplicated", step == 0), ("out of order", step < 0), ("gap", step > 1)):
        if not mask.any():
            continue
        position = int(np.argmax(mask))
        row = position + 2  # step i compares data rows i + 1 and i + 2
        previous, current = dates.iloc[position], dates.iloc[position + 1]
        detail = {
            "duplicated": f"date {current:%Y-%m-%d} is duplicated (also on row {row - 1})",
            "out of order": f"date {current:%Y-%m-%d} is earlier than {previous:%Y-%m-%d} on "
            f"row {row - 1}; dates must increase",
            "gap": f"gap in the daily series: {int(step[position]) - 1} day(s) missing between "
            f"{previous:%Y-%m-%d} and {current:%Y-%m-%d}; the series must be contiguous",
        }[kind]
        raise InputError(detail, source=path, row=row, column="date")
    return pd.DatetimeIndex(dates, name="date", freq="D")


def _validate_values(frame: pd.DataFrame, path: Path) -> None:
    """Physical range checks on the numeric columns (row numbers as in the file)."""
    table = frame.reset_index(drop=True)
    low_t, high_t = _TEMPERATURE_RANGE_C
    for name in ("tmin_c", "tmax_c", "tdew_c"):
        require_range(table, name, path, lower=low_t, upper=high_t, unit="°C")
    swapped = (table["tmin_c"] > table["tmax_c"]).to_numpy()
    if swapped.any():
        row = int(np.argmax(swapped))
        raise InputError(
            f"tmin_c {table['tmin_c'].iloc[row]:g} °C is above tmax_c "
            f"{table['tmax_c'].iloc[row]:g} °C",
            source=path,
            row=row + 1,
            column="tmin_c",
        )
    for name, unit in (
        ("rain_mm", "mm/day"),
        ("eto_mm", "mm/day"),
        ("wind_ms", "m/s"),
        ("rs_mj", "MJ m-2 day-1"),
        ("ea_kpa", "kPa"),
    ):
        require_range(table, name, path, lower=0.0, unit=unit)
    for name in ("rh_mean", "rhmin", "rhmax"):
        require_range(table, name, path, lower=0.0, upper=_PERCENT_MAX, unit="%")
    require_range(table, "sunshine_h", path, lower=0.0, upper=HOURS_PER_DAY, unit="h")
    if {"rhmin", "rhmax"} <= set(table):
        inverted = (table["rhmin"] > table["rhmax"]).to_numpy()
        if inverted.any():
            row = int(np.argmax(inverted))
            raise InputError(
                "rhmin is above rhmax", source=path, row=row + 1, column="rhmin"
            )


def _first_available(
    frame: pd.DataFrame, options: tuple[tuple[str, ...], ...], what: str, path: Path
) -> tuple[str, ...]:
    """The first option whose columns are all present, else InputError listing the options."""
    for option in options:
        if set(option) <= set(frame.columns):
            return option
    listed = " or ".join("+".join(option) for option in options)
    raise InputError(
        f"no eto_mm column, and ETo cannot be computed: {what} needs column(s) {listed}",
        source=path,
    )


def _site_value(
    value: float | None, name: str, low: float, high: float, unit: str, path: Path
) -> float:
    """A station coordinate needed for ETo: present and within ``[low, high]``."""
    if value is None:
        raise InputError(
            f"no eto_mm column, so ETo is computed and needs {name} (give it in the config "
            "[weather] section or as a keyword)",
            source=path,
            column=name,
        )
    if not low <= value <= high:
        raise InputError(f"{value:g} outside {low:g}…{high:g} {unit}", source=path, column=name)
    return float(value)


def _penman_monteith(
    frame: pd.DataFrame,
    path: Path,
    latitude_deg: float | None,
    elevation_m: float | None,
    wind_height_m: float,
) -> pd.Series:
    """FAO-56 Penman–Monteith ETo (mm/day) with :func:`pyet.pm_fao56`."""
    humidity = _first_available(frame, _HUMIDITY_OPTIONS, "humidity", path)
    _first_available(frame, (("wind_ms",),), "wind", path)
    radiation = _first_available(frame, _RADIATION_OPTIONS, "radiation", path)
    latitude = _site_value(latitude_deg, "latitude_deg", -90.0, 90.0, "degrees north", path)
    elevation = _site_value(elevation_m, "elevation_m", -500.0, 9000.0, "m", path)
    if not wind_height_m > _MIN_WIND_HEIGHT_M:
        raise InputError(
            f"{wind_height_m:g} m; must be > {_MIN_WIND_HEIGHT_M:g} m (FAO-56 eq. 47)",
            source=path,
            column="wind_height_m",
        )
    vapour = {
        ("ea_kpa",): lambda: {"ea": frame["ea_kpa"]},
        ("tdew_c",): lambda: {"ea": pyet.calc_e0(frame["tdew_c"])},  # FAO-56 eq. 14
        ("rhmax", "rhmin"): lambda: {"rhmax": frame["rhmax"], "rhmin": frame["rhmin"]},
        ("rh_mean",): lambda: {"rh": frame["rh_mean"]},
    }[humidity]()
    sun: dict[tuple[str, ...], dict[str, pd.Series]] = {
        ("rs_mj",): {"rs": frame.get("rs_mj")},
        ("sunshine_h",): {"n": frame.get("sunshine_h")},
    }
    tmean = (frame["tmax_c"] + frame["tmin_c"]) / 2.0  # FAO-56 eq. 9
    eto = pyet.pm_fao56(
        tmean,
        wind_speed_at_2m(frame["wind_ms"], wind_height_m),
        g=frame["soil_heat_flux_mj"] if "soil_heat_flux_mj" in frame else 0.0,
        tmax=frame["tmax_c"],
        tmin=frame["tmin_c"],
        elevation=elevation,
        lat=math.radians(latitude),
        **vapour,
        **sun[radiation],
    )
    return pd.Series(np.asarray(eto, dtype=float), index=frame.index, name="eto_mm")


def _check_start(weather: pd.DataFrame, start: pd.Timestamp, days: int, what: str) -> None:
    """Raise InputError unless ``weather`` covers ``days`` days from ``start``."""
    end = start + pd.Timedelta(days=days - 1)
    first, last = weather.index[0], weather.index[-1]
    if start < first or end > last:
        raise InputError(
            f"{what} {start:%Y-%m-%d}…{end:%Y-%m-%d} is outside the weather data "
            f"{first:%Y-%m-%d}…{last:%Y-%m-%d}",
            source=weather.attrs.get("source"),
            column="date",
        )


def forecast(
    weather: pd.DataFrame,
    start: str | pd.Timestamp,
    days: int = 7,
    noise_rel: float = 0.0,
    seed: int | np.random.Generator | None = None,
) -> pd.DataFrame:
    """The realised weather of ``days`` days from ``start``, optionally perturbed.

    With ``noise_rel > 0`` ETo and rain are multiplied by independent factors
    :math:`\\max(0, 1 + \\sigma \\epsilon)`, :math:`\\epsilon \\sim N(0, 1)`, :math:`\\sigma` =
    ``noise_rel``: a forecast whose error has relative standard deviation ``noise_rel``
    (truncated so depths stay non-negative). Temperatures are not perturbed.

    Parameters
    ----------
    weather : pandas.DataFrame
        Daily table from :func:`load_weather`.
    start : str or pandas.Timestamp
        First forecast day.
    days : int, default=7
        Forecast length (days), > 0.
    noise_rel : float, default=0.0
        Relative standard deviation of the multiplicative noise on ``eto_mm`` and ``rain_mm``.
    seed : int or numpy.random.Generator, optional
        Seed for reproducible noise.

    Returns
    -------
    pandas.DataFrame
        ``days`` rows indexed by date with :data:`BASE_COLUMNS` (mm/day, °C).
    """
    if days <= 0:
        raise InputError(f"{days}; must be a positive number of days", column="days")
    if not noise_rel >= 0.0:
        raise InputError(f"{noise_rel}; must be >= 0", column="noise_rel")
    start = pd.Timestamp(start)
    _check_start(weather, start, days, "forecast")
    realised = weather.loc[start : start + pd.Timedelta(days=days - 1), list(BASE_COLUMNS)].copy()
    if noise_rel > 0.0:
        rng = np.random.default_rng(seed)
        for name in ("eto_mm", "rain_mm"):
            factor = np.maximum(0.0, 1.0 + noise_rel * rng.standard_normal(len(realised)))
            realised[name] = realised[name] * factor
    return realised


def climatology(weather: pd.DataFrame, before: str | pd.Timestamp) -> pd.DataFrame:
    """Mean weather by calendar day over the history before ``before``.

    Days are matched by (month, day), not day of year, so that 1 March is 1 March in leap and
    common years. 29 February is the mean of the leap years' 29 Februaries when the history has
    any, otherwise the mean of the 28 February and 1 March climatologies.

    Parameters
    ----------
    weather : pandas.DataFrame
        Daily table from :func:`load_weather`.
    before : str or pandas.Timestamp
        Only days strictly before this date are used (e.g. the season start).

    Returns
    -------
    pandas.DataFrame
        366 rows indexed by ``month_day`` strings ``"01-01"`` … ``"12-31"`` with
        :data:`BASE_COLUMNS` (°C, mm/day) and ``n_years``, the number of values averaged.

    Raises
    ------
    InputError
        If the history before ``before`` does not cover every calendar day at least once.
    """
    before = pd.Timestamp(before)
    history = weather.loc[weather.index < before, list(BASE_COLUMNS)]
    keys = history.index.strftime("%m-%d")
    grouped = history.groupby(keys)
    table = grouped.mean()
    table["n_years"] = grouped.size()
    calendar = pd.date_range("2000-01-01", "2000-12-31").strftime("%m-%d")  # a leap year
    missing = [day for day in calendar if day not in table.index and day != "02-29"]
    if missing:
        raise InputError(
            f"climatology before {before:%Y-%m-%d} needs at least one full year of history; "
            f"{len(history)} day(s) available, calendar days missing e.g. {missing[0]}",
            source=weather.attrs.get("source"),
            column="date",
        )
    if "02-29" not in table.index:
        table.loc["02-29"] = (table.loc["02-28"] + table.loc["03-01"]) / 2.0
        table.loc["02-29", "n_years"] = 0
    table = table.reindex(calendar)
    table.index.name = "month_day"
    table["n_years"] = table["n_years"].astype(int)
    return table


def past_year_weather(weather: pd.DataFrame, dates: pd.DatetimeIndex,
                      years_before: int) -> pd.DataFrame:
    """The record's weather of the same calendar days ``years_before`` years earlier.

    Row ``i`` holds the weather of ``dates[i] − years_before`` years (29 February of a leap
    year maps to 28 February of a common year), indexed by ``dates``: the tail of ensemble
    member ``k = years_before`` (DESIGN §7, ``[weather] ensemble_members``).

    Raises
    ------
    InputError
        Naming ``ensemble_members``: ``years_before`` < 1, or the record lacks those days.
    """
    if years_before < 1:
        raise InputError(f"member {years_before}; ensemble members are numbered from 1",
                         column="ensemble_members")
    past = pd.DatetimeIndex([d - pd.DateOffset(years=years_before) for d in dates])
    missing = past.difference(weather.index)
    if len(missing):
        first, last = weather.index[0], weather.index[-1]
        raise InputError(
            f"member {years_before} needs the weather of {past[0]:%Y-%m-%d}…{past[-1]:%Y-%m-%d} "
            f"(the same days {years_before} year(s) before), but the weather data cover "
            f"{first:%Y-%m-%d}…{last:%Y-%m-%d} (first missing {missing[0]:%Y-%m-%d}); lower "
            "ensemble_members or give a longer record",
            source=weather.attrs.get("source"), column="ensemble_members")
    return weather.loc[past, list(BASE_COLUMNS)].set_axis(dates)


def forecast_span_days(forecast_days: int, inside_day: bool) -> int:
    """Calendar days the ``forecast_days`` after a decision touch: one more when the decision
    falls inside a day (``inside_day``) rather than at its start."""
    return forecast_days + int(forecast_days > 0 and inside_day)


def horizon_weather(
    weather: pd.DataFrame,
    start: str | pd.Timestamp,
    n_days: int,
    forecast_days: int = 7,
    *,
    start_offset_s: float = 0.0,
    noise_rel: float = 0.0,
    seed: int | np.random.Generator | None = None,
    climate: pd.DataFrame | None = None,
    member: int = 0,
    forecast_bias_rel: float = 0.0,
) -> pd.DataFrame:
    """Weather for a prediction horizon: a forecast, then climatology (DESIGN §6), or, for
    weather member ``k`` ≥ 1 of an ensemble (``[weather] ensemble_members``), the forecast
    then the same calendar days ``k`` years earlier (:func:`past_year_weather`).

    Parameters
    ----------
    weather : pandas.DataFrame
        Daily table from :func:`load_weather`.
    start : str or pandas.Timestamp
        First day of the horizon.
    n_days : int
        Horizon length (days), > 0.
    forecast_days : int, default=7
        Days of forecast (:func:`forecast`) after the decision, ≥ 0; the remaining days come
        from the climatology.
    start_offset_s : float, default=0.0
        Time of the decision into the first day (s, in ``[0, 86400)``). The forecast covers
        every day the ``forecast_days`` after the decision touch, one day more when the
        decision falls inside a day, so that a plan applied until the next decision,
        ``forecast_days`` later at most, never meets the climatology, whose mean rain falls
        every day as a drizzle.
    noise_rel : float, default=0.0
        Forecast noise (see :func:`forecast`).
    seed : int or numpy.random.Generator, optional
        Seed of the forecast noise.
    climate : pandas.DataFrame, optional
        A table from :func:`climatology`. Compute it once at the season start and pass it to
        every horizon of the season; by default it is computed from the history before ``start``.
        Not used by a member ``k`` ≥ 1.
    member : int, default=0
        0: climatology after the forecast days; ``k`` ≥ 1: the record's weather of the
        same dates ``k`` years earlier. The members of one ensemble share the forecast days
        when given the same ``seed`` (an int, or generators in the same state).
    forecast_bias_rel : float, default=0.0
        ``b`` in [−1, 1]: the forecast days' ETo multiplied by ``1 + b`` and their rain by
        ``1 − b``, over the forecast's noise; ``b > 0`` a drier member of an ensemble,
        ``b < 0`` a wetter one (``[weather] member_forecast_spread_rel``).

    Returns
    -------
    pandas.DataFrame
        ``n_days`` rows indexed by date with :data:`BASE_COLUMNS` (°C, mm/day) and a boolean
        ``is_forecast``.
    """
    if n_days <= 0:
        raise InputError(f"{n_days}; must be a positive number of days", column="n_days")
    if forecast_days < 0:
        raise InputError(f"{forecast_days}; must be >= 0", column="forecast_days")
    if member < 0:
        raise InputError(f"member {member}; must be >= 0", column="ensemble_members")
    if not -1.0 <= forecast_bias_rel <= 1.0:
        raise InputError(f"{forecast_bias_rel}; must be in [-1, 1]",
                         column="member_forecast_spread_rel")
    if not 0.0 <= start_offset_s < SECONDS_PER_DAY:
        raise InputError(f"{start_offset_s} s; must be in [0, 86400)", column="start_offset_s")
    start = pd.Timestamp(start)
    n_forecast = min(forecast_span_days(forecast_days, start_offset_s > 0.0), n_days)
    parts = []
    if n_forecast:
        days = forecast(weather, start, n_forecast, noise_rel, seed)
        days["eto_mm"] *= 1.0 + forecast_bias_rel
        days["rain_mm"] *= 1.0 - forecast_bias_rel
        parts.append(days.assign(is_forecast=True))
    if n_days > n_forecast:
        dates = pd.date_range(start + pd.Timedelta(days=n_forecast), periods=n_days - n_forecast)
        if member >= 1:
            tail = past_year_weather(weather, dates, member)
        else:
            if climate is None:
                climate = climatology(weather, before=start)
            tail = climate.loc[dates.strftime("%m-%d"), list(BASE_COLUMNS)].set_axis(dates)
        parts.append(tail.assign(is_forecast=False))
    horizon = pd.concat(parts)
    horizon.index = pd.DatetimeIndex(horizon.index, name="date", freq="D")
    return horizon
