"""Full-order Richards model: equilibria, symmetry, Jacobian, conservation, 1-D limit."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from pyomo_irr.crop import get_crop
from pyomo_irr.errors import InputError
from pyomo_irr.grid import CylindricalGrid
from pyomo_irr.richards import RichardsModel, Subdomain
from pyomo_irr.soil import SOILS, VanGenuchten

MM_DAY = 1e-3 / 86400.0
LOAM = SOILS["loam"]


def typical_rate(soil: VanGenuchten, h: float, dz: float) -> float:
    """Head rate (m/s) that a unit total-head gradient imbalance gives in a layer, K/(Δz C)."""
    return float(soil.conductivity(h) / (dz * soil.capacity(h)))


# -- equilibria -------------------------------------------------------------------------------
@pytest.mark.parametrize("layered", [False, True])
def test_hydrostatic_equilibrium_is_steady(make_model: Callable[..., RichardsModel],
                                            layered: bool) -> None:
    grid = CylindricalGrid()  # default 1920 nodes
    model = make_model(grid, "layered" if layered else "loam", None, "no_flux")
    h0 = -1.0
    h = h0 - grid.z  # total head h + z = h0 everywhere
    rate = model.rhs(h, np.zeros(grid.n_surface))
    scale = typical_rate(SOILS["clay_loam"] if layered else LOAM, -1.2, grid.dz)
    # Found: 2.9e-15 (uniform) — the floor is round-off in h0 − z, ~ulp(h)/Δz ≈ 4e-15, so the
    # bound is 1e-14 rather than 1e-15. A uniform head (gravity unbalanced) gives O(1).
    assert np.max(np.abs(rate)) < 1e-14 * scale
    unbalanced = model.rhs(np.full(grid.n, h0), 0.0)
    assert np.max(np.abs(unbalanced)) > 0.1 * scale


def test_unit_gradient_free_drainage(small_grid: CylindricalGrid,
                                     make_model: Callable[..., RichardsModel]) -> None:
    """A uniform head drains at K(h): with u = K(h) on top it is a steady state."""
    h0 = -0.8
    k0 = float(LOAM.conductivity(h0))
    model = make_model(small_grid, "loam", None, "free_drainage")
    h = np.full(small_grid.n, h0)
    fluxes = model.boundary_fluxes(h, 0.0)
    assert fluxes["drainage"] == pytest.approx(k0 * math.pi * 50.0**2, rel=1e-12)
    rate = model.rhs(h, np.full(small_grid.n_surface, k0))
    assert np.max(np.abs(rate)) < 1e-12 * typical_rate(LOAM, h0, small_grid.dz)
    # Without input only the top layer changes, and it loses exactly K(h) per area.
    q = model.net_flux(h, 0.0)
    top = small_grid.surface_nodes
    np.testing.assert_allclose(q[top], -k0 * small_grid.surface_area, rtol=1e-12)
    np.testing.assert_allclose(np.delete(q, top), 0.0, atol=1e-12 * k0 * 1e3)


# -- symmetry ---------------------------------------------------------------------------------
def test_uniform_input_keeps_sectors_identical(small_grid: CylindricalGrid,
                                               make_model: Callable[..., RichardsModel]
                                               ) -> None:
    g = small_grid
    model = make_model(g, "layered", "grass")
    h = -1.0 - 0.5 * g.ring - 0.7 * g.layer  # varies by ring and layer, not by sector
    u = (2.0 + g.ring[: g.n_surface]) * 1e-6  # per ring (pivot sprinklers), same per sector
    tp, ev = 3.0 * MM_DAY, 1.0 * MM_DAY
    rate = model.rhs(h, u, tp, ev).reshape(g.nz, g.nr, g.ntheta)
    assert np.max(np.abs(rate)) > 0
    spread = np.max(np.abs(rate - rate[:, :, :1]))
    assert spread <= 1e-14 * np.max(np.abs(rate))

    sol = solve_ivp(lambda t, y: model.rhs(y, u, tp, ev), (0.0, 3 * 3600.0), h, method="BDF",
                    jac=lambda t, y: model.jacobian(y, u, tp, ev), rtol=1e-8, atol=1e-10)
    assert sol.status == 0
    end = sol.y[:, -1].reshape(g.nz, g.nr, g.ntheta)
    assert np.max(np.abs(end - h.reshape(end.shape))) > 1e-3  # it did move
    assert np.max(np.abs(end - end[:, :, :1])) < 1e-9


# -- Jacobian ---------------------------------------------------------------------------------
def test_jacobian_matches_finite_differences(small_grid: CylindricalGrid,
                                             make_model: Callable[..., RichardsModel]) -> None:
    g = small_grid
    model = make_model(g, "layered", "grass", "free_drainage")
    crop = get_crop("grass")
    rng = np.random.default_rng(3)
    # Tp = 4.5 mm/d gives h3 = −2.75 m; heads on the plateau (−0.4…−2.5 m) and on the dry
    # ramp (−3…−12 m), none within 0.1 m of a Feddes kink.
    tp, ev = 4.5 * MM_DAY, 1.5 * MM_DAY
    assert float(crop.h3(tp)) == pytest.approx(-2.75)
    plateau = rng.uniform(-2.5, -0.4, g.n)
    dry = rng.uniform(-12.0, -3.0, g.n)
    h = np.where(rng.random(g.n) < 0.5, plateau, dry)
    u = rng.uniform(0.0, 5e-6, g.n_surface)
    jac = model.jacobian(h, u, tp, ev).toarray()
    fd = np.empty_like(jac)
    for j in range(g.n):
        step = 1e-6 * max(1.0, abs(h[j]))
        hp, hm = h.copy(), h.copy()
        hp[j] += step
        hm[j] -= step
        fd[:, j] = (model.rhs(hp, u, tp, ev) - model.rhs(hm, u, tp, ev)) / (2 * step)
    err = np.max(np.abs(jac - fd)) / np.max(np.abs(fd))
    assert err < 1e-6
    # Every FD nonzero lies in the analytic sparsity pattern.
    pattern = model.jacobian(h, u, tp, ev)
    assert np.all(pattern.toarray()[np.abs(fd) > 1e-12 * np.abs(fd).max()] != 0)


# -- conservation -----------------------------------------------------------------------------
@pytest.mark.parametrize("bottom", ["free_drainage", "no_flux"])
def test_net_flux_sums_to_boundary_fluxes(small_grid: CylindricalGrid,
                                          make_model: Callable[..., RichardsModel],
                                          bottom: str) -> None:
    g = small_grid
    model = make_model(g, "layered", "lettuce", bottom)
    rng = np.random.default_rng(7)
    h = rng.uniform(-10.0, -0.05, g.n)
    u = rng.uniform(0.0, 1e-5, g.n_surface)
    tp, ev = 4.0 * MM_DAY, 2.0 * MM_DAY
    total = model.net_flux(h, u, tp, ev).sum()
    b = model.boundary_fluxes(h, u, tp, ev)
    expected = b["inflow"] - b["evaporation"] - b["uptake"] - b["drainage"]
    assert b["inflow"] == pytest.approx(np.sum(u * g.surface_area), rel=1e-14)
    assert (b["drainage"] == 0.0) == (bottom == "no_flux")
    assert b["uptake"] > 0 and b["evaporation"] > 0
    scale = b["inflow"] + b["evaporation"] + b["uptake"] + b["drainage"]
    assert abs(total - expected) < 1e-12 * scale


@pytest.mark.parametrize("root_depth_m", [0.30, 0.125])
def test_uptake_at_full_alpha(small_grid: CylindricalGrid,
                              make_model: Callable[..., RichardsModel],
                              root_depth_m: float) -> None:
    """With α = 1 the field transpires Tp over its whole plan area (πR²), any root depth."""
    g = small_grid
    model = make_model(g, "loam", "grass", "no_flux", root_depth_m=root_depth_m)
    h = np.full(g.n, -1.0)  # plateau: h2 = −0.25 > h > h3 = −2 m
    tp = 5.0 * MM_DAY
    b = model.boundary_fluxes(h, 0.0, tp, 0.0)
    field = math.pi * 50.0**2
    assert b["uptake"] == pytest.approx(tp * field, rel=1e-12)
    assert model.net_flux(h, 0.0, tp, 0.0).sum() == pytest.approx(-tp * field, rel=1e-10)
    # No uptake from layers wholly below the roots (layer tops at 0, 0.075, 0.15, 0.225 m).
    q_no_crop = make_model(g, "loam", None, "no_flux").net_flux(h, 0.0)
    sink = q_no_crop - model.net_flux(h, 0.0, tp, 0.0)
    below = g.layer * g.dz >= root_depth_m
    np.testing.assert_allclose(sink[below], 0.0, atol=1e-20)


# -- 1-D limit against an independent fine-grid solution -------------------------------------
FLUX_M_PER_S, DEPTH_M, DURATION_S, H_INIT_M = 1e-6, 0.30, 86400.0, -2.0
T_FRONT_S = 6 * 3600.0
SPECIFIC_STORAGE = 1e-5  # same S_s as the model's default, part of the equation solved


def _vg_loam(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """θ, C and K of loam written out from van Genuchten (1980), independent of soil.py."""
    theta_r, theta_s, alpha, n, ks = 0.078, 0.43, 3.6, 1.56, 2.889e-6
    m = 1.0 - 1.0 / n
    x = alpha * np.maximum(-h, 1e-300)
    se = (1.0 + x**n) ** (-m)
    theta = theta_r + (theta_s - theta_r) * se
    cap = (theta_s - theta_r) * m * n * alpha * x ** (n - 1.0) * (1.0 + x**n) ** (-m - 1.0)
    k = ks * np.sqrt(se) * (1.0 - (1.0 - se ** (1.0 / m)) ** m) ** 2
    return theta, np.where(h < 0, cap, 0.0), np.where(h < 0, k, ks)


@pytest.fixture(scope="module")
def reference_1d() -> dict:
    """Method of lines, 200 cells, arithmetic-mean interface K, last state = drainage (m)."""
    nf = 200
    dz = DEPTH_M / nf

    def f(t: float, y: np.ndarray) -> np.ndarray:
        h = y[:nf]
        _, cap, k = _vg_loam(h)
        q = np.empty(nf + 1)  # downward flux at the nf + 1 interfaces (m/s)
        q[0] = FLUX_M_PER_S
        q[1:-1] = 0.5 * (k[:-1] + k[1:]) * ((h[:-1] - h[1:]) / dz + 1.0)
        q[-1] = k[-1]  # unit gradient
        return np.concatenate([(q[:-1] - q[1:]) / (dz * (cap + SPECIFIC_STORAGE)), q[-1:]])

    sparsity = sp.diags([1.0, 1.0, 1.0], [-1, 0, 1], shape=(nf + 1, nf + 1)).tolil()
    sparsity[nf, nf - 1] = 1.0
    y0 = np.concatenate([np.full(nf, H_INIT_M), [0.0]])
    sol = solve_ivp(f, (0.0, DURATION_S), y0, method="BDF", rtol=1e-7, atol=1e-10,
                    jac_sparsity=sparsity, t_eval=[T_FRONT_S, DURATION_S])
    assert sol.status == 0

    def storage(h: np.ndarray) -> float:
        return np.sum(dz * (_vg_loam(h)[0] + SPECIFIC_STORAGE * h))

    return {"depth": (np.arange(nf) + 0.5) * dz, "h_front": sol.y[:nf, 0],
            "h_end": sol.y[:nf, 1], "drainage": sol.y[nf, 1],
            "storage_change": storage(sol.y[:nf, 1]) - storage(y0[:nf])}


@pytest.fixture(scope="module")
def model_1d() -> dict:
    grid = CylindricalGrid(radius_m=1.0, depth_m=DEPTH_M, nr=1, ntheta=1, nz=30)
    model = RichardsModel(grid, LOAM, bottom="free_drainage")
    n, area = grid.n, float(grid.surface_area.sum())
    u = np.full(1, FLUX_M_PER_S)

    def f(t: float, y: np.ndarray) -> np.ndarray:
        k, _ = model.conductivity(y[:n])
        return np.concatenate([model.rhs(y[:n], u), [area * k[-1]]])

    def jac(t: float, y: np.ndarray) -> sp.spmatrix:
        _, dk = model.conductivity(y[:n])
        row = sp.csr_matrix(([area * dk[-1]], ([0], [n - 1])), shape=(1, n))
        return sp.bmat([[model.jacobian(y[:n], u), sp.csr_matrix((n, 1))],
                        [row, sp.csr_matrix((1, 1))]], format="csc")

    y0 = np.concatenate([np.full(n, H_INIT_M), [0.0]])
    sol = solve_ivp(f, (0.0, DURATION_S), y0, method="BDF", jac=jac, rtol=1e-7, atol=1e-10,
                    t_eval=[T_FRONT_S, DURATION_S])
    assert sol.status == 0
    h_end = sol.y[:n, 1]
    change = (model.storage_m3(h_end).sum() - model.storage_m3(y0[:n]).sum()) / area
    return {"depth": -grid.z, "h_front": sol.y[:n, 0], "h_end": h_end,
            "drainage": sol.y[n, 1] / area, "storage_change": change}


def test_1d_water_balance(model_1d: dict, reference_1d: dict) -> None:
    applied = FLUX_M_PER_S * DURATION_S  # 86.4 mm
    for result in (model_1d, reference_1d):
        # Storage change = input − drainage to solver tolerance (found 3e-8 relative).
        assert result["storage_change"] == pytest.approx(applied - result["drainage"],
                                                         rel=1e-6, abs=1e-6 * applied)
        assert 0.1 * applied < result["drainage"] < 0.5 * applied  # the front got through
    # Model (30 layers) vs reference (200): found 4.5e-6 and 1.6e-5 relative.
    assert model_1d["storage_change"] == pytest.approx(reference_1d["storage_change"], rel=1e-4)
    assert model_1d["drainage"] == pytest.approx(reference_1d["drainage"], rel=1e-4)


def test_1d_head_profile_after_one_day(model_1d: dict, reference_1d: dict) -> None:
    ref = np.interp(model_1d["depth"], reference_1d["depth"], reference_1d["h_end"])
    # Near the unit-gradient steady state K(h) = 1e-6 m/s (h ≈ −0.059 m); found 6.7e-6 m.
    assert np.max(np.abs(model_1d["h_end"] - ref)) < 5e-5
    assert float(LOAM.conductivity(ref[-1])) == pytest.approx(FLUX_M_PER_S, rel=0.05)


def test_1d_wetting_front_after_six_hours(model_1d: dict, reference_1d: dict) -> None:
    depth, h = model_1d["depth"], model_1d["h_front"]
    ref = np.interp(depth, reference_1d["depth"], reference_1d["h_front"])

    def front_depth(d: np.ndarray, head: np.ndarray) -> float:
        """The first depth where h drops below −1 m, interpolated linearly."""
        i = int(np.argmax(head < -1.0))
        return float(np.interp(-1.0, [head[i], head[i - 1]], [d[i], d[i - 1]]))

    # Front ≈ 0.125 m; the 1 cm grid places it within a fraction of a cell (found < 2 mm).
    assert front_depth(depth, h) == pytest.approx(
        front_depth(reference_1d["depth"], reference_1d["h_front"]), abs=5e-3)
    wet = ref > -0.5  # behind the front heads agree to a few % (found 3 %)
    assert wet.sum() >= 8
    np.testing.assert_allclose(h[wet], ref[wet], rtol=0.05)
    dry = depth > 0.2  # ahead of it the soil is still at its initial head
    np.testing.assert_allclose(h[dry], H_INIT_M, atol=1e-3)


def test_invalid_bottom_raises(small_grid: CylindricalGrid) -> None:
    with pytest.raises(InputError, match="bottom"):
        RichardsModel(small_grid, LOAM, bottom="seepage")


def test_wrong_number_of_soils_raises(small_grid: CylindricalGrid) -> None:
    with pytest.raises(InputError, match="soil"):
        RichardsModel(small_grid, [LOAM] * (small_grid.n - 1))


def test_face_flux_and_closed_faces(small_grid: CylindricalGrid,
                                    make_model: Callable[..., RichardsModel]) -> None:
    """Face fluxes add up to the net flux; closing faces removes exactly their exchange."""
    from pyomo_irr.grid import FACE_AZIMUTHAL

    g = small_grid
    model = make_model(g, "layered", "grass")
    h = -1.0 - 0.3 * g.sector - 0.2 * g.layer
    tp, ev = 3.0 * MM_DAY, 1.0 * MM_DAY
    q = model.face_flux(h)
    exchange = np.bincount(g.face_a, q, minlength=g.n) - np.bincount(g.face_b, q, minlength=g.n)
    boundary = model.node_boundary_fluxes(h, 0.0, tp, ev)
    sources = boundary["inflow"] - boundary["evaporation"] - boundary["uptake"] - boundary[
        "drainage"]
    np.testing.assert_allclose(model.net_flux(h, 0.0, tp, ev), exchange + sources, rtol=1e-12,
                               atol=1e-18)
    azimuthal = g.face_kind == FACE_AZIMUTHAL
    q_az = model.face_flux(h, azimuthal)
    az = np.bincount(g.face_a[azimuthal], q_az, minlength=g.n) - np.bincount(
        g.face_b[azimuthal], q_az, minlength=g.n)
    columns = Subdomain.sectors(g, np.arange(g.ntheta))
    closed = model.net_flux(h, 0.0, tp, ev, subdomain=columns)
    np.testing.assert_allclose(closed + az, model.net_flux(h, 0.0, tp, ev), rtol=1e-10,
                               atol=1e-18)
    _, entries = model.net_flux_and_jacobian_entries(h, 0.0, tp, ev, subdomain=columns)
    rows, cols = columns.jacobian_pattern
    assert entries.size == rows.size
    assert not np.any(g.sector[rows] != g.sector[cols])  # no coupling between sectors
    totals = model.boundary_fluxes(h, 0.0, tp, ev)
    assert totals["uptake"] == pytest.approx(boundary["uptake"].sum(), rel=1e-14)


def test_sector_columns_are_the_closed_field_restricted(
        small_grid: CylindricalGrid, make_model: Callable[..., RichardsModel]) -> None:
    """The columns of some sectors, evaluated on their own, give the fluxes and Jacobian of the
    whole field with its azimuthal faces closed, at those sectors' nodes."""
    g = small_grid
    model = make_model(g, "layered", "grass")
    h = -1.0 - 0.3 * g.sector - 0.2 * g.layer + 0.05 * g.ring
    u = 1e-6 * (1.0 + g.ring[g.surface_nodes])
    tp, ev = 3.0 * MM_DAY, 1.0 * MM_DAY
    all_columns = Subdomain.sectors(g, np.arange(g.ntheta))
    q_all, e_all = model.net_flux_and_jacobian_entries(h, u, tp, ev, subdomain=all_columns)
    some = Subdomain.sectors(g, [0, 2])
    nodes = some.nodes
    assert set(g.sector[nodes]) == {0, 2} and nodes.size == 2 * g.n // g.ntheta
    q_some, e_some = model.net_flux_and_jacobian_entries(h[nodes], u[nodes[some.top]], tp, ev,
                                                         subdomain=some)
    np.testing.assert_allclose(q_some, q_all[nodes], rtol=1e-13, atol=1e-20)
    rows, cols = some.jacobian_pattern
    jac_some = sp.csr_matrix((e_some, (rows, cols)), shape=(nodes.size,) * 2).toarray()
    rows, cols = all_columns.jacobian_pattern
    jac_all = sp.csr_matrix((e_all, (rows, cols)), shape=(g.n,) * 2).toarray()
    np.testing.assert_allclose(jac_some, jac_all[np.ix_(nodes, nodes)], rtol=1e-13, atol=1e-20)
    storage = model.storage_m3(h)
    np.testing.assert_allclose(model.storage_m3(h[nodes], some), storage[nodes], rtol=1e-15)
    boundary = model.node_boundary_fluxes(h, u[0], tp, ev)
    for name, values in model.node_boundary_fluxes(h[nodes], u[0], tp, ev,
                                                   subdomain=some).items():
        np.testing.assert_allclose(values, boundary[name][nodes], rtol=1e-15, err_msg=name)
