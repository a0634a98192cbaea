"""Coarse stage: render the mesh at rotation hypotheses and compare with the observation.

The observation is resampled into a *virtual crop camera* V: same centre of
projection as the Episode camera C, optical axis through the object's observed
centroid, focal length chosen so the object fills the ``render_size`` image. (A
plain pixel crop would put the principal point outside the image, which Drake's
CameraInfo rejects.) The resampling is a pure-rotation homography, so it is exact
up to nearest-pixel sampling; depths are re-expressed along V's axis.

Each hypothesis (a rotation ``R_VO`` of the super-Fibonacci set) is placed so its
rendered visible surface lands on the observed one: render, move the rendered
visible centroid onto the observed centroid and rescale so the silhouette areas
agree (``coarse_corrections`` times), then score
``w_s IoU - w_d mean(min(|d_r - d_o|, tau)) / tau`` on pixels not excluded as robot
or outside the Episode image. With ``coarse_occlusion`` (default) rendered pixels that lie
behind a nearer observed surface that is not the object (an arm link the exclusion boxes
do not cover, another object) are occluded, not wrong: they leave the IoU's union and the
silhouette-area correction (:func:`occluded_pixels`; the pre-filter does the same). On the
held mug of Table I this took the coarse stage's best hypothesis within 0.15 of the
diameter (MSSD) from 1 to 3 of 9 draws at the same render count. DINOv2 features (and,
with ``color_weight`` > 0, colour of textured meshes; off by default) re-rank the
``appearance_top_k`` best. ``spin_hypotheses`` (off by
default, :func:`_spin_search`) also turns the best hypotheses about their box axes. With a
grasp (``contact``: a held object, :mod:`~drake_twin.twin.align.contact`) the best
hypotheses' turns about the closing axis and their box axes are first scored by the cheap
pad-contact residual, and only the ``contact_render_k`` most contact-consistent ones are
rendered (:func:`_contact_search`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from drake_twin.geometry import CameraIntrinsics, invert, make_transform, rotation_from_axis_angle, transform_points
from drake_twin.twin.align.contact import (GraspContact, centre_between_pads, contact_residuals, contact_turns,
                                            grasp_scaled, grasp_scaled_many)
from drake_twin.twin.align.prefilter import _splat_scores_reference, splat_scores
from drake_twin.twin.align.types import AlignConfig, ExcludeFn, Observation
from drake_twin.twin.render import MeshRenderer

__all__ = ["CropView", "make_crop", "CoarseResult", "coarse_search", "score_depth", "crop_points",
           "occluded_pixels", "COARSE_RENDER_FACES"]

# Most triangles the hypotheses are rendered with (MeshRenderer.simplified): a cap for big
# generated meshes (a 160x120 render costs ~1 ms + ~0.25 ms per 1000 faces on llvmpipe; a
# 20k-face mesh 5-8 ms), above the benchmark's 3000-face meshes: decimating those to 1000
# or 2000 faces cost 2 of 42 coarse successes (MSSD < 0.1 diam.: 29 -> 27), so it is not done.
COARSE_RENDER_FACES = 10000
# Surface samples (the pre-filter's first, in random order) that give each grid rotation its
# grasp scale (_grasp_grid): 1500 of 6000, 0.18 against 0.64 s for 240 rotations on the busy
# 2-core machine
GRASP_GRID_POINTS = 1500


@dataclass
class CropView:
    """The observation resampled into the virtual camera V (all images ``(h, w)``)."""

    intrinsics: CameraIntrinsics
    X_WV: np.ndarray
    mask: np.ndarray       # bool, the object (robot pixels removed)
    depth: np.ndarray      # float32 metres along V's axis, NaN = no return
    ignore: np.ndarray     # bool, robot or outside the Episode image: not compared
    color: np.ndarray      # uint8 (h, w, 3)
    rays: np.ndarray       # (h, w, 3) V-frame rays with z = 1

    def points_V(self, depth: np.ndarray, select: np.ndarray) -> np.ndarray:
        """V-frame points ``(N, 3)`` of ``depth`` at the pixels ``select``."""
        return self.rays[select] * depth[select][:, None]


def make_crop(obs: Observation, p_WP: np.ndarray, size: tuple[int, int], margin: float,
              exclude_fn: ExcludeFn | None, *, dropout_px: float = 2.0) -> CropView:
    """Resample ``obs`` into a virtual camera looking at the centroid of ``p_WP`` (the
    object's cloud, robot points already removed) with ``size = (w, h)`` pixels.
    Ignored (not compared): the robot's pixels, those outside the Episode image, and the
    pixels without depth outside the mask within ``dropout_px`` Episode-camera pixels of an
    occluder's (the robot's, or a surface outside the mask nearer than the object's median
    depth). A depth sensor drops an occluder's silhouette edge; next to a finger that band
    may be the object or the background. Compared, a model rendered there counted as seen
    where nothing was (held rows of Table I: with the object's own dropouts, the model's
    partial cloud reached past the observed one, bbox scale 0.97-0.98 of the truth on
    average, 0.85 at worst; both rules: 0.996-0.998, lowest 0.977)."""
    view = obs.view
    K = view.intrinsics
    X_CW = invert(view.X_WC)
    p_CP = transform_points(X_CW, p_WP)
    z = p_CP.mean(axis=0)
    z /= np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z  # keep the image roll of camera C
    x /= np.linalg.norm(x)
    R_CV = np.column_stack([x, np.cross(z, x), z])
    rays_C = p_CP / np.linalg.norm(p_CP, axis=1, keepdims=True)
    theta = float(np.arccos(np.clip(rays_C @ z, -1.0, 1.0)).max())
    w, h = size
    f = (min(w, h) / 2.0 - 1.0) / np.tan(min(max(theta, 1e-3) * margin, 1.3))
    K_V = CameraIntrinsics(w, h, f, f, (w - 1) / 2.0, (h - 1) / 2.0)

    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays_V = np.stack([(u - K_V.cx) / f, (v - K_V.cy) / f, np.ones_like(u)], axis=-1)
    d_C = rays_V @ R_CV.T
    uo = np.rint(K.fx * d_C[..., 0] / d_C[..., 2] + K.cx).astype(int)
    vo = np.rint(K.fy * d_C[..., 1] / d_C[..., 2] + K.cy).astype(int)
    inside = (d_C[..., 2] > 0) & (uo >= 0) & (uo < K.width) & (vo >= 0) & (vo < K.height)
    uo, vo = np.where(inside, uo, 0), np.where(inside, vo, 0)
    depth_o = np.where(inside, np.asarray(view.depth, dtype=np.float32)[vo, uo], np.nan)
    p_C = np.stack([(uo - K.cx) / K.fx, (vo - K.cy) / K.fy, np.ones_like(depth_o)], axis=-1) * depth_o[..., None]
    depth_V = (p_C @ R_CV)[..., 2].astype(np.float32)
    depth_V[~(depth_V > 0)] = np.nan
    mask = inside & np.asarray(obs.mask, dtype=bool)[vo, uo]
    robot = np.zeros_like(mask)
    has_depth = np.isfinite(depth_V)
    if exclude_fn is not None and has_depth.any():
        p_W = transform_points(view.X_WC, p_C[has_depth])
        robot[has_depth] = np.asarray(exclude_fn(p_W), dtype=bool).reshape(-1)
    ignore = robot | ~inside
    if dropout_px > 0:
        with np.errstate(invalid="ignore"):
            occluder = robot | (~mask & has_depth & (depth_V < np.nanmedian(np.where(mask, depth_V, np.nan))))
        if occluder.any():
            r = int(np.ceil(dropout_px * f / K.fx))  # crop pixels per Episode-camera pixel: f / fx
            near = cv2.dilate(occluder.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)
            ignore |= near & ~has_depth & ~mask
    color = np.asarray(view.color)[vo, uo]
    X_WV = view.X_WC @ make_transform(R_CV)
    return CropView(K_V, X_WV, mask & ~robot, depth_V, ignore, color, rays_V)


def occluded_pixels(depth_r: np.ndarray, crop: CropView, config: AlignConfig) -> np.ndarray:
    """Rendered pixels ``(h, w)`` bool behind a nearer observed surface that is not the
    object (an arm link, another object): hidden there, neither seen nor contradicted."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_r) & ~crop.mask & (crop.depth < depth_r - config.depth_truncation)


def score_depth(depth_r: np.ndarray, crop: CropView, config: AlignConfig) -> float:
    """Offline comparison of a rendered depth with the observed crop (higher is better)."""
    valid = ~crop.ignore
    rendered = np.isfinite(depth_r) & valid
    if config.coarse_occlusion:
        rendered &= ~occluded_pixels(depth_r, crop, config)
    observed = crop.mask & valid
    union = np.count_nonzero(rendered | observed)
    if union == 0:
        return -np.inf
    both = rendered & observed
    iou = np.count_nonzero(both) / union
    overlap = both & np.isfinite(crop.depth)
    tau = config.depth_truncation
    residual = float(np.minimum(np.abs(depth_r[overlap] - crop.depth[overlap]), tau).mean()) / tau if overlap.any() else 1.0
    return config.silhouette_weight * iou - config.depth_weight * residual


def crop_points(crop: CropView, depth: np.ndarray, *, observed: bool) -> np.ndarray:
    """V-frame visible points of a rendered (or, with ``observed``, the observed) depth."""
    select = np.isfinite(depth) & ~crop.ignore
    if observed:
        select &= crop.mask
    return crop.points_V(depth, select)


@dataclass
class CoarseResult:
    X_WO: np.ndarray
    scale: float
    score: float
    scores: np.ndarray     # (n,) score of every grid (and extra) hypothesis before the local search
    renders: int
    # (X_WO, scale, score) of the best hypotheses, best first, pairwise at least
    # config.hypothesis_separation apart in rotation; [0] is the result above.
    candidates: list = field(default_factory=list)
    # (X_WO, scale, score) of a held object's grid at the scales the gripper opening gives
    # (_grasp_grid), best first, distinct as above; their scores are not comparable with the others'
    grasp_candidates: list = field(default_factory=list)


def _render(renderer: MeshRenderer, crop: CropView, X_VO: np.ndarray, scale: float, radius: float) -> np.ndarray:
    z = float(X_VO[2, 3])
    near = max(1e-3, z - 3.0 * scale * radius)
    return renderer.render_depth(invert(X_VO), crop.intrinsics, scale=scale, near=near, far=z + 3.0 * scale * radius)


def _evaluate(renderer: MeshRenderer, crop: CropView, R_VO: np.ndarray, p_VO: np.ndarray, s: float,
              radius_O: float, m_o: np.ndarray, A_o: int, corrections: int, config: AlignConfig, *,
              fixed_scale: bool = False):
    """Render one hypothesis, correcting its translation and scale ``corrections`` times
    (rendered visible centroid onto the observed one, silhouette areas equal; with
    ``fixed_scale`` the translation only). Returns ``(score, X_VO, scale, renders)``."""
    X_VO = make_transform(R_VO, p_VO)
    score, renders = -np.inf, 0
    for step in range(corrections + 1):
        depth = _render(renderer, crop, X_VO, s, radius_O)
        renders += 1
        select = np.isfinite(depth) & ~crop.ignore
        if config.coarse_occlusion:
            select &= ~occluded_pixels(depth, crop, config)
        A_r = np.count_nonzero(select)
        if A_r < 10:
            return -np.inf, X_VO, s, renders
        score = score_depth(depth, crop, config)
        if step == corrections:
            break
        m_r = crop.points_V(depth, select).mean(axis=0)
        k = 1.0 if fixed_scale else float(np.clip(np.sqrt(A_o / A_r) * m_o[2] / m_r[2], 0.7, 1.4))
        X_VO = make_transform(R_VO, m_o + k * (X_VO[:3, 3] - m_r))
        s *= k
    return score, X_VO, s, renders


def coarse_search(renderer: MeshRenderer, rotations: np.ndarray, crop: CropView, scale0: float,
                  center_O: np.ndarray, radius_O: float, config: AlignConfig, *, features=None,
                  step: float | None = None, samples: tuple[np.ndarray, np.ndarray] | None = None,
                  reference: bool = False, render_faces: int | None = COARSE_RENDER_FACES,
                  contact: tuple[np.ndarray, GraspContact] | None = None,
                  extra_rotations: np.ndarray | None = None) -> CoarseResult:
    """Best hypothesis over ``rotations (n, 3, 3)`` (``R_VO``), then a local search around
    the ``local_top_k`` best (axis perturbations of ``step``, halved ``local_iterations``
    times; ``step`` defaults to half the grid's typical spacing). ``center_O`` /
    ``radius_O``: the unit mesh's bounding-box centre and half-diagonal; ``scale0`` the
    initial scale. ``samples``: the unit mesh's oriented surface points
    (:func:`~drake_twin.twin.align.prefilter.surface_samples`); with them and
    ``config.prefilter_top_k`` only that many best pre-filtered hypotheses are rendered
    (the others keep score -inf). ``reference``: the plain formulation (float64 pre-filter,
    every local move evaluated, every search run to the end, the full mesh rendered) that
    the fast path is tested and benchmarked against. ``render_faces``: hypotheses are
    rendered with the mesh decimated to this many triangles (None: the full mesh);
    appearance re-ranking always renders the full mesh. ``contact``: ``(points_O, grasp)``,
    the unit mesh's surface points and the gripper's pads of a held object
    (:func:`_contact_search`). ``extra_rotations (m, 3, 3)``: more hypotheses scored with the
    grid's (:func:`~drake_twin.twin.align.rotations.principal_axis_rotations`); the local
    search's default ``step`` stays the grid's."""
    full = renderer
    if not reference and render_faces is not None:
        renderer = renderer.simplified(render_faces)
    if step is None:  # half the typical nearest-neighbour spacing of a uniform set of this size
        step = 0.5 * 2.0 * (np.pi / len(rotations)) ** (1.0 / 3.0)
    if extra_rotations is not None and len(extra_rotations):
        rotations = np.concatenate([rotations, extra_rotations])
    m_o = crop_points(crop, crop.depth, observed=True).mean(axis=0)
    A_o = np.count_nonzero(crop.mask & ~crop.ignore)
    ray = m_o / np.linalg.norm(m_o)
    p_VO = m_o + ray * 0.5 * scale0 * radius_O - rotations @ (scale0 * np.asarray(center_O, dtype=float))
    evaluated = np.arange(len(rotations))
    if samples is not None and 0 < config.prefilter_top_k < len(rotations):
        prefilter = _splat_scores_reference if reference else splat_scores
        cheap = prefilter(samples, rotations, crop, p_VO, scale0, m_o, config, downsample=config.prefilter_downsample)
        evaluated = np.sort(np.argsort(-cheap, kind="stable")[: config.prefilter_top_k])

    def evaluate(R_VO, p_VO_i, s, corrections):
        return _evaluate(renderer, crop, R_VO, p_VO_i, s, radius_O, m_o, A_o, corrections, config)

    poses = [make_transform(R, p) for R, p in zip(rotations, p_VO)]
    scales, scores = [scale0] * len(rotations), [-np.inf] * len(rotations)
    renders = 0
    for i in evaluated:
        scores[i], poses[i], scales[i], n = evaluate(rotations[i], p_VO[i], scale0, config.coarse_corrections)
        renders += n
    grid_scores = np.asarray(scores)
    optima: list[np.ndarray] = []  # final rotations of the searches done so far
    for i in np.argsort(-grid_scores)[: config.local_top_k]:
        if not reference and not np.isfinite(scores[i]):
            continue  # nothing was seen of this hypothesis: no hill to climb
        best, n = _local_search(evaluate, (scores[i], poses[i], scales[i]), center_O, step, config.local_iterations,
                                [] if reference else optima, reference=reference,
                                corrections=config.local_corrections)
        renders += n
        scores[i], poses[i], scales[i] = best
        optima.append(best[1][:3, :3])
    if config.spin_hypotheses > 1:
        renders += _spin_search(evaluate, poses, scales, scores, center_O, step, config, optima, reference=reference)
    if contact is not None and config.contact_turns > 1:
        renders += _contact_search(evaluate, poses, scales, scores, center_O, step, config, optima, contact,
                                   crop.X_WV, reference=reference)
    grasp_candidates = []
    if contact is not None and samples is not None and config.grasp_grid_keep > 0 and not reference \
            and _disagrees_with_opening(poses, scales, scores, center_O, contact, crop.X_WV, config):
        grasp_candidates, n = _grasp_grid(renderer, rotations, crop, p_VO, scale0, center_O, radius_O, m_o, A_o,
                                          samples, contact, config)
        renders += n
    scores = np.asarray(scores)
    order = np.argsort(-scores)
    if features is not None or (full.textured and config.color_weight > 0):
        order = _appearance_rerank(full, crop, order[: config.appearance_top_k], poses, scales, scores,
                                   radius_O, config, features)
    best_i = int(order[0])
    distinct: list[int] = []
    for i in order:
        R_i = poses[i][:3, :3]
        if all(_angle(R_i, poses[j][:3, :3]) > config.hypothesis_separation for j in distinct):
            distinct.append(int(i))
        if len(distinct) == config.refine_hypotheses:
            break
    candidates = [(crop.X_WV @ poses[i], float(scales[i]), float(scores[i])) for i in distinct]
    return CoarseResult(crop.X_WV @ poses[best_i], float(scales[best_i]), float(scores[best_i]), grid_scores, renders,
                        candidates, grasp_candidates)


def _disagrees_with_opening(poses: list, scales: list, scores: list, center_O: np.ndarray, contact: tuple,
                            X_WV: np.ndarray, config: AlignConfig) -> bool:
    """Whether the best hypothesis's scale differs from the one the gripper opening gives
    its rotation by more than ``grasp_scale_tolerance`` (or nothing of it lies between the
    pads): only then is the grid searched again at the opening's scales (:func:`_grasp_grid`).
    When the best agrees, the bbox scale was right and the grid's ranking stands."""
    points_O, grasp = contact
    best = int(np.argmax(scores))
    if not np.isfinite(scores[best]):
        return True
    rescaled = grasp_scaled(points_O[:GRASP_GRID_POINTS], X_WV @ poses[best], scales[best], center_O, grasp)
    return rescaled is None or abs(rescaled[1] / scales[best] - 1.0) > config.grasp_scale_tolerance


def _grasp_grid(renderer: MeshRenderer, rotations: np.ndarray, crop: CropView, p_VO: np.ndarray, scale0: float,
                center_O: np.ndarray, radius_O: float, m_o: np.ndarray, A_o: int, samples: tuple, contact: tuple,
                config: AlignConfig) -> tuple[list, int]:
    """A held object's rotation grid again (when the best hypothesis disagrees with the
    opening, :func:`_disagrees_with_opening`), each rotation at the scale at which its footprint
    spans the gripper opening (:func:`~drake_twin.twin.align.contact.grasp_scaled_many`,
    centred between the pads; scales beyond ``grasp_grid_scale_range`` times ``scale0`` either
    way are left out): pre-filtered at those scales, the ``grasp_grid_top_k`` best rendered
    with translation-only corrections (the scale kept), and the ``grasp_grid_keep`` best
    distinct ones returned as ``[(X_WO, scale, score)]`` with the renders spent. The fingers
    can hide most of a held brick: the grid then ranks rotations at the bounding-box scale of
    what shows (Table I's held foam brick 16: 0.68 of the truth, the right rotation 224th of
    240 by the pre-filter, the best rendered ones all wrong), while at their opening's scales
    the right rotation is the best rendered one (25th by the pre-filter: hence 32 rendered)."""
    points_O, grasp = contact
    X_WV, X_VW = crop.X_WV, invert(crop.X_WV)
    X_VO = np.repeat(np.eye(4)[None], len(rotations), axis=0)
    X_VO[:, :3, :3], X_VO[:, :3, 3] = rotations, p_VO
    X_WO, s_g, ok = grasp_scaled_many(points_O[:GRASP_GRID_POINTS], X_WV[None] @ X_VO, scale0, center_O, grasp)
    ok &= (s_g > scale0 / config.grasp_grid_scale_range) & (s_g < scale0 * config.grasp_grid_scale_range)
    index = np.flatnonzero(ok)
    if len(index) == 0:
        return [], 0
    X_VO = X_VW[None] @ X_WO[index]
    cheap = splat_scores(samples, X_VO[:, :3, :3], crop, X_VO[:, :3, 3], scale0, m_o, config,
                         downsample=config.prefilter_downsample, scales=s_g[index])
    poses, scales, scores, renders = [], [], [], 0
    for j in np.argsort(-cheap, kind="stable")[: config.grasp_grid_top_k]:
        score, X, s, n = _evaluate(renderer, crop, X_VO[j, :3, :3], X_VO[j, :3, 3], float(s_g[index[j]]), radius_O,
                                   m_o, A_o, config.coarse_corrections, config, fixed_scale=True)
        renders += n
        poses.append(X)
        scales.append(s)
        scores.append(score)
    keep = _distinct_best(poses, scores, config.grasp_grid_keep, config.hypothesis_separation)
    return [(X_WV @ poses[i], float(scales[i]), float(scores[i])) for i in keep], renders


def _spin_search(evaluate, poses: list, scales: list, scores: list, center_O: np.ndarray, step: float,
                 config: AlignConfig, optima: list, *, reference: bool = False) -> int:
    """Spin hypotheses (appended to ``poses`` / ``scales`` / ``scores`` in place): the
    ``spin_top_k`` best distinct hypotheses so far turned by ``2 pi k / spin_hypotheses``
    about each axis of O's bounding box (through its centre), each rendered with the usual
    corrections; then a local search from the best few of them. A mug whose handle is
    hidden (behind its body, the fingers) shows a near-axisymmetric body: the grid then
    ranks a wrong turn about the body's axis best, and the right one, 20-30 degrees from
    any grid rotation, is never rendered; turning the best body pose about that axis
    reaches it. Returns the renders spent."""
    renders, first = 0, len(poses)
    for i in _distinct_best(poses, scores, config.spin_top_k, config.hypothesis_separation):
        X_VO, s = poses[i], scales[i]
        c_V = X_VO[:3, :3] @ (s * center_O) + X_VO[:3, 3]
        for axis in np.eye(3):
            for k in range(1, config.spin_hypotheses):
                R_VO = X_VO[:3, :3] @ rotation_from_axis_angle(axis, 2.0 * np.pi * k / config.spin_hypotheses)
                score, X, s_k, n = evaluate(R_VO, c_V - R_VO @ (s * center_O), s, config.coarse_corrections)
                renders += n
                poses.append(X)
                scales.append(s_k)
                scores.append(score)
    return renders + _climb_appended(evaluate, poses, scales, scores, first, config.spin_local_top_k, center_O, step,
                                     config, optima, reference=reference)


def _distinct_best(poses: list, scores: list, k: int, separation: float) -> list[int]:
    """Indices of the ``k`` best finite-score poses, pairwise more than ``separation`` apart."""
    bases: list[int] = []
    for i in np.argsort(-np.asarray(scores)):
        if not np.isfinite(scores[i]) or len(bases) == k:
            break
        if all(_angle(poses[i][:3, :3], poses[j][:3, :3]) > separation for j in bases):
            bases.append(int(i))
    return bases


def _climb_appended(evaluate, poses: list, scales: list, scores: list, first: int, k: int, center_O: np.ndarray,
                    step: float, config: AlignConfig, optima: list, *, reference: bool = False) -> int:
    """Local search (in place) from the ``k`` best hypotheses appended from index ``first`` on;
    their optima join ``optima``. Returns the renders spent."""
    renders = 0
    for i in first + np.argsort(-np.asarray(scores[first:]))[:k]:
        if not np.isfinite(scores[i]):
            continue
        best, n = _local_search(evaluate, (scores[i], poses[i], scales[i]), center_O, step, config.local_iterations,
                                [] if reference else optima, reference=reference,
                                corrections=config.local_corrections)
        renders += n
        scores[i], poses[i], scales[i] = best
        optima.append(best[1][:3, :3])
    return renders


def _contact_search(evaluate, poses: list, scales: list, scores: list, center_O: np.ndarray, step: float,
                    config: AlignConfig, optima: list, contact: tuple, X_WV: np.ndarray, *,
                    reference: bool = False) -> int:
    """Contact hypotheses of a held object (appended in place, as :func:`_spin_search`):
    the ``spin_top_k`` best distinct hypotheses turned by ``2 pi k / contact_turns`` about
    the closing axis and about each box axis (:func:`~drake_twin.twin.align.contact.contact_turns`),
    each pushed midway between the pads along the closing axis, as closing fingers would;
    then, before any rendering, the pad-contact residual of every copy
    (:func:`~drake_twin.twin.align.contact.contact_residuals`, surface points only). Only the
    ``contact_render_k`` copies with the lowest residual, and below ``contact_tolerance``
    times the opening, are rendered (with the usual corrections); a local search climbs from
    the ``contact_local_top_k`` best of those. A mug whose handle is hidden behind its body or
    the arm shows a near-axisymmetric body: the grid's best is a wrong turn about the body's
    axis; the pads still pin the handle's side (the truth spans the opening, wrong turns
    73-119 mm of a 94 mm one). Returns the renders spent."""
    points_O, grasp = contact
    X_VW = invert(X_WV)
    turned, turned_s = [], []
    for i in _distinct_best(poses, scores, config.spin_top_k, config.hypothesis_separation):
        copies = contact_turns(X_WV @ poses[i], center_O, scales[i], grasp, config.contact_turns)
        turned.append(centre_between_pads(points_O, copies, scales[i], grasp))
        turned_s += [scales[i]] * len(copies)
    if not turned:
        return 0
    X_WO, s = np.concatenate(turned), np.asarray(turned_s)
    residual = contact_residuals(points_O, X_WO, s, grasp)
    order = np.argsort(residual, kind="stable")
    chosen = [j for j in order if residual[j] <= config.contact_tolerance * grasp.width][: config.contact_render_k]
    renders, first = 0, len(poses)
    for j in chosen:
        X_VO = X_VW @ X_WO[j]
        score, X, s_j, n = evaluate(X_VO[:3, :3], X_VO[:3, 3], float(s[j]), config.coarse_corrections)
        renders += n
        poses.append(X)
        scales.append(s_j)
        scores.append(score)
    return renders + _climb_appended(evaluate, poses, scales, scores, first, config.contact_local_top_k, center_O, step,
                                     config, optima, reference=reference)


_AXES = np.vstack([np.eye(3), -np.eye(3)])  # +x, +y, +z, -x, -y, -z: axis a's reverse is (a + 3) % 6


def _local_search(evaluate, best: tuple, center_O: np.ndarray, step: float, iterations: int,
                  optima: list[np.ndarray], *, reference: bool = False, corrections: int = 1) -> tuple[tuple, int]:
    """Greedy search from ``best = (score, X_VO, scale)``: rotate by ``+-step`` about each
    V axis through the bounding-box centre, keep any improvement, repeat until none, then
    halve the step (``iterations`` times). Returns ``(best, renders)``.

    Fast path (``reference=False``): the reverse of the move just taken is not tried (it
    leads back to the pose that move improved on), and the search stops once it comes
    within twice the current step of one of ``optima`` (rotations where an earlier search
    ended): from there it would climb the same hill, and the two results would be one
    candidate. On 42 benchmark observations (7 Table I rows x 6) this kept every coarse
    outcome class of the reference (MSSD < 0.1 / 0.2 of the diameter; one bottle better)
    with 281 instead of 365 renders."""
    renders, delta = 0, step
    for _ in range(iterations):
        improved, last = True, None
        while improved:
            improved = False
            for a, axis in enumerate(_AXES):
                if not reference and last is not None and a == (last + 3) % 6:
                    continue
                R_VO = rotation_from_axis_angle(axis, delta) @ best[1][:3, :3]
                c_V = best[1][:3, :3] @ (best[2] * center_O) + best[1][:3, 3]  # keep the box centre where it was
                score, X_VO, s, n = evaluate(R_VO, c_V - R_VO @ (best[2] * center_O), best[2], corrections)
                renders += n
                if score > best[0]:
                    best, improved, last = (score, X_VO, s), True, a
                    if any(_angle(X_VO[:3, :3], R_j) < 2.0 * delta for R_j in optima):
                        return best, renders
        delta /= 2.0
    return best, renders


def _angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R_a.T @ R_b) - 1.0) / 2.0, -1.0, 1.0)))


def _appearance_rerank(renderer, crop, top, poses, scales, scores, radius_O, config, features):
    """Re-order the ``top`` hypotheses by score + colour agreement and/or DINOv2 similarity."""
    totals, images = [], []
    for i in top:
        X_VO, s = poses[i], scales[i]
        z = float(X_VO[2, 3])
        color = renderer.render_color(invert(X_VO), crop.intrinsics, scale=s, near=max(1e-3, z - 3 * s * radius_O),
                                      far=z + 3 * s * radius_O)
        seen = np.isfinite(_render(renderer, crop, X_VO, s, radius_O))
        images.append(np.where(seen[..., None], color, 0).astype(np.uint8))
        total = scores[i]
        both = crop.mask & ~crop.ignore & seen
        if renderer.textured and config.color_weight > 0 and both.any():
            diff = np.abs(color[both].astype(float) - crop.color[both].astype(float)).mean() / 255.0
            total += config.color_weight * (1.0 - diff)
        totals.append(total)
    if features is not None:
        observed = np.where(crop.mask[..., None], crop.color, 0).astype(np.uint8)
        similarity = features.similarity(np.stack(images), observed)
        totals = [t + config.feature_weight * float(c) for t, c in zip(totals, similarity)]
    return np.asarray(top)[np.argsort(-np.asarray(totals))]
