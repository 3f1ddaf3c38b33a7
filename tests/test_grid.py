"""Cylindrical finite-volume grid: geometry, state order and face connectivity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyomo_irr.errors import InputError
from pyomo_irr.grid import FACE_AXIAL, FACE_AZIMUTHAL, FACE_RADIAL, CylindricalGrid

SHAPES = [(3, 8, 4), (5, 64, 6), (1, 1, 5), (2, 2, 3), (4, 3, 1)]


def test_default_grid() -> None:
    grid = CylindricalGrid()
    assert (grid.radius_m, grid.depth_m, grid.nr, grid.ntheta, grid.nz) == (50.0, 0.30, 5, 64, 6)
    assert grid.n == 1920
    assert grid.volumes.shape == (1920,)
    assert grid.surface_area.shape == (5 * 64,)


@pytest.mark.parametrize(("nr", "nt", "nz"), SHAPES)
def test_volumes_and_areas_sum_to_cylinder(nr: int, nt: int, nz: int) -> None:
    grid = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=nr, ntheta=nt, nz=nz)
    assert grid.volumes.sum() == pytest.approx(math.pi * 50.0**2 * 0.30, rel=1e-12)
    assert grid.surface_area.sum() == pytest.approx(math.pi * 50.0**2, rel=1e-12)
    assert np.all(grid.volumes > 0)
    # Annulus i has plan area ∝ (i+1)² − i² = 2i + 1.
    ratio = grid.surface_area / grid.surface_area[0]
    np.testing.assert_allclose(ratio, 2 * grid.ring[: grid.n_surface] + 1, rtol=1e-12)


def test_state_order(small_grid: CylindricalGrid) -> None:
    g = small_grid
    nr, nt, nz = g.nr, g.ntheta, g.nz
    seen = []
    for k in range(nz):
        for i in range(nr):
            for j in range(nt):
                idx = k * (nr * nt) + i * nt + j
                assert g.index(k, i, j) == idx
                assert (g.layer[idx], g.ring[idx], g.sector[idx]) == (k, i, j)
                seen.append(idx)
    assert sorted(seen) == list(range(g.n))
    np.testing.assert_array_equal(g.surface_nodes, np.arange(nr * nt))
    np.testing.assert_array_equal(g.bottom_nodes, np.arange((nz - 1) * nr * nt, nz * nr * nt))
    np.testing.assert_array_equal(g.layer_nodes(2), np.arange(2 * nr * nt, 3 * nr * nt))


def test_node_positions(small_grid: CylindricalGrid) -> None:
    g = small_grid
    dz = 0.30 / 4
    assert np.all(g.z[g.surface_nodes] == pytest.approx(-dz / 2))
    assert np.all(g.z[g.bottom_nodes] == pytest.approx(-0.30 + dz / 2))
    np.testing.assert_allclose(g.r, (g.ring + 0.5) * 50.0 / 3)
    np.testing.assert_allclose(g.theta, (g.sector + 0.5) * 2 * math.pi / 8)
    assert np.all(g.z < 0) and np.all(g.z > -0.30)


def _faces_per_node(grid: CylindricalGrid, kind: int) -> np.ndarray:
    mask = grid.face_kind == kind
    return (np.bincount(grid.face_a[mask], minlength=grid.n)
            + np.bincount(grid.face_b[mask], minlength=grid.n))


@pytest.mark.parametrize(("nr", "nt", "nz"), SHAPES)
def test_face_counts(nr: int, nt: int, nz: int) -> None:
    g = CylindricalGrid(nr=nr, ntheta=nt, nz=nz)
    # Totals: radial nz(nr−1)nθ, azimuthal nz·nr·nθ (periodic; one face pair for nθ = 2,
    # none for nθ = 1), axial (nz−1)·nr·nθ.
    n_az = nz * nr * nt if nt > 2 else (nz * nr if nt == 2 else 0)
    assert np.sum(g.face_kind == FACE_RADIAL) == nz * (nr - 1) * nt
    assert np.sum(g.face_kind == FACE_AZIMUTHAL) == n_az
    assert np.sum(g.face_kind == FACE_AXIAL) == (nz - 1) * nr * nt
    # Per node: two radial neighbours except at the centre and outer rings, two axial except
    # top and bottom, two azimuthal whenever nθ >= 2.
    radial = np.where((g.ring == 0) | (g.ring == nr - 1), 1, 2) if nr > 1 else np.zeros(g.n)
    axial = np.where((g.layer == 0) | (g.layer == nz - 1), 1, 2) if nz > 1 else np.zeros(g.n)
    azimuthal = np.full(g.n, 2 if nt >= 2 else 0)
    if nt == 2:
        azimuthal = np.ones(g.n)  # the two faces to the one neighbour are one merged face
    np.testing.assert_array_equal(_faces_per_node(g, FACE_RADIAL), radial)
    np.testing.assert_array_equal(_faces_per_node(g, FACE_AXIAL), axial)
    np.testing.assert_array_equal(_faces_per_node(g, FACE_AZIMUTHAL), azimuthal)


def test_faces_join_true_neighbours(small_grid: CylindricalGrid) -> None:
    g = small_grid
    a, b, kind = g.face_a, g.face_b, g.face_kind
    assert np.all(a != b)
    rad, az, ax = kind == FACE_RADIAL, kind == FACE_AZIMUTHAL, kind == FACE_AXIAL
    assert np.all((g.ring[b] - g.ring[a])[rad] == 1)
    assert np.all((g.layer[b] - g.layer[a])[ax] == 1)
    assert np.all((g.layer[a] == g.layer[b])[rad | az])
    assert np.all((g.ring[a] == g.ring[b])[az | ax])
    assert np.all(((g.sector[b] - g.sector[a]) % g.ntheta)[az] == 1)
    # No face is listed twice.
    pairs = {(int(x), int(y)) for x, y in zip(a, b, strict=True)}
    assert len(pairs) == a.size
    np.testing.assert_allclose(g.face_dz_m, g.z[b] - g.z[a])
    np.testing.assert_allclose(g.face_dz_m[ax], -0.30 / 4)
    np.testing.assert_array_equal(g.face_dz_m[rad | az], 0.0)


def test_periodic_faces(small_grid: CylindricalGrid) -> None:
    g = small_grid
    az = g.face_kind == FACE_AZIMUTHAL
    wrap = az & (g.sector[g.face_a] == g.ntheta - 1)
    assert np.sum(wrap) == g.nr * g.nz
    assert np.all(g.sector[g.face_b[wrap]] == 0)
    assert np.all(g.ring[g.face_b[wrap]] == g.ring[g.face_a[wrap]])
    assert np.all(g.layer[g.face_b[wrap]] == g.layer[g.face_a[wrap]])


@pytest.mark.parametrize(("nr", "nt", "nz"), SHAPES)
def test_transmissibilities(nr: int, nt: int, nz: int) -> None:
    g = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=nr, ntheta=nt, nz=nz)
    t = g.face_transmissibility_m
    assert np.all(t > 0) and np.all(np.isfinite(t))
    dr, dz = 50.0 / nr, 0.30 / nz
    ax, rad = g.face_kind == FACE_AXIAL, g.face_kind == FACE_RADIAL
    # Face areas recovered as A = T·d add up to known surfaces: each layer interface is a full
    # disc πR²; the radial faces at r = (i+1)Δr form a cylinder 2π r D over the depth.
    area_ax = t[ax] * dz
    assert area_ax.sum() == pytest.approx((nz - 1) * math.pi * 50.0**2, rel=1e-12)
    area_rad = t[rad] * dr
    r_face = (g.ring[g.face_a[rad]] + 1) * dr
    for radius in np.unique(r_face):
        assert area_rad[r_face == radius].sum() == pytest.approx(
            2 * math.pi * radius * 0.30, rel=1e-12)


@pytest.mark.parametrize(("nr", "nt", "nz"), [(3, 8, 4), (5, 64, 6), (2, 5, 2)])
def test_divergence_theorem_constant_field(nr: int, nt: int, nz: int) -> None:
    """Each control volume is closed: a constant vector field has zero net outflow.

    Interior face areas are ``A = T·d`` (``d`` = Δr, r_i Δθ or Δz); the boundary faces are the
    surface and bottom discs (``surface_area``) and the outer cylinder R Δθ Δz. The integral of
    the outward normal over a curved radial face spanning [θ_j, θ_j+1] is
    ``A/Δθ (sin θ_j+1 − sin θ_j, cos θ_j − cos θ_j+1, 0)``.
    """
    g = CylindricalGrid(radius_m=50.0, depth_m=0.30, nr=nr, ntheta=nt, nz=nz)
    dr, dth, dz = g.dr, g.dtheta, g.dz
    th0 = g.sector * dth
    th1 = th0 + dth

    def radial_normal_integral(area: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return (area / dth)[:, None] * np.stack(
            [np.sin(th1[idx]) - np.sin(th0[idx]), np.cos(th0[idx]) - np.cos(th1[idx]),
             np.zeros(idx.size)], axis=1)

    for field in np.eye(3):
        out = np.zeros(g.n)
        a, b, t, kind = g.face_a, g.face_b, g.face_transmissibility_m, g.face_kind
        rad = kind == FACE_RADIAL
        flux = radial_normal_integral(t[rad] * dr, a[rad]) @ field  # outward of a (+r)
        np.add.at(out, a[rad], flux)
        np.add.at(out, b[rad], -flux)
        az = kind == FACE_AZIMUTHAL
        area = t[az] * g.r[a[az]] * dth
        normal = np.stack([-np.sin(th1[a[az]]), np.cos(th1[a[az]]), np.zeros(area.size)], axis=1)
        flux = area * (normal @ field)
        np.add.at(out, a[az], flux)
        np.add.at(out, b[az], -flux)
        ax = kind == FACE_AXIAL
        flux = t[ax] * dz * -field[2]  # a is above b: outward normal of a is −z
        np.add.at(out, a[ax], flux)
        np.add.at(out, b[ax], -flux)
        # Boundary faces: top (+z), bottom (−z), outer cylinder.
        out[g.surface_nodes] += g.surface_area * field[2]
        out[g.bottom_nodes] -= g.surface_area * field[2]
        outer = np.flatnonzero(g.ring == nr - 1)
        out[outer] += radial_normal_integral(np.full(outer.size, 50.0 * dth * dz), outer) @ field
        scale = 50.0 * dth * dz
        np.testing.assert_allclose(out / scale, 0.0, atol=1e-12)


def test_grid_is_read_only(small_grid: CylindricalGrid) -> None:
    with pytest.raises(ValueError):
        small_grid.volumes[0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"nr": 0}, "nr"), ({"ntheta": -3}, "ntheta"), ({"nz": 2.5}, "nz"), ({"nz": 0}, "nz"),
     ({"radius_m": 0.0}, "radius_m"), ({"depth_m": -0.3}, "depth_m"),
     ({"radius_m": float("nan")}, "radius_m"), ({"depth_m": float("inf")}, "depth_m")],
)
def test_bad_sizes_raise(kwargs: dict, name: str) -> None:
    with pytest.raises(InputError, match=name):
        CylindricalGrid(**kwargs)
