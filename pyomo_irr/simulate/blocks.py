"""Unknowns solved together: partitions of the unknowns into groups on their own clocks
(:class:`Groups`), a subdomain's system with its Newton matrix and groups (:class:`Block`), and
the blocks one integration uses, kept in a cache (:class:`Blocks`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.simulate.banded import SectorBandedMatrix
from pyomo_irr.simulate.ponded import PondedField

FloatArray = NDArray[np.float64]

BLOCK_CACHE_SIZE = 512
"""Sets of sector columns whose models and Newton matrices a simulation keeps."""


class Groups:
    """A partition of the unknowns into groups that step on their own clocks.

    One group is the global scheme; one group per sector the multirate scheme.
    """

    def __init__(self, of_unknown: NDArray[np.int64]) -> None:
        self.of_unknown = of_unknown
        self.count = int(of_unknown.max()) + 1
        self.order = np.argsort(of_unknown, kind="stable")
        self.starts = np.searchsorted(of_unknown[self.order], np.arange(self.count))

    def max(self, values: FloatArray) -> FloatArray:
        """Largest value in every group."""
        return np.maximum.reduceat(values[self.order], self.starts)

    def expand(self, per_group: NDArray) -> NDArray:
        """Per-group values on every unknown."""
        return per_group[self.of_unknown]


@dataclass
class Block:
    """Unknowns solved together in one Newton iteration per round: a subdomain's system, its
    Newton matrix, and its groups of unknowns that keep their own clocks.

    ``members[g]`` is local group ``g``'s group in the interval (its sector in the multirate
    scheme, 0 in the global one).
    """

    system: PondedField
    matrix: SectorBandedMatrix
    groups: Groups
    members: NDArray[np.int64]

    @classmethod
    def whole(cls, field: PondedField) -> Block:
        """The whole field's system ``field`` as one group."""
        return cls(field, SectorBandedMatrix(field),
                   Groups(np.zeros(field.unknowns.size, dtype=np.int64)),
                   np.zeros(1, dtype=np.int64))

    @classmethod
    def columns(cls, field: PondedField, sectors: NDArray[np.int64]) -> Block:
        """The columns of ``sectors`` (increasing) of the whole field's system ``field``, with
        one group per sector."""
        system = field.sectors(sectors)
        return cls(system, SectorBandedMatrix(system),
                   Groups(np.searchsorted(sectors, system.sector_of_unknown)), sectors)


class Blocks:
    """The blocks an integration uses: the whole field, and the columns of the sectors still
    stepping in a multirate interval. That set shrinks within an interval and the same sets
    recur with every revolution, so blocks are kept (up to :data:`BLOCK_CACHE_SIZE`)."""

    def __init__(self, field: PondedField) -> None:
        self.field = Block.whole(field)
        self.cache: dict[bytes, Block] = {}
        self.last = self.field

    def refresh(self) -> None:
        """Drop the factorisations in use (the fluxes changed)."""
        self.field.matrix.lu = self.last.matrix.lu = None

    def columns(self, sectors: NDArray[np.int64]) -> Block:
        """The block of the columns of ``sectors`` (increasing), without a factorisation
        when it was not the last one used."""
        key = sectors.tobytes()
        block = self.cache.get(key)
        if block is None:
            if len(self.cache) >= BLOCK_CACHE_SIZE:
                del self.cache[next(iter(self.cache))]
            block = self.cache[key] = Block.columns(self.field.system, sectors)
        if block is not self.last:
            self.last.matrix.lu = None  # stale once another block steps; frees memory
            self.last = block
        return block
