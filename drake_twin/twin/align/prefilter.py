"""Cheap pre-filter of the coarse stage: score every rotation hypothesis by z-buffered
point splats instead of renders, so only the best few are rendered.

Each hypothesis places the unit mesh's oriented surface samples ``(p_O, n_O)`` in
the crop camera V exactly as :func:`~drake_twin.twin.align.coarse.coarse_search`
does, drops the samples facing away from the camera, projects the rest into the
crop image at ``1 / downsample`` resolution and keeps the nearest per pixel
(``np.minimum.at``: one z-buffer for a chunk of hypotheses at once). The visible
centroid and silhouette area correct translation and scale once, as the rendered
search does, and the splat depth is scored with the same IoU - depth-residual
formula. Splats miss thin features a render shows and leave pin-holes, so the
pre-filter only ranks; the ``prefilter_top_k`` best are then rendered and scored.
"""

from __future__ import annotations

import numpy as np
import trimesh

from drake_twin.twin.align.types import AlignConfig

__all__ = ["surface_samples", "splat_scores"]


def surface_samples(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(p_O (n, 3), n_O (n, 3))``: area-uniform surface points and their face normals."""
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(0, 2**31 - 1)))
    return np.asarray(points, dtype=float), np.asarray(mesh.face_normals[faces], dtype=float)


def _rotate(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``(r, n, 3)``: every rotation of ``R (r, 3, 3)`` applied to ``p (n, 3)`` as one matrix product."""
    r = len(R)
    return (p @ np.transpose(R, (2, 0, 1)).reshape(3, 3 * r)).reshape(len(p), r, 3).transpose(1, 0, 2)


def _splat(P: np.ndarray, N: np.ndarray, K, w: int, h: int) -> np.ndarray:
    """Z-buffer ``(r, h, w)`` float (inf = empty) of V-frame points ``P (r, n, 3)``."""
    r, n, _ = P.shape
    z = P[..., 2]
    facing = (N * P).sum(axis=2) < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(K[0] * P[..., 0] / z + K[2]).astype(np.int64, copy=False)
        v = np.rint(K[1] * P[..., 1] / z + K[3]).astype(np.int64, copy=False)
    keep = facing & (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    index = (np.arange(r)[:, None] * (h * w) + v * w + u)[keep]
    zbuf = np.full(r * h * w, np.inf)
    np.minimum.at(zbuf, index, z[keep])
    return zbuf.reshape(r, h, w)


def _score(zbuf: np.ndarray, observed: np.ndarray, valid: np.ndarray, depth_o: np.ndarray,
           config: AlignConfig) -> np.ndarray:
    rendered = np.isfinite(zbuf) & valid
    both = rendered & observed
    union = np.count_nonzero(rendered | observed, axis=(1, 2))
    iou = np.count_nonzero(both, axis=(1, 2)) / np.maximum(union, 1)
    overlap = both & np.isfinite(depth_o)
    tau = config.depth_truncation
    diff = np.where(overlap, np.minimum(np.abs(np.where(overlap, zbuf, 0.0) - np.nan_to_num(depth_o)), tau), 0.0)
    count = np.count_nonzero(overlap, axis=(1, 2))
    residual = np.where(count > 0, diff.sum(axis=(1, 2)) / np.maximum(count, 1) / tau, 1.0)
    return config.silhouette_weight * iou - config.depth_weight * residual


def splat_scores(samples: tuple[np.ndarray, np.ndarray], rotations: np.ndarray, crop, p_VO: np.ndarray,
                 scale0: float, m_o: np.ndarray, config: AlignConfig, *, downsample: int = 2,
                 chunk: int = 40) -> np.ndarray:
    """Pre-filter scores ``(n,)`` of the hypotheses ``R_VO = rotations[i]`` placed at
    ``p_VO[i]`` (V frame, m) with scale ``scale0``; ``m_o`` is the observed visible
    centroid in V. Higher is better, comparable only among themselves."""
    p_O, n_O = samples
    Ki = crop.intrinsics
    d = int(downsample)
    h, w = (Ki.height + d - 1) // d, (Ki.width + d - 1) // d
    K = (Ki.fx / d, Ki.fy / d, (Ki.cx + 0.5) / d - 0.5, (Ki.cy + 0.5) / d - 0.5)
    valid = ~crop.ignore[::d, ::d]
    observed = crop.mask[::d, ::d] & valid
    depth_o = crop.depth[::d, ::d]
    A_o = max(np.count_nonzero(observed), 1)
    out = np.empty(len(rotations))
    for start in range(0, len(rotations), chunk):
        R = rotations[start:start + chunk]
        N, P = _rotate(R, n_O), _rotate(R, scale0 * p_O) + p_VO[start:start + chunk, None, :]
        zbuf = _splat(P, N, K, w, h)
        # one centroid + area correction, as the rendered search's first one
        seen = np.isfinite(zbuf) & valid
        A_r = np.maximum(np.count_nonzero(seen, axis=(1, 2)), 1)
        facing = ((N * P).sum(axis=2) < 0.0)[..., None]
        m_r = (P * facing).sum(axis=1) / np.maximum(facing.sum(axis=1), 1)
        k = np.clip(np.sqrt(A_o / A_r) * m_o[2] / np.maximum(m_r[:, 2], 1e-6), 0.7, 1.4)
        P = m_o + k[:, None, None] * (P - m_r[:, None, :])
        out[start:start + chunk] = _score(_splat(P, N, K, w, h), observed, valid, depth_o, config)
    return out
