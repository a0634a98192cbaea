"""Turns about a near-symmetry axis (drake_twin/twin/align/spin.py) and their use as the
two-stage alignment's last search.

Synthetic meshes: a mug (a 48-gon cylinder with a box handle), a box, and a
textured cylinder whose side is red on one quarter and blue elsewhere, observed by
MeshRenderer from a 320x240 camera with 1 mm depth noise (tests/textured_views.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from drake_twin.geometry import make_transform, rotation_angle, rotation_from_rpy
from drake_twin.twin.align import AlignConfig, Observation, align_two_stage
from drake_twin.twin.align.prefilter import surface_samples
from drake_twin.twin.align.spin import (SymmetryAxis, asymmetric_faces, fine_turn, spin_about, spin_search,
                                        symmetry_axes)
from textured_views import observe as observe_textured

RADIUS, HEIGHT = 0.35, 0.8  # unit mesh of the mug's body


def mug() -> trimesh.Trimesh:
    body = trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=48)
    handle = trimesh.creation.box([0.25, 0.08, 0.5], transform=make_transform(np.eye(3), [RADIUS + 0.1, 0.0, 0.0]))
    return trimesh.util.concatenate([body, handle])


def _axes_of(mesh):
    lo, hi = np.asarray(mesh.bounds)
    points = surface_samples(mesh, 3000, np.random.default_rng(0))[0]
    return symmetry_axes(points, (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2), tolerance=2.0), (lo + hi) / 2


def test_the_mug_has_one_near_symmetry_axis_through_its_body():
    axes, center = _axes_of(mug())
    assert [tuple(a.axis_O) for a in axes] == [(0.0, 0.0, 1.0)], axes
    # the handle pulls the box centre 0.12 off the body's axis (x); the fitted line passes
    # within the lattice step (0.05 x the 0.63 half-diagonal / 1 = 0.03) of the axis
    assert abs(center[0]) > 0.1
    assert np.linalg.norm(axes[0].point_O[:2]) < 0.035, axes[0].point_O
    # the handle is a tenth of the surface: the 75 % quantile stays on the body (measured 1.1)
    assert axes[0].residual < 1.5


def test_boxes_have_no_near_symmetry_axis_and_a_cylinder_one():
    # a box's 45-degree turns move its corners: every axis measured >= 3.6 on Table I's boxes
    assert _axes_of(trimesh.creation.box([1.0, 0.6, 0.45]))[0] == []
    # a square section is not a continuous symmetry either (the quarter turns are the box seeds')
    assert _axes_of(trimesh.creation.box([0.5, 0.5, 1.0]))[0] == []
    axes, _ = _axes_of(trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64))
    assert [tuple(a.axis_O) for a in axes] == [(0.0, 0.0, 1.0)]


def test_spin_about_keeps_the_axis_line_in_place():
    axis = SymmetryAxis(np.array([0.0, 0.0, 1.0]), np.array([0.1, -0.2, 0.0]), 1.0)
    X_WO = make_transform(rotation_from_rpy([0.3, -0.2, 1.0]), [0.4, 0.1, 0.2])
    scale = 0.1
    X = spin_about(X_WO, scale, axis, 1.2)
    for z in (0.0, 0.5):  # two points of the line, in the unit mesh's frame
        p_O = np.array([0.1, -0.2, z])
        np.testing.assert_allclose(X[:3, :3] @ (scale * p_O) + X[:3, 3], X_WO[:3, :3] @ (scale * p_O) + X_WO[:3, 3],
                                   atol=1e-12)
    # and it turns by the angle about that line (exact up to rounding)
    assert rotation_angle(X_WO[:3, :3].T @ X[:3, :3]) == pytest.approx(1.2, abs=1e-9)


def test_spin_search_keeps_the_best_local_maxima():
    axis = SymmetryAxis(np.array([0.0, 0.0, 1.0]), np.zeros(3), 1.0)
    X_WO = np.eye(4)

    def score(X):  # peaks at 90 deg (1.0) and 225 deg (0.6); the base (0 deg) is not a result
        angle = np.arctan2(X[1, 0], X[0, 0]) % (2 * np.pi)
        return max(np.cos(angle - np.pi / 2), 0.6 * np.cos(angle - 1.25 * np.pi))

    turns = spin_search(score, X_WO, 1.0, axis, 24, 3)
    angles = [np.degrees(np.arctan2(X[1, 0], X[0, 0])) % 360 for X, _ in turns]
    # 15-degree steps: both peaks lie on the lattice; their shoulders are not kept; a third
    # local maximum (the two lobes' crossing) may follow them
    assert angles[:2] == pytest.approx([90.0, 225.0], abs=1e-6)
    assert [s for _, s in turns][:2] == pytest.approx([1.0, 0.6], abs=1e-9)
    assert len(turns) <= 3


# ---- the two-stage alignment with the spin: a cylinder told apart by its print ----

SCALE = 0.12


def banded_cylinder(sections: int = 48) -> trimesh.Trimesh:
    """A closed cylinder (radius 0.35, height 0.8) whose side is red over the quarter turn
    0-90 deg about z and blue elsewhere, the top cap yellow and the bottom one blue (with
    equal caps, the upside-down flip turned a quarter would show the same print); the
    seam's vertices are duplicated so the texture does not smear across it."""
    from PIL import Image

    image = np.zeros((8, 64, 3), np.uint8)
    image[:, :16] = (200, 40, 40)
    image[:, 16:] = (40, 40, 200)
    image[6:, :32] = (200, 190, 30)  # the caps' corners of the atlas: top
    image[6:, 32:] = (40, 40, 200)   # bottom: blue (a hue the top and the band correlate against)
    angles = 2 * np.pi * np.arange(sections + 1) / sections
    ring = np.column_stack([RADIUS * np.cos(angles), RADIUS * np.sin(angles)])
    bottom = np.column_stack([ring, np.full(sections + 1, -HEIGHT / 2)])
    top = np.column_stack([ring, np.full(sections + 1, HEIGHT / 2)])
    u = np.clip(np.arange(sections + 1) / sections, 0.001, 0.999)
    vertices = np.vstack([bottom, top, bottom, top, [[0, 0, -HEIGHT / 2], [0, 0, HEIGHT / 2]]])
    n = sections + 1
    bottom_uv, top_uv = [0.75, 0.05], [0.25, 0.05]  # v = 0.05: the image's bottom rows
    uv = np.vstack([np.column_stack([u, np.full(n, 0.4)]), np.column_stack([u, np.full(n, 0.6)]),
                    np.tile([bottom_uv], (n, 1)), np.tile([top_uv], (n, 1)), [bottom_uv, top_uv]])
    faces = []
    for k in range(sections):
        faces += [(k, k + 1, n + k + 1), (k, n + k + 1, n + k)]  # side, outward
        faces += [(4 * n, 2 * n + k + 1, 2 * n + k), (4 * n + 1, 3 * n + k, 3 * n + k + 1)]  # caps
    visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
    return trimesh.Trimesh(vertices, np.array(faces), visual=visual, process=False)


def observe(mesh, X_WO, rng) -> Observation:
    return observe_textured(mesh, X_WO, rng, SCALE)


def _yaw_error(X_a, X_b) -> float:
    """Angle (rad) between two poses of the cylinder, its upside-down flip included as a
    different pose (the caps look alike, the band does not)."""
    return rotation_angle(X_a[:3, :3].T @ X_b[:3, :3])


@pytest.mark.parametrize("yaw", [-0.9, -2.0])  # the red quarter in view (camera at -38 deg)
def test_the_spin_finds_the_turn_the_print_shows(yaw):
    mesh = banded_cylinder()
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, yaw]), [0.0, 0.0, SCALE * HEIGHT / 2])
    obs = observe(mesh, X_WO, np.random.default_rng(5))
    result = align_two_stage(mesh, obs, AlignConfig(), rng=np.random.default_rng(6))
    # 15-degree turns, the best one ICP-refined (ICP cannot turn a cylinder): the error is at
    # most half a step (7.5 deg) plus the tilt ICP leaves (< 1 deg on 1 mm noise)
    assert _yaw_error(result.X_WO, X_WO) < np.radians(9.0), np.degrees(_yaw_error(result.X_WO, X_WO))
    assert np.linalg.norm(result.X_WO[:3, 3] - X_WO[:3, 3]) < 0.005


def test_bad_axis_spin_settings_are_clear_errors():
    with pytest.raises(ValueError, match="axis_spin_steps must be 0"):
        AlignConfig(axis_spin_steps=1)
    with pytest.raises(ValueError, match="axis_spin_tolerance >= 1"):
        AlignConfig(axis_spin_tolerance=0.5)
    with pytest.raises(ValueError, match="axis_spin_screen_iterations >= 1"):
        AlignConfig(axis_spin_screen_iterations=0)
    with pytest.raises(ValueError, match="axis_spin_screen >= 0"):
        AlignConfig(axis_spin_screen=-1)
    assert dataclasses.replace(AlignConfig(), axis_spin_steps=0).axis_spin_steps == 0


def _seen_mug():
    """The synthetic mug (scale 0.12) standing turned 0.9 rad, handle in view, depth-observed
    with 1 mm noise: ``(mesh, scale, X_WO, observation, config, [the pipeline's view of it])``."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.coarse import make_crop
    from test_align import observe as observe_depth

    mesh, scale = mug(), 0.12
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, 0.9]), [0.0, 0.0, scale * HEIGHT / 2])
    obs = observe_depth(mesh, X_WO, scale, np.random.default_rng(4)).validated()
    config = AlignConfig()
    views = [P._View(make_crop(obs, obs.p_WP, config.render_size, config.crop_margin, None),
                     make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None))]
    return mesh, scale, X_WO, obs, config, views


def test_the_screen_ranks_turns_by_their_refined_score():
    """``pipeline._screen_turns``: turns of the synthetic mug about its body axis (handle in
    view) come back unchanged — the cheap refinement only ranks them — with the two 15
    degrees either side of the truth first: their cheap ICP brings them within ~2 degrees
    (measured 2.1 / 0.7; coarse-crop scores after it 0.93, the 90 / 180 degree turns 0.76 / 0.73)."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.refine import TargetCloud, auto_voxel
    from drake_twin.twin.render import MeshRenderer

    mesh, scale, X_WO, obs, config, views = _seen_mug()
    lo, hi = mesh.bounds
    radius_O = float(np.linalg.norm(hi - lo) / 2)
    (axis,), _ = _axes_of(mesh)
    angles = np.radians([90.0, 180.0, 15.0, 270.0, -15.0])
    turns = [(spin_about(X_WO, scale, axis, a), scale) for a in angles]
    ranked = P._screen_turns(MeshRenderer(mesh), views, TargetCloud(obs.p_WP), turns, radius_O,
                             auto_voxel(obs.p_WP, config), config, np.random.default_rng(0), None)
    assert len(ranked) == len(turns)
    order = [next(k for k, (X, _) in enumerate(turns) if np.array_equal(X, X_r)) for X_r, _ in ranked]
    assert sorted(order) == list(range(len(turns)))  # every turn back, unchanged
    assert set(order[:2]) == {2, 4}, np.degrees(angles[order])  # the near ones lead
    assert all(s == scale for _, s in ranked)


def test_the_box_turn_screen_ranks_the_turn_back_to_the_truth_first():
    """``turn_screen_keep``: the box-turn seeds are ranked by ``pipeline._screen_turns`` and
    only the best are fully refined. The synthetic mug's coarse pose upside down (the
    truth turned 180 degrees about x): of the 10 seeds about its two box axes that are not
    its body axis, the 180-degree turn about x is the truth itself and must come first
    (the 180-degree turn about y is the mug upright with its handle on the far side); in
    the pipeline (spin off: 15 seeds about all three axes) ``turn_screen_keep`` 3 leaves 12
    unrefined, and both find the pose within 5 degrees."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.refine import TargetCloud, auto_voxel
    from drake_twin.twin.align.select import box_turn_seeds, turned
    from drake_twin.twin.render import MeshRenderer

    mesh, scale, X_WO, obs, config, views = _seen_mug()
    lo, hi = mesh.bounds
    center_O, radius_O = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    upside_down = turned(X_WO, scale, center_O, np.array([1.0, 0.0, 0.0]), np.pi)
    seeds = box_turn_seeds(upside_down, scale, center_O, steps=6, axes=(0, 1))
    assert len(seeds) == 10
    ranked = P._screen_turns(MeshRenderer(mesh), views, TargetCloud(obs.p_WP), [(X, scale) for X in seeds], radius_O,
                             auto_voxel(obs.p_WP, config), config, np.random.default_rng(0), None)
    assert len(ranked) == 10
    errors = [np.degrees(rotation_angle(X[:3, :3].T @ X_WO[:3, :3])) for X, _ in ranked]
    assert errors[0] < 1e-6, errors  # the seed back to the truth, unchanged
    assert min(errors[1:]) > 50.0, errors  # the others are 60-180 degree turns of it

    # the refined starts, spin off: the coarse candidates + the seeds about all three box axes (15)
    base = dataclasses.replace(config, axis_spin_steps=0, turn_screen_keep=0)
    full = align_two_stage(mesh, obs, base, rng=np.random.default_rng(0))
    screened = align_two_stage(mesh, obs, dataclasses.replace(base, turn_screen_keep=3), rng=np.random.default_rng(0))
    assert len(full.hypotheses) - len(screened.hypotheses) == 15 - 3
    for result in (full, screened):
        assert np.degrees(rotation_angle(result.X_WO[:3, :3].T @ X_WO[:3, :3])) < 5.0
    with pytest.raises(ValueError, match="turn_screen_keep must be >= 0"):
        AlignConfig(turn_screen_keep=-1)


def test_the_spins_of_two_families_are_screened_and_refined_together():
    """``pipeline._axis_spins`` pools the turns of every family it spins before the screen:
    two refined starts of the synthetic mug (handle in view) — upside down (listed with the
    higher score, so it is spun first) and upright 60 degrees off about its body axis (the
    right family) — give ``axis_spin_keep`` refined poses in all, not that many per family,
    and the best of them is the truth within 3 degrees: the right family's turns outrank
    the flipped one's in the pool (measured 0.08 deg). ``axis_spin_top_k`` 2 spins both (the
    default, 1, spins the best family only)."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.refine import TargetCloud, auto_voxel
    from drake_twin.twin.align.select import turned
    from drake_twin.twin.render import MeshRenderer

    mesh, scale, X_WO, obs, config, views = _seen_mug()
    lo, hi = mesh.bounds
    center_O, radius_O = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    (axis,), _ = _axes_of(mesh)
    upside_down = turned(X_WO, scale, center_O, np.array([1.0, 0.0, 0.0]), np.pi)
    refined = [(upside_down, scale, 0.9), (spin_about(X_WO, scale, axis, np.radians(60.0)), scale, 0.5)]
    config = dataclasses.replace(config, axis_spin_top_k=2)
    found = P._axis_spins(MeshRenderer(mesh), views, TargetCloud(obs.p_WP), refined, [axis], radius_O,
                          auto_voxel(obs.p_WP, config), config, np.random.default_rng(0), None)
    assert len(found) == config.axis_spin_keep == 3
    X_best = max(found, key=lambda r: r[2])[0]
    error = np.degrees(rotation_angle(X_best[:3, :3].T @ X_WO[:3, :3]))
    assert error < 3.0, error


def test_fine_turn_finds_a_peak_between_the_steps():
    """``spin.fine_turn``: a unimodal score peaked 6.3 degrees about the axis is found within
    a quarter step (2.5-degree steps: the grid's best is 7.5, its half step 6.25; measured
    0.05 deg off), from 2 x 4 + 2 scores; a pose already at the peak comes back itself."""
    axis = SymmetryAxis(np.array([0.0, 0.0, 1.0]), np.array([0.05, 0.0, 0.0]), 1.0)
    X_WO = make_transform(rotation_from_rpy([0.2, 0.1, 0.4]), [0.3, 0.0, 0.1])
    peak, calls = np.radians(6.3), []

    def score(X):
        calls.append(X)
        return -rotation_angle(X_WO[:3, :3].T @ X[:3, :3] @ rotation_from_rpy([0.0, 0.0, -peak]))

    best, value = fine_turn(score, X_WO, 0.1, [axis], np.radians(2.5), 4, score(X_WO))
    assert len(calls) == 1 + 2 * 4 + 2
    assert np.degrees(-value) < 2.5 / 4, np.degrees(-value)
    assert np.degrees(rotation_angle(X_WO[:3, :3].T @ best[:3, :3])) == pytest.approx(6.25, abs=1e-6)
    at_peak = spin_about(X_WO, 0.1, axis, peak)
    best, value = fine_turn(score, at_peak, 0.1, [axis], np.radians(2.5), 4, score(at_peak))
    assert best is at_peak and value == pytest.approx(0.0, abs=1e-7)


def _turning_mug():
    """:func:`_seen_mug` with what the fine turns take: ``(mesh, scale, X_WO, config, views,
    radius_O, axis, renderer, 3000 surface samples)``."""
    from drake_twin.twin.render import MeshRenderer

    mesh, scale, X_WO, _, config, views = _seen_mug()
    lo, hi = mesh.bounds
    (axis,), _ = _axes_of(mesh)
    points_O = surface_samples(mesh, 3000, np.random.default_rng(0))[0]
    return mesh, scale, X_WO, config, views, float(np.linalg.norm(hi - lo) / 2), axis, MeshRenderer(mesh), points_O


def test_the_fine_turns_bring_a_pose_left_off_about_the_axis_back():
    """``pipeline._fine_turns`` on the synthetic mug (handle in view): the best refined pose,
    8 degrees off about the body axis, is turned back within 1.5 degrees (turns of 2.5, then
    1.25 degrees: a quarter step from the score's peak, which the handle's silhouette puts at
    the truth — measured 0.5 deg) and scores higher; a pose 90 degrees round (its handle's
    surface lies apart, a family of its own) is turned too, uphill, but by 11.25 degrees at
    most (four steps and a half: it climbs that far towards the truth), and with
    ``fine_turn_top_k`` 0 nothing moves. Ungated (``fine_turns_when_hidden`` false): by default
    a pose that shows its handle is not turned (the next test)."""
    from drake_twin.twin.align import pipeline as P

    mesh, scale, X_WO, config, views, radius_O, axis, renderer, points_O = _turning_mug()
    points_O = points_O[:1000]
    refined = [(X, scale, P._judge(renderer, views, X, scale, radius_O, config))
               for X in (spin_about(X_WO, scale, axis, np.radians(a)) for a in (8.0, 90.0))]
    on = dataclasses.replace(config, fine_turn_top_k=3, fine_turns_when_hidden=False)
    found = P._fine_turns(renderer, views, refined, [axis], points_O, radius_O, on, None, None, None)
    assert len(found) == 2 and found[0][2] > refined[0][2]
    errors = [np.degrees(rotation_angle(X[:3, :3].T @ X_WO[:3, :3])) for X, _, _ in found]
    assert errors[0] < 1.5, errors
    assert errors[1] >= 90.0 - 4 * 2.5 - 1.25 - 1e-6, errors  # a fine turn reaches 11.25 deg at most (measured)
    off = dataclasses.replace(on, fine_turn_top_k=0)
    unmoved = P._fine_turns(renderer, views, refined, [axis], points_O, radius_O, off, None, None, None)
    assert all(a[0] is b[0] for a, b in zip(unmoved, refined))


def test_the_asymmetric_part_of_the_mug_is_its_handle():
    """``spin.asymmetric_faces`` on the synthetic mug cut into small triangles (as a generated
    mesh is): every face more than 0.1 x the half-diagonal (0.063) beyond the body's radius —
    the handle's outer part, whose quarter turns land in empty space — is flagged, and no face
    of the body (centroid within 0.01 of its radius: its quarter turns land on itself); the
    handle's root, nearer the body than that, may go either way. A cylinder has no such part."""
    mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mug().vertices, mug().faces, max_edge=0.05))
    (axis,), _ = _axes_of(mesh)
    lo, hi = np.asarray(mesh.bounds)
    radius_O = float(np.linalg.norm(hi - lo) / 2)
    points = surface_samples(mesh, 3000, np.random.default_rng(0))[0]
    flagged = asymmetric_faces(mesh.triangles_center, points, axis, 0.1 * radius_O)
    r = np.linalg.norm(mesh.triangles_center[:, :2] - axis.point_O[:2], axis=1)
    far, body = r > RADIUS + 0.1 * radius_O + 0.01, r < RADIUS + 0.01
    assert far.sum() > 100 and flagged[far].all(), (far.sum(), flagged[far].mean())
    assert not flagged[body].any(), flagged[body].sum()
    cylinder = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    (c_axis,), _ = _axes_of(cylinder)
    c_points = surface_samples(cylinder, 3000, np.random.default_rng(0))[0]
    assert not asymmetric_faces(cylinder.triangles_center, c_points, c_axis, 0.1 * 0.58).any()


def test_the_fine_turns_wait_for_a_pose_that_hides_its_handle():
    """``fine_turns_when_hidden``: the fine turns run only when the best refined pose shows
    (almost) none of the asymmetric part. The synthetic mug 8 degrees off with its handle in
    view (it shows 0.07 of its pixels from the handle, measured) is left as it is at 0.002;
    the truth turned a quarter round, handle behind the body from this camera (it shows
    none), is turned; with no asymmetric part at all (``None``) nothing is turned."""
    from drake_twin.twin.align import pipeline as P

    mesh, scale, X_WO, config, views, radius_O, axis, renderer, points_O = _turning_mug()
    handle = asymmetric_faces(mesh.triangles_center, points_O, axis, 0.1 * radius_O)
    gated = config  # the default: fine_turn_top_k 3, gated at hidden_part_fraction 0.002
    assert (gated.fine_turn_top_k, gated.fine_turns_when_hidden, gated.hidden_part_fraction) == (3, True, 0.002)
    off = spin_about(X_WO, scale, axis, np.radians(8.0))
    behind = spin_about(X_WO, scale, axis, np.pi / 2)
    shown = [P._shown_fraction(renderer, views[0], X, scale, radius_O, handle, config) for X in (off, behind)]
    assert 0.02 < shown[0] and shown[1] == 0.0, shown
    in_view = [(off, scale, P._judge(renderer, views, off, scale, radius_O, config))]
    kept = P._fine_turns(renderer, views, in_view, [axis], points_O[:1000], radius_O, gated, None, None, None, handle)
    assert kept[0][0] is off
    hidden = [(behind, scale, P._judge(renderer, views, behind, scale, radius_O, config))]
    turned_ = P._fine_turns(renderer, views, hidden, [axis], points_O[:1000], radius_O, gated, None, None, None, handle)
    assert turned_[0][0] is not behind and turned_[0][2] > hidden[0][2]
    none = P._fine_turns(renderer, views, hidden, [axis], points_O[:1000], radius_O, gated, None, None, None, None)
    assert none[0][0] is behind


def test_bad_fine_turn_settings_are_clear_errors():
    with pytest.raises(ValueError, match="fine_turn_top_k must be >= 0"):
        AlignConfig(fine_turn_top_k=-1)
    with pytest.raises(ValueError, match="fine_turn_step_deg > 0"):
        AlignConfig(fine_turn_step_deg=0.0)
    with pytest.raises(ValueError, match="fine_turn_steps >= 1"):
        AlignConfig(fine_turn_steps=0)
    with pytest.raises(ValueError, match=r"hidden_part_fraction must be in \[0, 1\)"):
        AlignConfig(hidden_part_fraction=1.0)
    with pytest.raises(ValueError, match="asymmetric_distance > 0"):
        AlignConfig(asymmetric_distance=0.0)
