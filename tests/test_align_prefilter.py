"""drake_twin.twin.align.prefilter: the point-splat pre-filter of the coarse stage."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import (CameraIntrinsics, invert, look_at, make_transform, rotation_from_axis_angle,
                                 transform_points)
from drake_twin.twin.align import AlignConfig, Observation, make_crop, super_fibonacci_rotations
from drake_twin.errors import DrakeTwinError
from drake_twin.twin.align.coarse import COARSE_RENDER_FACES, _angle, _render, coarse_search
from drake_twin.twin.align.prefilter import _contract, _splat, _splat_scores_reference, splat_scores, surface_samples
from drake_twin.twin.render import MeshRenderer

K = CameraIntrinsics(320, 240, 300.0, 300.0, 159.5, 119.5)


@pytest.fixture(scope="module")
def scene():
    """An L-shaped block (no symmetry), unit extent, seen at scale 0.12 from 0.6 m; subdivided
    to 1536 faces, so a 1000-face render copy is a real decimation."""
    mesh = trimesh.util.concatenate([trimesh.creation.box((1.0, 0.4, 0.3)),
                                     trimesh.creation.box((0.3, 0.8, 0.3), transform=make_transform(None, [0.35, 0.4, 0]))])
    mesh = trimesh.Trimesh(mesh.vertices - mesh.bounds.mean(axis=0), mesh.faces)
    mesh = mesh.subdivide().subdivide().subdivide()
    renderer = MeshRenderer(mesh)
    X_WC = look_at([0.6, 0.2, 0.4], [0.0, 0.0, 0.0])
    X_WO = make_transform(rotation_from_axis_angle([0.2, 1.0, 0.4], 2.0))
    depth = renderer.render_depth(invert(X_WO) @ X_WC, K, scale=0.12)
    obs = Observation(np.isfinite(depth), CameraView(np.zeros((240, 320, 3), np.uint8), depth, CameraInfo(K, X_WC)))
    obs = obs.validated()
    crop = make_crop(obs, obs.p_WP, (160, 120), 1.5, None)
    return mesh, renderer, crop, X_WO


def test_splat_depth_matches_the_render(scene):
    mesh, renderer, crop, X_WO = scene
    X_VO = invert(crop.X_WV) @ X_WO
    rendered = _render(renderer, crop, X_VO, 0.12, 1.0)
    p_O, n_O = surface_samples(mesh, 20000, np.random.default_rng(0))
    Ki = crop.intrinsics
    P = transform_points(X_VO, 0.12 * p_O)[None]
    zbuf = _splat(P, (n_O @ X_VO[:3, :3].T)[None], (Ki.fx, Ki.fy, Ki.cx, Ki.cy), Ki.width, Ki.height)[0]
    both = np.isfinite(rendered) & np.isfinite(zbuf)
    # splats cover most of the silhouette (pin-holes and rim pixels differ: >= 85 %) ...
    assert np.count_nonzero(both) >= 0.85 * np.count_nonzero(np.isfinite(rendered))
    # ... near the rendered depth: the z-buffer keeps the nearest of several samples per pixel,
    # biased towards the camera by up to one pixel's depth gradient (a pixel is ~1.2 mm here,
    # faces ~45 deg to the view): measured median 1.8 mm, mean -1.1 mm
    assert np.median(np.abs(zbuf[both] - rendered[both])) < 2.5e-3


def test_prefilter_ranks_the_true_rotation_near_the_top(scene):
    mesh, renderer, crop, X_WO = scene
    R_VO_true = (invert(crop.X_WV) @ X_WO)[:3, :3]
    rotations = np.concatenate([super_fibonacci_rotations(240), R_VO_true[None]])
    m_o = crop.points_V(crop.depth, crop.mask & np.isfinite(crop.depth)).mean(axis=0)
    ray = m_o / np.linalg.norm(m_o)
    p_VO = m_o + ray * 0.5 * 0.12 - rotations @ np.zeros(3)  # the coarse stage's placement (centre_O = 0)
    scores = splat_scores(surface_samples(mesh, 6000, np.random.default_rng(1)), rotations, crop, p_VO, 0.12, m_o,
                          AlignConfig())
    rank = int(np.count_nonzero(scores > scores[-1]))
    # the true rotation must survive the default cut (prefilter_top_k = 24 of 241); measured rank 0
    assert rank < 5, rank


def test_prefilter_config_is_checked():
    with pytest.raises(ValueError, match="prefilter_top_k must be >= 0"):
        AlignConfig(prefilter_top_k=-1)
    with pytest.raises(ValueError, match="prefilter_points >= 100"):
        AlignConfig(prefilter_points=10)


def _placement(crop, rotations, scale, center_O, radius_O):
    """The coarse stage's initial placement of every hypothesis (see coarse_search)."""
    m_o = crop.points_V(crop.depth, crop.mask & np.isfinite(crop.depth)).mean(axis=0)
    ray = m_o / np.linalg.norm(m_o)
    return m_o + ray * 0.5 * scale * radius_O - rotations @ (scale * center_O), m_o


def test_fast_prefilter_matches_the_reference_formulation(scene):
    mesh, _, crop, _ = scene
    rotations = super_fibonacci_rotations(240)
    p_VO, m_o = _placement(crop, rotations, 0.12, np.zeros(3), 1.0)
    samples = surface_samples(mesh, 6000, np.random.default_rng(2))
    fast = splat_scores(samples, rotations, crop, p_VO, 0.12, m_o, AlignConfig())
    reference = _splat_scores_reference(samples, rotations, crop, p_VO, 0.12, m_o, AlignConfig())
    assert np.all(np.isfinite(fast)) and np.all(np.isfinite(reference))
    # float32 instead of float64 moves a handful of samples across a pixel border (a
    # pixel is ~1/2000 of the silhouette here): scores agree to 1e-2, measured max 2.4e-3
    # on the benchmark meshes and 3e-6 here
    np.testing.assert_allclose(fast, reference, atol=1e-2)
    assert int(np.argmax(fast)) == int(np.argmax(reference))
    # the hypotheses that get rendered: at most 2 of the 24 may swap at the cut (measured 0)
    top = lambda s: set(np.argsort(-s, kind="stable")[:24].tolist())  # noqa: E731
    assert len(top(fast) & top(reference)) >= 22


def test_contract_is_the_matrix_product():
    rng = np.random.default_rng(3)
    A, x = rng.normal(size=(5, 4, 3)), rng.normal(size=(3, 7))
    # three multiply-adds against BLAS: equal to float64 rounding
    np.testing.assert_allclose(_contract(A, x), A @ x, rtol=0, atol=1e-12)


def test_fast_coarse_search_picks_the_reference_rotation(scene):
    mesh, renderer, crop, X_WO = scene
    rotations = super_fibonacci_rotations(240)
    samples = surface_samples(mesh, 6000, np.random.default_rng(4))
    # three step halvings (finest step ~1.7 deg), the depth the tolerances below are set for (with
    # two the result lands 7 deg off here)
    config = AlignConfig(local_iterations=3)
    radius_O = float(np.linalg.norm(np.ptp(mesh.bounds, axis=0)) / 2.0)  # the mesh is centred on its box
    runs = {ref: coarse_search(renderer, rotations, crop, 0.12, np.zeros(3), radius_O, config,
                               samples=samples, reference=ref) for ref in (True, False)}
    fast, reference = runs[False], runs[True]
    lod = coarse_search(renderer, rotations, crop, 0.12, np.zeros(3), radius_O, config, samples=samples,
                        render_faces=1000)
    # the 1000-face render copy of a box-like shape changes nothing (measured 1e-6 deg)
    assert _angle(lod.X_WO[:3, :3], reference.X_WO[:3, :3]) < np.radians(4.0)
    R_true = X_WO[:3, :3]
    # the fast path skips moves back to where the search came from and stops a search that
    # reaches an earlier one's optimum: the result may end up to one finest local step
    # (~1.7 deg) elsewhere on the same hill; 4 deg allows two such steps (measured here:
    # the same rotation to 1e-6 deg, 334 vs 372 renders; 0-2.2 deg on benchmark observations)
    assert _angle(fast.X_WO[:3, :3], reference.X_WO[:3, :3]) < np.radians(4.0)
    # and both found the truth (grid spacing ~27 deg, local search to ~2 deg: measured 2.05 deg)
    assert _angle(fast.X_WO[:3, :3], R_true) < np.radians(6.0)
    assert _angle(reference.X_WO[:3, :3], R_true) < np.radians(6.0)
    assert abs(fast.scale - reference.scale) < 0.02 * reference.scale  # same hill: same area match (2 %)
    assert fast.score >= reference.score - 0.02                         # same optimum up to a final step
    assert fast.renders < reference.renders                              # the point of the fast path


def test_simplified_renderer_sees_the_same_object(scene):
    mesh, renderer, crop, X_WO = scene
    small = renderer.simplified(1000)
    assert small is not renderer and len(mesh.faces) > 1000 >= small.faces
    assert renderer.simplified(COARSE_RENDER_FACES) is renderer  # already small enough: no copy
    assert renderer.simplified(1000) is small                    # built once
    X_VO = invert(crop.X_WV) @ X_WO
    full, lod = _render(renderer, crop, X_VO, 0.12, 1.0), _render(small, crop, X_VO, 0.12, 1.0)
    seen_full, seen_lod = np.isfinite(full), np.isfinite(lod)
    # a decimated box keeps its planes: silhouettes differ by rim pixels only (IoU >= 0.97;
    # measured 1.0) and depths by far less than a pixel's footprint (~1.2 mm; measured 0)
    assert np.count_nonzero(seen_full & seen_lod) >= 0.97 * np.count_nonzero(seen_full | seen_lod)
    both = seen_full & seen_lod
    assert np.median(np.abs(full[both] - lod[both])) < 1e-3


def test_simplified_rejects_a_bad_face_count(scene):
    _, renderer, _, _ = scene
    with pytest.raises(DrakeTwinError, match="max_faces must be an integer >= 4"):
        renderer.simplified(2)


def test_vectorised_rotation_set_equals_the_per_quaternion_formula():
    from drake_twin.geometry import rotation_from_quaternion
    from drake_twin.twin.align.rotations import _rotations_from_quaternions

    q = np.random.default_rng(5).normal(size=(50, 4))
    expected = np.stack([rotation_from_quaternion(qi) for qi in q])
    # the same arithmetic, row-wise instead of one quaternion at a time: float64 rounding
    np.testing.assert_allclose(_rotations_from_quaternions(q), expected, rtol=0, atol=1e-14)
    with pytest.raises(DrakeTwinError, match="finite, non-zero norm"):
        _rotations_from_quaternions(np.zeros((2, 4)))


def test_prefilter_ranks_a_hollow_cup_like_the_renders():
    """The area + centroid correction uses the samples a render would show: a cup's inner
    wall faces the camera but is hidden behind its outer wall, and a centroid of every facing
    sample placed the hypothesis too deep (Table I's held mug: rank correlation with the
    rendered scores 0.08, its best rendered hypothesis pre-filter rank 198 of 240)."""
    from scipy.stats import spearmanr

    from drake_twin.twin.align.coarse import _evaluate

    wall = trimesh.creation.annulus(r_min=0.40, r_max=0.5, height=1.0, sections=48)
    bottom = trimesh.creation.cylinder(radius=0.45, height=0.1, sections=48, transform=make_transform(None, [0, 0, -0.45]))
    handle = trimesh.creation.box((0.12, 0.3, 0.6), transform=make_transform(None, [0, 0.6, 0]))
    mesh = trimesh.util.concatenate([wall, bottom, handle]).subdivide()
    mesh = trimesh.Trimesh(mesh.vertices - mesh.bounds.mean(axis=0), mesh.faces)
    renderer, config, rotations = MeshRenderer(mesh), AlignConfig(), super_fibonacci_rotations(240)
    radius = float(np.linalg.norm(mesh.extents) / 2)
    samples = surface_samples(mesh, 6000, np.random.default_rng(1))
    correlations = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        X_WC = look_at([0.5, 0.3, 0.45], [0.0, 0.0, 0.0])
        X_WO = make_transform(rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0, np.pi)))
        depth = renderer.render_depth(invert(X_WO) @ X_WC, K, scale=0.1)
        obs = Observation(np.isfinite(depth), CameraView(np.zeros((240, 320, 3), np.uint8), depth,
                                                         CameraInfo(K, X_WC))).validated()
        crop = make_crop(obs, obs.p_WP, (160, 120), 1.5, None)
        p_VO, m_o = _placement(crop, rotations, 0.1, np.zeros(3), radius)
        A_o = np.count_nonzero(crop.mask & ~crop.ignore)
        rendered = [_evaluate(renderer, crop, R, p, 0.1, radius, m_o, A_o, 1, config)[0] for R, p in zip(rotations, p_VO)]
        splats = splat_scores(samples, rotations, crop, p_VO, 0.1, m_o, config)
        correlations.append(spearmanr(splats, rendered).correlation)
    # mean Spearman correlation over 6 random poses: measured 0.455 (0.11-0.71); with the
    # centroid of every facing sample 0.221. 0.35 leaves room for pixel-rounding differences
    # and still fails the old formulation.
    assert np.mean(correlations) > 0.35, correlations


def test_prefilter_keeps_given_scales(scene):
    """``splat_scores(scales=)``: each hypothesis at its own scale, moved but not rescaled by
    the correction (a held object's scale from the gripper opening). At the true scale the
    true rotation ranks near the top of the grid at that scale (measured 0), and at half
    the scale it scores far lower (measured 0.78 -> 0.09): the default path's area
    correction would have grown it back by 1.4."""
    mesh, _, crop, X_WO = scene
    R_VO_true = (invert(crop.X_WV) @ X_WO)[:3, :3]
    rotations = np.concatenate([super_fibonacci_rotations(240), R_VO_true[None], R_VO_true[None]])
    p_VO, m_o = _placement(crop, rotations, 0.12, np.zeros(3), 1.0)
    scales = np.full(len(rotations), 0.12)
    scales[-1] = 0.06
    samples = surface_samples(mesh, 6000, np.random.default_rng(1))
    scores = splat_scores(samples, rotations, crop, p_VO, 0.12, m_o, AlignConfig(), scales=scales)
    assert int(np.count_nonzero(scores[:-1] > scores[-2])) < 5
    assert scores[-2] > scores[-1] + 0.5, scores[-2:]
