"""What a simulation returns: the :class:`Trajectory` (heads, ponded depths, cumulative
volumes, storage), its :class:`SolverStats`, and the names of the recorded volumes
(:data:`FLUX_NAMES`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.richards import RichardsModel

FloatArray = NDArray[np.float64]

FLUX_NAMES = ("irrigation", "rain", "infiltration", "evaporation", "uptake", "drainage", "runoff")
"""Cumulative volumes (m³) recorded in :attr:`Trajectory.cumulative_m3`."""


@dataclass
class SolverStats:
    """Work done by the integrator.

    ``steps`` and ``rejected_steps`` count sector steps in the multirate scheme (one round of
    the vectorised Newton solve advances many sectors); Newton iterations, Jacobian
    evaluations and factorisations are whole-field.
    """

    steps: int = 0
    rejected_steps: int = 0
    rejected_intervals: int = 0
    """Multirate intervals redone shorter because the lagged exchange was too inaccurate."""
    newton_iterations: int = 0
    jacobian_evaluations: int = 0
    factorizations: int = 0
    rhs_evaluations: int = 0
    wall_s: float = 0.0


@dataclass
class Trajectory:
    """Result of :func:`~pyomo_irr.simulate.simulate`.

    Attributes
    ----------
    times_s : ndarray, shape (T,)
    heads_m : ndarray, shape (T, n)
        Pressure head of every node (m).
    ponding_m : ndarray, shape (T, n_surface)
        Ponded depth on every surface node (m).
    cumulative_m3 : dict of str to ndarray, shape (T,)
        Cumulative volumes since the start, keys :data:`FLUX_NAMES` (m³).
    storage_m3 : ndarray, shape (T,)
        Water stored in the soil plus ponded on it (m³).
    stats : SolverStats
    """

    times_s: FloatArray
    heads_m: FloatArray
    ponding_m: FloatArray
    cumulative_m3: dict[str, FloatArray]
    storage_m3: FloatArray
    stats: SolverStats = field(default_factory=SolverStats)

    @property
    def final_heads_m(self) -> FloatArray:
        """Heads at the end (m)."""
        return self.heads_m[-1]

    @property
    def final_ponding_m(self) -> FloatArray:
        """Ponded depths at the end (m)."""
        return self.ponding_m[-1]

    def water_balance(self) -> dict[str, float]:
        """Storage change against the boundary fluxes over the whole run (m³).

        ``error = ΔS − (irrigation + rain − evaporation − uptake − drainage − runoff)``;
        ``relative_error`` divides by the sum of all the terms' magnitudes.
        """
        c = {k: float(v[-1] - v[0]) for k, v in self.cumulative_m3.items()}
        change = float(self.storage_m3[-1] - self.storage_m3[0])
        net_in = (c["irrigation"] + c["rain"] - c["evaporation"] - c["uptake"] - c["drainage"]
                  - c["runoff"])
        scale = abs(change) + sum(abs(c[k]) for k in FLUX_NAMES if k != "infiltration")
        error = change - net_in
        return {"storage_change": change, **c, "error": error,
                "relative_error": abs(error) / scale if scale > 0 else 0.0}

    def layer_heads(self, model: RichardsModel, layer: int) -> FloatArray:
        """Heads of one layer's nodes (T × nr·nθ, m; layer 0 at the surface)."""
        return self.heads_m[:, model.grid.layer_nodes(layer)]

