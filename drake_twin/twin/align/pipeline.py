"""The two alignment methods compared in the paper's Table I.

* :func:`align_two_stage` — render-and-compare over rotation hypotheses (coarse),
  then bounding-box scale of the two partial clouds and FPFH + RANSAC + point-to-plane
  ICP from the model-side partial cloud (rendered at the coarse pose) to the observed one,
  from the best coarse hypotheses and the best one's box turns; the pose is the refined
  start with the best visibility-aware re-rendered score (+ colour, textured meshes:
  :mod:`~drake_twin.twin.align.select`); for a held object (``grasp``) minus the weighted
  pad-contact residual (:mod:`~drake_twin.twin.align.contact`); that pose polished by
  ``polish_rounds`` more ICP rounds at a finer voxel unless that lowers its score.
* :func:`align_direct` — the baseline: FPFH + RANSAC + ICP of the whole mesh, sampled
  at the bounding-box scale, straight onto the observed cloud.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np
import trimesh

from drake_twin.geometry import invert, make_transform, transform_points
from drake_twin.twin.align.contact import GraspContact, contact_residuals, grasp_scaled
from drake_twin.twin.align.coarse import (CropView, coarse_search, crop_points, make_crop, occluded_pixels,
                                         score_depth)
from drake_twin.twin.align.prefilter import surface_samples
from drake_twin.twin.align.refine import TargetCloud, auto_voxel, bbox_scale_ratio, evaluate, register, sorted_extents
from drake_twin.twin.align.rotations import elongation, principal_axis_rotations, super_fibonacci_rotations
from drake_twin.twin.align.spin import asymmetric_faces, fine_turn, half_turn_axes, spin_search, symmetry_axes
from drake_twin.twin.align.select import (TextureSampler, box_turn_seeds, color_agreement, texture_agreement,
                                          view_score)
from drake_twin.twin.align.types import (AlignConfig, AlignmentError, AlignmentResult, MovedView, Observation,
                                         as_exclude_fn, check_mesh)
from drake_twin.twin.render import MeshRenderer

__all__ = ["align_two_stage", "align_direct", "initial_scale"]

_LOG = logging.getLogger(__name__)


def _observed_cloud(observation: Observation, exclude_fn) -> tuple[Observation, np.ndarray]:
    obs = observation.validated()
    p_WP = obs.p_WP
    if exclude_fn is not None:
        p_WP = p_WP[~np.asarray(exclude_fn(p_WP), dtype=bool).reshape(-1)]
        if len(p_WP) < 30:
            raise AlignmentError(f"only {len(p_WP)} object points remain after removing the robot's (needs >= 30)")
    return obs, p_WP


def _surface_points(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=int(rng.integers(0, 2**31 - 1)))
    return np.asarray(points, dtype=float)


def initial_scale(mesh: trimesh.Trimesh, p_WP: np.ndarray, rng: np.random.Generator) -> float:
    """Scale guess from bounding boxes: the mean ratio of the two largest principal
    extents of the observed cloud to those of the mesh's surface (a partial view
    usually shows the two largest dimensions; the depth one is cut short)."""
    mesh_ext = sorted_extents(_surface_points(mesh, 4000, rng))
    obs_ext = sorted_extents(p_WP)
    return float(np.mean(obs_ext[:2] / np.maximum(mesh_ext[:2], 1e-9)))


def _camera_of(crop: CropView, X_WO: np.ndarray, scale: float, radius_O: float) -> dict:
    """The renderer's arguments (``X_OC, intrinsics, scale, near, far``) for the mesh at
    ``(X_WO, scale)`` in ``crop``'s camera, clipped to +-3 object radii about its centre."""
    X_VO = invert(crop.X_WV) @ X_WO
    z = float(X_VO[2, 3])
    return dict(X_OC=invert(X_VO), intrinsics=crop.intrinsics, scale=scale, near=max(1e-3, z - 3 * scale * radius_O),
                far=z + 3 * scale * radius_O)


def _model_partial(renderer: MeshRenderer, crop: CropView, X_WO: np.ndarray, scale: float, radius_O: float,
                   occlusion: AlignConfig | None = None):
    """World-frame visible cloud of the mesh at ``(X_WO, scale)`` seen by ``crop``'s camera,
    and the rendered depth. With ``occlusion`` (a config with ``refine_occlusion``) the cloud
    leaves out the pixels behind a nearer observed surface that is not the object
    (:func:`occluded_pixels`): the camera cannot have seen them, so the observed cloud has no
    partner for them (they shrank the bbox scale of held objects by 10-20 %). With
    ``refine_mask_dropouts`` it also leaves out the object's pixels the sensor returned no
    depth for (the observed cloud has no points there either; they line a finger's edge)."""
    depth = renderer.render_depth(**_camera_of(crop, X_WO, scale, radius_O))
    shown = depth
    if occlusion is not None and occlusion.refine_occlusion:
        shown = np.where(occluded_pixels(depth, crop, occlusion), np.nan, shown)
    if occlusion is not None and occlusion.refine_mask_dropouts:
        shown = np.where(crop.mask & ~np.isfinite(crop.depth), np.nan, shown)
    return transform_points(crop.X_WV, crop_points(crop, shown, observed=False)), depth


def _selection_score(renderer: MeshRenderer, crop, X_WO: np.ndarray, scale: float, radius_O: float,
                     config: AlignConfig, sampler: TextureSampler | None = None) -> float:
    """Visibility-aware re-rendered score of a refined pose (:func:`view_score`) plus, for a
    textured mesh, the weighted colour agreement: of the texture at the shown surface with
    ``sampler`` (:func:`texture_agreement`), else of the lit render (:func:`color_agreement`)."""
    camera = _camera_of(crop, X_WO, scale, radius_O)
    # the ray-cast image's triangles give the exact texels of a textured mesh (texture_agreement)
    surface = renderer.render_surface(**camera) if (sampler is not None and config.selection_color_weight > 0
                                                    and renderer.depth_engine == "raycast") else None
    depth = surface.depth if surface is not None else renderer.render_depth(**camera)
    score = view_score(depth, crop, config)
    if sampler is not None and config.selection_color_weight > 0 and np.isfinite(score):
        agreement = texture_agreement(sampler, depth, crop, X_WO, scale, print_weight=config.selection_print_weight,
                                      surface=surface)
        return float(score + config.selection_color_weight * agreement)
    if renderer.textured and config.selection_color_weight > 0 and np.isfinite(score):
        color = renderer.render_color(**camera)
        score += config.selection_color_weight * color_agreement(color, depth, crop)
    return float(score)


@dataclass(frozen=True)
class _View:
    """One observation as the refinement and the selection see it: its coarse and
    full-resolution crops and the object's motion from the first observation (``None``:
    the first itself, whose world frame poses are given in)."""

    crop: CropView
    crop_hi: CropView
    X_moved: np.ndarray | None = None
    p_W: np.ndarray | None = None  # the observed cloud in the first view's world (several views only)

    def pose(self, X_WO: np.ndarray) -> np.ndarray:
        return X_WO if self.X_moved is None else self.X_moved @ X_WO

    def to_first(self, p_W: np.ndarray) -> np.ndarray:
        return p_W if self.X_moved is None else transform_points(invert(self.X_moved), p_W)


def _as_views(views) -> list:
    """A :class:`_View` list as given; one crop: a single view at that resolution."""
    return [_View(views, views)] if isinstance(views, CropView) else views


def _model_clouds(renderer: MeshRenderer, views: list, X_WO: np.ndarray, scale: float, radius_O: float,
                  config: AlignConfig) -> list:
    """The model's visible partial cloud (:func:`_model_partial`) in each view's
    full-resolution crop, in the first view's world."""
    return [v.to_first(_model_partial(renderer, v.crop_hi, v.pose(X_WO), scale, radius_O, config)[0]) for v in views]


def _joined(clouds: list) -> np.ndarray:
    """The clouds as one array (one view's as it is)."""
    return clouds[0] if len(clouds) == 1 else np.concatenate(clouds)


def _model_cloud(renderer: MeshRenderer, views: list, X_WO: np.ndarray, scale: float, radius_O: float,
                 config: AlignConfig) -> np.ndarray:
    """All views' model clouds (:func:`_model_clouds`) as one: what the registration moves."""
    return _joined(_model_clouds(renderer, views, X_WO, scale, radius_O, config))


def _bbox_scale(clouds: list, views: list, p_WP: np.ndarray) -> float:
    """The bbox scale factor of the model's clouds ``clouds`` (one per view) onto the observed
    (:func:`bbox_scale_ratio`; with several views the observed clouds ``views[k].p_W``).
    With several views, each view's observed cloud is thinned by a stride first so that all
    views have the same ratio of observed to model points: the concatenated clouds' percentile
    extents weigh each view by its point count, and a close wrist camera returns ~30x the
    points of the base camera's image where the model's crops render alike counts in both (on
    Table I's held mug its view took the scale to 0.77 of the truth). Views of one camera keep
    stride 1: the concatenated ratio as before (the geometric mean of per-view ratios instead
    lost a held mug and a foam brick of the wrist-turned second view's 20 each)."""
    if len(clouds) == 1:
        return bbox_scale_ratio(clouds[0], p_WP)
    # observed points per model point of each view (every observed cloud has >= 30 points)
    density = [len(v.p_W) / max(len(c), 1) for c, v in zip(clouds, views)]
    observed = [v.p_W[:: max(int(round(d / min(density))), 1)] for v, d in zip(views, density)]
    return bbox_scale_ratio(np.concatenate(clouds), np.concatenate(observed))


def _mean(scores: list) -> float:
    return scores[0] if len(scores) == 1 else float(np.mean(scores))


def _judge(renderer: MeshRenderer, views: list, X_WO: np.ndarray, scale: float, radius_O: float,
           config: AlignConfig, sampler=None, *, coarse: bool = False) -> float:
    """The selection score (:func:`_selection_score`) of a pose, the mean over the views
    (the full-resolution crops; ``coarse``: the coarse ones)."""
    return _mean([_selection_score(renderer, v.crop if coarse else v.crop_hi, v.pose(X_WO), scale, radius_O, config,
                                   sampler) for v in views])


def _contact_penalty(refined: list, points_O: np.ndarray | None, grasp: GraspContact | None,
                     config: AlignConfig) -> np.ndarray:
    """Selection penalty of each refined ``(X_WO, scale, score)``: ``contact_weight`` times
    its pad-contact residual beyond ``contact_slack`` over the opening (zeros without a
    grasp). The slack: a right pose of a generated mesh (+-3 % scale, smoothed) misses the
    pads by 1-7 mm; a full-weight residual cost such a pose the selection against a wrong,
    contact-perfect quarter turn of a brick."""
    if grasp is None or not refined or config.contact_weight == 0:
        return np.zeros(len(refined))
    X = np.asarray([r[0] for r in refined])
    residual = contact_residuals(points_O, X, np.asarray([r[1] for r in refined]), grasp)
    return config.contact_weight * np.maximum(residual - config.contact_slack, 0.0) / grasp.width


def _refine(renderer: MeshRenderer, views, p_WP, X_WO: np.ndarray, scale: float, radius_O: float,
            voxel: float, config: AlignConfig, rng: np.random.Generator, *,
            ransac: bool = True, keep_scale: bool = False) -> tuple[np.ndarray, float, float]:
    """Bbox scale + RANSAC/ICP rounds from one coarse hypothesis (``ransac=False``: ICP
    only) onto the observed cloud ``p_WP`` (an array or a :class:`TargetCloud` shared by
    the calls; with more views, all of theirs in the first view's world); ``views``: a
    :class:`_View` list, or one crop (a single view); ``keep_scale``: no bbox rescaling (a
    scale measured otherwise: the gripper opening's). Returns ``(X_WO, scale, score)`` with
    the re-rendered depth score of the result (the mean over the views)."""
    views = _as_views(views)
    crop_hi = views[0].crop_hi
    target = TargetCloud.of(p_WP)
    p_WP = target.points
    X_WO = X_WO.copy()
    best_score = -np.inf
    for round_ in range(config.refine_rounds):
        clouds = _model_clouds(renderer, views, X_WO, scale, radius_O, config)
        p_model = _joined(clouds)
        if len(p_model) < 30:
            raise AlignmentError("the model's rendered partial cloud is (almost) empty at the coarse pose")
        if not keep_scale:
            k = float(np.clip(_bbox_scale(clouds, views, p_WP), 0.7, 1.4))
            m = p_model.mean(axis=0)
            X_WO[:3, 3] = m + k * (X_WO[:3, 3] - m)
            scale *= k
            p_model = _model_cloud(renderer, views, X_WO, scale, radius_O, config)
        candidates = register(p_model, target, config, rng, voxel=voxel, use_ransac=ransac and round_ == 0)
        best_score, X_best = -np.inf, X_WO
        for candidate in candidates:
            X_candidate = candidate.T_W @ X_WO
            if (invert(crop_hi.X_WV) @ X_candidate)[2, 3] + 3 * scale * radius_O <= 1e-3:
                continue  # a registration outlier that puts the object behind the camera: nothing to render
            if np.linalg.norm(X_candidate[:3, 3] - p_WP.mean(axis=0)) > 10 * scale * radius_O:
                continue  # an outlier that moves the object several sizes away from what was seen
            candidate_score = _mean([score_depth(renderer.render_depth(**_camera_of(v.crop_hi, v.pose(X_candidate),
                                                                                   scale, radius_O)), v.crop_hi, config)
                                     for v in views])
            if candidate_score > best_score:
                best_score, X_best = candidate_score, X_candidate
        X_WO = X_best
    return X_WO, float(scale), float(best_score)


def _axis_spins(renderer: MeshRenderer, views: list, target: TargetCloud, refined: list, axes: list,
                radius_O: float, voxel: float, config: AlignConfig, rng: np.random.Generator, sampler,
                families: int | None = None) -> list:
    """Refined poses ``(X_WO, scale, score)`` found by turning the ``families`` (default
    ``axis_spin_top_k``) best of ``refined``, one per family, about the mesh's near-symmetry
    ``axes`` (:mod:`~drake_twin.twin.align.spin`):
    the ``axis_spin_keep`` best turns of all the spins together by the selection score in the
    ``views``' coarse crops (a quarter of the full resolution's pixels: a textured mug's score
    ~18 instead of ~38 ms on the busy 2-core machine, session 8) — with ``axis_spin_screen``,
    the best of that many after a cheap refinement (:func:`_screen_turns`) — each ICP-refined
    (the turn puts a hidden handle where it may be; ICP fits what of it shows) and scored
    again. One spin per family: a pose whose axis line lies where an already-spun pose's does
    (same sense within 10 degrees, within a tenth of the radius) is a turn of it; its
    upside-down flip is not. The spins' turns are pooled before the screen: on Table I's mugs
    the second family's never won (0 of 40 trials, seed 0) and per spin they had cost as
    many screens and refinements as the first's (pooled: the same poses on 120 mug trials,
    seeds 0-2, and 80 cup and soup can trials, at 0.83-0.97 of the alignment time)."""
    lines, pooled = [], []
    one_round = dataclasses.replace(config, refine_rounds=1)
    families = config.axis_spin_top_k if families is None else families
    for X_WO, scale, score in sorted(refined, key=lambda r: -r[2]):
        if len(lines) >= families * len(axes) or not np.isfinite(score):
            break
        for axis in axes:
            direction = X_WO[:3, :3] @ axis.axis_O
            point = transform_points(X_WO, scale * axis.point_O[None])[0]
            if any(direction @ d > np.cos(np.radians(10.0))
                   and np.linalg.norm(np.cross(point - p, d)) < 0.1 * scale * radius_O for d, p in lines):
                continue
            lines.append((direction, point))
            pooled += [(score_, X, scale) for X, score_ in spin_search(
                lambda X: _judge(renderer, views, X, scale, radius_O, config, sampler, coarse=True), X_WO, scale, axis,
                config.axis_spin_steps, max(config.axis_spin_keep, config.axis_spin_screen))]
    pooled.sort(key=lambda r: -r[0])  # stable: a tie keeps the better family's turn first
    turns = [(X, s) for _, X, s in pooled[: max(config.axis_spin_keep, config.axis_spin_screen)]]
    if config.axis_spin_screen > config.axis_spin_keep:
        turns = _screen_turns(renderer, views, target, turns, radius_O, voxel, config, rng, sampler)
    return _refined_once(renderer, views, target, turns[: config.axis_spin_keep], radius_O, voxel, one_round, config,
                         rng, sampler)


def _refined_once(renderer: MeshRenderer, views: list, target: TargetCloud, poses: list, radius_O: float,
                  voxel: float, one_round: AlignConfig, config: AlignConfig, rng: np.random.Generator,
                  sampler) -> list:
    """``poses`` ``[(X_WO, scale)]`` after one refinement round each (``one_round``: ICP only),
    with their selection scores (``config``): ``[(X_WO, scale, score)]``, leaving out the
    poses that render (almost) nothing."""
    found = []
    for X, s in poses:
        try:
            X, s, _ = _refine(renderer, views, target, X, s, radius_O, voxel, one_round, rng, ransac=False)
        except AlignmentError:
            continue
        found.append((X, s, _judge(renderer, views, X, s, radius_O, config, sampler)))
    return found


def _screen_turns(renderer: MeshRenderer, views: list, target: TargetCloud, turns: list, radius_O: float,
                  voxel: float, config: AlignConfig, rng: np.random.Generator, sampler) -> list:
    """``turns`` ``[(X_WO, scale)]`` of a spin, best first by the selection score (coarse
    crops) each has after a cheap refinement — one bbox-scale + ICP round in the ``views``'
    coarse crops, ``axis_spin_screen_iterations`` ICP iterations. The turns are returned as
    they were: the refinement only ranks them. A 15-degree turn puts a mug's handle up to
    7.5 degrees (8 mm) off the one in view, and its unrefined score then says little: on
    Table I's mugs the turn that refines to the truth ranked 5th-8th of the 8 best (free 4 /
    18, held 0: 1.35 / 1.27 / 1.35 against 1.54-1.80). Refining the fully refined starts
    from the cheap poses instead lost two held mugs (11, 12) that the turns themselves keep."""
    coarse_views = [dataclasses.replace(v, crop_hi=v.crop) for v in views]
    cheap = dataclasses.replace(config, refine_rounds=1, icp_iterations=config.axis_spin_screen_iterations)
    screened = []
    for X_WO, scale in turns:
        try:
            X, s, _ = _refine(renderer, coarse_views, target, X_WO, scale, radius_O, voxel, cheap, rng, ransac=False)
        except AlignmentError:
            continue
        screened.append((_judge(renderer, views, X, s, radius_O, config, sampler, coarse=True), X_WO, scale))
    screened.sort(key=lambda r: -r[0])
    return [(X, s) for _, X, s in screened]


def _refined_flips(renderer: MeshRenderer, views: list, target: TargetCloud, refined: list, flip_axes: list,
                   center_O: np.ndarray, radius_O: float, voxel: float, config: AlignConfig, rng: np.random.Generator,
                   sampler) -> list:
    """Refined poses ``(X_WO, scale, score)`` from every first-round pose of ``refined``
    turned 180 degrees about each of its box axes ``flip_axes`` (those whose half turn is a
    near-symmetry of the mesh, :func:`~drake_twin.twin.align.spin.half_turn_axes`), screened
    as the spin's turns are (:func:`_screen_turns`), and the ``refined_flips`` best given one
    refinement round (``config`` has one). A near-box object's half turns are its near-symmetries: the
    first round reaches one member of such a family from each start, and only the print
    tells the members apart, so every member of a family that made it into the set must
    compete. The box-turn seeds turn the best COARSE hypothesis only; where that one is a
    wrong quarter turn, no seed is the right member (Table I, seed 1, foam brick 0: the
    right family's members in the set had its holes on the hidden face and lost to the
    quarter turn 0.955 / 0.993; its half turn, holes up, 1.134)."""
    flips = [(X, scale) for X_WO, scale, _ in refined
             for X in box_turn_seeds(X_WO, scale, center_O, quarter=False, axes=flip_axes)]
    best = _screen_turns(renderer, views, target, flips, radius_O, voxel, config, rng, sampler)[: config.refined_flips]
    return _refined_once(renderer, views, target, best, radius_O, voxel, config, config, rng, sampler)


def _grasp_scaled(renderer: MeshRenderer, views: list, target: TargetCloud, refined: list, points_O: np.ndarray,
                  center_O: np.ndarray, grasp: GraspContact, radius_O: float, voxel: float, config: AlignConfig,
                  rng: np.random.Generator, sampler) -> list:
    """Refined poses ``(X_WO, scale, score)`` from the ``refine_keep`` best of ``refined``
    rescaled to the scale the gripper opening gives their rotation
    (:func:`~drake_twin.twin.align.contact.grasp_scaled`), for those whose scale differs
    from it by more than ``grasp_scale_tolerance``: one ICP round (``config`` has one) from
    there. A held brick's bbox scale from the little the fingers leave in view can be 30 %
    short, and every hypothesis inherits it; ICP does not change the scale."""
    found = []
    for X_WO, scale, _ in sorted(refined, key=lambda r: -r[2])[: config.refine_keep]:
        rescaled = grasp_scaled(points_O, X_WO, scale, center_O, grasp)
        if rescaled is None or abs(rescaled[1] / scale - 1.0) <= config.grasp_scale_tolerance:
            continue
        try:
            X, s, _ = _refine(renderer, views, target, *rescaled, radius_O, voxel, config, rng, ransac=False)
        except AlignmentError:
            continue
        _LOG.debug("grasp scale: %.4f -> %.4f (refined %.4f)", scale, rescaled[1], s)
        found.append((X, s, _judge(renderer, views, X, s, radius_O, config, sampler)))
    return found


def _polish(renderer: MeshRenderer, views, target, X_WO: np.ndarray, scale: float, score: float,
            radius_O: float, voxel: float, config: AlignConfig, rng: np.random.Generator, sampler,
            points_O: np.ndarray | None, grasp: GraspContact | None) -> tuple[np.ndarray, float]:
    """The selected pose after ``polish_rounds`` more bbox-scale + ICP rounds at
    ``polish_voxel`` x the registration voxel, if its selection score (``score`` is the
    selected pose's) does not drop; else the selected pose. The winner's rounds at the
    registration voxel may stop short of the optimum (Table I's held banana 11 and wooden
    box 19: MSSD 0.134 / 0.129 of the diameter -> 0.083 / 0.072 after one round at half the
    voxel); but along a near-symmetry the finer ICP can slide: a held mug whose handle
    barely shows turned about its body axis (0.040 -> 0.132, its score 1.575 -> 1.066), and
    only the texture's agreement, part of the selection score, tells."""
    polish = dataclasses.replace(config, refine_rounds=config.polish_rounds)
    try:
        X, s, _ = _refine(renderer, views, target, X_WO, scale, radius_O, config.polish_voxel * voxel, polish, rng,
                          ransac=False)
    except AlignmentError as exc:  # renders (almost) nothing at a finer voxel: keep the selected pose
        _LOG.info("polish skipped: %s", exc)
        return X_WO, scale
    polished = _judge(renderer, _as_views(views), X, s, radius_O, config, sampler)
    polished -= float(_contact_penalty([(X, s, polished)], points_O, grasp, config)[0])
    _LOG.info("polish: selection score %.3f -> %.3f (%s)", score, polished, "kept" if polished >= score else "undone")
    return (X, s) if polished >= score else (X_WO, scale)


def _shown_fraction(renderer: MeshRenderer, view: "_View", X_WO: np.ndarray, scale: float, radius_O: float,
                    faces: np.ndarray, config: AlignConfig) -> float:
    """The share of the pose's rendered pixels in ``view``'s full-resolution crop that show
    the mesh's ``faces`` (bool per face) and that the camera could have seen: not ignored
    (the robot), not behind a nearer observed surface off the object (as the view score
    counts them, :func:`~drake_twin.twin.align.select.view_score`)."""
    crop = view.crop_hi
    surface = renderer.render_surface(**_camera_of(crop, view.pose(X_WO), scale, radius_O))
    depth = surface.depth
    rendered = np.isfinite(depth) & ~crop.ignore
    with np.errstate(invalid="ignore"):
        occluded = rendered & ~crop.mask & np.isfinite(crop.depth) & (crop.depth < depth - config.depth_truncation)
    shown = rendered & ~occluded
    if not shown.any():
        return 0.0
    face = surface.face[shown]
    return float(np.count_nonzero(faces[face[face >= 0]]) / np.count_nonzero(shown))


def _fine_turns(renderer: MeshRenderer, views: list, refined: list, axes: list, points_O: np.ndarray,
                radius_O: float, config: AlignConfig, sampler, contact_points: np.ndarray | None,
                grasp: GraspContact | None, asymmetric: np.ndarray | None = None) -> list:
    """``refined`` ``[(X_WO, scale, score)]`` (scores net of the contact penalty) with the
    ``fine_turn_top_k`` best whose surfaces lie apart (:func:`_apart`) each replaced by its best
    fine turn about the near-symmetry ``axes`` (:func:`~drake_twin.twin.align.spin.fine_turn`,
    judged in the coarse crops) where that turn's full-resolution score is higher. ICP sets
    what the body's geometry pins; the turn about the body's axis rests on the few points of a
    handle and is left where ICP's nearest neighbours stop, while the selection score, which
    sees the print, can peak a few degrees away. With ``fine_turns_when_hidden``, only when the
    best pose shows at most ``hidden_part_fraction`` of its pixels from the mesh's ``asymmetric``
    faces (:func:`~drake_twin.twin.align.spin.asymmetric_faces`; ``None`` or none: no turns): where
    it shows its handle, the geometry has pinned the turn and the turns only lift wrong poses
    on the print (Table I's mugs, ungated: 4 hidden-handle trials gained, 5 with the handle in
    view lost); where it shows none, the texture alone can set the turn, and a right pose 4-10
    degrees off its peak loses to a wrong one at its own."""
    def judge(X, scale, coarse):
        value = _judge(renderer, views, X, scale, radius_O, config, sampler, coarse=coarse)
        return value - float(_contact_penalty([(X, scale, value)], contact_points, grasp, config)[0])

    if config.fine_turns_when_hidden:
        if asymmetric is None or not asymmetric.any():
            return refined
        X, scale, _ = max(refined, key=lambda r: r[2])
        shown = _shown_fraction(renderer, views[0], X, scale, radius_O, asymmetric, config)
        _LOG.info("fine turns: the best pose shows %.4f of its pixels from the asymmetric part", shown)
        if shown > config.hidden_part_fraction:
            return refined
    chosen: list[int] = []
    for i in sorted(range(len(refined)), key=lambda i: -refined[i][2]):
        if len(chosen) == config.fine_turn_top_k or not np.isfinite(refined[i][2]):
            break
        if all(_apart(refined[i], refined[j], points_O, radius_O, config.distinct_fraction) for j in chosen):
            chosen.append(i)
    out = list(refined)
    for i in chosen:
        X, scale, score = refined[i]
        turned_X, _ = fine_turn(lambda Y: judge(Y, scale, True), X, scale, axes, np.radians(config.fine_turn_step_deg),
                                config.fine_turn_steps, judge(X, scale, True))
        if turned_X is not X:
            turned_score = judge(turned_X, scale, False)
            _LOG.info("fine turn: %.3f -> %.3f", score, turned_score)
            if turned_score > score:
                out[i] = (turned_X, scale, turned_score)
    return out


def _apart(a: tuple, b: tuple, points_O: np.ndarray, radius_O: float, fraction: float) -> bool:
    """Whether the placements ``(X_WO, scale, ...)`` ``a`` and ``b`` of the unit mesh's surface
    samples ``points_O`` lie more than ``fraction`` of the mesh's bounding-box diagonal (at
    ``a``'s scale) apart, Hausdorff."""
    from scipy.spatial import cKDTree

    p_a = points_O @ (a[1] * a[0][:3, :3]).T + a[0][:3, 3]
    p_b = points_O @ (b[1] * b[0][:3, :3]).T + b[0][:3, 3]
    limit = fraction * 2.0 * radius_O * a[1]
    return max(cKDTree(p_a).query(p_b)[0].max(), cKDTree(p_b).query(p_a)[0].max()) > limit


def _runner_up(refined: list, best: tuple, points_O: np.ndarray, radius_O: float,
               fraction: float) -> tuple[float, tuple | None]:
    """``(margin, runner-up)``: the score of the ``best`` ``(X_WO, scale, score)`` minus that of
    the best of ``refined`` whose surface differs from the best's materially — the Hausdorff
    distance of the two placements of the surface samples ``points_O`` (unit mesh) over
    ``fraction`` of the mesh's bounding-box diagonal at the best's scale; ``(inf, None)``
    when none does. A surface distance, not a point-to-point one: a cup turned about its
    axis, or a box by a half turn, is the same shape where it stands (only the print could
    tell), a mug with its handle elsewhere is not."""
    distinct = [r for r in refined if _apart(best, r, points_O, radius_O, fraction)]
    if not distinct:
        return float("inf"), None
    runner = max(distinct, key=lambda r: r[2])
    return float(best[2] - runner[2]), runner


def align_two_stage(mesh: trimesh.Trimesh, observation: Observation, config: AlignConfig | None = None, *,
                    rng: np.random.Generator, exclude_fn=None, X_WG: np.ndarray | None = None,
                    renderer: MeshRenderer | None = None, features=None,
                    grasp: GraspContact | None = None, more_views: tuple[MovedView, ...] = ()) -> AlignmentResult:
    """Align ``mesh`` (its own frame, any scale) to ``observation``.

    exclude_fn : callable ``p_WP (N, 3) -> (N,) bool`` (True = robot) or a list of
        world boxes (see :func:`boxes_exclude_fn`); those points and pixels are ignored.
    X_WG : gripper pose; when given the result also holds ``X_GO``.
    renderer / features : reuse a :class:`MeshRenderer` of this mesh or a features
        adapter; by default built here (DINOv2 only when ``config.features`` says so).
    grasp : the gripper's pads and measured opening when the object is held
        (:class:`~drake_twin.twin.align.contact.GraspContact`): with ``config.contact_turns``
        contact-consistent turns of the best coarse hypotheses are rendered too, with
        ``config.contact_weight`` the selection prefers poses that touch both pads (both
        off by default); with ``config.grasp_scale_tolerance`` (on) the best first-round
        poses whose scale disagrees with the opening's are refined again from that scale.
    more_views : further observations of the object after known motions of it
        (:class:`~drake_twin.twin.align.types.MovedView`: a held object after the wrist
        turned). The coarse stage searches the first view; every refinement registers the
        model's visible clouds of all views onto all observed clouds, and every selection
        score is the mean over the views, so a handle hidden in one view counts where
        another shows it. The result is the pose in the first view's world.
    """
    config = config or AlignConfig()
    timings: dict[str, float] = {}
    start = time.perf_counter()
    mesh = check_mesh(mesh)
    exclude_fn = as_exclude_fn(exclude_fn)
    obs, p_WP = _observed_cloud(observation, exclude_fn)
    if features is None and config.features == "dinov2":
        from drake_twin.twin.align.features import DinoV2Features

        features = DinoV2Features(config.dinov2_weights)
    renderer = renderer or MeshRenderer(mesh)
    lo, hi = np.asarray(mesh.bounds, dtype=float)
    center_O, radius_O = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo) / 2.0)
    scale0 = initial_scale(mesh, p_WP, rng)
    timings["setup"] = time.perf_counter() - start

    t = time.perf_counter()
    crop = make_crop(obs, p_WP, config.render_size, config.crop_margin, exclude_fn,
                     dropout_px=config.occluder_dropout_px)
    rotations = super_fibonacci_rotations(config.num_rotations)
    samples = surface_samples(mesh, config.prefilter_points, rng) if config.prefilter_top_k > 0 else None
    spin = config.axis_spin_steps > 1 and config.axis_spin_top_k > 0
    points_O = None  # the unit mesh's surface samples, for the contact prior, principal axes and spin axes
    if grasp is not None or config.principal_axis_spins > 0 or spin:
        points_O = samples[0] if samples is not None else surface_samples(mesh, config.prefilter_points, rng)[0]
    contact_points = points_O if grasp is not None else None
    extra = None
    if config.principal_axis_spins > 0:
        points_V = crop_points(crop, crop.depth, observed=True)
        if min(elongation(points_O), elongation(points_V)) >= config.principal_axis_elongation:
            extra = principal_axis_rotations(points_O, points_V, config.principal_axis_spins)
    coarse = coarse_search(renderer, rotations, crop, scale0, center_O, radius_O, config, features=features,
                           samples=samples, contact=None if grasp is None else (contact_points, grasp),
                           extra_rotations=extra)
    timings["coarse"] = time.perf_counter() - t
    _LOG.info("coarse: %d hypotheses, %d renders, score %.3f, scale %.4f in %.2f s", len(rotations), coarse.renders,
              coarse.score, coarse.scale, timings["coarse"])

    t = time.perf_counter()
    crop_hi = make_crop(obs, p_WP, config.refine_render_size, config.crop_margin, exclude_fn,
                        dropout_px=config.occluder_dropout_px)
    voxel = auto_voxel(p_WP, config)
    views, observed = [_View(crop, crop_hi, None, p_WP if more_views else None)], [p_WP]
    for moved in more_views:
        moved_exclude = as_exclude_fn(moved.exclude_fn)
        obs_k, p_k = _observed_cloud(moved.observation, moved_exclude)
        views.append(_View(make_crop(obs_k, p_k, config.render_size, config.crop_margin, moved_exclude,
                                     dropout_px=config.occluder_dropout_px),
                           make_crop(obs_k, p_k, config.refine_render_size, config.crop_margin, moved_exclude,
                                     dropout_px=config.occluder_dropout_px), moved.X_moved))
        views[-1] = dataclasses.replace(views[-1], p_W=views[-1].to_first(p_k))
        observed.append(views[-1].p_W)
    # the observed clouds (in the first view's world) downsampled once per voxel for every registration below
    target = TargetCloud(p_WP if len(observed) == 1 else np.concatenate(observed))
    # Refine the best few distinct hypotheses fully, and the best one turned about its
    # box axes, and keep the one whose re-rendered view agrees best with the observation
    # (select.py): a coarse score cannot always tell an object from its turned copy (a
    # mug's handle seen edge-on, a near-square brick), a refined one more often can.
    sampler = (TextureSampler(mesh) if renderer.textured and config.selection_color_weight > 0
               and config.selection_color_source == "texture" else None)
    # (X_WO, scale, RANSAC too, scale kept in the first round) of every refinement start
    starts = [(X, s, True, False) for X, s, _ in coarse.candidates or [(coarse.X_WO, coarse.scale, coarse.score)]]
    axes = []  # near-symmetry axes: their turns are searched by the spin below, not seeded here
    if spin:
        axes = symmetry_axes(points_O[:3000], center_O, radius_O, tolerance=config.axis_spin_tolerance)
    if config.flip_hypotheses:  # ICP only from the turned copies
        seed_axes = [a for a in range(3) if not any(axis.axis_O[a] == 1.0 for axis in axes)]
        seeds = box_turn_seeds(coarse.X_WO, coarse.scale, center_O, quarter=config.quarter_turn_hypotheses,
                               steps=config.turn_steps, axes=seed_axes)
        if 0 < config.turn_screen_keep < len(seeds):
            seeds = [X for X, _ in _screen_turns(renderer, views, target, [(X, coarse.scale) for X in seeds], radius_O,
                                                 voxel, config, rng, sampler)[: config.turn_screen_keep]]
        starts += [(X, coarse.scale, False, False) for X in seeds]
    # a held object's grid ranked at the opening's scales (coarse._grasp_grid): ICP only, the
    # scale kept in this round (a bbox ratio of a pose 10-20 deg off took the right rotation of held
    # foam brick 16 from 0.98 back to 0.68), last, so every start before it draws what it drew
    starts += [(X, s, False, True) for X, s, _ in coarse.grasp_candidates]
    # One bbox-scale + registration round from every start, then the remaining rounds
    # only from the refine_keep best by the selection score (most turned copies are
    # plainly wrong after one round; refining them further would only cost time).
    first_round = dataclasses.replace(config, refine_rounds=1)
    refined, failures = [], []
    for X, s, ransac, keep_scale in starts:
        try:
            X, s, _ = _refine(renderer, views, target, X, s, radius_O, voxel, first_round, rng, ransac=ransac,
                              keep_scale=keep_scale)
        except AlignmentError as exc:  # this hypothesis renders (almost) nothing; others may
            failures.append(str(exc))
            continue
        refined.append((X, s, _judge(renderer, views, X, s, radius_O, config, sampler)))
    flip_axes = []  # box axes whose half turn is a near-symmetry (a box: all three, a bottle: its long one)
    if config.refined_flips > 0 and config.flip_hypotheses and not axes and points_O is not None:
        flip_axes = half_turn_axes(points_O[:3000], center_O, tolerance=config.axis_spin_tolerance)
    if flip_axes and refined:
        refined += _refined_flips(renderer, views, target, refined, flip_axes, center_O, radius_O, voxel, first_round,
                                  rng, sampler)
    if grasp is not None and config.grasp_scale_tolerance > 0:
        refined += _grasp_scaled(renderer, views, target, refined, contact_points, center_O, grasp, radius_O, voxel,
                                 first_round, rng, sampler)
    if config.refine_rounds > 1:
        more_rounds = dataclasses.replace(config, refine_rounds=config.refine_rounds - 1)
        penalty = _contact_penalty(refined, contact_points, grasp, config)
        kept = sorted(range(len(refined)), key=lambda i: penalty[i] - refined[i][2])[: config.refine_keep]
        for i in kept:
            try:
                X, s, _ = _refine(renderer, views, target, *refined[i][:2], radius_O, voxel, more_rounds, rng,
                                  ransac=False)
            except AlignmentError:
                continue  # keep the first-round pose of this start
            refined[i] = (X, s, _judge(renderer, views, X, s, radius_O, config, sampler))
    if not refined:
        raise AlignmentError(failures[0])
    if axes:
        # a half turn across the axis that maps the mesh onto itself (a closed can's caps look alike):
        # upright and upside down are told apart by the print only, after a spin each
        across = [a for a in half_turn_axes(points_O[:3000], center_O, tolerance=config.axis_spin_tolerance)
                  if all(abs(axis.axis_O[a]) < 0.5 for axis in axes)]
        families = max(config.axis_spin_top_k, 2) if across else config.axis_spin_top_k
        refined += _axis_spins(renderer, views, target, refined, axes, radius_O, voxel, config, rng, sampler,
                               families)
    penalty = _contact_penalty(refined, contact_points, grasp, config)
    refined = [(X, s, score - p) for (X, s, score), p in zip(refined, penalty)]
    asymmetric = None  # the faces that break the near-symmetry (a handle), per face of the rendered mesh
    if axes and renderer.depth_engine == "raycast" and renderer.faces == len(mesh.faces):
        asymmetric = asymmetric_faces(np.asarray(mesh.triangles_center), points_O[:3000], axes[0],
                                      config.asymmetric_distance * radius_O)
        asymmetric = asymmetric if asymmetric.any() else None
    if axes and config.fine_turn_top_k > 0:
        refined = _fine_turns(renderer, views, refined, axes, points_O[:1000], radius_O, config, sampler,
                              contact_points, grasp, asymmetric)
    X_WO, scale, score = max(refined, key=lambda r: r[2])
    _LOG.info("refine: %d hypotheses, re-rendered scores %s", len(refined), [round(r[2], 3) for r in refined])
    if points_O is None:  # (a generator of its own: the caller's draws stay what they were)
        points_O = surface_samples(mesh, 1000, np.random.default_rng(0))[0]
    margin, runner = _runner_up(refined, (X_WO, scale, score), points_O[:1000], radius_O, config.distinct_fraction)
    if config.polish_rounds > 0:
        X_WO, scale = _polish(renderer, views, target, X_WO, scale, score, radius_O, voxel, config, rng, sampler,
                              contact_points, grasp)
    part_shown = None if asymmetric is None else _shown_fraction(renderer, views[0], X_WO, scale, radius_O,
                                                                 asymmetric, config)
    p_model, _ = _model_partial(renderer, crop_hi, X_WO, scale, radius_O)
    threshold = config.icp_threshold if config.icp_threshold is not None else 2.0 * voxel
    rmse, fitness = evaluate(p_model, target if len(views) == 1 else p_WP, threshold, voxel)  # the first view's
    timings["refine"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - start
    X_GO = invert(np.asarray(X_WG, dtype=float)) @ X_WO if X_WG is not None else None
    return AlignmentResult(X_WO, float(scale), rmse, fitness, coarse.score, len(rotations), timings, X_GO,
                           coarse.X_WO, coarse.scale, "two_stage", refined, margin,
                           None if runner is None else runner[0], None if runner is None else float(runner[1]),
                           bool(margin < config.ambiguity_margin), part_shown,
                           part_shown is not None and part_shown <= config.hidden_part_fraction)


def align_direct(mesh: trimesh.Trimesh, observation: Observation, config: AlignConfig | None = None, *,
                 rng: np.random.Generator, exclude_fn=None, X_WG: np.ndarray | None = None) -> AlignmentResult:
    """The direct baseline: the whole mesh (surface samples at the bounding-box scale)
    registered onto the observed cloud by FPFH + RANSAC + point-to-plane ICP."""
    config = config or AlignConfig()
    start = time.perf_counter()
    mesh = check_mesh(mesh)
    exclude_fn = as_exclude_fn(exclude_fn)
    _, p_WP = _observed_cloud(observation, exclude_fn)
    scale = initial_scale(mesh, p_WP, rng)
    p_OV = _surface_points(mesh, config.direct_points, rng) * scale
    X_init = make_transform(None, p_WP.mean(axis=0) - p_OV.mean(axis=0))
    voxel = auto_voxel(p_WP, config)
    (registration,) = register(transform_points(X_init, p_OV), p_WP, config, rng, voxel=voxel,
                               include_identity=False)
    X_WO = registration.T_W @ X_init
    total = time.perf_counter() - start
    X_GO = invert(np.asarray(X_WG, dtype=float)) @ X_WO if X_WG is not None else None
    return AlignmentResult(X_WO, float(scale), registration.rmse, registration.fitness, None, 0,
                           {"total": total}, X_GO, None, None, "direct")
