"""The soil + surface-store system integrated by the simulator (:class:`PondedField`) and its
inputs over a stretch without input change (:class:`Inputs`).

The plant integrates the soil heads ``h`` (one per node) together with the ponded depth ``p``
(m, one per surface node). Under the arm the instantaneous rate is ``nθ`` times the
revolution-averaged rate, far above the soils' Ks, so water ponds and infiltrates after the arm
has passed (DESIGN §9). The surface store obeys

.. math::

    \\frac{dp}{dt} = s - q_\\mathrm{inf} - q_\\mathrm{off},\\qquad
    q_\\mathrm{inf} = \\operatorname{smin}\\Big(s + \\frac{p}{\\tau},\\;
        \\bar K\\,\\frac{p - h_\\mathrm{top} + \\Delta z/2}{\\Delta z/2}\\Big),\\qquad
    q_\\mathrm{off} = \\frac{\\max(p - p_\\max, 0)}{\\tau}

with ``s`` the supplied flux (irrigation + rain), ``K̄ = (Ks + K(h_top))/2`` the surface face's
conductivity with a saturated surface, ``τ`` (default 60 s) the time constant in which
unponded supply enters the soil, and ``smin`` the minimum smoothed over a width of
``10⁻² Ks`` so that Newton's method sees a differentiable switch. The second argument is the
flux of a Dirichlet condition ``h = p`` at the surface: while water stands, the top
condition is the ponding head, as in HYDRUS; when it is gone, the condition is the supplied
flux.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.grid import FACE_AZIMUTHAL
from pyomo_irr.richards import RichardsModel, Subdomain
from pyomo_irr.simulate.results import FLUX_NAMES
from pyomo_irr.simulate.settings import SimulationSettings

FloatArray = NDArray[np.float64]

SMOOTH_MIN_FRACTION = 1e-2
"""Width of the smooth minimum between supply and infiltration capacity, as a fraction of Ks."""


@dataclass(frozen=True)
class Inputs:
    """Inputs of a :class:`PondedField` while none of them changes.

    Attributes
    ----------
    irrigation_m_per_s : ndarray, shape (ns,)
        Irrigation into each of the system's surface stores (m/s).
    rain_m_per_s, tp_m_per_s, ev_m_per_s : float
        Rain, potential transpiration and potential soil evaporation (m/s).
    lagged_m3_per_s : ndarray, shape (n,), optional
        Azimuthal exchange of each of the system's nodes held constant (m³/s): the multirate
        scheme's lagged exchange on a subdomain of sector columns, whose own azimuthal faces
        are closed.
    """

    irrigation_m_per_s: FloatArray
    rain_m_per_s: float
    tp_m_per_s: float
    ev_m_per_s: float
    lagged_m3_per_s: FloatArray | None = None

    @cached_property
    def supply_m_per_s(self) -> FloatArray:
        """``s``: irrigation + rain on each surface store (m/s)."""
        supply: FloatArray = self.irrigation_m_per_s + self.rain_m_per_s
        return supply


class PondedField:
    """Fluxes ``G(y)`` and storage ``W(y)`` of the soil + surface-store system of a
    subdomain: the whole field, or the columns of some sectors (azimuthal faces closed).

    The local unknowns are ``y = [h of the subdomain's nodes, p of its top nodes]``;
    :attr:`unknowns` maps them to the field's ``[h, p]`` and :attr:`surface` the top nodes to
    surface-node indices.
    """

    def __init__(self, model: RichardsModel, settings: SimulationSettings,
                 subdomain: Subdomain | None = None) -> None:
        self.model, self.settings = model, settings
        g = model.grid
        d = self.subdomain = subdomain or model.whole
        self.n, self.ns = d.n, d.top.size
        self.top = d.top
        self.surface = d.nodes[d.top]
        self.unknowns = np.concatenate([d.nodes, g.n + self.surface])
        self.area = d.surface_area
        self.half_dz = 0.5 * g.dz
        self.ks_top = model.saturated_conductivity()[self.surface]
        # Volume per unknown: node volumes, and the surface nodes' volumes for the surface
        # stores (so that a ponded depth change counts like the same water in the top node).
        self.unit_volume = np.concatenate([d.volumes, d.volumes[self.top]])
        self.tau = settings.ponding_release_s
        self.smooth_eps2 = (SMOOTH_MIN_FRACTION * self.ks_top) ** 2
        self.max_ponding = settings.max_ponding_m
        self.azimuthal = g.face_kind == FACE_AZIMUTHAL
        self.sector_of_unknown = g.sector[self.unknowns % g.n]

    def storage(self, y: FloatArray) -> FloatArray:
        """``W(y)`` per unknown (m³)."""
        return np.concatenate([self.model.storage_m3(y[: self.n], self.subdomain),
                               self.area * y[self.n:]])

    def storage_and_derivative(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``W(y)`` per unknown (m³) and ``dW/dy`` (diagonal; m², m³/m)."""
        w_soil, c = self.model.storage_and_capacity(y[: self.n], self.subdomain)
        return (np.concatenate([w_soil, self.area * y[self.n:]]),
                np.concatenate([self.subdomain.volumes * c, self.area]))

    @property
    def ponding_pattern(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Rows and columns (unknown indices) of the surface-store Jacobian entries."""
        ps = self.n + np.arange(self.ns)
        return (np.concatenate([self.top, self.top, ps, ps]),
                np.concatenate([self.top, ps, self.top, ps]))

    def sectors(self, sectors: NDArray[np.int64]) -> PondedField:
        """The same system on the columns of ``sectors`` (their azimuthal faces closed)."""
        return PondedField(self.model, self.settings,
                           Subdomain.sectors(self.model.grid, sectors))

    def azimuthal_exchange(self, y: FloatArray) -> FloatArray:
        """Net inflow of every node of the field (``y`` the field's unknowns) through its
        azimuthal faces (m³/s; sums to 0)."""
        g = self.model.grid
        q = self.model.face_flux(y[: g.n], self.azimuthal)
        a, b = g.face_a[self.azimuthal], g.face_b[self.azimuthal]
        exchange: FloatArray = (np.bincount(a, q, minlength=g.n)  # type: ignore[assignment]
                                - np.bincount(b, q, minlength=g.n))  # float weights: float64
        return exchange

    def surface_rates(
        self, y: FloatArray, supply: FloatArray,
        conductivity_top: tuple[FloatArray, FloatArray] | None = None,
    ) -> dict[str, FloatArray]:
        """Infiltration and runoff (m/s) of every surface store and their derivatives
        (``conductivity_top``: K and dK/dh of the top nodes, if already evaluated)."""
        n, top = self.n, self.top
        h_top, p = y[top], y[n:]
        k_top, dk_top = conductivity_top or self.model.conductivity(h_top, self.surface)
        k_face = 0.5 * (self.ks_top + k_top)
        head = (p - h_top + self.half_dz) / self.half_dz
        capacity = k_face * head
        release = supply + p / self.tau
        # Smooth minimum (a + b − sqrt((a − b)² + ε²))/2 with ε = SMOOTH_MIN_FRACTION·Ks.
        gap = capacity - release
        root = np.sqrt(gap * gap + self.smooth_eps2)
        w_capacity = 0.5 * (1.0 - gap / root)  # ∂q_inf/∂capacity; ∂q_inf/∂release = 1 − w
        if self.max_ponding is None:
            q_off = doff_dp = np.zeros_like(p)
        else:
            q_off = np.maximum(p - self.max_ponding, 0.0) / self.tau
            doff_dp = (p > self.max_ponding) / self.tau
        return {"infiltration": 0.5 * (capacity + release - root), "runoff": q_off,
                "dinf_dh": w_capacity * (0.5 * dk_top * head - k_face / self.half_dz),
                "dinf_dp": w_capacity * k_face / self.half_dz + (1.0 - w_capacity) / self.tau,
                "doff_dp": doff_dp}

    def fluxes(
        self, y: FloatArray, inputs: Inputs, jacobian: bool,
    ) -> tuple[FloatArray, tuple[FloatArray, FloatArray] | None]:
        """``G(y)`` (m³/s) under ``inputs`` and, when asked, the entries of ``∂G/∂y``: the
        soil's at the subdomain's ``jacobian_pattern`` and the surface store's at
        :attr:`ponding_pattern`. The lagged exchange of ``inputs``, if any, is added to the
        nodes' fluxes.
        """
        n, top, area = self.n, self.top, self.area
        supply, tp, ev = inputs.supply_m_per_s, inputs.tp_m_per_s, inputs.ev_m_per_s
        h = y[:n]
        k, dk = self.model.conductivity(h, self.subdomain.nodes)
        surface = self.surface_rates(y, supply, (k[top], dk[top]))
        q_inf = surface["infiltration"]
        if jacobian:
            q_soil, soil_entries = self.model.net_flux_and_jacobian_entries(
                h, 0.0, tp, ev, subdomain=self.subdomain, conductivity=(k, dk))
        else:
            q_soil = self.model.net_flux(h, 0.0, tp, ev, subdomain=self.subdomain,
                                         conductivity=(k, dk))
        if inputs.lagged_m3_per_s is not None:
            q_soil += inputs.lagged_m3_per_s
        q_soil[top] += area * q_inf
        g_y = np.concatenate([q_soil, area * (supply - q_inf - surface["runoff"])])
        if not jacobian:
            return g_y, None
        dq_dh, dq_dp = surface["dinf_dh"], surface["dinf_dp"]
        pond_entries = np.concatenate([area * dq_dh, area * dq_dp, -area * dq_dh,
                                       -area * (dq_dp + surface["doff_dp"])])
        return g_y, (soil_entries, pond_entries)

    def step_volumes(self, y: FloatArray, inputs: Inputs, dt_s: FloatArray) -> FloatArray:
        """Boundary volumes ``Δt·rate(y)`` of every unknown (m³; rows in the order of
        :data:`FLUX_NAMES`, shape ``(7, unknowns)``): the surface terms on the surface stores,
        the soil terms on the nodes.

        ``dt_s`` is the step of every unknown (one per sector in the multirate scheme).
        """
        n, area = self.n, self.area
        irrigation, rain = inputs.irrigation_m_per_s, inputs.rain_m_per_s
        dt_soil, dt_surface = dt_s[:n], dt_s[n:] * area
        soil = self.model.node_boundary_fluxes(y[:n], 0.0, inputs.tp_m_per_s, inputs.ev_m_per_s,
                                               subdomain=self.subdomain)
        surface = self.surface_rates(y, inputs.supply_m_per_s)
        volumes = np.zeros((len(FLUX_NAMES), y.size))
        volumes[[0, 1, 2, 6], n:] = dt_surface * np.array(
            [irrigation, np.full(self.ns, rain), surface["infiltration"], surface["runoff"]])
        volumes[3:6, :n] = dt_soil * np.array([soil["evaporation"], soil["uptake"],
                                               soil["drainage"]])
        return volumes
