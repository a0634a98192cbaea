"""Refinement of a partly hidden object: the model-side partial cloud leaves out what a
nearer non-object surface hides (AlignConfig.refine_occlusion), so the bounding-box scale
compares like with like.

Synthetic: a box seen from a 320x240 camera behind a plate (not the object, not the robot:
another object or an arm link outside the exclusion boxes) that hides about half of it;
the mask holds only the object's visible pixels; 1 mm depth noise.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import trimesh

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics, invert, look_at, make_transform, rotation_from_rpy
from drake_twin.twin.align import AlignConfig, Observation, align_two_stage
from drake_twin.twin.align.coarse import make_crop
from drake_twin.twin.align.pipeline import _model_partial
from drake_twin.twin.align.refine import bbox_scale_ratio
from drake_twin.twin.render import MeshRenderer

X_WC = look_at([0.45, -0.35, 0.5], [0.0, 0.0, 0.05])
INTRINSICS = CameraIntrinsics.from_fov_y(320, 240, np.radians(45.0))
SCALE = 0.12
EXTENTS = np.array([1.0, 0.7, 0.5])  # unit box


def hidden_scene():
    mesh = trimesh.creation.box(EXTENTS)
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, 0.4]), [0.0, 0.0, SCALE * EXTENTS[2] / 2])
    depth = MeshRenderer(mesh).render_depth(invert(X_WO) @ X_WC, INTRINSICS, scale=SCALE, near=0.05, far=3.0)
    # a thin plate between the camera and the box's +x half, 10 cm in front of it
    towards_camera = (X_WC[:3, 3] - X_WO[:3, 3]) / np.linalg.norm(X_WC[:3, 3] - X_WO[:3, 3])
    X_WB = look_at(X_WO[:3, 3] + 0.10 * towards_camera + [0.06, 0.03, 0.0], X_WC[:3, 3])
    plate = MeshRenderer(trimesh.creation.box((0.08, 0.3, 0.004)))
    plate_depth = plate.render_depth(invert(X_WB) @ X_WC, INTRINSICS, near=0.05, far=3.0)
    in_front = np.isfinite(plate_depth) & ~(plate_depth > depth)
    mask = np.isfinite(depth) & ~in_front
    depth = np.where(in_front, plate_depth, depth)
    depth = (depth + np.random.default_rng(2).normal(0.0, 0.001, depth.shape)).astype(np.float32)
    color = np.zeros((INTRINSICS.height, INTRINSICS.width, 3), np.uint8)
    obs = Observation(mask, CameraView(color, depth, CameraInfo(INTRINSICS, X_WC))).validated()
    return mesh, X_WO, obs


@pytest.fixture(scope="module")
def scene():
    return hidden_scene()


def test_model_partial_leaves_out_what_the_plate_hides(scene):
    mesh, X_WO, obs = scene
    config = AlignConfig()
    crop = make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None)
    renderer, radius = MeshRenderer(mesh), float(np.linalg.norm(EXTENTS) / 2)
    p_all, _ = _model_partial(renderer, crop, X_WO, SCALE, radius)
    p_off, _ = _model_partial(renderer, crop, X_WO, SCALE, radius,
                              AlignConfig(refine_occlusion=False, refine_mask_dropouts=False))
    p_shown, _ = _model_partial(renderer, crop, X_WO, SCALE, radius, config)
    assert len(p_off) == len(p_all)
    # the plate hides a good part of the box: measured 4475 of 14747 points left out
    assert len(p_shown) < 0.8 * len(p_all)
    # like with like: the shown surface's box matches the observed one's within 3 % (1 mm noise
    # on a 12 cm box, 2-98 % percentile extents); with the hidden part the model's box is
    # larger and the scale would shrink (measured 1.007 vs 0.852)
    assert abs(bbox_scale_ratio(p_shown, obs.p_WP) - 1.0) < 0.03
    assert bbox_scale_ratio(p_all, obs.p_WP) < 0.9


def test_two_stage_scale_of_the_hidden_box(scene):
    mesh, X_WO, obs = scene
    result = align_two_stage(mesh, obs, AlignConfig(), rng=np.random.default_rng(0))
    # 3 % scale, 5 mm: the tolerances of tests/test_align.py (measured 0.1-0.3 %, 1.1-1.6 mm over
    # three seeds; with refine_occlusion off 0.849 of the scale and 15 mm off, every seed)
    assert abs(result.scale / SCALE - 1.0) < 0.03, result.scale / SCALE
    assert np.linalg.norm(result.X_WO[:3, 3] - X_WO[:3, 3]) < 0.005


def test_sensor_dropouts_at_an_occluder_edge_are_not_compared(scene):
    """A depth sensor drops the pixels on both sides of an occluder's edge (the world's
    noise model: 1 px each side of a depth jump; here the plate's, as a finger's in the
    held rows), while the mask still holds the object's. Those outside the mask may be object
    or background: not compared (make_crop's dropout band); those inside have no observed
    point: the model's cloud leaves them out too (AlignConfig.refine_mask_dropouts). So the
    bounding-box scale compares like with like."""
    mesh, X_WO, obs = scene
    plate = (np.isfinite(obs.view.depth) & ~obs.mask).astype(np.uint8)
    kernel = np.ones((3, 3), np.uint8)
    edge = cv2.dilate(plate, kernel).astype(bool) & ~cv2.erode(plate, kernel).astype(bool)
    depth = np.where(edge, np.nan, obs.view.depth).astype(np.float32)
    dropped = Observation(obs.mask, dataclasses.replace(obs.view, depth=depth)).validated()
    renderer, radius = MeshRenderer(mesh), float(np.linalg.norm(EXTENTS) / 2)
    ratios = {}
    for name, config in (("on", AlignConfig()), ("off", AlignConfig(occluder_dropout_px=0, refine_mask_dropouts=False))):
        crop = make_crop(dropped, dropped.p_WP, config.refine_render_size, config.crop_margin, None,
                         dropout_px=config.occluder_dropout_px)
        p_model, _ = _model_partial(renderer, crop, X_WO, SCALE, radius, config)
        ratios[name] = bbox_scale_ratio(p_model, dropped.p_WP)
    # at the true pose: measured ratio 1.004 with both rules, 0.973 without (the model's cloud
    # reaches into the dropped band); 2 % is the first test's 1 mm noise allowance
    assert abs(ratios["on"] - 1.0) < 0.02 and ratios["off"] < 0.98, ratios
    errors = {name: abs(align_two_stage(mesh, dropped, config, rng=np.random.default_rng(0)).scale / SCALE - 1.0)
              for name, config in (("on", AlignConfig()),
                                   ("off", AlignConfig(occluder_dropout_px=0, refine_mask_dropouts=False)))}
    # the two-stage scale, seeds 0-2: 2.3-2.5 % off with the rules, 4.2-8.6 % without; within the
    # first test's 3 % and at least 1 % nearer than without
    assert errors["on"] < 0.03 and errors["on"] < errors["off"] - 0.01, errors


def test_dropout_band_width_is_checked():
    with pytest.raises(ValueError, match="occluder_dropout_px must be >= 0"):
        AlignConfig(occluder_dropout_px=-1.0)


def _brick_views(seed: int = 5):
    """A brick's partial view (source, 12.5k points) and a turned, noisy one of it (target, 2k)."""
    mesh = trimesh.creation.box((0.05, 0.052, 0.075))
    rng = np.random.default_rng(seed)
    p, faces = trimesh.sample.sample_surface(mesh, 25000, seed=seed)
    view = rng.normal(size=3)
    view /= np.linalg.norm(view)
    source = p[mesh.face_normals[faces] @ view > 0.1]
    q, faces = trimesh.sample.sample_surface(mesh, 4000, seed=100 + seed)
    target = q[mesh.face_normals[faces] @ view > 0.1]
    R = rotation_from_rpy(rng.normal(0.0, 0.3, 3))
    target = target @ R.T + rng.normal(0.0, 0.01, 3) + rng.normal(0.0, 1e-3, target.shape)
    return source, target, R


def test_prepared_target_registers_as_the_plain_cloud():
    """A TargetCloud reused across registrations (the pipeline's ~25 per alignment) gives
    the plain array's registrations bit for bit, RANSAC and ICP alike, and downsamples and
    describes the target once per voxel."""
    from drake_twin.twin.align.refine import TargetCloud, evaluate, register

    source, target, _ = _brick_views()
    prepared = TargetCloud(target)
    for voxel, ransac in ((0.003, True), (0.003, False), (0.0015, False)):
        plain = register(source, target, AlignConfig(), np.random.default_rng(0), voxel=voxel, use_ransac=ransac)
        reused = register(source, prepared, AlignConfig(), np.random.default_rng(0), voxel=voxel, use_ransac=ransac)
        assert all(np.array_equal(a.T_W, b.T_W) and a.rmse == b.rmse for a, b in zip(plain, reused))
    assert prepared.cloud(0.003) is prepared.cloud(0.003) and prepared.features(0.003) is prepared.features(0.003)
    assert sorted(prepared._clouds) == [0.0015, 0.003]
    assert evaluate(source, prepared, 0.006, 0.003) == evaluate(source, target, 0.006, 0.003)
    assert TargetCloud.of(prepared) is prepared


def test_registration_gives_one_result_per_seed():
    """The same clouds and seed registered again give the same poses bit for bit (RANSAC
    and ICP on one open3d thread). A brick's partial view, 12.5k model points onto 2k
    observed ones (1 mm noise), the proportions of Table I's first registration: on
    open3d's default two threads repeats of it differed by up to 2 mm (RANSAC's threads
    draw from the seeded generator in a varying order; ICP's parallel sums differed by
    ~1e-17 on their own)."""
    import open3d as o3d

    from drake_twin.twin.align.refine import register

    source, target, R = _brick_views()
    before = o3d.utility.get_max_threads()
    runs = [[r.T_W for r in register(source, target, AlignConfig(), np.random.default_rng(0), voxel=0.003)]
            for _ in range(6)]
    assert o3d.utility.get_max_threads() == before  # the caller's thread limit is restored
    assert all(np.array_equal(T, T0) for run in runs for T, T0 in zip(run, runs[0]))
    # and they are registrations: the better of the two candidates (identity start,
    # RANSAC start) recovers the turn within 3 degrees (a brick's view, 1 mm noise)
    errors = [np.degrees(np.arccos(np.clip((np.trace(T[:3, :3].T @ R) - 1) / 2, -1, 1))) for T in runs[0]]
    assert min(errors) < 3.0


def test_icp_does_not_read_the_source_normals():
    """ICP-only registrations and the evaluation skip the source's normals (point-to-plane
    ICP uses the target's): the same poses and errors bit for bit as with them."""
    from drake_twin.twin.align import refine

    source, target, _ = _brick_views()
    plain = refine.TargetCloud(target)
    without = refine.register(source, plain, AlignConfig(), np.random.default_rng(0), voxel=0.003, use_ransac=False)
    src = refine._cloud(source, 0.003)
    assert src.has_normals() and not refine._cloud(source, 0.003, normals=False).has_normals()
    with_normals = refine._icp(src, plain.cloud(0.003), np.eye(4), 0.006, AlignConfig())
    assert np.array_equal(without[0].T_W, with_normals.T_W) and without[0].rmse == with_normals.rmse
