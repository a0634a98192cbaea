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

Speed (:func:`splat_scores`): every array is laid out ``(hypotheses, points)`` in
float32 and the back-face test needs no rotated normals — for ``P = R (s p) + t``,
``(R n) . P = s (n . p) + n . (R^T t)``, one ``(points, 3) @ (3, hypotheses)``
product. The first pass z-buffers only the samples a render would show in the compared
pixels (not robot, not behind a nearer non-object surface): the area and the centroid of
the correction are those of the samples on top of their pixel, as a render's are (the
centroid of every facing sample put a hollow mug's inner wall into it and the hypothesis
too deep: Table I's held mug, rank correlation with the rendered scores 0.08 -> 0.61).
No product goes through BLAS (see :func:`_contract`).
:func:`_splat_scores_reference` is the plain
float64 formulation, kept as the test oracle and the benchmark's baseline.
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


def _image(crop, downsample: int):
    """Pre-filter image size ``(h, w)``, intrinsics ``(fx, fy, cx, cy)`` at ``1 / downsample``
    and the crop's observed mask, validity and depth subsampled to it."""
    Ki, d = crop.intrinsics, int(downsample)
    h, w = (Ki.height + d - 1) // d, (Ki.width + d - 1) // d
    K = (Ki.fx / d, Ki.fy / d, (Ki.cx + 0.5) / d - 0.5, (Ki.cy + 0.5) / d - 0.5)
    valid = ~crop.ignore[::d, ::d]
    return h, w, K, valid, crop.mask[::d, ::d] & valid, crop.depth[::d, ::d]


def splat_scores(samples: tuple[np.ndarray, np.ndarray], rotations: np.ndarray, crop, p_VO: np.ndarray,
                 scale0: float, m_o: np.ndarray, config: AlignConfig, *, downsample: int = 2,
                 chunk: int = 20, scales: np.ndarray | None = None) -> np.ndarray:
    """Pre-filter scores ``(n,)`` of the hypotheses ``R_VO = rotations[i]`` placed at
    ``p_VO[i]`` (V frame, m) with scale ``scale0``; ``m_o`` is the observed visible
    centroid in V. Higher is better, comparable only among themselves. ``scales (n,)``:
    each hypothesis at its own scale instead, kept (the correction moves it only; a held
    object's scale from the gripper opening, :func:`~drake_twin.twin.align.contact.grasp_scaled_many`)."""
    p_O, n_O = samples
    h, w, (fx, fy, cx, cy), valid, observed, depth_o = _image(crop, downsample)
    valid_f, observed_f = valid.ravel(), observed.ravel()
    depth_f = np.nan_to_num(depth_o.ravel()).astype(np.float32)
    has_depth_f = observed_f & np.isfinite(depth_o.ravel())
    seen_f = np.where(np.isfinite(depth_o.ravel()), depth_o.ravel(), np.inf).astype(np.float32)  # inf: saw nothing
    A_o = max(np.count_nonzero(observed), 1)
    tau = np.float32(config.depth_truncation)
    sp = np.ascontiguousarray((scale0 * np.asarray(p_O, dtype=float)).T, dtype=np.float32)  # (3, n)
    nT = np.ascontiguousarray(np.asarray(n_O).T, dtype=np.float32)                         # (3, n)
    sp_dot_n = (sp * nT).sum(axis=0)                                         # (n,)
    m_o32 = np.asarray(m_o, dtype=np.float32)
    if scales is not None:
        p32 = np.ascontiguousarray(np.asarray(p_O, dtype=float).T, dtype=np.float32)       # (3, n) unit
        p_dot_n = (p32 * nT).sum(axis=0)
    out = np.empty(len(rotations))
    for start in range(0, len(rotations), chunk):
        R = np.asarray(rotations[start:start + chunk], dtype=np.float32)    # (r, 3, 3)
        t = np.asarray(p_VO[start:start + chunk], dtype=np.float32)         # (r, 3)
        r = len(R)
        if scales is None:
            P = _contract(R, sp) + t[:, :, None]                             # (r, 3, n)
            NP = sp_dot_n + _contract(np.einsum("rji,rj->ri", R, t), nT)     # (r, n): (R n) . P
        else:
            s_r = np.asarray(scales[start:start + chunk], dtype=np.float32)  # (r,)
            P = s_r[:, None, None] * _contract(R, p32) + t[:, :, None]
            NP = s_r[:, None] * p_dot_n + _contract(np.einsum("rji,rj->ri", R, t), nT)
        facing = NP < 0.0
        u, v, keep = _project(P, facing, fx, fy, cx, cy, w, h)
        pixel = v * w + u
        keep &= valid_f[pixel]
        if config.coarse_occlusion:  # as the rendered search: hidden behind a non-object surface is not area
            keep &= ~(~observed_f[pixel] & (seen_f[pixel] < P[:, 2, :] - tau))
        index = (np.arange(r)[:, None] * (h * w) + pixel)
        zbuf = np.full(r * h * w, np.inf, dtype=np.float32)
        np.minimum.at(zbuf, index[keep], P[:, 2, :][keep])
        A_r = np.maximum(np.count_nonzero(np.isfinite(zbuf).reshape(r, h * w), axis=1), 1)
        # one centroid + area correction, as the rendered search's first one: the centroid of
        # the samples on top of their pixel's z-buffer (a mug's inner wall is not seen)
        keep &= P[:, 2, :] <= zbuf[index] + tau
        F = keep.astype(np.float32)
        m_r = np.einsum("rin,rn->ri", P, F) / np.maximum(F.sum(axis=1), 1.0)[:, None]
        if scales is None:
            k = np.clip(np.sqrt(A_o / A_r) * m_o32[2] / np.maximum(m_r[:, 2], 1e-6), 0.7, 1.4).astype(np.float32)
        else:  # the scale is given: the visible centroid is moved onto the observed one
            k = np.ones(r, dtype=np.float32)
        shift = m_o32 - k[:, None] * m_r                                     # P' = k P + shift
        P = k[:, None, None] * P + shift[:, :, None]
        facing = (k[:, None] * NP + _contract(np.einsum("rji,rj->ri", R, shift), nT)) < 0.0
        u, v, keep = _project(P, facing, fx, fy, cx, cy, w, h)
        index = (np.arange(r)[:, None] * (h * w) + v * w + u)[keep]
        zbuf = np.full(r * h * w, np.inf, dtype=np.float32)
        np.minimum.at(zbuf, index, P[:, 2, :][keep])
        zbuf = zbuf.reshape(r, h * w)
        rendered = np.isfinite(zbuf) & valid_f
        if config.coarse_occlusion:  # behind a nearer surface that is not the object: not compared
            rendered &= ~(~observed_f & (seen_f < zbuf - tau))
        both = rendered & observed_f
        union = np.count_nonzero(rendered | observed_f, axis=1)
        iou = np.count_nonzero(both, axis=1) / np.maximum(union, 1)
        overlap = both & has_depth_f
        diff = np.minimum(np.abs(np.where(overlap, zbuf, 0.0) - depth_f), tau)
        count = np.count_nonzero(overlap, axis=1)
        residual = np.where(count > 0, np.where(overlap, diff, 0.0).sum(axis=1, dtype=np.float64)
                            / np.maximum(count, 1) / tau, 1.0)
        out[start:start + chunk] = config.silhouette_weight * iou - config.depth_weight * residual
    return out


def _contract(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A (..., 3)`` times ``x (3, n)``: ``(..., n)``. Three broadcast multiply-adds, not a
    BLAS product: a multi-threaded BLAS on a busy 2-core machine took 30 ms for the
    ``(60, 3) @ (3, 6000)`` that this does in 0.2 ms."""
    return A[..., 0, None] * x[0] + A[..., 1, None] * x[1] + A[..., 2, None] * x[2]


def _project(P: np.ndarray, facing: np.ndarray, fx, fy, cx, cy, w: int, h: int):
    """Pixel ``(u, v)`` int arrays ``(r, n)`` of V-frame points ``P (r, 3, n)`` and the mask
    of those that face the camera, lie in front of it and inside the image."""
    z = P[:, 2, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = 1.0 / z
        u = np.rint(fx * P[:, 0, :] * inv_z + cx)
        v = np.rint(fy * P[:, 1, :] * inv_z + cy)
    keep = facing & (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u = np.where(keep, u, 0).astype(np.int64)
    v = np.where(keep, v, 0).astype(np.int64)
    return u, v, keep


# ---- reference formulation (float64, rotated normals, two z-buffers): test oracle and baseline ----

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
    if config.coarse_occlusion:
        with np.errstate(invalid="ignore"):
            rendered &= ~(~observed & (depth_o < zbuf - config.depth_truncation))
    both = rendered & observed
    union = np.count_nonzero(rendered | observed, axis=(1, 2))
    iou = np.count_nonzero(both, axis=(1, 2)) / np.maximum(union, 1)
    overlap = both & np.isfinite(depth_o)
    tau = config.depth_truncation
    diff = np.where(overlap, np.minimum(np.abs(np.where(overlap, zbuf, 0.0) - np.nan_to_num(depth_o)), tau), 0.0)
    count = np.count_nonzero(overlap, axis=(1, 2))
    residual = np.where(count > 0, diff.sum(axis=(1, 2)) / np.maximum(count, 1) / tau, 1.0)
    return config.silhouette_weight * iou - config.depth_weight * residual


def _splat_scores_reference(samples, rotations, crop, p_VO, scale0, m_o, config, *, downsample: int = 2,
                            chunk: int = 40) -> np.ndarray:
    """:func:`splat_scores` in the plain float64 formulation (same inputs, same result up to
    float32 rounding of a few pixel assignments)."""
    p_O, n_O = samples
    h, w, K, valid, observed, depth_o = _image(crop, downsample)
    A_o = max(np.count_nonzero(observed), 1)
    out = np.empty(len(rotations))
    for start in range(0, len(rotations), chunk):
        R = rotations[start:start + chunk]
        N, P = _rotate(R, n_O), _rotate(R, scale0 * p_O) + p_VO[start:start + chunk, None, :]
        # the samples a render would show in the compared pixels: facing, in a valid pixel, not
        # behind a nearer non-object surface (coarse_occlusion), on top of their pixel's z-buffer
        z = P[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(K[0] * P[..., 0] / z + K[2])
            v = np.rint(K[1] * P[..., 1] / z + K[3])
        keep = ((N * P).sum(axis=2) < 0.0) & (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v = np.where(keep, u, 0).astype(np.int64), np.where(keep, v, 0).astype(np.int64)
        keep &= valid[v, u]
        if config.coarse_occlusion:
            with np.errstate(invalid="ignore"):
                keep &= ~(~observed[v, u] & (depth_o[v, u] < z - config.depth_truncation))
        index = np.arange(len(R))[:, None] * (h * w) + v * w + u
        zbuf = np.full(len(R) * h * w, np.inf)
        np.minimum.at(zbuf, index[keep], z[keep])
        A_r = np.maximum(np.count_nonzero(np.isfinite(zbuf).reshape(len(R), -1), axis=1), 1)
        shown = (keep & (z <= zbuf[index] + config.depth_truncation))[..., None]
        m_r = (P * shown).sum(axis=1) / np.maximum(shown.sum(axis=1), 1)
        k = np.clip(np.sqrt(A_o / A_r) * m_o[2] / np.maximum(m_r[:, 2], 1e-6), 0.7, 1.4)
        P = m_o + k[:, None, None] * (P - m_r[:, None, :])
        out[start:start + chunk] = _score(_splat(P, N, K, w, h), observed, valid, depth_o, config)
    return out
