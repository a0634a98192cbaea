"""Coarse-stage pieces for held (partly occluded) objects: the occlusion-aware coarse score
and pre-filter (``AlignConfig.coarse_occlusion``) and the spin hypotheses
(``AlignConfig.spin_hypotheses``).

Observations are synthetic, as in tests/test_align.py: a known unit-scale mesh rendered by
MeshRenderer from a 320x240 camera, resampled into the 160x120 crop camera.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_twin.geometry import invert, make_transform, rotation_angle, rotation_from_axis_angle, rotation_from_rpy
from drake_twin.twin.align import AlignConfig
from drake_twin.twin.align.coarse import _spin_search, crop_points, make_crop, occluded_pixels, score_depth
from drake_twin.twin.align.prefilter import _splat_scores_reference, splat_scores, surface_samples
from drake_twin.twin.render import MeshRenderer
from test_align import l_block, observe

SCALE = 0.12


@pytest.fixture(scope="module")
def scene():
    """The L block at a known pose, its crop, renderer, and the crop with the right half of
    the object hidden behind a surface 5 cm nearer (an arm link: not the object, not excluded)."""
    mesh = l_block()
    X_WO = make_transform(rotation_from_rpy([0.3, 0.2, 0.4]), [0.0, 0.0, 0.1])
    obs = observe(mesh, X_WO, SCALE, np.random.default_rng(3), noise=0.0).validated()
    crop = make_crop(obs, obs.p_WP, (160, 120), 1.5, None)
    cols = np.nonzero(crop.mask.any(axis=0))[0]
    hidden = np.zeros_like(crop.mask)
    hidden[:, (cols.min() + cols.max()) // 2:] = True
    occluded = dataclasses.replace(crop, mask=crop.mask & ~hidden,
                                   depth=np.where(hidden & crop.mask, crop.depth - 0.05, crop.depth))
    return mesh, X_WO, crop, occluded, MeshRenderer(mesh)


def _render(renderer, crop, X_WO):
    return renderer.render_depth(invert(invert(crop.X_WV) @ X_WO), crop.intrinsics, scale=SCALE, near=0.05, far=3.0)


def test_coarse_occlusion_keeps_the_hidden_part_out_of_the_score(scene):
    mesh, X_WO, crop, occluded, renderer = scene
    depth = _render(renderer, crop, X_WO)
    on, off = AlignConfig(coarse_occlusion=True), AlignConfig(coarse_occlusion=False)
    right = score_depth(depth, crop, on)
    # unoccluded, the flag changes nothing: no rendered pixel lies behind a non-object surface
    # (exactly equal: the same pixels are compared)
    assert score_depth(depth, crop, off) == right and not occluded_pixels(depth, crop, on).any()
    # noise-free truth: blocky nearest-pixel crop edges keep it below 1 (measured ~0.9)
    assert right > 0.85
    # half the object behind a nearer surface: those rendered pixels are occluded, not wrong,
    # so the score stays within 0.05 of the unoccluded one; the blind score loses the hidden
    # half's IoU (measured ~0.45 lower; > 0.3 is far outside the visible half's pixel noise)
    assert abs(score_depth(depth, occluded, on) - right) < 0.05
    assert score_depth(depth, occluded, off) < right - 0.3
    # a model pushed 8 cm toward the camera, in front of the 5 cm nearer surface, is NOT
    # occluded: it lies in front of what was seen
    toward = crop.X_WV[:3, 3] - X_WO[:3, 3]
    X_near = make_transform(X_WO[:3, :3], X_WO[:3, 3] + 0.08 * toward / np.linalg.norm(toward))
    assert not occluded_pixels(_render(renderer, crop, X_near), occluded, on).any()


def test_prefilter_occlusion_matches_its_reference_and_ranks_the_truth_first(scene):
    """The fast pre-filter and its float64 reference agree with the occlusion term too. The
    term takes rendered, not-observed pixels behind a nearer surface out of the IoU's union
    and, as the rendered search does, out of the area + centroid correction: the hidden half
    no longer drags the hypothesis's centroid and scale, so the true rotation scores best."""
    mesh, X_WO, crop, occluded, _ = scene
    config = AlignConfig(coarse_occlusion=True)
    samples = surface_samples(mesh, 6000, np.random.default_rng(0))
    X_VO = invert(crop.X_WV) @ X_WO
    rng = np.random.default_rng(1)
    rotations = np.stack([X_VO[:3, :3]] + [rotation_from_axis_angle(rng.normal(size=3), rng.uniform(0.3, 3.0))
                                           @ X_VO[:3, :3] for _ in range(9)])
    p_VO = np.repeat(X_VO[None, :3, 3], len(rotations), axis=0)
    m_o = crop_points(occluded, occluded.depth, observed=True).mean(axis=0)
    fast = splat_scores(samples, rotations, occluded, p_VO, SCALE, m_o, config)
    reference = _splat_scores_reference(samples, rotations, occluded, p_VO, SCALE, m_o, config)
    # float32 vs float64: a few pixel assignments differ (2 % of the score range)
    np.testing.assert_allclose(fast, reference, atol=0.02)
    blind = splat_scores(samples, rotations, occluded, p_VO, SCALE, m_o,
                         dataclasses.replace(config, coarse_occlusion=False))
    # the true rotation (index 0): measured 0.728 with the term, 0.090 without (its hidden
    # half pulled the centroid correction behind the plate); first of the 10 by >= 0.1
    # (measured margin 0.42 over the next)
    assert fast[0] > blind[0] + 0.3, (fast[0], blind[0])
    assert fast[0] > np.max(fast[1:]) + 0.1, fast


def test_spin_search_turns_about_the_box_axes_through_the_centre():
    """Every spin hypothesis is a base pose turned k 360/n deg about one of O's axes with the
    box centre where it was (exact algebra: float error only); the best turned copy gets the
    local search."""
    center_O = np.array([0.05, -0.1, 0.02])
    X_VO = make_transform(rotation_from_rpy([0.3, -0.2, 1.0]), [0.01, 0.02, 0.5])
    tried = []

    def evaluate(R_VO, p_VO, s, corrections):
        tried.append(make_transform(R_VO, p_VO))
        return -rotation_angle(R_VO.T @ X_VO[:3, :3] @ rotation_from_axis_angle([0, 1, 0], np.pi / 2)), \
            make_transform(R_VO, p_VO), s, 1

    poses, scales, scores = [X_VO], [0.2], [0.5]
    config = AlignConfig(spin_hypotheses=4, spin_top_k=1, spin_local_top_k=1)
    renders = _spin_search(evaluate, poses, scales, scores, center_O, 0.2, config, [])
    spins = tried[:9]
    assert len(poses) == 1 + 9 and renders >= 9  # 3 axes x 3 turns, then local-search renders
    c_V = X_VO[:3, :3] @ (0.2 * center_O) + X_VO[:3, 3]
    angles = sorted(rotation_angle(X_VO[:3, :3].T @ X[:3, :3]) for X in spins)
    np.testing.assert_allclose(angles, [np.pi / 2] * 6 + [np.pi] * 3, atol=1e-9)
    for X in spins:
        np.testing.assert_allclose(X[:3, :3] @ (0.2 * center_O) + X[:3, 3], c_V, atol=1e-12)
    # the scoring favours the +90 deg turn about y, which the spins contain exactly: it wins
    assert max(scores[1:]) == pytest.approx(0.0, abs=1e-9)


def test_spin_config_errors():
    with pytest.raises(ValueError, match="spin_hypotheses"):
        AlignConfig(spin_hypotheses=1)
    with pytest.raises(ValueError, match="spin_top_k"):
        AlignConfig(spin_hypotheses=8, spin_top_k=0)
