"""Cylindrical finite-volume grid of a centre-pivot field.

The field is a cylinder of radius ``R`` and depth ``D`` split into ``nr`` rings of equal width,
``nθ`` sectors of equal angle and ``nz`` layers of equal thickness. Node ``(k, i, j)`` (layer,
ring, sector; layer 0 at the surface, ring 0 at the centre) has state index

.. math::  \\mathrm{index} = k\\,n_r n_\\theta + i\\,n_\\theta + j

(DESIGN §2). Its control volume spans ``r ∈ [iΔr, (i+1)Δr]``, ``θ ∈ [jΔθ, (j+1)Δθ]``,
``z ∈ [−(k+1)Δz, −kΔz]`` and has volume ``½(r_out² − r_in²) Δθ Δz``. Faces between neighbours
carry the transmissibility ``A/d`` (face area over centre distance, m): radial faces
``r_{i+½} Δθ Δz / Δr``, azimuthal faces ``Δr Δz / (r_i Δθ)`` (periodic in θ), axial faces
``A_surface / Δz``. The centre and the outer radius have no face (no flux); the surface and the
bottom are boundary faces handled by the physics.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pyomo_irr.errors import InputError

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]

FACE_RADIAL, FACE_AZIMUTHAL, FACE_AXIAL = 0, 1, 2
"""Codes of the three face orientations in :attr:`CylindricalGrid.face_kind`."""


@dataclass(frozen=True)
class CylindricalGrid:
    """Finite-volume grid of the field (all lengths in m).

    Parameters
    ----------
    radius_m : float, default=50.0
        Field (pivot arm) radius.
    depth_m : float, default=0.30
        Depth of the modelled soil column.
    nr, ntheta, nz : int, default=5, 64, 6
        Rings (one per sprinkler), sectors and layers.

    Attributes
    ----------
    n : int
        Number of nodes, ``nr·nθ·nz``.
    layer, ring, sector : ndarray of int, shape (n,)
        Indices ``k, i, j`` of every node.
    r, theta, z : ndarray of float, shape (n,)
        Node-centre radius (m), angle (rad) and height (m; surface 0, negative below).
    volumes : ndarray, shape (n,)
        Control volumes (m³).
    surface_nodes, bottom_nodes : ndarray of int, shape (nr·nθ,)
        State indices of the top and bottom layers, in state order.
    surface_area : ndarray, shape (nr·nθ,)
        Plan area of each surface (and bottom) node (m²).
    face_a, face_b : ndarray of int, shape (n_faces,)
        The two nodes of each interior face.
    face_transmissibility_m : ndarray, shape (n_faces,)
        Face area over centre distance ``A/d`` (m).
    face_dz_m : ndarray, shape (n_faces,)
        ``z_b − z_a`` (m), the gravity part of the total-head difference.
    face_kind : ndarray of int, shape (n_faces,)
        :data:`FACE_RADIAL`, :data:`FACE_AZIMUTHAL` or :data:`FACE_AXIAL`.
    """

    radius_m: float = 50.0
    depth_m: float = 0.30
    nr: int = 5
    ntheta: int = 64
    nz: int = 6
    layer: IntArray = field(init=False, repr=False)
    ring: IntArray = field(init=False, repr=False)
    sector: IntArray = field(init=False, repr=False)
    r: FloatArray = field(init=False, repr=False)
    theta: FloatArray = field(init=False, repr=False)
    z: FloatArray = field(init=False, repr=False)
    volumes: FloatArray = field(init=False, repr=False)
    surface_nodes: IntArray = field(init=False, repr=False)
    bottom_nodes: IntArray = field(init=False, repr=False)
    surface_area: FloatArray = field(init=False, repr=False)
    face_a: IntArray = field(init=False, repr=False)
    face_b: IntArray = field(init=False, repr=False)
    face_transmissibility_m: FloatArray = field(init=False, repr=False)
    face_dz_m: FloatArray = field(init=False, repr=False)
    face_kind: IntArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("radius_m", "depth_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise InputError(f"must be a positive length in m, got {value!r}", column=name)
        for name, minimum in (("nr", 1), ("ntheta", 1), ("nz", 1)):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < minimum:
                raise InputError(f"must be an integer >= {minimum}, got {value!r}", column=name)
        set_ = object.__setattr__
        nr, nt, nz = self.nr, self.ntheta, self.nz
        dr, dtheta, dz = self.dr, self.dtheta, self.dz
        k3, i3, j3 = np.meshgrid(np.arange(nz), np.arange(nr), np.arange(nt), indexing="ij")
        k, i, j = k3.ravel(), i3.ravel(), j3.ravel()
        set_(self, "layer", k)
        set_(self, "ring", i)
        set_(self, "sector", j)
        set_(self, "r", (i + 0.5) * dr)
        set_(self, "theta", (j + 0.5) * dtheta)
        set_(self, "z", -(k + 0.5) * dz)
        plan_area = 0.5 * (((i + 1) * dr) ** 2 - (i * dr) ** 2) * dtheta
        set_(self, "volumes", plan_area * dz)
        set_(self, "surface_nodes", np.arange(nr * nt))
        set_(self, "bottom_nodes", np.arange((nz - 1) * nr * nt, nz * nr * nt))
        set_(self, "surface_area", plan_area[: nr * nt].copy())
        self._build_faces()
        for name in ("layer", "ring", "sector", "r", "theta", "z", "volumes", "surface_nodes",
                     "bottom_nodes", "surface_area", "face_a", "face_b",
                     "face_transmissibility_m", "face_dz_m", "face_kind"):
            getattr(self, name).setflags(write=False)

    @property
    def n(self) -> int:
        """Number of nodes (states of the full model)."""
        return self.nr * self.ntheta * self.nz

    @property
    def dr(self) -> float:
        """Ring width (m)."""
        return self.radius_m / self.nr

    @property
    def dtheta(self) -> float:
        """Sector angle (rad)."""
        return 2.0 * np.pi / self.ntheta

    @property
    def dz(self) -> float:
        """Layer thickness (m)."""
        return self.depth_m / self.nz

    @property
    def n_surface(self) -> int:
        """Number of surface nodes, ``nr·nθ``."""
        return self.nr * self.ntheta

    def index(self, layer: int, ring: int, sector: int) -> int:
        """State index of node (layer, ring, sector)."""
        return (layer * self.nr + ring) * self.ntheta + sector

    def layer_nodes(self, layer: int) -> IntArray:
        """State indices of one layer (0 = top), in state order."""
        start = layer * self.n_surface
        return np.arange(start, start + self.n_surface)

    def _build_faces(self) -> None:
        nr, nt, nz = self.nr, self.ntheta, self.nz
        dr, dtheta, dz = self.dr, self.dtheta, self.dz
        idx = np.arange(self.n).reshape(nz, nr, nt)
        faces_a, faces_b, trans, kinds = [], [], [], []

        # Radial faces between ring i and i + 1 at r = (i + 1) Δr.
        a, b = idx[:, :-1, :].ravel(), idx[:, 1:, :].ravel()
        r_face = (self.ring[a] + 1) * dr
        faces_a.append(a)
        faces_b.append(b)
        trans.append(r_face * dtheta * dz / dr)
        kinds.append(np.full(a.size, FACE_RADIAL))

        # Azimuthal faces between sector j and j + 1 (periodic). With nθ = 2 the two faces
        # of a node lead to the same neighbour and both are kept; with nθ = 1 there are none.
        if nt > 1:
            a = idx.ravel()
            b = np.roll(idx, -1, axis=2).ravel()
            keep = slice(None) if nt > 2 else (self.sector[a] == 0)
            a, b = a[keep], b[keep]
            faces_a.append(a)
            faces_b.append(b)
            factor = 1.0 if nt > 2 else 2.0
            trans.append(factor * dr * dz / (self.r[a] * dtheta))
            kinds.append(np.full(a.size, FACE_AZIMUTHAL))

        # Axial faces between layer k and k + 1.
        a, b = idx[:-1].ravel(), idx[1:].ravel()
        faces_a.append(a)
        faces_b.append(b)
        plan_area = self.volumes[a] / dz
        trans.append(plan_area / dz)
        kinds.append(np.full(a.size, FACE_AXIAL))

        face_a = np.concatenate(faces_a)
        face_b = np.concatenate(faces_b)
        set_ = object.__setattr__
        set_(self, "face_a", face_a)
        set_(self, "face_b", face_b)
        set_(self, "face_transmissibility_m", np.concatenate(trans))
        set_(self, "face_dz_m", self.z[face_b] - self.z[face_a])
        set_(self, "face_kind", np.concatenate(kinds))
