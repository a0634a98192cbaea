"""Procedural object shapes: a visual mesh plus convex collision pieces, in frame O.

Every generator returns :class:`ShapeMeshes` with the object frame convention of
:mod:`drake_twin.objects`: origin at the centre of the bottom face of the upright
bounding box, +z up (the opening direction of containers). Lengths in metres.

Open containers have real walls. Their visual mesh is one closed mesh of walls and
bottom; their collision is a list of convex pieces (a bottom plate and wall slabs,
or ``segments`` wall sectors for round containers) that touch but do not overlap,
so the union's mass properties are those of the shell and the interior is empty.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
import trimesh

from drake_twin.errors import ModelError, choices

__all__ = ["ShapeSpec", "ShapeMeshes", "make_shape", "SHAPE_PARAMETERS"]

ShapeKind = Literal["box", "cylinder", "ellipsoid", "banana", "open_box", "open_cylinder", "ycb"]

# kind -> (required parameters, optional parameters)
SHAPE_PARAMETERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "box": (("size",), ()),
    "cylinder": (("radius", "height"), ("segments",)),
    "ellipsoid": (("radii",), ("subdivisions",)),
    "banana": (("length", "arc_angle", "radii"), ("tip_scale", "segments")),
    "open_box": (("size", "wall", "bottom"), ()),
    "open_cylinder": (("radius", "height", "wall", "bottom"), ("radius_top", "segments")),
    "ycb": (("source",), ()),
}
_PARAMETERS = ("size", "radius", "radius_top", "height", "radii", "wall", "bottom", "segments",
               "subdivisions", "length", "arc_angle", "tip_scale", "source")


@dataclasses.dataclass(frozen=True)
class ShapeSpec:
    """Shape of a library object (a ``shape:`` block of library.yaml).

    ``box``: ``size (x, y, z)``. ``cylinder``: ``radius``, ``height``, ``segments``.
    ``ellipsoid``: ``radii`` semi-axes (x, y, z), ``subdivisions`` of the icosphere.
    ``banana``: a tapered tube of elliptic section swept along a horizontal arc:
    ``length`` chord (along x), ``arc_angle`` rad, ``radii`` (horizontal, vertical)
    semi-axes at the middle, ``tip_scale`` of the section at the ends, ``segments``
    convex collision pieces. ``open_box``: outer ``size``, ``wall`` and ``bottom``
    thickness. ``open_cylinder`` (can, cup): outer ``radius`` at the bottom,
    ``radius_top`` (tapered cup; default = radius), ``height``, ``wall``, ``bottom``,
    ``segments`` wall sectors. ``ycb``: ``source`` ``"<dataset>/<object folder>"``.
    """

    kind: ShapeKind
    size: tuple[float, float, float] | None = None
    radius: float | None = None
    radius_top: float | None = None
    height: float | None = None
    radii: tuple[float, ...] | None = None
    wall: float | None = None
    bottom: float | None = None
    segments: int | None = None
    subdivisions: int | None = None
    length: float | None = None
    arc_angle: float | None = None
    tip_scale: float | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_PARAMETERS:
            raise ValueError(f"unknown shape kind {self.kind!r}. Valid kinds: {choices(SHAPE_PARAMETERS)}")
        required, optional = SHAPE_PARAMETERS[self.kind]
        given = {p for p in _PARAMETERS if getattr(self, p) is not None}
        missing = [p for p in required if p not in given]
        extra = sorted(given - set(required) - set(optional))
        if missing:
            raise ValueError(f"shape kind {self.kind!r} needs {choices(missing)}")
        if extra:
            raise ValueError(f"shape kind {self.kind!r} does not take {choices(extra)}. "
                             f"Valid parameters: {choices(required + optional)}")
        for p in given - {"source", "arc_angle"}:
            values = np.atleast_1d(getattr(self, p))
            if not np.all(np.isfinite(values)) or np.any(values <= 0):
                raise ValueError(f"shape parameter {p!r} must be positive, got {getattr(self, p)!r}")
        if self.kind == "ellipsoid" and len(self.radii) != 3:
            raise ValueError(f"ellipsoid radii must be 3 semi-axes, got {self.radii!r}")
        if self.kind == "banana" and (len(self.radii) != 2 or not 0 < self.arc_angle < np.pi):
            raise ValueError("banana needs radii (horizontal, vertical) and 0 < arc_angle < pi")
        if self.kind == "open_box" and (2 * self.wall >= min(self.size[:2]) or self.bottom >= self.size[2]):
            raise ValueError(f"open_box walls {self.wall} / bottom {self.bottom} leave no interior in {self.size}")
        if self.kind == "open_cylinder":
            r_min = min(self.radius, self.radius_top or self.radius)
            if self.wall >= r_min or self.bottom >= self.height:
                raise ValueError(f"open_cylinder wall {self.wall} / bottom {self.bottom} leave no interior")


@dataclasses.dataclass
class ShapeMeshes:
    """``visual``: one mesh for rendering; ``collision``: closed convex pieces. Frame O."""

    visual: trimesh.Trimesh
    collision: list[trimesh.Trimesh]


def make_shape(spec: ShapeSpec) -> ShapeMeshes:
    """Generate the meshes of a procedural shape (not ``ycb``: see :mod:`.ycb`)."""
    makers = {"box": _box, "cylinder": _cylinder, "ellipsoid": _ellipsoid, "banana": _banana,
              "open_box": _open_box, "open_cylinder": _open_cylinder}
    if spec.kind not in makers:
        raise ModelError(f"shape kind {spec.kind!r} is not procedural. Procedural kinds: {choices(makers)}")
    meshes = makers[spec.kind](spec)
    # Re-centre on the bottom face of the bounding box (numerical safety for every kind).
    lo, hi = meshes.visual.bounds
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    for m in [meshes.visual, *meshes.collision]:
        m.apply_translation(shift)
    return meshes


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def _box_at(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _box(spec: ShapeSpec) -> ShapeMeshes:
    x, y, z = spec.size
    mesh = _box_at((-x / 2, -y / 2, 0), (x / 2, y / 2, z))
    return ShapeMeshes(mesh, [mesh.copy()])


def _ring(radius: float, z: float, n: int) -> np.ndarray:
    phi = 2 * np.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.full(n, z)])


def _cylinder(spec: ShapeSpec) -> ShapeMeshes:
    n = spec.segments or 32
    mesh = _hull(np.vstack([_ring(spec.radius, 0.0, n), _ring(spec.radius, spec.height, n)]))
    return ShapeMeshes(mesh, [mesh.copy()])


def _ellipsoid(spec: ShapeSpec) -> ShapeMeshes:
    visual = trimesh.creation.icosphere(subdivisions=spec.subdivisions or 3)
    visual.apply_scale(spec.radii)
    # Collision: a coarser hull (320 faces) keeps hydroelastic contact cheap (NOTES-drake.md).
    coarse = trimesh.creation.icosphere(subdivisions=min(spec.subdivisions or 3, 2))
    coarse.apply_scale(spec.radii)
    return ShapeMeshes(visual, [_hull(coarse.vertices)])


def _banana(spec: ShapeSpec) -> ShapeMeshes:
    n_rings, n_around = 41, 20
    theta = spec.arc_angle
    R = spec.length / (2 * np.sin(theta / 2))  # arc radius from the chord
    a, b = spec.radii
    tip = spec.tip_scale or 0.35
    s = np.linspace(0.0, 1.0, n_rings)
    phi = (s - 0.5) * theta
    scale = tip + (1 - tip) * np.sin(np.pi * s) ** 0.6
    t = 2 * np.pi * np.arange(n_around) / n_around
    centre = np.column_stack([R * np.sin(phi), R * np.cos(phi), np.zeros_like(phi)])  # arc in the x-y plane
    radial = np.column_stack([np.sin(phi), np.cos(phi), np.zeros_like(phi)])
    z_axis = np.array([0.0, 0.0, 1.0])
    rings = (centre[:, None, :]
             + (a * scale)[:, None, None] * np.cos(t)[None, :, None] * radial[:, None, :]
             + (b * scale)[:, None, None] * np.sin(t)[None, :, None] * z_axis)
    vertices = np.vstack([rings.reshape(-1, 3), centre[0], centre[-1]])
    faces = []
    for i in range(n_rings - 1):
        for j in range(n_around):
            k, k2 = i * n_around + j, i * n_around + (j + 1) % n_around
            faces += [[k, k2, k + n_around], [k2, k2 + n_around, k + n_around]]
    first, last = len(vertices) - 2, len(vertices) - 1
    for j in range(n_around):
        faces.append([first, (j + 1) % n_around, j])
        off = (n_rings - 1) * n_around
        faces.append([last, off + j, off + (j + 1) % n_around])
    visual = trimesh.Trimesh(vertices, np.array(faces), process=True)
    trimesh.repair.fix_normals(visual)
    pieces = spec.segments or 8
    bounds = np.linspace(0, n_rings - 1, pieces + 1).round().astype(int)
    collision = [_hull(rings[i0:i1 + 1].reshape(-1, 3)) for i0, i1 in zip(bounds[:-1], bounds[1:])]
    return ShapeMeshes(visual, collision)


def _open_box(spec: ShapeSpec) -> ShapeMeshes:
    hx, hy = spec.size[0] / 2, spec.size[1] / 2
    H, w, b = spec.size[2], spec.wall, spec.bottom
    ix, iy = hx - w, hy - w
    # Visual: a closed genus-0 mesh (outer box minus an inner box open at the top).
    outer = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    inner = [(-ix, -iy), (ix, -iy), (ix, iy), (-ix, iy)]
    v = ([(px, py, 0.0) for px, py in outer] + [(px, py, H) for px, py in outer]
         + [(px, py, H) for px, py in inner] + [(px, py, b) for px, py in inner])
    f = [[0, 2, 1], [0, 3, 2], [12, 13, 14], [12, 14, 15]]  # outer bottom, inner floor
    for k in range(4):
        k1 = (k + 1) % 4
        f += [[k, k1, 4 + k1], [k, 4 + k1, 4 + k]]                  # outer side
        f += [[4 + k, 4 + k1, 8 + k1], [4 + k, 8 + k1, 8 + k]]      # rim
        f += [[8 + k, 8 + k1, 12 + k1], [8 + k, 12 + k1, 12 + k]]   # inner side
    visual = trimesh.Trimesh(np.array(v), np.array(f), process=True)
    trimesh.repair.fix_normals(visual)
    collision = [
        _box_at((-hx, -hy, 0), (hx, hy, b)),          # bottom plate
        _box_at((-hx, -hy, b), (hx, -iy, H)),         # long walls span the full length
        _box_at((-hx, iy, b), (hx, hy, H)),
        _box_at((-hx, -iy, b), (-ix, iy, H)),         # short walls between them
        _box_at((ix, -iy, b), (hx, iy, H)),
    ]
    return ShapeMeshes(visual, collision)


def _open_cylinder(spec: ShapeSpec) -> ShapeMeshes:
    n = spec.segments or 16
    H, w, b = spec.height, spec.wall, spec.bottom
    r0, r1 = spec.radius, spec.radius_top or spec.radius

    def r_out(z: float) -> float:
        return r0 + (r1 - r0) * z / H

    # Visual: revolve the wall cross-section about z (closed, watertight).
    profile = np.array([[0.0, 0.0], [r0, 0.0], [r1, H], [r1 - w, H], [r_out(b) - w, b], [0.0, b]])
    visual = trimesh.creation.revolve(profile, sections=4 * n)
    trimesh.repair.fix_normals(visual)
    # Collision: a bottom prism and n wall sectors, vertices on the true radii (so
    # the inner chords make the usable interior slightly smaller: factor cos(pi/n)).
    phi = 2 * np.pi * np.arange(n + 1) / n
    collision = [_hull(np.vstack([_ring(r0, 0.0, n), _ring(r_out(b), b, n)]))]
    for k in range(n):
        pts = []
        for a in (phi[k], phi[k + 1]):
            c, s = np.cos(a), np.sin(a)
            for z in (b, H):
                for r in (r_out(z), r_out(z) - w):
                    pts.append((r * c, r * s, z))
        collision.append(_hull(np.array(pts)))
    return ShapeMeshes(visual, collision)
