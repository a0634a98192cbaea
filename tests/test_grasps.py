"""Antipodal sampler, gripper-box collision check and the paper's instance filter
d(g) <= tau, on synthetic clouds with known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import PlanningError
from drake_twin.perception.grasps import (GraspConfig, GraspSet, GripperGeometry, grasp_distances,
                                          instance_filter, points_in_gripper, sample_antipodal_grasps)

UP = np.array([0.0, 0.0, 1.0])
TABLE = (UP, 0.0)


def box_surface(centre, size, per_face, rng):
    """Points uniformly on the faces of an axis-aligned box (no bottom face: it rests on the table)."""
    size = np.asarray(size, dtype=float)
    faces = []
    for axis in range(3):
        for sign in (-1, 1):
            if axis == 2 and sign < 0:
                continue
            p = rng.uniform(-0.5, 0.5, (per_face, 3)) * size
            p[:, axis] = sign * size[axis] / 2
            faces.append(p)
    return np.vstack(faces) + np.asarray(centre, dtype=float)


@pytest.fixture(scope="module")
def cube_grasps():
    rng = np.random.default_rng(0)
    cube = box_surface([0.4, 0.0, 0.02], [0.04] * 3, 600, rng)
    config = GraspConfig(num_samples=150)
    return cube, config, sample_antipodal_grasps(cube, cube, config, rng=rng, table=TABLE)


def test_sampled_grasps_respect_gripper_range_and_friction_cone(cube_grasps):
    cube, config, grasps = cube_grasps
    g = config.gripper
    # A 4 cm cube fits the 85 mm gripper in three directions: hundreds of grasps expected.
    assert len(grasps) > 50
    assert np.all(np.isfinite(grasps.X_WG))
    assert np.all(grasps.width >= g.min_width - 1e-12)
    assert np.all(grasps.width <= g.max_width - 2 * g.open_clearance + 1e-9)
    # Every pair is antipodal within the configured friction angle: the closing axis
    # (G's y) is the contact line, and each contact's outward normal lies within the
    # friction cone about it (1e-9: exact unit-vector arithmetic).
    y = grasps.X_WG[:, :3, 1]
    line = grasps.contacts_W[:, 1] - grasps.contacts_W[:, 0]
    line /= np.linalg.norm(line, axis=1, keepdims=True)
    assert np.allclose(np.einsum("ij,ij->i", line, y), 1.0, atol=1e-9)
    cos_mu = np.cos(np.radians(config.friction_angle_deg))
    assert np.all(np.einsum("ij,ij->i", grasps.normals_W[:, 0], -y) >= cos_mu - 1e-9)
    assert np.all(np.einsum("ij,ij->i", grasps.normals_W[:, 1], y) >= cos_mu - 1e-9)
    # so the two normals oppose within twice the friction angle
    opposing = -np.einsum("ij,ij->i", grasps.normals_W[:, 0], grasps.normals_W[:, 1])
    assert np.all(opposing >= np.cos(np.radians(2 * config.friction_angle_deg)) - 1e-9)
    # Rotations are proper and orthonormal (1e-9: built from cross products of unit vectors).
    R = grasps.X_WG[:, :3, :3]
    assert np.allclose(np.einsum("mji,mjk->mik", R, R), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-9)


def test_a_grasp_is_centred_on_the_cube(cube_grasps):
    _, _, grasps = cube_grasps
    d = np.linalg.norm(grasps.centres_W - [0.4, 0.0, 0.02], axis=1)
    # Brief: a grasp within 5 mm of the cube centre exists (points are 3 mm voxels apart).
    assert d.min() < 0.005
    # Ranked best first; the best is top-down-ish (approach within 35 deg of straight down).
    assert np.all(np.diff(grasps.score) <= 1e-12)
    assert grasps.X_WG[0, :3, 2] @ -UP > np.cos(np.radians(35))


def test_no_grasp_for_an_object_wider_than_the_gripper():
    rng = np.random.default_rng(1)
    big = box_surface([0.4, 0.0, 0.06], [0.12, 0.12, 0.12], 600, rng)
    grasps = sample_antipodal_grasps(big, big, GraspConfig(num_samples=100), rng=rng, table=TABLE)
    # 12 cm in every direction exceeds the 85 mm stroke: no antipodal pair fits.
    assert len(grasps) == 0


def test_finger_through_neighbouring_box_is_rejected():
    rng = np.random.default_rng(2)
    g = GripperGeometry()
    cube = box_surface([0.4, 0.0, 0.02], [0.04] * 3, 600, rng)
    # A neighbour 1 cm beside the cube's +y face: a finger closing along y needs
    # finger_thickness (12 mm) + clearance there, so y-closing grasps must collide.
    neighbour = box_surface([0.4, 0.02 + 0.01 + 0.02, 0.02], [0.04] * 3, 600, rng)
    X = np.eye(4)
    X[:3, :3] = np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]])  # top-down, closing along world y
    X[:3, 3] = [0.4, 0.0, 0.03]  # 1 cm above mid-height: the palm clears the top face
    width = np.array([0.04 + 2 * g.open_clearance])
    assert points_in_gripper(X[None], width, neighbour, g)[0] > 20  # the finger box holds many neighbour points
    assert points_in_gripper(X[None], width, cube, g)[0] == 0  # the cube itself lies between the pads
    # Depth offsets up to 1 cm: with the centre raised 2 cm a
    # y-closing grasp on the cube's top edge does clear the 4 cm neighbour, legitimately.
    grasps = sample_antipodal_grasps(cube, np.vstack([cube, neighbour]),
                                     GraspConfig(num_samples=200, depth_offsets=(0.0, 0.01)), rng=rng, table=TABLE)
    closing = np.abs(grasps.X_WG[:, :3, 1])
    # No surviving grasp closes along y (the neighbour's side) - 0.9 = within 26 deg.
    assert len(grasps) > 0 and not np.any(closing[:, 1] > 0.9)
    assert np.any(closing[:, 0] > 0.9)  # but closing along x is still free


def _grasps_at(centres):
    m = len(centres)
    X = np.tile(np.eye(4), (m, 1, 1))
    X[:, :3, 3] = centres
    return GraspSet(X, np.full(m, 0.03), np.linspace(1.0, 0.5, m), np.zeros((m, 2, 3)), np.ones(m, bool))


def test_instance_filter_keeps_grasps_within_tau_exactly():
    cloud = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    distances = np.array([0.0, 0.005, 0.00999, 0.01, 0.01001, 0.02, 0.3])
    centres = np.column_stack([np.zeros_like(distances), distances, np.zeros_like(distances)])
    grasps = _grasps_at(centres)
    # KD-tree nearest-neighbour distances are exact (to float rounding, 1e-12 m).
    assert np.allclose(grasp_distances(grasps, cloud), distances, atol=1e-12)
    kept = instance_filter(grasps, cloud, tau=0.01)
    # d <= tau kept, boundary included; 0.01001 (10 um beyond) dropped.
    assert np.allclose(np.sort(kept.centres_W[:, 1]), [0.0, 0.005, 0.00999, 0.01], atol=1e-12)
    assert len(instance_filter(grasps, cloud, tau=0.0)) == 1


def test_instance_filter_takes_top_k_by_score_first():
    cloud = np.zeros((1, 3))
    centres = np.zeros((5, 3))
    centres[3:, 1] = 0.5  # two far grasps
    grasps = _grasps_at(centres)
    grasps.score[:] = [0.1, 0.2, 0.3, 0.9, 0.8]  # the far ones score best
    kept = instance_filter(grasps, cloud, tau=0.01, top_k=3)
    # top 3 by score = 0.9, 0.8 (far, dropped by tau) and 0.3 (near): one survives.
    assert len(kept) == 1 and abs(kept.score[0] - 0.3) < 1e-12


def test_instance_filter_bad_input():
    grasps = _grasps_at(np.zeros((2, 3)))
    with pytest.raises(PlanningError, match="tau >= 0"):
        instance_filter(grasps, np.zeros((1, 3)), tau=-0.01)
    with pytest.raises(Exception, match="object cloud is empty"):
        instance_filter(grasps, np.zeros((0, 3)), tau=0.01)


# ------------------------------------------------- single view of a lying cup


def lying_cup_view(rng, p_cam, centre=(0.32, -0.06), r=0.034, length=0.085, n=4000):
    """The surface points of an open cylinder (the blue cup's mean radius and height) lying
    on the table, axis along world y at height r, closed end at -y, that face ``p_cam``:
    a single view, as the world's camera sees the blue-cup scenarios. Also the full
    outer surface (both sides), the ground truth for collisions."""
    th, s = rng.uniform(0, 2 * np.pi, n), rng.uniform(-length / 2, length / 2, n)
    p = np.column_stack([centre[0] + r * np.cos(th), centre[1] + s, r + r * np.sin(th)])
    normal = np.column_stack([np.cos(th), np.zeros(n), np.sin(th)])
    rr, ph = np.sqrt(rng.uniform(0, 1, n // 4)) * r, rng.uniform(0, 2 * np.pi, n // 4)
    disc = np.column_stack([centre[0] + rr * np.cos(ph), np.full(n // 4, centre[1] - length / 2), r + rr * np.sin(ph)])
    p, normal = np.vstack([p, disc]), np.vstack([normal, np.tile([0, -1.0, 0], (n // 4, 1))])
    seen = (np.einsum("ij,ij->i", normal, p_cam - p) > 0) & (p[:, 2] > 0.002)
    return p[seen], p[: n]


def test_a_single_view_of_a_lying_cup_gives_collision_free_grasps_across_it():
    rng = np.random.default_rng(0)
    p_cam = np.array([0.98, 0.0, 0.37])  # the world camera of the blue-cup scenarios
    seen, full = lying_cup_view(rng, p_cam)
    config = GraspConfig()
    grasps = sample_antipodal_grasps(seen, seen, config, rng=rng, p_WCamera=p_cam,
                                     centre_W=np.array([0.32, -0.06, 0.034]), table=TABLE)
    g = config.gripper
    # Measured 490-563 over seeds 0-2 (45-54 with the former depth offsets 0, 0.01 m,
    # where the palm hits the cup's top): 300 leaves a margin for the sampler's randomness.
    assert len(grasps) >= 300
    assert np.all(grasps.width <= g.max_width - 2 * g.open_clearance + 1e-9)  # 1e-9: the sampler's own slack
    # Across the diameter (68 mm): the pairs are within 5 mm of it (the friction cone
    # admits chords a little off the axis; 5 mm = 1 - cos(20 deg) of the diameter, rounded up).
    assert np.all(np.abs(grasps.width - 0.068) <= 0.005)
    # The far side is never seen: mirror completion supplies the partners and the
    # obstacle points. Against the full true surface, measured 95 % of the grasps keep
    # within the noise allowance; 90 % is the margin.
    hits = points_in_gripper(grasps.X_WG, np.minimum(grasps.width + 2 * g.open_clearance, g.max_width), full, g)
    assert np.mean(hits <= config.max_collision_points) >= 0.9
    # A grasp whose centre moved up towards the cup's top passes the paper's instance filter.
    assert len(instance_filter(grasps, seen, 0.015)) >= 1


def test_box_seen_end_on_is_grasped_across_its_hidden_sides():
    # a 25 x 6 x 4 cm box seen from its +x end: only the top and that end face have points,
    # so no two seen surfaces face each other within the gripper's 11 cm
    rng = np.random.default_rng(3)
    size = np.array([0.25, 0.06, 0.04])
    centre = np.array([0.3, -0.25, 0.02])
    top = rng.uniform(-0.5, 0.5, (1500, 3)) * size
    top[:, 2] = size[2] / 2
    end = rng.uniform(-0.5, 0.5, (300, 3)) * size
    end[:, 0] = size[0] / 2
    cloud = np.vstack([top, end]) + centre
    camera = centre + [0.6, 0.0, 0.4]
    bare = sample_antipodal_grasps(cloud, cloud, GraspConfig(box_completion=False), rng=np.random.default_rng(0),
                                   table=TABLE, p_WCamera=camera)
    assert len(bare) == 0
    grasps = sample_antipodal_grasps(cloud, cloud, GraspConfig(), rng=np.random.default_rng(0), table=TABLE,
                                     p_WCamera=camera)
    assert len(grasps) > 0
    best = grasps.ranked().select(np.arange(min(10, len(grasps))))
    # across the 6 cm width (the footprint rectangle is fitted to 3 mm voxels: +-1 cm), never along the 25 cm length
    assert np.all(np.abs(best.width - 0.06) < 0.01)
    # contacts on the two long sides: y = centre +- 3 cm within 1 cm (rectangle fit of a noisy footprint)
    np.testing.assert_allclose(np.sort(np.abs(best.contacts_W[:, :, 1] - centre[1]), axis=1), 0.03, atol=0.01)
