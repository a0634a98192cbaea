"""Choosing the pose among refined hypotheses.

Three pieces, used by :func:`~drake_twin.twin.align.pipeline.align_two_stage`:

* :func:`box_turn_seeds` — extra refinement starts: the best coarse hypothesis turned
  180 degrees about each axis of the mesh's bounding box and (``quarter``) +-90
  degrees about each. These are the poses a near-symmetric object (a box, a brick, a
  bottle seen from the side) is most often confused with; the coarse grid may hold
  none of them near enough for ICP to find.
* :func:`color_agreement` — for textured meshes, the correlation of the rendered and
  observed grey levels where both see the object, computed within groups of pixels whose
  surface faces the same way (z-scores per group): the lights shade such a group alike up
  to a gain, so the renderer's lights need not match the camera's. Geometry alone cannot
  tell a brick turned 90 degrees about its near-square long axis, or a bottle turned 180
  degrees about its axis, from the truth; the print can.
* :func:`view_score` — a visibility-aware comparison of a hypothesis' re-rendered depth
  with the observation (higher is better): silhouette IoU, minus the truncated depth
  residual where both see the object, minus the *free-space violation* — the fraction
  of rendered pixels where the model would lie in front of a surface the camera saw
  (``d_r < d_o - tau``): the camera saw through that space, so nothing can be there.
  Rendered pixels behind a nearer observed surface (the gripper, another object) are
  occluded, not wrong: they are left out of the IoU's union.
"""

from __future__ import annotations

import numpy as np

from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.twin.align.types import AlignConfig

__all__ = ["box_turn_seeds", "view_score", "color_agreement", "turned"]


def turned(X_WO: np.ndarray, scale: float, center_O: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``X_WO`` turned by ``angle`` (rad) about ``axis`` of frame O through the box centre
    ``center_O`` (unit-mesh coordinates; ``p_W = X_WO @ (scale p_O)``): the box centre
    stays where it is in the world."""
    R = rotation_from_axis_angle(axis, angle)
    center_O = np.asarray(center_O, dtype=float)
    return X_WO @ make_transform(R, scale * (center_O - R @ center_O))


def box_turn_seeds(X_WO: np.ndarray, scale: float, center_O: np.ndarray, *, quarter: bool = True) -> list[np.ndarray]:
    """Poses ``(4, 4)``: ``X_WO`` turned 180 deg about each of O's axes, then (``quarter``)
    +90 and -90 deg about each: 3 or 9 seeds."""
    angles = (np.pi, np.pi / 2, -np.pi / 2) if quarter else (np.pi,)
    return [turned(X_WO, scale, center_O, axis, angle) for angle in angles for axis in np.eye(3)]


def view_score(depth_r: np.ndarray, crop, config: AlignConfig) -> float:
    """Visibility-aware score of a rendered depth ``(h, w)`` (NaN = no model) against the
    observed crop (:class:`~drake_twin.twin.align.coarse.CropView`); higher is better,
    ``-inf`` when the model and the object cover no common pixel.

    ``w_s IoU - w_d residual / tau - w_v violation`` with ``tau = depth_truncation``,
    the residual the mean ``min(|d_r - d_o|, tau)`` over pixels both see, and
    ``violation`` the fraction of rendered pixels with ``d_r < d_o - tau`` anywhere in
    the crop (object or not). Weights: ``silhouette_weight``, ``depth_weight``,
    ``free_space_weight``.
    """
    valid = ~crop.ignore
    rendered = np.isfinite(depth_r) & valid
    observed = crop.mask & valid
    seen = np.isfinite(crop.depth)
    tau = config.depth_truncation
    with np.errstate(invalid="ignore"):
        occluded = rendered & ~observed & seen & (crop.depth < depth_r - tau)
        violating = rendered & seen & (depth_r < crop.depth - tau)
    both = rendered & observed
    union = np.count_nonzero((rendered & ~occluded) | observed)
    if union == 0 or not both.any():
        return -np.inf
    iou = np.count_nonzero(both) / union
    overlap = both & seen
    residual = float(np.minimum(np.abs(depth_r[overlap] - crop.depth[overlap]), tau).mean()) / tau if overlap.any() else 1.0
    violation = np.count_nonzero(violating) / max(np.count_nonzero(rendered), 1)
    return config.silhouette_weight * iou - config.depth_weight * residual - config.free_space_weight * violation


def _normal_groups(depth_r: np.ndarray, crop, select: np.ndarray, bins: float) -> np.ndarray:
    """Integer label ``(N,)`` of the rendered surface normal's direction at the pixels
    ``select``: the V-frame normal (from the rendered depth's image gradients) rounded
    on a grid of ``1 / bins``, so one label spans about ``60 / bins`` degrees."""
    p = crop.rays * np.where(np.isfinite(depth_r), depth_r, np.nan)[..., None]
    du, dv = np.gradient(p, axis=1), np.gradient(p, axis=0)
    n = np.cross(du, dv)[select]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    q = np.rint(np.nan_to_num(n) * bins).astype(np.int64) + 8
    return (q[:, 0] * 17 + q[:, 1]) * 17 + q[:, 2]


def color_agreement(color_r: np.ndarray, depth_r: np.ndarray, crop, *, bins: float = 2.0, min_std: float = 1.0,
                    min_pixels: int = 50) -> float:
    """Correlation ``[-1, 1]`` of the rendered grey levels (from ``color_r (h, w, 3)``) and
    the observed crop's on the object's pixels both see, *within* groups of pixels whose
    rendered surface faces the same way: each group's values are turned into z-scores in
    both images, and the products averaged over all pixels. Inside such a group the lights
    shade the surface alike (up to a gain), so what is compared is the print (text, a
    label, holes), not the renderer's lights against the camera's, and a dimly lit face
    counts as much as a bright one. A group's spread is floored at ``min_std`` grey levels
    (a flat face's quantisation is no evidence). 0 where fewer than ``min_pixels`` are
    shared. (Blurring both images first, or a floor of 4-8 grey levels, selected the right
    pose less often in the measurement of benchmarks/results/alignment.md.)"""
    both = np.isfinite(depth_r) & crop.mask & ~crop.ignore
    if np.count_nonzero(both) < min_pixels:
        return 0.0
    groups = _normal_groups(depth_r, crop, both, bins)
    _, label, count = np.unique(groups, return_inverse=True, return_counts=True)
    label = label.reshape(-1)
    keep = count[label] >= 10  # a handful of edge pixels has no meaningful mean
    if np.count_nonzero(keep) < min_pixels:
        return 0.0
    a = np.asarray(color_r, dtype=float)[both][keep].mean(axis=1)
    b = np.asarray(crop.color, dtype=float)[both][keep].mean(axis=1)
    _, label = np.unique(label[keep], return_inverse=True)
    label = label.reshape(-1)
    n = np.bincount(label).astype(float)
    for x in (a, b):  # z-scores within each group: a dim face's print counts as much as a lit one's
        mean = np.bincount(label, x) / n
        x -= mean[label]
        std = np.sqrt(np.bincount(label, x * x) / n)
        x /= np.maximum(std, min_std)[label]  # a face with less spread is flat: its noise is no evidence
    return float(np.mean(a * b))
