"""Objects standing behind another one (a step of :mod:`drake_twin.perception.segment`).

An object standing close behind another may show only its top above the nearer one:
none of its points are near the table (its foot is out of sight), and they fall into
the nearer object's depth cluster (M2T2 scene 03: a spray bottle behind a granola
box; its white cap looks like the box's white print, so the colour split keeps it
too). GrabCut, on the cluster's mask, takes the cap out as background.
:func:`parts_behind` looks at what GrabCut took out: a blob whose points
:func:`stands_behind` the rest is an object of its own, not a part (a bottle's cap, a
toy plane's wing), and :func:`grow_behind` gives it back its rim.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from drake_twin.episode import CameraView
from drake_twin.perception.cloud import Cloud

if TYPE_CHECKING:
    from drake_twin.perception.segment import SegmenterConfig

__all__ = ["stands_behind", "grow_behind", "parts_behind"]

log = logging.getLogger(__name__)

_OPEN_PX = 7  # opening of the pixels GrabCut drops: a rim of misregistration is no blob
_MIN_SUPPORT_POINTS = 5  # points within support_gap that make a piece stand on the table (as in the colour split)


def stands_behind(p_W: np.ndarray, is_piece: np.ndarray, height: np.ndarray, p_WCamera: np.ndarray, up_W: np.ndarray, *,
                  voxel: float, link: float, min_gap: float, min_rise: float, support_gap: float,
                  hidden_fraction: float = 0.8) -> bool:
    """Whether the points ``p_W[is_piece]`` ((N, 3) metres, ``is_piece`` (N,) bool; the
    rest is the object they were found in; ``height`` (N,) above the table) are an
    object standing behind the rest rather than a part of it:

    * fewer than 5 of its points within ``support_gap`` of the table (else it stands itself);
    * a height range of ``min_rise`` or more (a flat piece is a lid or a wing);
    * nothing of the rest lower and nearer the camera at ``p_WCamera`` within
      ``min_gap`` sideways of its lowest fifth (median over them): a cap has its
      bottle's shoulder right under it, a bottle behind a box has the box's top edge
      a gap away in front;
    * the table under that lowest fifth (dropped along ``up_W``) hidden by the rest
      for ``hidden_fraction`` of it: the ray from each foot to the camera passes within
      ``link`` of the rest at least ``min_gap`` nearer.

    Points are reduced to ``voxel`` means first (the piece's and the rest's apart)."""
    from scipy.spatial import cKDTree

    is_piece = np.asarray(is_piece, dtype=bool)
    if not is_piece.any() or is_piece.all():
        return False
    if np.count_nonzero(height[is_piece] < support_gap) >= _MIN_SUPPORT_POINTS:
        return False
    keys = np.column_stack([np.floor(p_W / voxel).astype(np.int64), is_piece])
    _, vox, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    vox = vox.reshape(-1)
    p = np.zeros((len(counts), 3))
    np.add.at(p, vox, p_W)
    p /= counts[:, None]
    h = np.bincount(vox, weights=height) / counts
    own = np.bincount(vox, weights=is_piece) > 0
    if np.ptp(h[own]) < min_rise:
        return False
    camera = np.asarray(p_WCamera, dtype=float).reshape(3)
    up = np.asarray(up_W, dtype=float) / np.linalg.norm(up_W)
    distance = np.linalg.norm(p - camera, axis=1)
    rest, piece = np.flatnonzero(~own), np.flatnonzero(own)
    bottom = piece[h[piece] <= np.percentile(h[piece], 20)]
    d = p[rest][None, :, :] - p[bottom][:, None, :]
    sideways = np.linalg.norm(d - (d @ up)[:, :, None] * up, axis=2)
    under = (h[rest][None, :] < h[bottom][:, None] - voxel) & (distance[rest][None, :] < distance[bottom][:, None])
    gap = float(np.median(np.where(under, sideways, np.inf).min(axis=1)))
    if not gap >= min_gap:
        return False
    feet = p[bottom] - h[bottom, None] * up
    to_camera = camera - feet
    length = np.linalg.norm(to_camera, axis=1)
    steps = np.arange(min_gap, length.max(), 0.5 * link)
    samples = feet[:, None, :] + steps[None, :, None] * (to_camera / length[:, None])[:, None, :]
    near, _ = cKDTree(p[rest]).query(samples.reshape(-1, 3), distance_upper_bound=link)
    hit = np.isfinite(near).reshape(len(bottom), len(steps)) & (steps[None, :] < length[:, None])
    hidden = float(hit.any(axis=1).mean())
    log.debug("stands_behind: %d voxels, rise %.3f m, gap under it %.3f m, foot hidden for %.2f",
              len(piece), np.ptp(h[own]), gap, hidden)
    return hidden >= hidden_fraction


def grow_behind(p_W: np.ndarray, piece: np.ndarray, p_WCamera: np.ndarray, reach: float) -> np.ndarray:
    """``piece`` (N,) bool over ``p_W`` (N, 3) grown, repeatedly, by the points within
    ``reach`` metres of it that are no nearer the camera at ``p_WCamera`` than its
    nearest twentieth: its rim, which GrabCut left with the object in front, goes with
    it; the nearer object's surface does not."""
    from scipy.spatial import cKDTree

    distance = np.linalg.norm(p_W - np.asarray(p_WCamera, dtype=float), axis=1)
    layer = distance >= np.percentile(distance[piece], 5)
    tree = cKDTree(p_W)
    piece = np.asarray(piece, dtype=bool).copy()
    frontier = np.flatnonzero(piece)
    while len(frontier):
        found = np.unique(np.concatenate([np.asarray(n, dtype=np.int64)
                                          for n in tree.query_ball_point(p_W[frontier], reach)]))
        frontier = found[layer[found] & ~piece[found]]
        piece[frontier] = True
    return piece


def parts_behind(cloud: Cloud, depth_mask: np.ndarray, grabcut_mask: np.ndarray, pixels: np.ndarray, height: np.ndarray,
                 view: CameraView, up_W: np.ndarray, config: "SegmenterConfig") -> list[np.ndarray]:
    """(N,) bool selections of ``cloud`` (one segment's points; ``pixels`` (N, 2) their
    colour-image pixels, ``height`` (N,) above the table): each a blob of at least
    ``config.behind_min_px`` pixels that GrabCut took out of the segment's
    ``depth_mask`` (H, W) bool (``grabcut_mask``: what it kept) whose points stand
    behind the rest (:func:`stands_behind`), grown by its rim (:func:`grow_behind`).
    Dark blobs (median brightest channel below ``config.flat_dark_value``) are skipped:
    like the colour split, they have no colour to tell them from a shadow or a tyre."""
    import cv2

    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_OPEN_PX, _OPEN_PX))
    dropped = (depth_mask & ~grabcut_mask).astype(np.uint8)
    count, blobs, stats, _ = cv2.connectedComponentsWithStats(cv2.morphologyEx(dropped, cv2.MORPH_OPEN, kernel))
    v, u = pixels.T
    camera = view.X_WC[:3, 3]
    parts = []
    for j in range(1, count):
        if stats[j, cv2.CC_STAT_AREA] < config.behind_min_px:
            continue
        blob = (cv2.dilate((blobs == j).astype(np.uint8), kernel) > 0) & (dropped > 0)  # back to the blob's own edge
        piece = blob[v, u]
        if not piece.any():
            continue
        if config.flat_dark_value > 0 and np.median(view.color[v[piece], u[piece], :3].max(axis=1)) < config.flat_dark_value:
            continue
        if stands_behind(cloud.p_W, piece, height, camera, up_W, voxel=config.colour_split_voxel,
                         link=config.cluster_distance, min_gap=config.behind_gap, min_rise=config.behind_min_rise,
                         support_gap=config.support_gap):
            parts.append(grow_behind(cloud.p_W, piece, camera, config.cluster_voxel))
    return parts
