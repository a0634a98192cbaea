"""Interaction regions of the target objects: where the dropped object should go.

Computed from the twins' geometry in the world: each target is given as world-frame
points ``p_W (N, 3)`` of its mesh or cloud (:class:`TargetGeometry`), with an up /
opening axis for a single target (default world +z). Per relation:

==========  =======  =============================================================
relation    targets  region
==========  =======  =============================================================
on          1        the top face: points within ``top_tolerance`` of the highest;
stack_on    1        its convex hull across the up axis, flat, at the top height
in          1        the opening: the rim's hull (inset by ``rim_margin``), from
                     ``below_rim`` under the rim to ``above_rim`` over it
bridge      2        the span over the two supports: between their facing top edges,
                     where both exist side by side, at the higher top
in_gap      2        the gap: between the facing sides, where both exist side by
                     side, from the lowest point up to the lower top
==========  =======  =============================================================

A region is a box (``centroid``, half-sizes ``extent`` along the columns of
``R_WRegion``, whose z is up) cut, for ``on``/``stack_on``/``in``, by the convex
footprint of the top face or rim. :func:`sample_translations` draws release
positions: a point of the footprint, the released object's lowest point at a height
in ``release_offset`` (along region z, from the centroid) plus ``clearance``, and the
object's centre ``object_half_height`` above that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from drake_twin.errors import ConfigError, DrakeTwinError, PlanningError, choices

__all__ = [
    "REGION_RELATIONS",
    "InteractionRegion",
    "RegionConfig",
    "TargetGeometry",
    "interaction_region",
    "sample_translations",
]

#: Relation names, as in :mod:`drake_twin.perception.taskspec`, with their target counts.
REGION_RELATIONS: dict[str, int] = {"in": 1, "on": 1, "stack_on": 1, "bridge": 2, "in_gap": 2}


@dataclass
class RegionConfig:
    """Tolerances of region extraction, metres."""

    top_tolerance: float = 0.004  # points this close to the highest are the top face / rim
    surface_margin: float = 0.0  # inset of the on / stack_on footprint from the top-face hull
    rim_margin: float = 0.01  # inset of the opening from the rim's hull: wall thickness + clearance
    below_rim: float = 0.01
    above_rim: float = 0.02

    def __post_init__(self):
        for name in ("top_tolerance", "surface_margin", "rim_margin", "below_rim", "above_rim"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name} must be >= 0 metres, got {getattr(self, name)}")


@dataclass(frozen=True)
class TargetGeometry:
    """A target object: world-frame points ``p_W (N, 3)`` of its twin, and for
    containers or tilted supports the unit axis out of its opening / top face."""

    p_W: np.ndarray
    up_axis_W: np.ndarray | None = None
    name: str = ""


@dataclass(frozen=True)
class InteractionRegion:
    """centroid : (3,) world; extent : (3,) half-sizes along R_WRegion's columns;
    R_WRegion : (3, 3), z up; kind : the relation; footprint : (K, 3) half-planes
    ``a x + b y + c <= 0`` in region x-y coordinates (None: the box alone);
    release_offset : (lo, hi) along region z from the centroid for the released
    object's lowest point."""

    centroid: np.ndarray
    extent: np.ndarray
    R_WRegion: np.ndarray
    kind: str
    footprint: np.ndarray | None = None
    release_offset: tuple[float, float] = (0.0, 0.0)

    def to_region(self, p_W: np.ndarray) -> np.ndarray:
        """Points ``(N, 3)`` in region coordinates (origin at the centroid)."""
        return (np.asarray(p_W, dtype=float).reshape(-1, 3) - self.centroid) @ self.R_WRegion

    def contains(self, p_W: np.ndarray, *, tol: float = 1e-9) -> np.ndarray:
        """``(N,)`` bool: inside the box and the footprint, within ``tol`` metres."""
        p = self.to_region(p_W)
        inside = np.all(np.abs(p) <= self.extent + tol, axis=1)
        if self.footprint is not None:
            inside &= np.all(p[:, :2] @ self.footprint[:, :2].T + self.footprint[:, 2] <= tol, axis=1)
        return inside


def _as_target(target, index: int) -> TargetGeometry:
    t = target if isinstance(target, TargetGeometry) else TargetGeometry(np.asarray(target))
    p = np.asarray(t.p_W, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise DrakeTwinError(f"target {index} ({t.name or 'unnamed'}): points must be a non-empty (N, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise DrakeTwinError(f"target {index} ({t.name or 'unnamed'}): points contain NaN or infinite values")
    axis = np.array([0.0, 0.0, 1.0]) if t.up_axis_W is None else np.asarray(t.up_axis_W, dtype=float).reshape(3)
    if not np.isfinite(np.linalg.norm(axis)) or np.linalg.norm(axis) < 1e-9:
        raise DrakeTwinError(f"target {index} ({t.name or 'unnamed'}): up axis {axis.tolist()} has zero length")
    return TargetGeometry(p, axis / np.linalg.norm(axis), t.name)


def _basis(up: np.ndarray) -> np.ndarray:
    """Columns e1, e2, up: a right-handed frame with z along ``up``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, up)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(up, e1), up])


def _hull_2d(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Hull vertices ``(K, 2)`` and half-planes ``(K, 3)``; ``None`` half-planes when
    the points are collinear or too few for a polygon."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError):
        return uv, None
    return uv[hull.vertices], hull.equations


def _top_footprint(target: TargetGeometry, tol: float, margin: float):
    """Frame, centroid, half-extents and half-planes of the top face (or rim)."""
    B = _basis(target.up_axis_W)
    local = target.p_W @ B
    top_h = float(local[:, 2].max())
    uv = local[local[:, 2] >= top_h - tol, :2]
    vertices, _ = _hull_2d(uv)
    best = None  # minimum-area rectangle: one side is along a hull edge
    directions = np.diff(np.vstack([vertices, vertices[:1]]), axis=0)
    for d in directions[np.linalg.norm(directions, axis=1) > 1e-12] if len(vertices) > 1 else [np.array([1.0, 0.0])]:
        c, s = d / np.linalg.norm(d)
        rot = np.array([[c, -s], [s, c]])  # columns: rectangle axes in uv
        r = vertices @ rot
        lo, hi = r.min(axis=0), r.max(axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0] - 1e-15:
            best = (area, rot, lo, hi)
    _, rot, _, _ = best
    # The rectangle's four edge directions give the same rectangle; which one qhull's
    # vertex order yields first is at the mercy of round-off. Take the one whose x axis
    # is closest to world +x so the region frame (and the samples drawn in it) repeat.
    quarter = np.array([[0.0, -1.0], [1.0, 0.0]])
    turns = [rot @ np.linalg.matrix_power(quarter, k) for k in range(4)]
    rot = max(turns, key=lambda r: round(float((B[:, :2] @ r)[0, 0]), 9))
    r = vertices @ rot
    lo, hi = r.min(axis=0), r.max(axis=0)
    R = np.column_stack([B[:, :2] @ rot, target.up_axis_W])
    centre_uv = rot @ ((lo + hi) / 2)
    centroid = B @ np.r_[centre_uv, top_h]
    half = np.maximum((hi - lo) / 2 - margin, 0.0)
    _, planes = _hull_2d((uv - centre_uv) @ rot)  # half-planes in region x-y
    if planes is not None:
        planes = planes.copy()
        planes[:, 2] += margin  # unit normals from qhull: an inset by ``margin``
    return R, centroid, half, planes


def _pair_frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal frame with x from ``a`` towards ``b`` (xy), z world up."""
    d = np.r_[b[:2] - a[:2], 0.0]
    if np.linalg.norm(d) < 1e-9:
        raise PlanningError("the two targets are centred at the same place: no span or gap between them")
    x = d / np.linalg.norm(d)
    return np.column_stack([x, np.cross([0.0, 0.0, 1.0], x), [0.0, 0.0, 1.0]])


def _bounds_centre(p: np.ndarray) -> np.ndarray:
    return (p.min(axis=0) + p.max(axis=0)) / 2


def _overlap(pa: np.ndarray, pb: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """Shared range of both point sets along ``axis``. Along the normal of the line
    through their box centres both ranges hold that line, so it is never empty."""
    lo = max(float((pa @ axis).min()), float((pb @ axis).min()))
    hi = min(float((pa @ axis).max()), float((pb @ axis).max()))
    return lo, max(lo, hi)


def _two_target_region(kind: str, a: TargetGeometry, b: TargetGeometry, tol: float) -> InteractionRegion:
    tops = [t.p_W[t.p_W[:, 2] >= t.p_W[:, 2].max() - tol] for t in (a, b)]
    top_z = [float(t.p_W[:, 2].max()) for t in (a, b)]
    if kind == "bridge":
        pa, pb = tops
        R = _pair_frame(_bounds_centre(pa), _bounds_centre(pb))
        x_lo, x_hi = float((pa @ R[:, 0]).max()), float((pb @ R[:, 0]).min())  # facing top edges
        z_lo = z_hi = max(top_z)
    else:
        pa, pb = a.p_W, b.p_W
        R = _pair_frame(_bounds_centre(pa), _bounds_centre(pb))
        x_lo, x_hi = float((pa @ R[:, 0]).max()), float((pb @ R[:, 0]).min())  # facing sides
        if x_hi <= x_lo:
            raise PlanningError(f"the two targets touch or overlap (gap {x_hi - x_lo:.4f} m): there is no gap to place into")
        z_lo, z_hi = float(min(pa[:, 2].min(), pb[:, 2].min())), min(top_z)
    y_lo, y_hi = _overlap(pa, pb, R[:, 1])
    local = np.array([(x_lo + x_hi) / 2, (y_lo + y_hi) / 2, (z_lo + z_hi) / 2])
    extent = np.array([max(x_hi - x_lo, 0.0) / 2, (y_hi - y_lo) / 2, (z_hi - z_lo) / 2])
    release = (extent[2], extent[2])  # bridge: flat; in_gap: dropped from just above the lower top
    return InteractionRegion(R @ local, extent, R, kind, None, release)


def interaction_region(relation: str, targets: Sequence[TargetGeometry | np.ndarray],
                       config: RegionConfig | None = None) -> InteractionRegion:
    """The region of ``targets`` where the manipulated object must end for ``relation``."""
    cfg = config if config is not None else RegionConfig()
    if relation not in REGION_RELATIONS:
        raise DrakeTwinError(f"unknown relation {relation!r}. Valid relations: {choices(REGION_RELATIONS)}")
    needed = REGION_RELATIONS[relation]
    if len(targets) != needed:
        raise DrakeTwinError(f"relation {relation!r} needs {needed} target object(s), got {len(targets)}")
    ts = [_as_target(t, i) for i, t in enumerate(targets)]
    if needed == 2:
        return _two_target_region(relation, ts[0], ts[1], cfg.top_tolerance)
    margin = cfg.rim_margin if relation == "in" else cfg.surface_margin
    R, centroid, half, planes = _top_footprint(ts[0], cfg.top_tolerance, margin)
    if relation != "in":
        return InteractionRegion(centroid, np.r_[half, 0.0], R, relation, planes, (0.0, 0.0))
    half_z = (cfg.below_rim + cfg.above_rim) / 2
    centre = centroid + R[:, 2] * (cfg.above_rim - cfg.below_rim) / 2
    return InteractionRegion(centre, np.r_[half, half_z], R, relation, planes, (-half_z, half_z))


def _footprint_samples(region: InteractionRegion, n: int, rng: np.random.Generator, sigma: float | None) -> np.ndarray:
    """``(n, 2)`` region x-y points inside the box and the footprint: uniform (``sigma``
    None) or normal about the centre with ``sigma`` x the half-extents."""
    ex, ey = region.extent[:2]
    kept: list[np.ndarray] = []
    count = 0
    if n == 0:
        return np.zeros((0, 2))
    for _ in range(100):
        m = max(2 * (n - count), 16)
        if sigma is None:
            xy = rng.uniform(-1.0, 1.0, (m, 2)) * [ex, ey]
        else:
            xy = rng.normal(0.0, sigma, (m, 2)) * [ex, ey]
            xy = xy[np.all(np.abs(xy) <= [ex, ey], axis=1)]
        if region.footprint is not None:
            xy = xy[np.all(xy @ region.footprint[:, :2].T + region.footprint[:, 2] <= 0.0, axis=1)]
        kept.append(xy)
        count += len(xy)
        if count >= n:
            break
    else:
        raise PlanningError(f"the {region.kind} region's footprint is empty or degenerate: no release position inside it")
    return np.vstack(kept)[:n]


def sample_translations(region: InteractionRegion, n: int, rng: np.random.Generator, *,
                        object_half_height: float = 0.0, clearance: float = 0.015,
                        centred_fraction: float = 0.0, centred_sigma: float = 0.3) -> np.ndarray:
    """``(n, 3)`` release positions ``p_WO`` of the dropped object's centre (metres):
    uniform over the region's footprint, lowest point at a uniform height in
    ``release_offset`` plus ``clearance``, the centre ``object_half_height`` above it.
    A share ``centred_fraction`` (the first ones) is drawn instead from a normal about the
    region's centre with ``centred_sigma`` times its half-extents as standard deviations
    (kept inside the footprint): releases far from the support's or the gap's middle are
    the marginal ones, so they deserve fewer samples."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise DrakeTwinError(f"n must be a non-negative integer, got {n!r}")
    if not isinstance(rng, np.random.Generator):
        raise DrakeTwinError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if object_half_height < 0 or clearance < 0:
        raise DrakeTwinError(f"object_half_height ({object_half_height}) and clearance ({clearance}) must be >= 0 metres")
    if not 0.0 <= centred_fraction <= 1.0 or centred_sigma <= 0:
        raise DrakeTwinError(f"centred_fraction must be in [0, 1] and centred_sigma > 0, got {centred_fraction}, {centred_sigma}")
    n_centred = int(round(n * centred_fraction))
    xy = np.vstack([_footprint_samples(region, n_centred, rng, centred_sigma),
                    _footprint_samples(region, n - n_centred, rng, None)])
    lo, hi = region.release_offset
    s = rng.uniform(lo, hi, n) + clearance + object_half_height
    return region.centroid + np.column_stack([xy, s]) @ region.R_WRegion.T
