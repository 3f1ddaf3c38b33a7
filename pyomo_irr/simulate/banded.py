"""The Newton matrix of the simulator as a band matrix (:class:`SectorBandedMatrix`), factored
and solved with LAPACK's banded LU."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgbtrf, dgbtrs

from pyomo_irr.grid import FACE_AZIMUTHAL
from pyomo_irr.simulate.ponded import PondedField

FloatArray = NDArray[np.float64]


class SectorBandedMatrix:
    """Newton matrix ``W'(y) − β Δt ∂G/∂y`` without the azimuthal couplings, as a band matrix.

    The unknowns are reordered sector by sector, each sector as ``[p(ring 0…nr−1),
    h(layer 0, rings), h(layer 1, rings), …]``, so that radial and axial neighbours and the
    surface store lie within ``nr`` of each other: the matrix is banded with half-width ``nr``
    and LAPACK's banded LU (``dgbtrf``/``dgbtrs``) costs O(n·nr²). Azimuthal exchange between
    sectors is orders of magnitude weaker than the vertical one (transmissibility ratio
    ``Δz²/(r Δθ)²``, below 1 % on the default grid), so leaving it out of the Newton matrix only
    turns Newton's quadratic convergence into a fast linear one; the residual keeps every flux,
    so the converged step and its water balance are exact. In the multirate scheme the
    azimuthal exchange is lagged and the matrix is exact. ``β Δt`` may differ by sector.
    """

    def __init__(self, system: PondedField) -> None:
        g, d = system.model.grid, system.subdomain
        nr = g.nr
        block = nr * (g.nz + 1)
        sector = g.sector[d.nodes]
        rank = np.searchsorted(np.unique(sector), sector)  # the sector's place in the subdomain
        pos_h = rank * block + nr + g.layer[d.nodes] * nr + g.ring[d.nodes]
        pos_p = rank[d.top] * block + g.ring[system.surface]
        self.position = np.concatenate([pos_h, pos_p])
        self.size = self.position.size
        self.kl = self.ku = nr
        rows, cols = d.jacobian_pattern
        face_kind = np.concatenate([np.tile(d.face_kind, 4), np.full(d.n, -1)])
        self.keep = face_kind != FACE_AZIMUTHAL
        p_rows, p_cols = system.ponding_pattern
        self.entry_rows = np.concatenate([rows[self.keep], p_rows])
        cols = np.concatenate([cols[self.keep], p_cols])
        self.shape = (2 * self.kl + self.ku + 1, self.size)
        self.flat = np.concatenate([self._flat(self.position[self.entry_rows],
                                               self.position[cols]),
                                    self._flat(self.position, self.position)])
        self.lu: FloatArray | None = None
        self.pivots: NDArray[np.int32] | None = None
        self.dt_s: FloatArray | None = None

    def _flat(self, pr: NDArray[np.int64], pc: NDArray[np.int64]) -> NDArray[np.int64]:
        """Flat index in LAPACK's band storage ``ab[kl + ku + r − c, c]`` of rows ``pr``
        and columns ``pc`` (banded positions)."""
        return (self.kl + self.ku + pr - pc) * self.size + pc

    def is_current(self, dt_s: FloatArray) -> bool:
        """Whether the factorisation exists and was made with these steps."""
        return self.lu is not None and self.dt_s is not None \
            and np.array_equal(self.dt_s, dt_s)

    def factor(self, storage_derivative: FloatArray, entries: tuple[FloatArray, FloatArray],
               dt_s: FloatArray) -> bool:
        """Assemble and factor with the step ``dt_s`` of every unknown; ``False`` if singular."""
        soil, pond = entries
        data = np.concatenate([-dt_s[self.entry_rows] * np.concatenate([soil[self.keep], pond]),
                               storage_derivative])
        ab = np.bincount(self.flat, data, minlength=self.shape[0] * self.size).reshape(self.shape)
        lu, pivots, info = dgbtrf(ab, self.kl, self.ku)
        if info != 0:
            self.lu = None
            return False
        self.lu, self.pivots, self.dt_s = lu, pivots, dt_s.copy()
        return True

    def solve(self, rhs: FloatArray) -> FloatArray:
        """Solve with the last factorisation (unknowns in the simulator's order)."""
        assert self.lu is not None and self.pivots is not None
        banded = np.empty(self.size)
        banded[self.position] = rhs
        x, info = dgbtrs(self.lu, self.kl, self.ku, banded, self.pivots)
        return x[self.position]

