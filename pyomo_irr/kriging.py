"""Soil samples and ordinary kriging of their van Genuchten parameters over the field.

:func:`load_soil_samples` reads and validates a table of soil samples; :func:`krige_soil_parameters`
interpolates their van Genuchten–Mualem parameters (Ks, θs, θr, α, n) to arbitrary points with
pykrige's ordinary kriging, and returns a :class:`KrigedSoil` that builds one
:class:`~pyomo_irr.soil.VanGenuchten` per point.

References
----------
Murphy, B., Müller, S. & Yurchak, R. (2022). GeoStat-Framework/PyKrige. Zenodo,
doi:10.5281/zenodo.3738604.

Kitanidis, P. K. (1997). *Introduction to Geostatistics: Applications in Hydrogeology*.
Cambridge University Press.

van Genuchten, M. Th. (1980). A closed-form equation for predicting the hydraulic conductivity of
unsaturated soils. *Soil Sci. Soc. Am. J.* 44, 892–898.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from pykrige.ok import OrdinaryKriging
from pykrige.ok3d import OrdinaryKriging3D

from pyomo_irr.errors import InputError
from pyomo_irr.io import read_csv_strict, require_range

if TYPE_CHECKING:
    from pyomo_irr.soil import VanGenuchten

__all__ = [
    "MIN_KRIGING_SAMPLES",
    "PARAMETERS",
    "THETA_MIN_GAP",
    "VARIOGRAM_MODELS",
    "KrigedSoil",
    "krige_soil_parameters",
    "load_soil_samples",
]

FloatArray = NDArray[np.float64]

#: Van Genuchten parameter columns: name -> meaning (unit).
PARAMETERS = {
    "Ks": "saturated hydraulic conductivity (m/s)",
    "theta_s": "saturated water content (m³/m³)",
    "theta_r": "residual water content (m³/m³)",
    "alpha": "inverse air-entry scale (1/m)",
    "n": "pore-size distribution index (-), > 1",
}

#: Kriged variable of each parameter and its inverse: log Ks, log α and log(n − 1) keep Ks > 0,
#: α > 0 and n > 1 wherever the kriging goes; θs and θr are kriged as they are.
_Transform = Callable[[FloatArray], FloatArray]
_TRANSFORMS: dict[str, tuple[_Transform, _Transform]] = {
    "Ks": (np.log, np.exp),
    "theta_s": (np.asarray, np.asarray),
    "theta_r": (np.asarray, np.asarray),
    "alpha": (np.log, np.exp),
    "n": (lambda n: np.log(n - 1.0), lambda v: 1.0 + np.exp(v)),
}

#: Smallest θs − θr (m³/m³) kept after kriging; θr is lowered to θs − THETA_MIN_GAP if needed.
THETA_MIN_GAP = 0.01

#: Fewest samples kriged. One sample gives a constant field and two a field that varies only
#: along the line through them, with a sill (the sample variance) estimated from one degree of
#: freedom; three are the fewest that span the field in plan.
MIN_KRIGING_SAMPLES = 3

#: Distance (m) below which two samples count as the same location.
_SAME_LOCATION_M = 1e-9

#: Variogram parameters without nugget for a variable of sample variance ``sill`` and a
#: correlation length ``range_m`` (pykrige's dict form).
VARIOGRAM_MODELS: dict[str, Callable[[float, float], dict[str, float]]] = {
    "spherical": lambda sill, range_m: {"sill": sill, "range": range_m, "nugget": 0.0},
    "exponential": lambda sill, range_m: {"sill": sill, "range": range_m, "nugget": 0.0},
    "linear": lambda sill, range_m: {"slope": sill / range_m, "nugget": 0.0},
}

#: Vertical stretch of depth in 3-D kriging: 1 m of depth counts as this many metres in plan.
DEFAULT_VERTICAL_ANISOTROPY = 100.0

_LOCATION = ("x_m", "y_m", "depth_m")


def load_soil_samples(
    path: str | os.PathLike[str], *, field_radius_m: float | None = None
) -> pd.DataFrame:
    """Load soil samples: locations and either a reference soil name or van Genuchten parameters.

    Columns: ``x_m``, ``y_m`` (plan position relative to the pivot at the field centre, m),
    ``depth_m`` (sampling depth below the surface, m, ≥ 0), and ``soil`` (a name in
    :data:`pyomo_irr.soil.SOILS`) or all of ``Ks`` (m/s), ``theta_s``, ``theta_r`` (m³/m³),
    ``alpha`` (1/m), ``n`` (-). If both are given, the parameter columns are the data and
    ``soil`` is a validated label.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    field_radius_m : float, optional
        Field radius (m); when given, every sample must lie within it.

    Returns
    -------
    pandas.DataFrame
        One row per sample with ``x_m, y_m, depth_m``, ``soil`` if given, and the five parameter
        columns (float64); ``attrs["source"]`` is the file.

    Raises
    ------
    InputError
        Bad file or cell (see :func:`pyomo_irr.io.read_csv_strict`), unknown soil name, some but
        not all parameter columns, Ks ≤ 0, α ≤ 0, n ≤ 1, θr < 0, θs > 1, θr ≥ θs, negative depth,
        a sample outside ``field_radius_m``, or two samples at the same location.
    """
    from pyomo_irr.soil import SOILS  # lazy: soil.py imports nothing from here

    path = Path(path)
    frame = read_csv_strict(
        path, _LOCATION, (*_LOCATION, *PARAMETERS), optional_columns=("soil", *PARAMETERS)
    )
    given = [name for name in PARAMETERS if name in frame]
    if given and len(given) < len(PARAMETERS):
        missing = next(name for name in PARAMETERS if name not in frame)
        raise InputError(
            f"parameter columns must be given all together ({', '.join(PARAMETERS)}); "
            f"found only {', '.join(given)}",
            source=path,
            column=missing,
        )
    if not given and "soil" not in frame:
        raise InputError(
            f"need a 'soil' column or all of {', '.join(PARAMETERS)}", source=path, column="soil"
        )
    if "soil" in frame:
        unknown = ~frame["soil"].isin(list(SOILS)).to_numpy()
        if unknown.any():
            row = int(np.argmax(unknown))
            raise InputError(
                f"unknown soil {frame['soil'].iloc[row]!r}; known soils: {', '.join(SOILS)}",
                source=path,
                row=row + 1,
                column="soil",
            )
        if not given:
            for name in PARAMETERS:
                frame[name] = [float(getattr(SOILS[soil], name)) for soil in frame["soil"]]
    _validate_samples(frame, path, field_radius_m)
    frame.attrs["source"] = str(path)
    return frame


def _validate_samples(frame: pd.DataFrame, path: Path, field_radius_m: float | None) -> None:
    """Physical checks of the parameters and locations (row numbers as in the file)."""
    require_range(frame, "depth_m", path, lower=0.0, unit="m")
    require_range(frame, "Ks", path, lower=0.0, lower_inclusive=False, unit="m/s")
    require_range(frame, "alpha", path, lower=0.0, lower_inclusive=False, unit="1/m")
    require_range(frame, "n", path, lower=1.0, lower_inclusive=False)
    require_range(frame, "theta_r", path, lower=0.0, unit="m³/m³")
    require_range(frame, "theta_s", path, upper=1.0, unit="m³/m³")
    inverted = (frame["theta_r"] >= frame["theta_s"]).to_numpy()
    if inverted.any():
        row = int(np.argmax(inverted))
        raise InputError(
            f"theta_r {frame['theta_r'].iloc[row]:g} must be below theta_s "
            f"{frame['theta_s'].iloc[row]:g} m³/m³",
            source=path,
            row=row + 1,
            column="theta_r",
        )
    if field_radius_m is not None:
        radius = np.hypot(frame["x_m"].to_numpy(), frame["y_m"].to_numpy())
        outside = radius > field_radius_m * (1.0 + 1e-12)
        if outside.any():
            row = int(np.argmax(outside))
            raise InputError(
                f"sample at (x_m, y_m) = ({frame['x_m'].iloc[row]:g}, {frame['y_m'].iloc[row]:g})"
                f" is {radius[row]:g} m from the centre, outside the field radius "
                f"{field_radius_m:g} m",
                source=path,
                row=row + 1,
                column="x_m",
            )
    points = frame[list(_LOCATION)].to_numpy()
    distance = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    same = np.triu(distance < _SAME_LOCATION_M, k=1)
    if same.any():
        pairs = np.argwhere(same)
        first, second = pairs[np.argmin(pairs[:, 1])]  # the earliest row repeating another
        raise InputError(
            f"sample at the same location (x_m, y_m, depth_m) as row {int(first) + 1}",
            source=path,
            row=int(second) + 1,
            column="x_m",
        )


@dataclass(frozen=True)
class KrigedSoil:
    """Van Genuchten parameters kriged to a set of points.

    Attributes
    ----------
    x_m, y_m : ndarray of float, shape (m,)
        Plan coordinates of the points (m).
    depth_m : ndarray of float, shape (m,) or None
        Depths of the points (m below the surface); ``None`` when kriged in plan.
    Ks : ndarray of float, shape (m,)
        Saturated hydraulic conductivity (m/s).
    theta_s, theta_r : ndarray of float, shape (m,)
        Saturated and residual water contents (m³/m³), ``theta_r < theta_s``.
    alpha : ndarray of float, shape (m,)
        Inverse air-entry scale (1/m).
    n : ndarray of float, shape (m,)
        Pore-size distribution index (-), > 1.
    variance : dict of str to ndarray, shape (m,)
        Kriging variance of each kriged variable, in its kriged (transformed) units: of ln Ks,
        θs, θr, ln α and ln(n − 1). Zero at the samples.
    variogram_model : str
        The variogram model used.
    range_m : float
        Variogram range (spherical, exponential) or slope length (linear) used (m).
    """

    x_m: FloatArray
    y_m: FloatArray
    depth_m: FloatArray | None
    Ks: FloatArray
    theta_s: FloatArray
    theta_r: FloatArray
    alpha: FloatArray
    n: FloatArray
    variance: Mapping[str, FloatArray]
    variogram_model: str
    range_m: float

    def to_soil_list(self, significant_digits: int | None = None) -> list[VanGenuchten]:
        """One :class:`~pyomo_irr.soil.VanGenuchten` per point.

        Parameters
        ----------
        significant_digits : int, optional
            Round Ks, θs, θr, α and n − 1 to this many significant digits first (n − 1, not n,
            so that n > 1 holds after rounding). Points whose rounded
            parameters coincide share one ``VanGenuchten`` object, so a reducer that groups
            nodes by distinct soil sees fewer soils. ``None`` keeps full precision.

        Returns
        -------
        list of VanGenuchten
            In point order.
        """
        columns = np.column_stack([getattr(self, name) for name in PARAMETERS])
        if significant_digits is not None:
            if significant_digits < 1:
                raise InputError(
                    f"{significant_digits}; must be >= 1", column="significant_digits"
                )
            n_column = list(PARAMETERS).index("n")
            columns[:, n_column] -= 1.0  # round n − 1, so that n > 1 survives rounding
            columns = np.vectorize(lambda value: float(f"{value:.{significant_digits}g}"))(columns)
            columns[:, n_column] += 1.0
        return _soils_of_rows(columns)

    def to_soil_classes(self, n_classes: int, seed: int = 0, *,
                        source: str | None = None) -> list[VanGenuchten]:
        """One soil per point from ``n_classes`` soil classes (management zones).

        The points are grouped by k-means (scikit-learn ``KMeans``) on the standardised kriged
        variables (ln Ks, θs, θr, ln α, ln(n − 1)); each class takes the mean of its members
        in those variables, back-transformed. The reduced model's cost grows with the number
        of distinct (cluster, soil) pairs, so a handful of classes keeps the scheduler small
        where point-wise kriged parameters would make every node its own soil.

        Parameters
        ----------
        n_classes : int
            Number of classes, 1 ≤ n_classes ≤ number of distinct kriged parameter sets (k-means
            cannot make more classes than there are distinct points).
        seed : int, default=0
            Seed of the k-means initialisation (the result is deterministic for a seed).
        source : str, optional
            Where ``n_classes`` came from (e.g. ``"scenario.toml [soil]"``), named in errors.
        """
        from sklearn.cluster import KMeans

        kriged = np.column_stack([np.log(self.Ks), self.theta_s, self.theta_r,
                                  np.log(self.alpha), np.log(self.n - 1.0)])
        distinct = len(np.unique(kriged, axis=0))
        if not 1 <= n_classes <= distinct:
            raise InputError(f"{n_classes} soil classes asked, but the kriged field has "
                             f"{distinct} distinct soil(s); must be between 1 and {distinct}",
                             source=source, column="n_classes")
        spread = kriged.std(axis=0)
        scaled = (kriged - kriged.mean(axis=0)) / np.where(spread > 0, spread, 1.0)
        labels = KMeans(n_clusters=n_classes, n_init=10, random_state=seed).fit_predict(scaled)
        means = np.array([kriged[labels == k].mean(axis=0) for k in range(n_classes)])
        log_ks, theta_s, theta_r, log_alpha, log_n1 = means[labels].T
        # Columns in PARAMETERS order: Ks, theta_s, theta_r, alpha, n.
        return _soils_of_rows(np.column_stack([np.exp(log_ks), theta_s, theta_r,
                                               np.exp(log_alpha), 1.0 + np.exp(log_n1)]))


def _soils_of_rows(columns: FloatArray) -> list[VanGenuchten]:
    """One soil per row of parameters in :data:`PARAMETERS` order; equal rows share one."""
    from pyomo_irr.soil import VanGenuchten

    cache: dict[tuple[float, ...], VanGenuchten] = {}
    soils = []
    for row in columns:
        key = tuple(float(value) for value in row)
        if key not in cache:
            cache[key] = VanGenuchten(**dict(zip(PARAMETERS, key, strict=True)))
        soils.append(cache[key])
    return soils


def krige_soil_parameters(
    samples: pd.DataFrame,
    x_m: ArrayLike,
    y_m: ArrayLike,
    depth_m: ArrayLike | None = None,
    *,
    variogram_model: str = "spherical",
    range_m: float | None = None,
    vertical_anisotropy: float = DEFAULT_VERTICAL_ANISOTROPY,
) -> KrigedSoil:
    """Krige van Genuchten parameters from soil samples to points, by ordinary kriging.

    Each parameter is kriged separately as a continuous variable: ln Ks, ln α and ln(n − 1)
    (so that Ks > 0, α > 0 and n > 1 hold after back-transformation) and θs, θr as they are.
    Continuous kriging rather than indicator kriging of soil classes, because the model consumes
    the parameters themselves and they vary continuously between soils; the reducer groups nodes
    by distinct soil, and :meth:`KrigedSoil.to_soil_list` can round the parameters so that
    similar nodes share one soil.

    The ordinary-kriging estimate at a point :math:`x_0` is

    .. math:: \\hat z(x_0) = \\sum_i \\lambda_i z(x_i), \\qquad
              \\sum_j \\lambda_j \\gamma(x_i, x_j) + \\mu = \\gamma(x_i, x_0), \\quad
              \\sum_i \\lambda_i = 1,

    with :math:`\\gamma` the variogram, :math:`\\lambda_i` the weights and :math:`\\mu` the
    Lagrange multiplier (Kitanidis 1997, ch. 3), solved by :class:`pykrige.ok.OrdinaryKriging`.
    The variogram has no nugget, its sill is the sample variance of the variable and its range
    ``range_m`` (half the largest distance between samples by default), so the estimate is an
    exact interpolator: it returns the sample value at a sample location.

    Ordinary-kriging weights can be negative, so the estimate can overshoot the samples. Each
    kriged variable is therefore clipped to the range of its sample values, which (the
    transforms being monotone) keeps every parameter within the sample range. Finally θr is
    lowered, where needed, to θs − :data:`THETA_MIN_GAP`, which only acts if the samples' θr and
    θs ranges overlap.

    Parameters
    ----------
    samples : pandas.DataFrame
        Table from :func:`load_soil_samples`.
    x_m, y_m : array_like, shape (m,)
        Plan coordinates of the points (m), pivot at the origin.
    depth_m : array_like, shape (m,), optional
        Depths of the points (m). Used only when the samples are at more than one depth: then
        the field is kriged in 3-D (:class:`pykrige.ok3d.OrdinaryKriging3D`) and ``depth_m`` is
        required. When all samples share one depth the field is kriged in plan and each soil
        column is uniform with depth.
    variogram_model : {"spherical", "exponential", "linear"}, default="spherical"
        Variogram model (see :data:`VARIOGRAM_MODELS`); Gaussian is not offered because it is
        ill-conditioned without a nugget.
    range_m : float, optional
        Variogram range (m) (for "linear", the distance at which the variogram reaches the sample
        variance). Default: half the largest sample-to-sample distance (in 3-D with depth
        stretched by ``vertical_anisotropy``).
    vertical_anisotropy : float, default=100.0
        In 3-D, 1 m of depth counts as this many metres of plan distance (pykrige's
        ``anisotropy_scaling_z``): soil changes much faster with depth than across a field.

    Returns
    -------
    KrigedSoil
        Parameters and kriging variances at the points.
    """
    if variogram_model not in VARIOGRAM_MODELS:
        raise InputError(
            f"unknown variogram model {variogram_model!r}; use one of "
            f"{', '.join(VARIOGRAM_MODELS)}",
            column="variogram_model",
        )
    x = np.atleast_1d(np.asarray(x_m, dtype=float))
    y = np.atleast_1d(np.asarray(y_m, dtype=float))
    if x.shape != y.shape or x.ndim != 1 or not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise InputError(
            f"x_m and y_m must be finite 1-D arrays of one length, got shapes {x.shape}, "
            f"{y.shape}",
            column="x_m",
        )
    source = samples.attrs.get("source")
    if len(samples) < MIN_KRIGING_SAMPLES:
        raise InputError(f"{len(samples)} soil sample(s); kriging needs at least "
                         f"{MIN_KRIGING_SAMPLES} (one gives a constant field, two a field that "
                         "varies only along one line)", source=source)
    sample_depths = samples["depth_m"].to_numpy(dtype=float)
    three_d = np.ptp(sample_depths) > 0.0
    depth: FloatArray | None = None
    points: tuple[FloatArray, ...] = (x, y)
    if three_d:
        if depth_m is None:
            raise InputError(
                "samples are at several depths, so points need depth_m for 3-D kriging",
                source=source,
                column="depth_m",
            )
        depth = np.broadcast_to(np.asarray(depth_m, dtype=float), x.shape).copy()
        points = (x, y, depth)
    sample_xyz = samples[list(_LOCATION if three_d else _LOCATION[:2])].to_numpy(dtype=float)
    if range_m is None:
        scaled = sample_xyz * ([1.0, 1.0, vertical_anisotropy] if three_d else 1.0)
        spread = np.linalg.norm(scaled[:, None, :] - scaled[None, :, :], axis=-1)
        range_m = 0.5 * float(spread.max()) if spread.max() > 0 else 1.0
    if not range_m > 0:
        raise InputError(f"{range_m}; must be > 0 m", column="range_m")
    values: dict[str, FloatArray] = {}
    variance: dict[str, FloatArray] = {}
    for name, (forward, inverse) in _TRANSFORMS.items():
        data = forward(samples[name].to_numpy(dtype=float))
        estimate, variance[name] = _krige(
            sample_xyz, data, points, variogram_model, range_m, vertical_anisotropy
        )
        values[name] = inverse(np.clip(estimate, data.min(), data.max()))
    values["theta_r"] = np.minimum(values["theta_r"], values["theta_s"] - THETA_MIN_GAP)
    return KrigedSoil(
        x_m=x,
        y_m=y,
        depth_m=depth,
        variance=variance,
        variogram_model=variogram_model,
        range_m=float(range_m),
        **values,
    )


def _krige(
    sample_xyz: FloatArray,
    data: FloatArray,
    points: tuple[FloatArray, ...],
    variogram_model: str,
    range_m: float,
    vertical_anisotropy: float,
) -> tuple[FloatArray, FloatArray]:
    """Ordinary kriging of one variable; a constant variable is returned without kriging."""
    sill = float(np.var(data))
    if sill == 0.0:
        return np.full(points[0].shape, data[0]), np.zeros(points[0].shape)
    parameters = VARIOGRAM_MODELS[variogram_model](sill, range_m)
    if len(points) == 3:
        kriger = OrdinaryKriging3D(
            *sample_xyz.T,
            data,
            variogram_model=variogram_model,
            variogram_parameters=parameters,
            anisotropy_scaling_z=vertical_anisotropy,
            exact_values=True,
        )
    else:
        kriger = OrdinaryKriging(
            *sample_xyz.T,
            data,
            variogram_model=variogram_model,
            variogram_parameters=parameters,
            exact_values=True,
        )
    estimate, kriging_variance = kriger.execute("points", *points)
    return np.asarray(estimate, dtype=float), np.maximum(np.asarray(kriging_variance), 0.0)
