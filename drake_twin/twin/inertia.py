"""Mass properties of a twin mesh: mass, centre of mass and rotational inertia.

Solid objects integrate a uniform density over the closed volume (divergence
theorem: the volume is a signed sum of tetrahedra from the origin to each face).
A mesh that is not watertight has no inside; it is replaced by its convex hull,
with the reason logged and ``method='convex_hull'`` recorded. Thin-walled objects
(a cup, a can, a cardboard box) use the thin-shell mode: mass spread over the
surface with ``density x shell_thickness`` per square metre.

The integrals are written here (not taken from trimesh) so the tests can check
them against trimesh's own figures independently.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh

from drake_twin.errors import DrakeTwinError

__all__ = ["MassProperties", "mass_properties", "solid_integrals", "shell_integrals"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MassProperties:
    """Mass properties in the mesh's frame O.

    mass : kg. p_OCom : (3,) m, centre of mass in O. I_Com : (3, 3) kg m^2, inertia
    about the centre of mass, axes of O. volume : m^3 of the integrated solid (the
    enclosed volume also in shell mode). watertight : whether the input mesh was.
    method : 'solid', 'convex_hull' (not watertight: its hull was used) or 'shell'.
    """

    mass: float
    p_OCom: np.ndarray
    I_Com: np.ndarray
    volume: float
    watertight: bool
    method: str


def solid_integrals(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Volume V, first moment ``∫ p dV (3,)`` and second moment ``∫ p pᵀ dV (3, 3)``
    of the closed, outward-oriented triangle surface ``vertices (n, 3)``, ``faces (m, 3)``.

    Each face with the origin spans a tetrahedron of signed volume ``det[a b c] / 6``;
    its second moment is ``det / 120 · (a aᵀ + b bᵀ + c cᵀ + s sᵀ)`` with ``s = a + b + c``.
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = det.sum() / 6.0
    first = (det[:, None] * (a + b + c)).sum(axis=0) / 24.0
    s = a + b + c
    outer = lambda u: np.einsum("ni,nj->nij", u, u)  # noqa: E731
    second = np.einsum("n,nij->ij", det, outer(a) + outer(b) + outer(c) + outer(s)) / 120.0
    return float(volume), first, second


def shell_integrals(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Area A, ``∫ p dA (3,)`` and ``∫ p pᵀ dA (3, 3)`` over the triangle surface.

    For a triangle of area ``A_f``: ``∫ p dA = A_f s / 3`` and
    ``∫ p pᵀ dA = A_f / 12 · (a aᵀ + b bᵀ + c cᵀ + s sᵀ)``.
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    s = a + b + c
    outer = lambda u: np.einsum("ni,nj->nij", u, u)  # noqa: E731
    first = (area[:, None] * s).sum(axis=0) / 3.0
    second = np.einsum("n,nij->ij", area, outer(a) + outer(b) + outer(c) + outer(s)) / 12.0
    return float(area.sum()), first, second


def _inertia_about_com(mass: float, first: np.ndarray, second: np.ndarray, scale: float):
    """Centre of mass and inertia about it from the moments (``scale`` = mass per unit)."""
    p_OCom = first / (mass / scale)
    C_Com = scale * second - mass * np.outer(p_OCom, p_OCom)  # mass-weighted covariance
    I_Com = np.trace(C_Com) * np.eye(3) - C_Com
    return p_OCom, 0.5 * (I_Com + I_Com.T)


def mass_properties(mesh: trimesh.Trimesh, density: float, *, shell_thickness: float | None = None) -> MassProperties:
    """Mass properties of ``mesh`` (metres, frame O) of uniform ``density`` (kg/m^3).

    With ``shell_thickness`` (m) the object is a thin shell: mass = density ×
    thickness × area, inertia of the surface (valid while the thickness is small
    against the object; the enclosed volume is still reported). Otherwise a solid:
    a watertight mesh is integrated as it is (inward-facing windings are flipped);
    a non-watertight one through its convex hull, logged.
    """
    if not np.isfinite(density) or density <= 0:
        raise DrakeTwinError(f"mass_properties: density must be a positive number of kg/m^3, got {density}")
    if shell_thickness is not None and (not np.isfinite(shell_thickness) or shell_thickness <= 0):
        raise DrakeTwinError(f"mass_properties: shell_thickness must be > 0 m or None, got {shell_thickness}")
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) < 4 or not np.all(np.isfinite(vertices)):
        raise DrakeTwinError(f"mass_properties: mesh has {len(faces)} faces or non-finite vertices; need a closed surface")
    watertight = bool(mesh.is_watertight and mesh.is_winding_consistent)
    # Integrate about the vertex centroid: keeps the moments well conditioned far from O.
    origin = vertices.mean(axis=0)
    if shell_thickness is not None:
        area, first, second = shell_integrals(vertices - origin, faces)
        mass = density * shell_thickness * area
        if mass <= 0:
            raise DrakeTwinError("mass_properties: mesh has zero surface area")
        p, I_Com = _inertia_about_com(mass, first, second, density * shell_thickness)
        volume = _enclosed_volume(mesh, vertices - origin, faces, watertight)
        return MassProperties(mass, p + origin, I_Com, volume, watertight, "shell")
    method = "solid"
    if not watertight:
        log.warning("mass_properties: mesh (%d faces) is not watertight; using its convex hull", len(faces))
        hull = mesh.convex_hull
        vertices, faces = np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int64)
        origin = vertices.mean(axis=0)
        method = "convex_hull"
    volume, first, second = solid_integrals(vertices - origin, faces)
    if volume < 0:  # consistently inward windings
        volume, first, second = -volume, -first, -second
    if volume <= 0:
        raise DrakeTwinError("mass_properties: mesh encloses zero volume (flat or degenerate)")
    mass = density * volume
    p, I_Com = _inertia_about_com(mass, first, second, density)
    return MassProperties(mass, p + origin, I_Com, volume, watertight, method)


def _enclosed_volume(mesh: trimesh.Trimesh, vertices: np.ndarray, faces: np.ndarray, watertight: bool) -> float:
    if watertight:
        return abs(solid_integrals(vertices, faces)[0])
    return float(mesh.convex_hull.volume)
