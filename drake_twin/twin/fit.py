"""Offline mesh source: fit a mesh to an object's partial point cloud.

The object rests on a table of known plane. In the table frame T (z along the table
normal, z = 0 on the plane) primitives that stand or lie on the table are fitted by
robust least squares on the point-to-surface distance, each extending down to the
table (the unseen bottom):

* ``box``: oriented box, yaw about the normal (init: minimum-area rectangle);
* ``cylinder``: upright, axis along the normal;
* ``sphere`` and ``ellipsoid`` (one axis along the normal, yaw about it);
* ``capsule``: lying, axis parallel to the table (elongated fruit, bottles).

The kind with the lowest RMS residual plus a complexity penalty (0.1 mm per
parameter beyond three) wins if its RMS is within ``accept_rms`` and the cloud
covers its upward-facing surface (``min_coverage``); otherwise the
cloud is completed instead (``kind='completed'``): its footprint on the table is
mirrored about the best vertical symmetry plane (searched over yaw), every column
is filled from the table up to the observed top surface, and the voxel solid is
meshed by marching cubes. The result carries its pose and true scale, so the
pipeline skips alignment for fitted meshes (generated meshes need it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import make_transform, rotation_from_axis_angle

__all__ = ["FitConfig", "FittedMesh", "fit_mesh", "table_frame"]

log = logging.getLogger(__name__)

PRIMITIVES = ("box", "cylinder", "sphere", "ellipsoid", "capsule")
_NUM_PARAMS = {"sphere": 3, "cylinder": 4, "capsule": 5, "box": 6, "ellipsoid": 6}


@dataclass(frozen=True)
class FitConfig:
    """noise: sensor noise std (m). accept_rms: largest RMS residual (m) at which a
    primitive is kept (3x the noise). voxel: cell size (m) of the completed solid.
    kinds: primitives tried. min_points: fewer points are an error. min_coverage:
    least fraction of a primitive's upward-facing surface with cloud points near it."""

    noise: float = 0.001
    accept_rms: float = 0.003
    voxel: float = 0.003
    kinds: tuple[str, ...] = PRIMITIVES
    min_points: int = 30
    min_coverage: float = 0.8

    def __post_init__(self) -> None:
        unknown = [k for k in self.kinds if k not in PRIMITIVES]
        if unknown:
            raise ValueError(f"unknown primitive kind {unknown[0]!r}. Valid choices: {', '.join(PRIMITIVES)}")
        if not (self.noise > 0 and self.accept_rms > 0 and self.voxel > 0):
            raise ValueError("noise, accept_rms and voxel must be > 0 m")


@dataclass(frozen=True)
class FittedMesh:
    """mesh: watertight, with normals, in the object's canonical frame O (origin at
    the centre of its footprint on the table, z along the table normal, x along the
    primitive's main horizontal axis), true scale, metres. X_WO: (4, 4) pose in world.
    kind: a primitive name or 'completed'. residual_rms: m, cloud to the fitted surface.
    params: the primitive's dimensions (m), e.g. {'size': (lx, ly, lz)} or {'radius', 'height'}."""

    mesh: trimesh.Trimesh
    X_WO: np.ndarray
    kind: str
    residual_rms: float
    params: dict = field(default_factory=dict)


def table_frame(table_height: float, table_normal=(0.0, 0.0, 1.0), p_W=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``X_WT``: z along the unit table normal, origin where the plane
    ``n · p = table_height`` is closest to ``p_W``."""
    n = np.asarray(table_normal, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
        raise DrakeTwinError(f"table_normal must be a finite non-zero 3-vector, got {table_normal!r}")
    n = n / np.linalg.norm(n)
    p = np.asarray(p_W, dtype=float)
    origin = p - (n @ p - table_height) * n
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    x = helper - (helper @ n) * n
    x /= np.linalg.norm(x)
    return make_transform(np.column_stack([x, np.cross(n, x), n]), origin)


def _check_cloud(cloud_W, min_points: int) -> np.ndarray:
    cloud = np.asarray(cloud_W, dtype=float)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise DrakeTwinError(f"fit_mesh: cloud must be (N, 3), got shape {cloud.shape}")
    if not np.all(np.isfinite(cloud)):
        raise DrakeTwinError(f"fit_mesh: cloud has {int((~np.isfinite(cloud)).any(axis=1).sum())} rows with NaN/inf; drop them first")
    if len(cloud) < min_points:
        raise DrakeTwinError(f"fit_mesh: cloud has {len(cloud)} points, need at least {min_points}")
    s = np.linalg.svd(cloud - cloud.mean(axis=0), compute_uv=False)
    if s[1] < 1e-3 * max(s[0], 1e-12) or s[0] < 1e-6:
        raise DrakeTwinError("fit_mesh: cloud is degenerate (all points on a line or at one point)")
    return cloud


def _rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _local(p: np.ndarray, cx: float, cy: float, yaw: float) -> np.ndarray:
    """Points of the table frame in a frame at (cx, cy, 0) yawed by ``yaw``."""
    xy = (p[:, :2] - [cx, cy]) @ _rot2(yaw)
    return np.column_stack([xy, p[:, 2]])


def _box_sd(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    d = np.abs(q) - half
    return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)


def _residuals(kind: str, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    if kind == "box":
        cx, cy, yaw, lx, ly, h = x
        q = _local(p, cx, cy, yaw) - [0, 0, h / 2]
        return _box_sd(q, np.abs([lx / 2, ly / 2, h / 2]))
    if kind == "cylinder":
        cx, cy, r, h = x
        d = np.column_stack([np.hypot(p[:, 0] - cx, p[:, 1] - cy) - abs(r), np.abs(p[:, 2] - h / 2) - abs(h) / 2])
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    if kind == "sphere":
        cx, cy, r = x
        return np.linalg.norm(p - [cx, cy, abs(r)], axis=1) - abs(r)
    if kind == "ellipsoid":
        cx, cy, yaw, a, b, c = x
        q = _local(p, cx, cy, yaw) - [0, 0, abs(c)]
        radial = np.linalg.norm(q / np.abs([a, b, c]), axis=1)
        return (1 - 1 / np.maximum(radial, 1e-9)) * np.linalg.norm(q, axis=1)  # along the ray to the centre
    if kind == "capsule":
        cx, cy, yaw, r, half_len = x
        q = _local(p, cx, cy, yaw) - [0, 0, abs(r)]
        q[:, 0] = np.maximum(np.abs(q[:, 0]) - abs(half_len), 0)
        return np.linalg.norm(q, axis=1) - abs(r)
    raise AssertionError(kind)


def _min_area_yaw(xy: np.ndarray) -> float:
    from scipy.spatial import ConvexHull

    hull = xy[ConvexHull(xy).vertices]
    yaws = np.deg2rad(np.arange(0.0, 90.0, 0.25))
    areas = [np.prod(np.ptp(hull @ _rot2(y), axis=0)) for y in yaws]
    return float(yaws[int(np.argmin(areas))])


def _initial(kind: str, p: np.ndarray) -> np.ndarray:
    xy, top = p[:, :2], float(np.percentile(p[:, 2], 99.5))
    centre = xy.mean(axis=0)
    major = np.linalg.eigh(np.cov((xy - centre).T))[1][:, -1]
    pca_yaw = float(np.arctan2(major[1], major[0]))
    if kind == "box":
        yaw = _min_area_yaw(xy)
        uv = xy @ _rot2(yaw)
        lo, hi = np.percentile(uv, 0.5, axis=0), np.percentile(uv, 99.5, axis=0)
        c = _rot2(yaw) @ ((lo + hi) / 2)
        return np.array([c[0], c[1], yaw, *(hi - lo), top])
    if kind == "cylinder":  # algebraic circle fit to the footprint's boundary
        from scipy.spatial import ConvexHull

        rim = xy[ConvexHull(xy).vertices]
        A = np.column_stack([2 * rim, np.ones(len(rim))])
        sol = np.linalg.lstsq(A, (rim ** 2).sum(axis=1), rcond=None)[0]
        return np.array([sol[0], sol[1], np.sqrt(max(sol[2] + sol[0] ** 2 + sol[1] ** 2, 1e-8)), top])
    if kind == "sphere":
        return np.array([*centre, top / 2])
    if kind == "ellipsoid":
        uv = (xy - centre) @ _rot2(pca_yaw)
        return np.array([*centre, pca_yaw, *(np.ptp(uv, axis=0) / 2 + 1e-3), top / 2])
    uv = (xy - centre) @ _rot2(pca_yaw)  # capsule
    return np.array([*centre, pca_yaw, top / 2, max(np.ptp(uv[:, 0]) / 2 - top / 2, 1e-3)])


def _fit_primitive(kind: str, p: np.ndarray, noise: float) -> tuple[np.ndarray, float]:
    result = least_squares(lambda x: _residuals(kind, x, p), _initial(kind, p), loss="soft_l1",
                           f_scale=3 * noise, x_scale="jac", max_nfev=200)
    return result.x, float(np.sqrt(np.mean(_residuals(kind, result.x, p) ** 2)))


def _primitive_mesh(kind: str, x: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray, dict]:
    """Mesh in O, ``X_TO`` and the dimensions of a fitted primitive."""
    if kind == "box":
        cx, cy, yaw, lx, ly, h = x
        lx, ly, h = abs(lx), abs(ly), abs(h)
        if ly > lx:  # x along the longer side
            lx, ly, yaw = ly, lx, yaw + np.pi / 2
        mesh, params = trimesh.creation.box(extents=(lx, ly, h)), {"size": (lx, ly, h)}
        mesh.apply_translation([0, 0, h / 2])
    elif kind == "cylinder":
        cx, cy, r, h = x
        yaw, r, h = 0.0, abs(r), abs(h)
        mesh, params = trimesh.creation.cylinder(radius=r, height=h, sections=64), {"radius": r, "height": h}
        mesh.apply_translation([0, 0, h / 2])
    elif kind == "sphere":
        cx, cy, r = x
        yaw, r = 0.0, abs(r)
        mesh, params = trimesh.creation.icosphere(subdivisions=3, radius=r), {"radius": r}
        mesh.apply_translation([0, 0, r])
    elif kind == "ellipsoid":
        cx, cy, yaw, a, b, c = x
        a, b, c = abs(a), abs(b), abs(c)
        if b > a:
            a, b, yaw = b, a, yaw + np.pi / 2
        mesh, params = trimesh.creation.icosphere(subdivisions=3, radius=1.0), {"semi_axes": (a, b, c)}
        mesh.apply_scale([a, b, c])
        mesh.apply_translation([0, 0, c])
    else:
        cx, cy, yaw, r, half_len = x
        r, half_len = abs(r), abs(half_len)
        mesh = trimesh.creation.capsule(height=2 * half_len, radius=r, count=[32, 32])
        mesh.apply_transform(make_transform(rotation_from_axis_angle([0, 1, 0], np.pi / 2), [0, 0, r]))
        params = {"radius": r, "length": 2 * (half_len + r)}
    X_TO = make_transform(rotation_from_axis_angle([0, 0, 1], float(yaw)), [cx, cy, 0.0])
    return mesh, X_TO, params


def _top_coverage(mesh: trimesh.Trimesh, X_TO: np.ndarray, tree, tolerance: float) -> float:
    """Fraction of the primitive's upward-facing surface (normal within 37° of the table
    normal: seen by any camera above ~40° elevation) that has a cloud point within
    ``tolerance``. The point-to-surface residual alone cannot reject a primitive that
    swallows the cloud (a flat disk over a banana): this does."""
    samples, face = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    up = mesh.face_normals[face][:, 2] > 0.8
    if not up.any():
        return 0.0
    distance, _ = tree.query(samples[up] @ X_TO[:3, :3].T + X_TO[:3, 3])
    return float(np.mean(distance < tolerance))


def fit_mesh(cloud_W: np.ndarray, *, table_height: float = 0.0, table_normal=(0.0, 0.0, 1.0),
             config: FitConfig | None = None) -> FittedMesh:
    """Fit a watertight mesh to one object's partial cloud ``cloud_W (N, 3)`` (metres,
    world) resting on the table plane ``n · p = table_height``.

    Raises DrakeTwinError for fewer than ``config.min_points`` points, NaN/inf rows,
    or a cloud on a line or a point.
    """
    config = config or FitConfig()
    cloud_W = _check_cloud(cloud_W, config.min_points)
    X_WT = table_frame(table_height, table_normal, cloud_W.mean(axis=0))
    p = (cloud_W - X_WT[:3, 3]) @ X_WT[:3, :3]
    p = p[p[:, 2] > -3 * config.noise]
    if len(p) < config.min_points or np.percentile(p[:, 2], 99) < 2 * config.noise:
        raise DrakeTwinError("fit_mesh: the cloud lies on or below the table plane; nothing to fit")
    tree = cKDTree(p)
    spacing = float(np.median(tree.query(p, k=2)[0][:, 1]))
    tolerance = max(3 * config.noise, 2.5 * spacing)
    fits, score = {}, {}
    for kind in config.kinds:
        x, rms = _fit_primitive(kind, p, config.noise)
        mesh, X_TO, params = _primitive_mesh(kind, x)
        coverage = _top_coverage(mesh, X_TO, tree, tolerance)
        fits[kind] = (mesh, X_TO, params, rms, coverage)
        if rms <= config.accept_rms and coverage >= config.min_coverage:
            score[kind] = rms + 1e-4 * (_NUM_PARAMS[kind] - 3)
    log.debug("fit_mesh (rms mm, top coverage): %s",
              {k: (round(v[3] * 1000, 2), round(v[4], 2)) for k, v in fits.items()})
    if score:
        kind = min(score, key=score.get)
        mesh, X_TO, params, rms, _ = fits[kind]
    else:
        from drake_twin.twin.completion import completed_mesh

        kind = "completed"
        mesh, X_TO, rms = completed_mesh(p, voxel=config.voxel)
        params = {"mirrored": bool(mesh.metadata.get("mirrored", False))}
        best = min(fits, key=lambda k: fits[k][3])
        log.info("fit_mesh: no primitive within %.1f mm with its top seen (best %s: %.1f mm, coverage %.2f); "
                 "completed the cloud", config.accept_rms * 1000, best, fits[best][3] * 1000, fits[best][4])
    mesh.fix_normals()
    return FittedMesh(mesh=mesh, X_WO=X_WT @ X_TO, kind=kind, residual_rms=float(rms), params=params)
