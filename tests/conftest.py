"""Shared small fixtures for the physics tests."""

from __future__ import annotations

import pytest

from pyomo_irr.grid import CylindricalGrid


@pytest.fixture
def small_grid() -> CylindricalGrid:
    """A 3 ring × 8 sector × 4 layer grid (96 nodes) of a 50 m × 0.30 m field."""
    return CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=3, ntheta=8, nz=4)
