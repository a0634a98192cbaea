"""Two-stage alignment, the direct baseline, the hypothesis renderer and their errors.

Observations are synthetic: a known unit-scale mesh rendered by MeshRenderer at a
known pose and scale from a 320x240 camera, with seeded 1 mm Gaussian depth noise.

Tolerances of the recovered pose (5 mm, 5 degrees, 3 % scale): with 1 mm noise on
thousands of points the ICP optimum moves well under 1 mm; what remains is the
partial-to-partial bias (the model side is rendered at the slightly wrong pose, so
its visible surface differs from the observed one by a few pixels) and the bbox
scale estimate (2-98 % percentile extents, ~1 % here). Measured errors are
0.5-1.5 mm, < 1.5 degrees and < 1 %, so the bounds hold with margin.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from drake_twin.config import load_config
from drake_twin.episode import CameraInfo, CameraView
from drake_twin.errors import AdapterUnavailableError, ConfigError
from drake_twin.geometry import (CameraIntrinsics, invert, look_at, make_transform, rotation_angle,
                                 rotation_from_axis_angle, rotation_from_quaternion, rotation_from_rpy)
from drake_twin.twin.align import (AlignConfig, AlignmentError, Observation, align_direct, align_two_stage,
                                   boxes_exclude_fn, covering_radius, rotation_distances, super_fibonacci_rotations)
from drake_twin.twin.render import MeshRenderer

POSITION_TOL = 0.005   # m
ANGLE_TOL = np.radians(5.0)
SCALE_TOL = 0.03
X_WC = look_at([0.45, -0.35, 0.5], [0.0, 0.0, 0.05])
INTRINSICS = CameraIntrinsics.from_fov_y(320, 240, np.radians(45.0))


def _normalised(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Unit scale in its own frame, like a generated mesh: centred box, largest extent 1."""
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    mesh.apply_scale(1.0 / np.max(mesh.extents))
    return mesh


def l_block() -> trimesh.Trimesh:
    """Three boxes in an asymmetric L-with-a-post: no proper rotation maps it to itself."""
    parts = [trimesh.creation.box((0.6, 0.2, 0.2)), trimesh.creation.box((0.2, 0.4, 0.2)),
             trimesh.creation.box((0.2, 0.2, 0.25))]
    parts[1].apply_translation((0.2, 0.3, 0.0))
    parts[2].apply_translation((-0.2, 0.0, 0.225))
    return _normalised(trimesh.util.concatenate(parts))


def mug() -> trimesh.Trimesh:
    """A closed cylinder with a torus handle set above mid-height (breaks the flip symmetry)."""
    body = trimesh.creation.cylinder(radius=0.4, height=1.0, sections=48)
    handle = trimesh.creation.torus(major_radius=0.25, minor_radius=0.06, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation((0.45, 0.0, 0.15))
    return _normalised(trimesh.util.concatenate([body, handle]))


def observe(mesh, X_WO, scale, rng, *, occluder=None, noise=0.001):
    """Observation of ``mesh`` at ``(X_WO, scale)``. ``occluder = (X_WB, size)`` adds a box
    (the gripper) in front; the mask then covers object and box, as a segmenter that
    cannot tell the held object from the fingers would return."""
    depth = MeshRenderer(mesh).render_depth(invert(X_WO) @ X_WC, INTRINSICS, scale=scale, near=0.05, far=3.0)
    mask = np.isfinite(depth)
    if occluder is not None:
        X_WB, size = occluder
        box_depth = MeshRenderer(trimesh.creation.box(size)).render_depth(invert(X_WB) @ X_WC, INTRINSICS,
                                                                          near=0.05, far=3.0)
        in_front = np.isfinite(box_depth) & ~(box_depth > depth)
        depth = np.where(in_front, box_depth, depth)
        mask |= in_front & (np.abs(box_depth - np.nanmedian(depth[mask])) < 0.1)
    depth = (depth + rng.normal(0.0, noise, depth.shape)).astype(np.float32)
    color = np.zeros((INTRINSICS.height, INTRINSICS.width, 3), np.uint8)
    return Observation(mask, CameraView(color, depth, CameraInfo(INTRINSICS, X_WC)))


def pose_errors(X_est, X_true):
    return (float(np.linalg.norm(X_est[:3, 3] - X_true[:3, 3])),
            rotation_angle(X_est[:3, :3].T @ X_true[:3, :3]))


@pytest.fixture(scope="module")
def meshes():
    return {"l_block": l_block(), "mug": mug()}


def _cases():
    rng = np.random.default_rng(7)
    cases = []
    for _ in range(2):  # the L block in arbitrary orientations
        cases.append(("l_block", make_transform(rotation_from_quaternion(rng.normal(size=4)), [0.02, -0.01, 0.08]),
                      float(rng.uniform(0.08, 0.15))))
    # the mug upright, tilted a little, handle in profile (visible: one right answer)
    cases.append(("mug", make_transform(rotation_from_rpy([0.2, -0.1, np.radians(52.0)]), [0.0, 0.02, 0.06]), 0.11))
    return cases


@pytest.mark.parametrize("name, X_WO, scale", _cases())
def test_two_stage_recovers_pose_and_scale(meshes, name, X_WO, scale):
    mesh = meshes[name]
    obs = observe(mesh, X_WO, scale, np.random.default_rng(1))
    result = align_two_stage(mesh, obs, AlignConfig(), rng=np.random.default_rng(2))
    # compare the bbox centres (the frame origin is the centre of the unit mesh's box)
    dp, da = pose_errors(result.X_WO, X_WO)
    assert np.isfinite([dp, da, result.scale, result.rmse]).all()
    assert dp < POSITION_TOL and da < ANGLE_TOL, (dp, np.degrees(da))
    assert abs(result.scale / scale - 1.0) < SCALE_TOL
    # the coarse stage alone lands within the 240-rotation grid's covering radius (~35 deg) of
    # the truth or, for the mug, of its half turn about the body's horizontal axis: its handle in
    # profile looks alike upside down in a 160x120 render, and the refinement's box-turn seeds
    # (180 deg about each axis) tell them apart (with local_top_k 3 the coarse stage ends on the
    # flip here, 180 deg off; the refined pose is within ANGLE_TOL above)
    radius = covering_radius(super_fibonacci_rotations(240), np.random.default_rng(0), samples=5000)
    alike = [X_WO] + ([X_WO @ make_transform(rotation_from_rpy([np.pi, 0.0, 0.0]))] if name == "mug" else [])
    assert min(pose_errors(result.X_WO_coarse, X)[1] for X in alike) < radius
    # 1 mm noise: inlier RMSE of a right registration is a few mm at most, nearly all points matched
    assert result.rmse < 0.004 and result.fitness > 0.9
    assert result.hypotheses_tried == 240 and result.X_GO is None


def test_polish_converges_only_the_selected_pose(meshes):
    """The selected pose's polish (``polish_rounds`` 1 more ICP round at half the voxel):
    off, the result is the best-scored hypothesis itself; on, the hypotheses are the same
    (a seed gives one result, and only the winner is polished) and the pose is closer to
    the truth. Measured on these three views: rotation error 0.37 / 0.37 / 0.69 deg ->
    0.27 / 0.27 / 0.40 (2 rounds: 0.24 / 0.29 / 0.38), position within 0.1 mm of the
    unpolished one; the bound (no case worse by more than 0.05 deg, the mean down by a
    quarter) leaves room for another platform's float rounding, while a round at an
    unchanged voxel would not meet it (0.22 / 0.42 / 0.80)."""
    errors = {0: [], 1: []}
    for name, X_WO, scale in _cases():
        obs = observe(meshes[name], X_WO, scale, np.random.default_rng(1))
        plain = align_two_stage(meshes[name], obs, AlignConfig(polish_rounds=0), rng=np.random.default_rng(2))
        polished = align_two_stage(meshes[name], obs, AlignConfig(), rng=np.random.default_rng(2))
        best = max(plain.hypotheses, key=lambda r: r[2])
        assert np.array_equal(plain.X_WO, best[0]) and plain.scale == best[1]
        assert all(np.array_equal(a[0], b[0]) and a[2] == b[2] for a, b in zip(plain.hypotheses, polished.hypotheses))
        for rounds, result in ((0, plain), (1, polished)):
            errors[rounds].append(np.degrees(pose_errors(result.X_WO, X_WO)[1]))
        assert pose_errors(polished.X_WO, X_WO)[0] < POSITION_TOL
    assert all(b < a + 0.05 for a, b in zip(errors[0], errors[1])), errors
    assert np.mean(errors[1]) < 0.75 * np.mean(errors[0]), errors


def test_polish_is_undone_when_it_lowers_the_selection_score(meshes):
    """``pipeline._polish`` from a pose 2 degrees and 4.5 mm off: kept when its selection
    score is at least the selected pose's (measured: score 0.70 -> 0.93, 2 -> 0.28 degrees,
    0.8 mm; the bound asks for half the angle), the selected pose returned unchanged when
    the score it must beat is higher (a slide along a near-symmetry lowers it)."""
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.pipeline import _polish, _selection_score
    from drake_twin.twin.align.refine import auto_voxel

    name, X_WO, scale = _cases()[0]
    mesh = meshes[name]
    obs = observe(mesh, X_WO, scale, np.random.default_rng(1)).validated()
    config = AlignConfig()
    crop = make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None)
    renderer = MeshRenderer(mesh)
    radius = float(np.linalg.norm(np.ptp(mesh.bounds, axis=0)) / 2)
    start = make_transform(rotation_from_axis_angle([0.3, 0.8, 0.5], np.radians(2.0)), [0.002, 0.0, 0.0]) @ X_WO
    score = _selection_score(renderer, crop, start, scale, radius, config)
    args = (renderer, crop, obs.p_WP, start, scale)
    rest = (radius, auto_voxel(obs.p_WP, config), config, np.random.default_rng(0), None, None, None)
    X, s = _polish(*args, score, *rest)
    assert _selection_score(renderer, crop, X, s, radius, config) >= score
    assert pose_errors(X, X_WO)[1] < 0.5 * pose_errors(start, X_WO)[1]
    X, s = _polish(*args, score + 10.0, *rest)
    assert X is start and s == scale


def test_direct_baseline_on_the_same_input(meshes):
    """Reported, not required to fail: the baseline's RANSAC + ICP result is self-consistent
    (inlier RMSE below the 2-voxel ICP threshold) and its scale is the bbox estimate,
    within 15 % here (a partial view's extents underestimate the hidden dimension)."""
    name, X_WO, scale = _cases()[2]
    obs = observe(meshes[name], X_WO, scale, np.random.default_rng(1))
    result = align_direct(meshes[name], obs, AlignConfig(), rng=np.random.default_rng(2))
    assert result.method == "direct" and np.isfinite(result.X_WO).all()
    assert 0.0 < result.rmse < 2 * 0.01 and 0.0 < result.fitness <= 1.0
    assert abs(result.scale / scale - 1.0) < 0.15


def test_a_second_view_tells_the_hidden_handle(meshes):
    """A mug seen with its handle behind the body is ambiguous from one view (measured:
    the one-view result is the 180-degree flip, 12 mm off, at this pose); turned 90 degrees
    about the vertical through its centre and seen again (``more_views``, as a held mug
    after the wrist turns), the handle shows, and the pose in the first view's world is
    found within the module's tolerances (measured 0.1 degrees, 1.1 mm, scale 0.995)."""
    from drake_twin.twin.align import MovedView

    mesh, scale = meshes["mug"], 0.1
    away = -X_WC[:2, 3]  # the handle (mesh +x) points away from the camera, hidden by the body
    X_WO = make_transform(rotation_from_axis_angle([0, 0, 1], np.arctan2(away[1], away[0]) + 0.3), [0, 0, scale / 2])
    c = X_WO[:3, 3]
    X_moved = make_transform(None, c) @ make_transform(rotation_from_axis_angle([0, 0, 1], np.pi / 2), -c)
    first = observe(mesh, X_WO, scale, np.random.default_rng(1))
    second = MovedView(observe(mesh, X_moved @ X_WO, scale, np.random.default_rng(2)), X_moved)
    result = align_two_stage(mesh, first, AlignConfig(), rng=np.random.default_rng(0), more_views=(second,))
    dp, da = pose_errors(result.X_WO, X_WO)
    assert dp < POSITION_TOL and da < ANGLE_TOL, (dp, np.degrees(da))
    assert abs(result.scale / scale - 1.0) < SCALE_TOL


def test_a_hidden_handle_is_reported_ambiguous_and_a_handle_in_view_is_not(meshes):
    """``AlignmentResult.selection_margin`` / ``ambiguous``: the mug with its handle behind
    the body (one view) leaves a materially different refined pose — the handle elsewhere
    behind the body, its surface > 10 % of the mesh's size from the chosen one's — scoring
    within ``ambiguity_margin`` (0.05) of the chosen one (measured 0.005); with the handle in profile the best
    different pose scores far lower (measured 0.137). The runner-up is that pose. ``part_hidden``:
    the chosen pose hides the handle in the first case (it shows none of it) and shows it in the
    second (measured 0.063 of its visible pixels, 30x ``hidden_part_fraction`` 0.002)."""
    mesh, scale = meshes["mug"], 0.1
    away = -X_WC[:2, 3]  # the handle (mesh +x) points away from the camera, hidden by the body
    hidden = make_transform(rotation_from_axis_angle([0, 0, 1], np.arctan2(away[1], away[0]) + 0.3), [0, 0, scale / 2])
    seen = make_transform(rotation_from_axis_angle([0, 0, 1], np.arctan2(away[1], away[0]) + np.pi / 2),
                          [0, 0, scale / 2])
    results = {name: align_two_stage(mesh, observe(mesh, X, scale, np.random.default_rng(1)), AlignConfig(),
                                     rng=np.random.default_rng(0)) for name, X in (("hidden", hidden), ("seen", seen))}
    assert results["hidden"].ambiguous and results["hidden"].selection_margin < 0.05
    assert not results["seen"].ambiguous and results["seen"].selection_margin > 0.1
    runner = results["hidden"]
    assert runner.X_WO_runner_up is not None and runner.scale_runner_up > 0
    assert results["hidden"].part_hidden and results["hidden"].part_shown <= 0.002, results["hidden"].part_shown
    assert not results["seen"].part_hidden and results["seen"].part_shown > 0.02, results["seen"].part_shown
    assert any(np.array_equal(runner.X_WO_runner_up, h[0]) for h in runner.hypotheses)
    with pytest.raises(ValueError, match="distinct_fraction must be > 0"):
        AlignConfig(distinct_fraction=0.0)


def test_the_bbox_scale_of_several_views_thins_the_denser_view():
    """``pipeline._bbox_scale``: with several views each view's observed cloud is thinned to
    the same ratio of observed to model points before the clouds' bbox ratio is taken. A
    close wrist camera returns ~30x the points of the base camera's image while the model's
    crops render alike counts in both: unthinned, the concatenated clouds' percentile extents
    compare mostly one view's observation with both views' model (on Table I's held mug the
    wrist camera's view took the scale to 0.77 of the truth and the alignment from 17 to 1 of
    20 trials). Here a box's whole top face seen by one view and a patch at its end by the
    other, 30x denser, the observed clouds 1.2x the model's: thinned, the factor is 1.2
    (within the 2-98 % extents' error of a few hundred points, ~2 %); unthinned it is the
    patch's extent against the face's. One view: the plain ratio."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.refine import bbox_scale_ratio

    rng = np.random.default_rng(0)

    def patch(lo, hi, n: int) -> np.ndarray:
        return rng.uniform(lo, hi, (n, 3))

    top = ([-0.05, -0.03, 0.02], [0.05, 0.03, 0.02])  # the 10 x 6 cm top face of a 4 cm high box
    end = ([0.03, -0.03, -0.02], [0.05, 0.03, 0.02])  # the last 2 cm of it, all sides
    model = [patch(*top, 800), patch(*end, 800)]
    observed = [1.2 * patch(*top, 200), 1.2 * patch(*end, 6000)]
    views = [P._View(None, None, None, observed[0]), P._View(None, None, np.eye(4), observed[1])]
    thinned = P._bbox_scale(model, views, np.concatenate(observed))
    assert abs(thinned - 1.2) < 0.03, thinned
    unthinned = bbox_scale_ratio(np.concatenate(model), np.concatenate(observed))
    assert unthinned < 1.0, unthinned  # the dense patch's extents against the face's and the patch's
    # views of alike densities keep every point: the plain ratio of the concatenated clouds
    alike = [P._View(None, None, None, observed[0]), P._View(None, None, np.eye(4), 1.2 * model[1][:200])]
    assert P._bbox_scale(model, alike, None) == bbox_scale_ratio(np.concatenate(model),
                                                                 np.concatenate([observed[0], 1.2 * model[1][:200]]))
    assert P._bbox_scale(model[:1], views[:1], observed[0]) == bbox_scale_ratio(model[0], observed[0])  # one view


def test_moved_view_needs_a_rigid_motion(meshes):
    from drake_twin.twin.align import MovedView

    obs = observe(meshes["mug"], make_transform(None, [0, 0, 0.05]), 0.1, np.random.default_rng(1))
    with pytest.raises(AlignmentError, match="rigid"):
        MovedView(obs, np.diag([2.0, 1.0, 1.0, 1.0]))


def test_grasped_object_with_gripper_excluded(meshes):
    mesh, scale = meshes["l_block"], 0.12
    X_WO = make_transform(rotation_from_rpy([0.3, 0.2, 0.4]), [0.0, 0.0, 0.1])
    # a finger-like box between the camera and the object, covering part of it
    toward_camera = X_WC[:3, 3] - X_WO[:3, 3]
    X_WG = make_transform(rotation_from_axis_angle([0, 0, 1], 0.3), X_WO[:3, 3] + 0.09 * toward_camera / np.linalg.norm(toward_camera) + [0.03, 0, 0])
    size = (0.02, 0.03, 0.08)
    obs = observe(mesh, X_WO, scale, np.random.default_rng(3), occluder=(X_WG, size))
    exclude = boxes_exclude_fn([(X_WG, size)], margin=0.005)
    result = align_two_stage(mesh, obs, AlignConfig(), rng=np.random.default_rng(4), exclude_fn=exclude, X_WG=X_WG)
    dp, da = pose_errors(result.X_WO, X_WO)
    assert dp < POSITION_TOL and da < ANGLE_TOL, (dp, np.degrees(da))
    assert abs(result.scale / scale - 1.0) < SCALE_TOL
    np.testing.assert_allclose(result.X_GO, invert(X_WG) @ result.X_WO, atol=1e-12)  # composition, float error only
    dp_G, da_G = pose_errors(result.X_GO, invert(X_WG) @ X_WO)
    assert dp_G < POSITION_TOL and da_G < ANGLE_TOL  # a rigid change of frame keeps the errors


def test_renderer_scale_equals_a_scaled_mesh(meshes):
    """Rendering the unit mesh with ``scale`` must match rendering the scaled mesh: the
    same geometry, so equal up to depth-buffer quantisation (< 0.1 mm at 0.6 m)."""
    X_OC = invert(make_transform(rotation_from_rpy([0.4, 0.1, -0.3]), [0.0, 0.0, 0.0])) @ X_WC
    scaled = meshes["mug"].copy()
    scaled.apply_scale(0.1)
    a = MeshRenderer(meshes["mug"]).render_depth(X_OC, INTRINSICS, scale=0.1, near=0.05, far=3.0)
    b = MeshRenderer(scaled).render_depth(X_OC, INTRINSICS, near=0.05, far=3.0)
    both = np.isfinite(a) & np.isfinite(b)
    assert np.count_nonzero(np.isfinite(a) ^ np.isfinite(b)) <= 0.01 * both.sum()  # silhouette edge pixels only
    assert both.sum() > 500 and np.abs(a[both] - b[both]).max() < 1e-4


def test_renderer_takes_a_thin_depth_range_far_away():
    """A registration outlier once put a 4 cm twin 130 m from the camera: its clipping range
    (+-3 object radii) is 1e-4 of the distance, and a depth range shrunk by a relative factor
    turned inside out (a Table II trial crashed). The depth range is now shrunk by a fraction of
    the clipping span, so any near < far renders."""
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    X_OC = make_transform(None, [0.0, 0.0, -130.0])  # camera 130 m from the box's centre, along +z
    # +-5 mm about its near face at 129 m: 7.7e-5 of the distance (the old near x 1.0001 >
    # far x 0.9999 here)
    depth = MeshRenderer(box).render_depth(X_OC, INTRINSICS, near=128.995, far=129.005)
    # the 2 m face spans ~4.5 px at 129 m (f ~290 px): seen, at its depth within the 1 cm
    # range's quantisation
    seen = np.isfinite(depth)
    assert seen.sum() >= 9 and np.all(np.abs(depth[seen] - 129.0) < 0.005), (seen.sum(), depth[seen])


def test_super_fibonacci_covers_so3():
    R = super_fibonacci_rotations(240)
    assert np.allclose(np.einsum("nij,nkj->nik", R, R), np.eye(3), atol=1e-9)  # proper rotations
    # near-uniform: every rotation within 40 deg of the set (uniform 240: ~35 deg), no two closer than 8 deg
    assert covering_radius(R, np.random.default_rng(0), samples=5000) < np.radians(40.0)
    d = rotation_distances(R, R) + np.eye(len(R)) * 10
    assert d.min() > np.radians(8.0)


def test_boxes_exclude_fn_marks_points_inside():
    X_WB = make_transform(rotation_from_axis_angle([0, 0, 1], np.pi / 4), [1.0, 0.0, 0.0])
    is_robot = boxes_exclude_fn([(X_WB, (0.2, 0.1, 0.1))])
    p = np.array([[1.0, 0.0, 0.0], [1.06, 0.06, 0.0], [1.06, -0.06, 0.0], [1.0, 0.0, 0.06]])
    # (1.06, 0.06) lies along the box's 0.2 m axis (rotated 45 deg): inside; (1.06, -0.06) across it: outside
    assert is_robot(p).tolist() == [True, True, False, False]


def test_bad_inputs_raise_clear_errors(meshes):
    name, X_WO, scale = _cases()[0]
    obs = observe(meshes[name], X_WO, scale, np.random.default_rng(1))
    rng = np.random.default_rng(0)
    with pytest.raises(AlignmentError, match="mask is empty"):
        align_two_stage(meshes[name], Observation(np.zeros_like(obs.mask), obs.view), rng=rng)
    with pytest.raises(AlignmentError, match="mask is 160x120 but depth is 320x240"):
        align_two_stage(meshes[name], Observation(np.ones((120, 160), bool), obs.view), rng=rng)
    empty = trimesh.Trimesh(vertices=np.eye(3), faces=np.zeros((0, 3), int))
    for align in (align_two_stage, align_direct):
        with pytest.raises(AlignmentError, match="no faces"):
            align(empty, obs, rng=rng)
    with pytest.raises(ConfigError, match="unknown key 'num_rotation'"):
        load_config(AlignConfig, "num_rotation: 10")
    with pytest.raises(ConfigError, match="Valid choices: 'dinov2', 'offline'"):
        load_config(AlignConfig, "features: clip")
    with pytest.raises(ConfigError, match=r"polish_voxel in \(0, 1\] of the registration voxel, got 2, 1.5"):
        load_config(AlignConfig, "{polish_rounds: 2, polish_voxel: 1.5}")


def test_dinov2_configured_without_torch_or_weights_fails_clearly(meshes, tmp_path):
    name, X_WO, scale = _cases()[0]
    obs = observe(meshes[name], X_WO, scale, np.random.default_rng(1))
    missing = tmp_path / "dinov2_vits14.pt"
    config = load_config(AlignConfig, f"features: dinov2\ndinov2_weights: {missing}")
    with pytest.raises(AdapterUnavailableError, match="pip install torch==2.13.0|do not exist") as info:
        align_two_stage(meshes[name], obs, config, rng=np.random.default_rng(0))
    assert str(missing) in str(info.value)
    with pytest.raises(AdapterUnavailableError, match="no weights path"):
        align_two_stage(meshes[name], obs, load_config(AlignConfig, "features: dinov2"), rng=np.random.default_rng(0))


def _flip_prone_mug_pose():
    """Case 2 of the seeded mug set measured in benchmarks/results/alignment.md: refining
    only the best coarse hypothesis (refine_hypotheses=1, no flips) returns the mug
    turned 180 degrees (10.7 mm, 180.0 deg)."""
    rng = np.random.default_rng(11)
    for _ in range(3):
        X = make_transform(rotation_from_rpy([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                                              rng.uniform(-np.pi, np.pi)]), [0.0, 0.02, 0.06])
    return X


def test_flip_hypotheses_fix_the_mug_flip(meshes):
    X_WO = _flip_prone_mug_pose()
    obs = observe(meshes["mug"], X_WO, 0.11, np.random.default_rng(102))
    result = align_two_stage(meshes["mug"], obs, AlignConfig(), rng=np.random.default_rng(202))
    dp, da = pose_errors(result.X_WO, X_WO)
    assert dp < POSITION_TOL and da < ANGLE_TOL, (dp, np.degrees(da))  # same bounds as above
    with pytest.raises(ConfigError, match="refine_hypotheses must be >= 1"):
        load_config(AlignConfig, "refine_hypotheses: 0")
    with pytest.raises(ConfigError, match="refine_keep >= 1"):
        load_config(AlignConfig, "refine_keep: 0")
    with pytest.raises(ConfigError, match="free_space_weight, selection_color_weight and selection_print_weight "
                                          "must be >= 0"):
        load_config(AlignConfig, "free_space_weight: -0.5")
    with pytest.raises(ConfigError, match="selection_print_weight must be >= 0, got 0.5, 0.5, -1.0"):
        load_config(AlignConfig, "selection_print_weight: -1.0")


# --- selection among refined hypotheses (drake_twin/twin/align/select.py) ---------------

BRICK = np.array([0.524, 0.777, 0.510]) / 0.777  # the YCB foam brick's proportions, unit largest extent


def printed_brick() -> trimesh.Trimesh:
    """A unit box with the foam brick's near-square long-axis section (52.4 x 51.0 mm) and
    three dark holes printed on its +z face, uniform red elsewhere: geometry alone cannot
    tell it from its 90-degree turn about y, the print can."""
    from PIL import Image

    half = BRICK / 2.0
    size = 256
    image = np.zeros((size, 3 * size, 3), np.uint8)
    image[:] = (150, 30, 40)
    u, v = np.meshgrid(np.arange(size), np.arange(size))
    for cy in (0.25, 0.5, 0.75):  # the +z face's tile is the left third of the atlas
        image[:, :size][(u - 0.5 * size) ** 2 + (v - cy * size) ** 2 < (0.09 * size) ** 2] = (20, 5, 5)
    vertices, faces, uv = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            a, b = [k for k in range(3) if k != axis]
            corners = []
            for s_a, s_b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[a], p[b] = sign * half[axis], s_a * half[a], s_b * half[b]
                corners.append(p)
            tile = 0 if (axis == 2 and sign > 0) else 1 + (axis + (sign < 0)) % 2
            # v-up texture coordinates; the +z tile maps a (x) across and b (y) up its third
            uv += [((tile + (s_a + 1) / 2) / 3.0, (s_b + 1) / 2) for s_a, s_b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            n0 = len(vertices)
            vertices += corners
            outward = np.cross(corners[1] - corners[0], corners[2] - corners[0]) @ (np.eye(3)[axis] * sign) > 0
            quad = [(n0, n0 + 1, n0 + 2), (n0, n0 + 2, n0 + 3)]
            faces += quad if outward else [f[::-1] for f in quad]
    visual = trimesh.visual.TextureVisuals(uv=np.array(uv), image=Image.fromarray(image))
    return trimesh.Trimesh(np.array(vertices), np.array(faces), visual=visual, process=False)


def observe_colored(mesh, X_WO, scale, rng, *, noise=0.001):
    """Like :func:`observe`, with the mesh's colours in the image, brightened (x 1.4 + 15):
    the camera's lights are not the renderer's."""
    renderer = MeshRenderer(mesh)
    X_OC = invert(X_WO) @ X_WC
    depth = renderer.render_depth(X_OC, INTRINSICS, scale=scale, near=0.05, far=3.0)
    color = renderer.render_color(X_OC, INTRINSICS, scale=scale, near=0.05, far=3.0)
    color = np.clip(1.4 * color.astype(float) + 15.0, 0, 255).astype(np.uint8)
    depth = (depth + rng.normal(0.0, noise, depth.shape)).astype(np.float32)
    return Observation(np.isfinite(depth), CameraView(color, depth, CameraInfo(INTRINSICS, X_WC)))


def test_box_turn_seeds_turn_about_the_box_centre():
    from drake_twin.twin.align.select import box_turn_seeds

    X_WO = make_transform(rotation_from_rpy([0.3, -0.2, 1.0]), [0.1, 0.2, 0.3])
    center_O, scale = np.array([0.05, -0.1, 0.02]), 0.2
    seeds = box_turn_seeds(X_WO, scale, center_O)
    assert len(seeds) == 9 and len(box_turn_seeds(X_WO, scale, center_O, quarter=False)) == 3
    c_W = X_WO[:3, :3] @ (scale * center_O) + X_WO[:3, 3]
    angles = sorted(rotation_angle(X_WO[:3, :3].T @ X[:3, :3]) for X in seeds)
    for X in seeds:  # exact algebra: the box centre stays put (float error only)
        np.testing.assert_allclose(X[:3, :3] @ (scale * center_O) + X[:3, 3], c_W, atol=1e-12)
    np.testing.assert_allclose(angles, [np.pi / 2] * 6 + [np.pi] * 3, atol=1e-9)


def test_view_score_penalises_free_space_not_occlusion(meshes):
    """A render pushed 3 cm toward the camera lies in front of the observed surface (free-space
    violation: nearly all its pixels); the same render behind an observed occluder is not
    penalised for the occluded pixels."""
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.coarse import score_depth
    from drake_twin.twin.align.select import view_score

    mesh, scale = meshes["l_block"], 0.12
    X_WO = make_transform(rotation_from_rpy([0.3, 0.2, 0.4]), [0.0, 0.0, 0.1])
    obs = observe(mesh, X_WO, scale, np.random.default_rng(3), noise=0.0).validated()
    crop = make_crop(obs, obs.p_WP, (160, 120), 1.5, None)
    renderer = MeshRenderer(mesh)
    config = AlignConfig()

    def render(X):
        return renderer.render_depth(invert(invert(crop.X_WV) @ X), crop.intrinsics, scale=scale, near=0.05, far=3.0)

    right = view_score(render(X_WO), crop, config)
    toward = X_WC[:3, 3] - X_WO[:3, 3]
    X_near = make_transform(X_WO[:3, :3], X_WO[:3, 3] + 0.03 * toward / np.linalg.norm(toward))
    near = view_score(render(X_near), crop, config)
    near_blind = view_score(render(X_near), crop, AlignConfig(free_space_weight=0.0))
    # noise-free truth: the crop resamples the image by nearest pixel, so its edges are blocky
    # (measured 0.90); 0.85 still far above any wrong pose here
    assert right > 0.85
    # 3 cm in front: the residual saturates and most rendered pixels violate free space
    # (measured 0.46 = 0.92 of the 0.5 weight; > 0.8 of them)
    assert near_blind - near > 0.8 * config.free_space_weight and near < right - 0.5
    # an occluder 5 cm in front hides the right half of the object (no longer in the mask):
    # the rendered pixels behind it are occluded, not wrong, so the score stays within 0.05
    # of the unoccluded one (a visibility-blind IoU would halve)
    cols = np.nonzero(crop.mask.any(axis=0))[0]
    hidden = np.zeros_like(crop.mask)
    hidden[:, (cols.min() + cols.max()) // 2:] = True
    occluded = dataclasses.replace(crop, mask=crop.mask & ~hidden,
                                   depth=np.where(hidden & crop.mask, crop.depth - 0.05, crop.depth))
    assert abs(view_score(render(X_WO), occluded, config) - right) < 0.05
    # the coarse stage's score made visibility-blind (coarse_occlusion off; its default is aware now): measured 0.45
    assert score_depth(render(X_WO), occluded, AlignConfig(coarse_occlusion=False)) < right - 0.3


def test_color_rejects_the_quarter_turned_brick():
    """The foam brick's failure: geometry scores the brick and its 90-degree turn about the
    long axis alike; the colour term (holes printed on one face) picks the truth."""
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.pipeline import _selection_score
    from drake_twin.twin.align.select import turned, view_score

    mesh, scale = printed_brick(), 0.0777
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, 0.6]), [0.0, 0.0, scale * BRICK[2] / 2])
    obs = observe_colored(mesh, X_WO, scale, np.random.default_rng(5)).validated()
    config = AlignConfig()
    crop = make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None)
    renderer = MeshRenderer(mesh)
    radius = float(np.linalg.norm(BRICK) / 2)
    X_turned = turned(X_WO, scale, np.zeros(3), [0.0, 1.0, 0.0], np.pi / 2)

    def depth(X):
        return renderer.render_depth(invert(invert(crop.X_WV) @ X), crop.intrinsics, scale=scale, near=0.05, far=3.0)

    # geometry: the turn moves the surface by 1.4 mm of 52 mm: scores within 0.05 (IoU of a few edge pixels)
    assert abs(view_score(depth(X_WO), crop, config) - view_score(depth(X_turned), crop, config)) < 0.05
    right = _selection_score(renderer, crop, X_WO, scale, radius, config)
    wrong = _selection_score(renderer, crop, X_turned, scale, radius, config)
    # the holes correlate on the right pose only: measured 1.14 vs 0.92 at selection_color_weight 0.5
    # (geometry 0.90 vs 0.91; the texture agreements differ by ~0.44): a margin > 0.15 is the colour's
    assert right - wrong > 0.15, (right, wrong)
    result = align_two_stage(mesh, observe_colored(mesh, X_WO, scale, np.random.default_rng(5)), config,
                             rng=np.random.default_rng(6))
    X_sym = [X_WO @ make_transform(rotation_from_axis_angle(axis, np.pi)) for axis in np.eye(3)] + [X_WO]
    dp, da = min((pose_errors(result.X_WO, X) for X in X_sym), key=lambda e: e[1])  # the box's half turns
    assert dp < POSITION_TOL and da < ANGLE_TOL, (dp, np.degrees(da))


def test_refined_flips_bring_the_printed_face_into_the_set():
    """``pipeline._refined_flips``: the printed brick's right pose turned 180 degrees about x
    (holes on the hidden bottom face: the same geometry, so a first round can end there) is
    the only refined pose; its half turns about the three box axes are screened and the
    best refined once, and the best must have the holes up (its z axis within 3 degrees of
    the truth's and its centre within 3 mm: one ICP round on a 1 mm-noise view; the print's
    row of holes looks the same turned 180 degrees about z) and score above the hidden-print member by
    more than 0.1 (the print's agreement, hue + half the grey print, at weight 0.5; geometry
    alone within 0.05, as the quarter-turn test above measures; measured 1.3 mm, 0.2 degrees,
    1.27 against 0.90)."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.refine import TargetCloud, auto_voxel
    from drake_twin.twin.align.select import TextureSampler, turned

    mesh, scale = printed_brick(), 0.0777
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, 0.6]), [0.0, 0.0, scale * BRICK[2] / 2])
    obs = observe_colored(mesh, X_WO, scale, np.random.default_rng(5)).validated()
    config = dataclasses.replace(AlignConfig(), refine_rounds=1)
    views = [P._View(make_crop(obs, obs.p_WP, config.render_size, config.crop_margin, None),
                     make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None))]
    renderer, sampler = MeshRenderer(mesh), TextureSampler(mesh)
    radius = float(np.linalg.norm(BRICK) / 2)
    hidden = turned(X_WO, scale, np.zeros(3), [1.0, 0.0, 0.0], np.pi)
    judge = P._judge(renderer, views, hidden, scale, radius, config, sampler)
    found = P._refined_flips(renderer, views, TargetCloud(obs.p_WP), [(hidden, scale, judge)], [0, 1, 2], np.zeros(3),
                             radius, auto_voxel(obs.p_WP, config), config, np.random.default_rng(0), sampler)
    assert len(found) == config.refined_flips
    X, s, score = max(found, key=lambda r: r[2])
    dp, _ = pose_errors(X, X_WO)
    up = np.degrees(np.arccos(np.clip(X[:3, 2] @ X_WO[:3, 2], -1.0, 1.0)))
    assert dp < 0.003 and up < 3.0, (dp, up)
    assert score - judge > 0.1, (score, judge)
    with pytest.raises(ValueError, match="refined_flips must be >= 0"):
        AlignConfig(refined_flips=-1)


def test_half_turn_axes_are_a_boxs_three_and_none_of_an_l_block():
    """``spin.half_turn_axes``: which half turns ``_refined_flips`` tries. The brick maps onto
    itself turned 180 degrees about each box axis (residual ~1 x the sampling's spacing);
    the asymmetric L-block about none (no proper rotation maps it to itself)."""
    from drake_twin.twin.align.spin import half_turn_axes

    for mesh, expected in ((trimesh.creation.box(BRICK), [0, 1, 2]), (l_block(), [])):
        points = np.asarray(trimesh.sample.sample_surface(mesh, 3000, seed=0)[0])
        lo, hi = mesh.bounds
        assert half_turn_axes(points, (lo + hi) / 2, tolerance=2.0) == expected
