"""Settings of the full-order simulator: :class:`SimulationSettings` and the integrators'
names (:data:`METHODS`)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from pyomo_irr.config import SimulationConfig
from pyomo_irr.errors import InputError
from pyomo_irr.io import suggest

METHODS = ("bdf2", "scipy_bdf", "cvode")
"""Integrators of :func:`~pyomo_irr.simulate.simulate` (``SimulationSettings.method``)."""
_CONFIG = SimulationConfig()
"""The ``[simulation]`` section's declared defaults: the defaults of the fields it sets.
``max_ponding_m`` is the exception: a direct :func:`simulate` call keeps all water on the
field (``None``) unless told otherwise, while a scenario's plant runs off above 0.02 m."""


def _is_number(value: object) -> bool:
    """A real number that is not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of :func:`~pyomo_irr.simulate.simulate`.

    Attributes
    ----------
    method : {"bdf2", "scipy_bdf", "cvode"}
        Integrator (see :mod:`pyomo_irr.simulate`).
    rtol, atol_m : float
        Local-error tolerances on heads (relative, m); ponded depth uses ``atol_m`` too.
    max_step_s, initial_step_s : float
        Largest step and the first step after each input change (s).
    newton_tol_theta : float
        Newton stops when the largest update, as water content ``W'(y) δy / V``, is below
        this (m³/m³): a mass tolerance, well defined also where the soil is saturated.
    theta_tol : float
        Local-error tolerance on water content (m³/m³); a node passes the error test if its
        head error is within ``atol_m + rtol |h|`` or its water-content error within this.
    max_newton_iterations : int
    ponding_release_s : float
        ``τ``: time constant in which unponded supplied water enters the soil (s).
    max_ponding_m : float or None
        Ponded depth beyond which water runs off (m); ``None`` keeps all water on the field.
    output_interval_s : float
        Spacing of the recorded trajectory (s); values between steps (a sector's own steps in
        the multirate scheme) are interpolated linearly.
    multirate : bool
        Step every sector on its own clock while the pivot waters or water is ponded, with the
        azimuthal exchange lagged (:mod:`pyomo_irr.simulate.multirate`); ``False`` keeps one
        global step.
    multirate_sync_s : float
        Longest time the sectors' clocks run apart and the azimuthal exchange is held
        constant (s; default half a revolution); the clocks also meet at day boundaries and
        event starts and ends. Shorter is more accurate at the centre ring, longer cheaper
        (docs/simulator.md).
    lag_tol_theta : float
        Largest water-content error (m³/m³) a multirate interval may make by holding the
        azimuthal exchange ``E`` constant, estimated per node as ``½|E(t1) − E(t0)| L / V``;
        an interval beyond it is redone shorter and the next one starts shorter.
    """

    method: str = "bdf2"
    rtol: float = _CONFIG.rtol
    atol_m: float = _CONFIG.atol_m
    max_step_s: float = 6 * 3600.0
    initial_step_s: float = 10.0
    newton_tol_theta: float = 1e-10
    theta_tol: float = 1e-4
    max_newton_iterations: int = 10
    ponding_release_s: float = 60.0
    max_ponding_m: float | None = None
    output_interval_s: float = 3600.0
    multirate: bool = True
    multirate_sync_s: float = _CONFIG.multirate_sync_s
    lag_tol_theta: float = 3e-2

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"unknown method {self.method!r}; use one of {METHODS}",
                             column="method")
        for name in ("rtol", "atol_m", "max_step_s", "initial_step_s", "newton_tol_theta",
                     "theta_tol", "ponding_release_s", "output_interval_s", "multirate_sync_s",
                     "lag_tol_theta"):
            value = getattr(self, name)
            if not (_is_number(value) and np.isfinite(value) and value > 0):
                raise InputError(f"must be a number > 0, got {value!r}", column=name)
        if not (isinstance(self.max_newton_iterations, int)
                and not isinstance(self.max_newton_iterations, bool)
                and self.max_newton_iterations >= 1):
            raise InputError(f"must be a whole number >= 1, got {self.max_newton_iterations!r}",
                             column="max_newton_iterations")
        if not isinstance(self.multirate, bool):
            raise InputError(f"must be True or False, got {self.multirate!r}",
                             column="multirate")
        if self.max_ponding_m is not None and not (_is_number(self.max_ponding_m)
                                                   and self.max_ponding_m >= 0):
            raise InputError(f"must be a number >= 0 m, got {self.max_ponding_m!r}",
                             column="max_ponding_m")

    def with_overrides(self, **overrides: object) -> SimulationSettings:
        """A copy with the fields named in ``overrides`` replaced, checked like a new one.

        Raises
        ------
        InputError
            If a keyword is not a field, naming it and the valid names.
        """
        names = [f.name for f in fields(self)]
        for key in overrides:
            if key not in names:
                raise InputError(f"unknown simulation setting{suggest(key, names)}; valid "
                                 f"names: {', '.join(names)}", column=key)
        return replace(self, **overrides)  # type: ignore[arg-type]
