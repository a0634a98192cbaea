"""The grasp-contact prior of held objects (drake_twin/twin/align/contact.py), its use in the
coarse stage (coarse._contact_search) and the builder's hand-over of the grasp.

A synthetic 60 x 40 x 80 mm box between pads 60 mm apart: its faces lie exactly on the pad
faces, and area samples lie on those faces, so a right pose has residual 0 to float error
(1e-9 m), and every wrong one has a residual known in closed form.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from drake_twin.episode import RobotState
from drake_twin.geometry import invert, make_transform, rotation_from_axis_angle, rotation_from_rpy
from drake_twin.sim.robot import PadGeometry
from drake_twin.twin import TwinError, grasp_contact
from drake_twin.twin.align import AlignConfig, AlignmentError, GraspContact, contact_residual, contact_residuals
from drake_twin.twin.align.coarse import _contact_search
from drake_twin.twin.align.contact import centre_between_pads, contact_turns, grasp_scaled, grasp_scaled_many

FLOAT_TOL = 1e-9  # m: the face samples lie on the pad faces up to float rounding
PAD = PadGeometry(depth=0.044, width=0.024, thickness=0.016, closing_axis_in_tool=(1.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def box():
    """Unit-scale box samples (the model frame O at the box centre) and a grasp whose pads
    touch its two 60 mm-apart faces: O's x along the closing axis."""
    mesh = trimesh.creation.box((0.06, 0.04, 0.08))
    points, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    X_WT = make_transform(rotation_from_rpy([0.4, -0.2, 1.0]), [0.3, 0.1, 0.2])
    grasp = GraspContact.from_tool(X_WT, 0.06, PAD)
    R_PO = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # O's x = P's y (closing)
    X_WO = grasp.X_WP @ make_transform(R_PO, [0.0, 0.0, 0.01])
    return np.asarray(points), grasp, X_WO


def test_right_pose_touches_both_pads(box):
    points, grasp, X_WO = box
    assert contact_residual(points, X_WO, 1.0, grasp) == pytest.approx(0.0, abs=FLOAT_TOL)


def test_turns_about_the_closing_axis_keep_contact(box):
    points, grasp, X_WO = box
    # the object may turn about the line between the pads and still touch both
    R = rotation_from_axis_angle(grasp.X_WP[:3, 1], 0.7)
    X = X_WO.copy()
    X[:3, :3] = R @ X_WO[:3, :3]
    X[:3, 3] = grasp.X_WP[:3, 3] + R @ (X_WO[:3, 3] - grasp.X_WP[:3, 3])
    assert contact_residual(points, X, 1.0, grasp) == pytest.approx(0.0, abs=FLOAT_TOL)


def test_wrong_poses_cost_their_distance(box):
    points, grasp, X_WO = box
    # a quarter turn about the approach axis: the 40 mm side between 60 mm-apart pads, 10 mm gap each side
    turned = X_WO @ make_transform(rotation_from_axis_angle([0, 0, 1], np.pi / 2))
    assert contact_residual(points, turned, 1.0, grasp) == pytest.approx(0.020, abs=FLOAT_TOL)
    # 5 mm off-centre along the closing axis: 5 mm into one pad, 5 mm short of the other
    shifted = make_transform(None, 0.005 * grasp.X_WP[:3, 1]) @ X_WO
    assert contact_residual(points, shifted, 1.0, grasp) == pytest.approx(0.010, abs=FLOAT_TOL)
    # 10 % too large: 3 mm into each pad
    assert contact_residual(points, X_WO, 1.1, grasp) == pytest.approx(0.006, abs=FLOAT_TOL)
    # pulled 20 cm out of the gripper along the approach axis: nothing between the pads
    away = make_transform(None, 0.2 * grasp.X_WP[:3, 2]) @ X_WO
    assert contact_residual(points, away, 1.0, grasp) == pytest.approx(grasp.width, abs=FLOAT_TOL)


def test_batch_matches_single_and_centring_removes_the_offset(box):
    points, grasp, X_WO = box
    poses = np.stack([make_transform(None, d * grasp.X_WP[:3, 1]) @ X_WO for d in (-0.004, 0.0, 0.007)])
    single = [contact_residual(points, X, 1.0, grasp) for X in poses]
    np.testing.assert_allclose(contact_residuals(points, poses, 1.0, grasp), single, atol=FLOAT_TOL)  # same arithmetic
    centred = centre_between_pads(points, poses, 1.0, grasp)
    np.testing.assert_allclose(contact_residuals(points, centred, 1.0, grasp), 0.0, atol=FLOAT_TOL)
    np.testing.assert_allclose(centred[:, :3, 3], np.broadcast_to(X_WO[:3, 3], (3, 3)), atol=FLOAT_TOL)


def test_grasp_scaled_recovers_the_scale_the_opening_measures(box):
    """The right rotation at 0.7 x the true scale, 3 mm off along the closing axis: the
    opening (60 mm across the 60 mm face) gives back scale 1 and the centred pose, to float
    error, whatever the starting scale (the footprint is found again at each step); the
    box's centre kept in the pads' plane. A quarter turn (the 40 mm side between the pads)
    is given the scale 1.5 that would make that side 60 mm."""
    points, grasp, X_WO = box
    center_O = np.zeros(3)
    shrunk = X_WO.copy()
    shrunk[:3, 3] += 0.003 * grasp.X_WP[:3, 1]
    for start in (0.7, 1.3):
        X, scale = grasp_scaled(points, shrunk, start, center_O, grasp)
        assert scale == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(X, X_WO, atol=1e-9)
    turned = X_WO @ make_transform(rotation_from_axis_angle([0, 0, 1], np.pi / 2))
    assert grasp_scaled(points, turned, 1.0, center_O, grasp)[1] == pytest.approx(1.5, abs=1e-9)
    away = X_WO.copy()
    away[:3, 3] += 0.5 * grasp.X_WP[:3, 2]  # half a metre along the approach axis: nothing between the pads
    assert grasp_scaled(points, away, 1.0, center_O, grasp) is None
    with pytest.raises(ValueError, match="grasp_scale_tolerance must be >= 0"):
        AlignConfig(grasp_scale_tolerance=-0.1)


def test_grasp_scaled_many_is_grasp_scaled_per_pose(box):
    """The batch version (the coarse stage's whole grid at once) gives each pose what
    :func:`grasp_scaled` gives it (to rounding: measured bit-equal), and a pose with
    nothing between the pads back unchanged with ``ok`` False."""
    points, grasp, X_WO = box
    rng = np.random.default_rng(1)
    poses = [X_WO @ make_transform(rotation_from_rpy(rng.normal(0.0, 0.4, 3)), rng.normal(0.0, 0.004, 3))
             for _ in range(8)]
    away = X_WO.copy()
    away[:3, 3] += 0.5 * grasp.X_WP[:3, 2]
    poses.append(away)
    X, s, ok = grasp_scaled_many(points, np.stack(poses), 0.8, np.zeros(3), grasp)
    assert ok.tolist() == [True] * 8 + [False]
    for i in range(8):
        X_i, s_i = grasp_scaled(points, poses[i], 0.8, np.zeros(3), grasp)
        np.testing.assert_allclose(X[i], X_i, atol=1e-12)
        assert s[i] == pytest.approx(s_i, abs=1e-12)
    assert np.array_equal(X[-1], away) and s[-1] == 0.8


def test_contact_turns_contain_the_consistent_ones(box):
    points, grasp, X_WO = box
    turns = contact_turns(X_WO, np.zeros(3), 1.0, grasp, 4)
    assert turns.shape == (12, 4, 4)  # 3 turns about the closing axis + 3 about each of 3 box axes
    residual = contact_residuals(points, turns, 1.0, grasp)
    # about the closing axis (first 3) and O's x (= closing) the box stays between the pads;
    # a quarter turn about O's y or z puts the 40 or 80 mm side there (10 mm gap / 10 mm into each pad)
    np.testing.assert_allclose(residual[:6], 0.0, atol=FLOAT_TOL)
    np.testing.assert_allclose(residual[[6, 8, 9, 11]], 0.020, atol=FLOAT_TOL)


def test_contact_search_renders_only_consistent_turns(box):
    points, grasp, X_WO = box
    X_WV = np.eye(4)
    rendered = []

    def evaluate(R_VO, p_VO, s, corrections):  # a stand-in renderer: records, scores by nothing
        rendered.append(make_transform(R_VO, p_VO))
        return 0.5, make_transform(R_VO, p_VO), s, 1

    config = AlignConfig(contact_turns=4, contact_render_k=5, contact_tolerance=0.1, spin_top_k=1,
                         contact_local_top_k=0)
    poses, scales, scores = [X_WO.copy()], [1.0], [0.9]
    renders = _contact_search(evaluate, poses, scales, scores, np.zeros(3), 0.1, config, [], (points, grasp), X_WV)
    # 12 turned copies; 6 touch both pads (residual 0), the other 6 miss by 20 mm > 0.1 x 60 mm
    assert renders == 5 and len(poses) == 6  # capped at contact_render_k
    np.testing.assert_allclose(contact_residuals(points, np.stack(rendered), 1.0, grasp), 0.0, atol=FLOAT_TOL)


def test_bad_grasp_inputs_name_the_problem():
    with pytest.raises(AlignmentError, match="width.*> 0"):
        GraspContact(np.eye(4), -0.01, (0.02, 0.01, 0.04))
    with pytest.raises(AlignmentError, match="pad_size"):
        GraspContact(np.eye(4), 0.05, (0.02, 0.0, 0.04))
    with pytest.raises(AlignmentError, match="orthonormal"):
        GraspContact(np.diag([2.0, 1.0, 1.0, 1.0]), 0.05, (0.02, 0.01, 0.04))
    with pytest.raises(ValueError, match="contact_turns"):
        AlignConfig(contact_turns=-1)


def test_builder_hands_over_the_grasp():
    X_WG = make_transform(rotation_from_rpy([np.pi, 0.0, 0.4]), [0.3, 0.0, 0.2])
    grasp = grasp_contact(RobotState(q={}, X_WG=X_WG, gripper_width=0.05), PAD)
    np.testing.assert_allclose(grasp.X_WP, X_WG @ PAD.X_TG(), atol=1e-15)  # one product: float error only
    assert grasp.width == 0.05 and grasp.pad_size == (PAD.width, PAD.thickness, PAD.depth)
    assert grasp_contact(RobotState(q={}, X_WG=X_WG, gripper_width=0.0), PAD) is None  # closed: nothing held
    assert grasp_contact(RobotState(q={}, X_WG=X_WG, gripper_width=0.05), None) is None  # no pad model
    with pytest.raises(TwinError, match="gripper_width must be >= 0"):
        grasp_contact(RobotState(q={}, X_WG=X_WG, gripper_width=-0.01), PAD)


def test_benchmark_held_pose_touches_both_pads():
    """benchmarks/alignment.py's held_pose is a physical grasp: the fingers close until both
    pads touch the object inside their footprint, so the true pose's residual is the 2 mm
    the measured (commanded) opening exceeds the contact width, and no point is in a finger."""
    import importlib.util
    import pathlib

    from drake_twin.world import build_world, load_scenario

    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "alignment.py"
    spec = importlib.util.spec_from_file_location("alignment_benchmark_contact", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    world = build_world(load_scenario(bench._scenario("blue_cup", True)))
    mesh = trimesh.load(world.objects["target"].visual_mesh, force="mesh")
    points = np.asarray(trimesh.sample.sample_surface_even(mesh, 20000, seed=1)[0])
    X_WO, exclude, grasp = bench.held_pose(world, points, np.random.default_rng(0))
    # the same samples placed the grasp: 1 mm gap per pad exactly, up to float error
    assert contact_residual(points, X_WO, 1.0, grasp) == pytest.approx(0.002, abs=FLOAT_TOL)
    from drake_twin.twin.builder import TwinConfig, gripper_exclude_fn

    pad = world.robot_config.pad
    X_WT = grasp.X_WP @ np.linalg.inv(pad.X_TG())
    # the finger and palm boxes without the 4 mm margin, the fingers 1 um apart from the contact
    # (the contact points lie exactly on the pad faces, a box's closed boundary)
    boxes = gripper_exclude_fn(X_WT, grasp.width - 0.002 + 2e-6, TwinConfig(gripper_margin=0.0), pad=pad)
    assert not boxes(points @ X_WO[:3, :3].T + X_WO[:3, 3]).any()


def test_selection_penalty_spares_the_slack(box):
    from drake_twin.twin.align.pipeline import _contact_penalty

    points, grasp, X_WO = box
    shifted = [make_transform(None, d * grasp.X_WP[:3, 1]) @ X_WO for d in (0.0, 0.002, 0.006)]
    refined = [(X, 1.0, 0.0) for X in shifted]  # residuals 0, 4 and 12 mm (2 x the offset)
    penalty = _contact_penalty(refined, points, grasp, AlignConfig(contact_weight=5.0, contact_slack=0.005))
    # within the 5 mm slack: free; 12 mm: 5 x (12 - 5) / 60 mm
    np.testing.assert_allclose(penalty, [0.0, 0.0, 5.0 * 0.007 / 0.06], atol=1e-6)  # residuals exact to 1e-9 m
    assert not _contact_penalty(refined, points, None, AlignConfig()).any()  # no grasp: no penalty


def test_pipeline_refines_a_short_scale_again_from_the_opening():
    """``pipeline._grasp_scaled``: the right rotation of a brick at 0.7 x its scale (what a
    held brick's bbox gave when the fingers hid most of it) is refined again from the scale
    the opening gives (within 3 %, measured 0.2 %: the ICP round moves the pose, not the
    scale; the pose within 5 mm, measured 0.9) and scores higher than the short pose (by
    0.2; measured 0.96 vs 0.16); a pose within ``grasp_scale_tolerance`` of it is left
    alone. The pads close on the brick's x extent (1 x 0.12 m = 120 mm)."""
    from drake_twin.twin.align import pipeline as P
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.refine import TargetCloud, auto_voxel
    from drake_twin.twin.render import MeshRenderer
    from test_align import observe

    mesh, scale = trimesh.creation.box((1.0, 0.6, 0.45)), 0.12
    X_WO = make_transform(rotation_from_rpy([0.3, 0.2, 0.4]), [0.0, 0.0, 0.1])
    obs = observe(mesh, X_WO, scale, np.random.default_rng(3), noise=0.0005).validated()
    config = dataclasses.replace(AlignConfig(), refine_rounds=1)
    views = [P._View(make_crop(obs, obs.p_WP, config.render_size, config.crop_margin, None),
                     make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None))]
    lo, hi = mesh.bounds
    center_O, radius_O = (lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2)
    extent_x = float(np.ptp(mesh.vertices[:, 0]))
    # pad frame: closing axis (y) along the block's x, approach (z) along its z, at its box centre
    R_OP = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    X_WP = X_WO @ make_transform(R_OP, scale * center_O)
    grasp = GraspContact(X_WP, scale * extent_x, (0.024, 0.016, 0.044))
    points_O = surface_samples_of(mesh)
    renderer, target = MeshRenderer(mesh), TargetCloud(obs.p_WP)
    voxel = auto_voxel(obs.p_WP, config)
    c_W = X_WO[:3, :3] @ (scale * center_O) + X_WO[:3, 3]
    short = X_WO.copy()
    short[:3, 3] = c_W - X_WO[:3, :3] @ (0.7 * scale * center_O)
    short_score = P._judge(renderer, views, short, 0.7 * scale, radius_O, config)
    found = P._grasp_scaled(renderer, views, target, [(short, 0.7 * scale, short_score)], points_O, center_O, grasp,
                            radius_O, voxel, config, np.random.default_rng(0), None)
    assert len(found) == 1
    X, s, score = found[0]
    assert s == pytest.approx(scale, rel=0.03) and score > short_score + 0.2, (s, score, short_score)
    assert np.linalg.norm(X[:3, 3] - X_WO[:3, 3]) < 0.005
    assert P._grasp_scaled(renderer, views, target, [(X_WO, 0.95 * scale, 1.0)], points_O, center_O, grasp,
                           radius_O, voxel, config, np.random.default_rng(0), None) == []


def surface_samples_of(mesh) -> np.ndarray:
    """20k area samples of ``mesh`` (its frame), seeded."""
    return np.asarray(trimesh.sample.sample_surface(mesh, 20000, seed=0)[0])


def test_grasp_grid_ranks_rotations_at_the_openings_scale():
    """``coarse._grasp_grid``: the rotation grid again, each rotation at the scale at which
    its footprint spans the opening, with the bbox scale 0.6 x the truth (what a brick the
    fingers mostly hide gave). Its best hypothesis is a neighbour of the true rotation
    (within 30 degrees up to the box's half turns: measured 23; the grid's nearest rotation
    is 14 off, its points up to 35 apart) near the true scale (within 15 %, measured 0.93:
    a grid rotation off the truth spans the 120 mm opening with a longer footprint), kept
    through the corrections — not the 0.6 it was given."""
    from drake_twin.twin.align import coarse as CO
    from drake_twin.twin.align.coarse import make_crop
    from drake_twin.twin.align.prefilter import surface_samples
    from drake_twin.twin.align.rotations import super_fibonacci_rotations
    from drake_twin.twin.render import MeshRenderer
    from test_align import observe

    mesh, scale = trimesh.creation.box((1.0, 0.6, 0.45)), 0.12
    X_WO = make_transform(rotation_from_rpy([0.3, 0.2, 0.4]), [0.0, 0.0, 0.1])
    obs = observe(mesh, X_WO, scale, np.random.default_rng(3), noise=0.0005).validated()
    config = AlignConfig()
    crop = make_crop(obs, obs.p_WP, config.render_size, config.crop_margin, None)
    R_OP = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    grasp = GraspContact(X_WO @ make_transform(R_OP), scale * 1.0, (0.024, 0.016, 0.044))
    rotations = super_fibonacci_rotations(config.num_rotations)
    scale0 = 0.6 * scale
    m_o = CO.crop_points(crop, crop.depth, observed=True).mean(axis=0)
    A_o = np.count_nonzero(crop.mask & ~crop.ignore)
    radius_O = float(np.linalg.norm([1.0, 0.6, 0.45]) / 2)
    p_VO = m_o + m_o / np.linalg.norm(m_o) * 0.5 * scale0 * radius_O
    p_VO = np.broadcast_to(p_VO, (len(rotations), 3))
    samples = surface_samples(mesh, config.prefilter_points, np.random.default_rng(0))
    found, renders = CO._grasp_grid(MeshRenderer(mesh), rotations, crop, p_VO, scale0, np.zeros(3), radius_O, m_o, A_o,
                                    samples, (samples[0], grasp), config)
    assert len(found) == config.grasp_grid_keep and renders >= config.grasp_grid_top_k
    X, s, score = found[0]
    R_err = min(np.degrees(CO._angle(X[:3, :3], X_WO[:3, :3] @ np.diag(d)))
                for d in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)))
    assert R_err < 30.0 and s == pytest.approx(scale, rel=0.15), (R_err, s / scale, score)
    # searched only when the best hypothesis's scale disagrees with its rotation's opening
    # scale (by more than grasp_scale_tolerance 12 %): the true pose at 0.6 x does, at 1 x not
    X_VO = invert(crop.X_WV) @ X_WO
    assert CO._disagrees_with_opening([X_VO], [scale0], [1.0], np.zeros(3), (samples[0], grasp), crop.X_WV, config)
    assert not CO._disagrees_with_opening([X_VO], [scale], [1.0], np.zeros(3), (samples[0], grasp), crop.X_WV, config)
