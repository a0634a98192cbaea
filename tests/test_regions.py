"""Interaction regions from twin geometry (boxes, an open container, a cylinder)
and the translations sampled in them; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import DrakeTwinError, PlanningError
from drake_twin.geometry import rotation_from_axis_angle
from drake_twin.planning.regions import (
    REGION_RELATIONS,
    InteractionRegion,
    RegionConfig,
    TargetGeometry,
    interaction_region,
    sample_translations,
)

STEP = 0.005  # surface grid spacing of the synthetic twins, metres


def _face_grid(size_a: float, size_b: float) -> np.ndarray:
    a = np.linspace(-size_a / 2, size_a / 2, int(round(size_a / STEP)) + 1)
    b = np.linspace(-size_b / 2, size_b / 2, int(round(size_b / STEP)) + 1)
    return np.array([(u, v) for u in a for v in b])


def box_points(centre, size, *, yaw: float = 0.0, open_top: bool = False, R=None) -> np.ndarray:
    """Grid points on the surface of a box (edges included), optionally without its
    top face (an open container), turned by ``yaw`` about z or by ``R`` about its centre."""
    sx, sy, sz = size
    faces = []
    for sign in (-1, 1):
        if sign == -1 or not open_top:
            g = _face_grid(sx, sy)
            faces.append(np.column_stack([g, np.full(len(g), sign * sz / 2)]))
        g = _face_grid(sy, sz)
        faces.append(np.column_stack([np.full(len(g), sign * sx / 2), g]))
        g = _face_grid(sx, sz)
        faces.append(np.column_stack([g[:, 0], np.full(len(g), sign * sy / 2), g[:, 1]]))
    p = np.vstack(faces)
    R = rotation_from_axis_angle([0, 0, 1], yaw) if R is None else R
    return p @ R.T + np.asarray(centre, dtype=float)


def _bottoms(region: InteractionRegion, p_WO: np.ndarray, lift: float) -> np.ndarray:
    return p_WO - lift * region.R_WRegion[:, 2]


@pytest.mark.parametrize("relation", ["on", "stack_on"])
def test_on_region_is_the_top_face(relation):
    p_W = box_points([0.3, -0.1, 0.05], [0.2, 0.1, 0.1], yaw=np.deg2rad(30))
    region = interaction_region(relation, [p_W])
    # Grid points include the face edges, so the hull is the exact top rectangle:
    # centre and half-sizes to rounding; 1 mm is the requirement.
    np.testing.assert_allclose(region.centroid, [0.3, -0.1, 0.1], atol=1e-3)
    np.testing.assert_allclose(np.sort(region.extent), [0.0, 0.05, 0.1], atol=1e-3)
    np.testing.assert_allclose(region.R_WRegion[:, 2], [0, 0, 1], atol=1e-12)
    assert region.kind == relation
    # The rectangle is aligned with the yawed box: its x axis is +-30 or +-120 deg.
    angle = np.degrees(np.arctan2(region.R_WRegion[1, 0], region.R_WRegion[0, 0])) % 90
    assert abs(angle - 30) < 0.1


def test_on_samples_lie_on_the_face_at_release_height():
    p_W = box_points([0.0, 0.0, 0.05], [0.2, 0.1, 0.1])
    region = interaction_region("on", [p_W])
    p_WO = sample_translations(region, 500, np.random.default_rng(0), object_half_height=0.03, clearance=0.015)
    assert p_WO.shape == (500, 3)
    # Release height exact up to rounding: top 0.1 + half height 0.03 + clearance 0.015.
    np.testing.assert_allclose(p_WO[:, 2], 0.145, atol=1e-12)
    assert np.all(region.contains(_bottoms(region, p_WO, 0.045)))
    # Uniform over the face: the mean is its centre within 4 standard errors
    # (half-width / sqrt(3 n) = 0.0026 m along the long side).
    np.testing.assert_allclose(p_WO[:, :2].mean(axis=0), [0, 0], atol=4 * 0.1 / np.sqrt(3 * 500))


def test_cylinder_footprint_keeps_samples_on_the_disk():
    theta = np.linspace(0, 2 * np.pi, 181)[:-1]
    rim = np.column_stack([0.05 * np.cos(theta), 0.05 * np.sin(theta)])
    p_W = np.vstack([np.column_stack([rim * s, np.full(len(rim), 0.08)]) for s in (0.2, 0.6, 1.0)]
                    + [np.column_stack([rim, np.full(len(rim), z)]) for z in np.linspace(0, 0.07, 8)])
    region = interaction_region("on", [p_W])
    p_WO = sample_translations(region, 400, np.random.default_rng(1), clearance=0.0)
    # Inside the disk of radius 5 cm (the 180-gon inscribed in it loses < 0.01 mm),
    # not merely in its bounding square; and some samples reach into the square's
    # ring of 4.5-5 cm, so the footprint is not over-shrunk.
    radius = np.hypot(p_WO[:, 0], p_WO[:, 1])
    assert radius.max() <= 0.05 + 1e-9 and radius.max() > 0.045
    np.testing.assert_allclose(region.centroid, [0, 0, 0.08], atol=1e-3)  # 1 mm requirement


def test_in_region_lies_inside_the_rim():
    outer = np.array([0.15, 0.12, 0.12])
    p_W = box_points([0.1, 0.2, 0.06], outer, open_top=True)
    cfg = RegionConfig(rim_margin=0.01, below_rim=0.01, above_rim=0.02)
    region = interaction_region("in", [TargetGeometry(p_W, name="box")], cfg)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * region.extent
    corners_W = region.centroid + corners @ region.R_WRegion.T
    # Every corner is inside the rim by the margin (1e-6: rounding of the grid hull).
    assert np.all(np.abs(corners_W[:, 0] - 0.1) <= outer[0] / 2 - 0.01 + 1e-6)
    assert np.all(np.abs(corners_W[:, 1] - 0.2) <= outer[1] / 2 - 0.01 + 1e-6)
    # From 1 cm under the rim (at 0.12 m) to 2 cm over it, to rounding.
    np.testing.assert_allclose([corners_W[:, 2].min(), corners_W[:, 2].max()], [0.11, 0.14], atol=1e-9)
    p_WO = sample_translations(region, 300, np.random.default_rng(2), object_half_height=0.02)
    assert np.all(region.contains(_bottoms(region, p_WO, 0.02 + 0.015)))


def test_in_region_follows_a_tilted_opening_axis():
    R_tilt = rotation_from_axis_angle([1, 0, 0], np.deg2rad(20))
    p_W = box_points([0, 0, 0.1], [0.1, 0.1, 0.1], open_top=True, R=R_tilt)
    axis = R_tilt[:, 2]
    region = interaction_region("in", [TargetGeometry(p_W, up_axis_W=axis)], RegionConfig(below_rim=0.0, above_rim=0.0))
    np.testing.assert_allclose(region.R_WRegion[:, 2], axis, atol=1e-12)
    # The rim centre is 5 cm along the axis from the box centre (1 mm requirement).
    np.testing.assert_allclose(region.centroid, [0, 0, 0.1] + 0.05 * axis, atol=1e-3)


def test_bridge_region_spans_the_gap_between_the_supports():
    a = box_points([-0.1, 0.3, 0.05], [0.1, 0.1, 0.1])
    b = box_points([0.12, 0.3, 0.04], [0.1, 0.12, 0.08])  # lower and wider: 12 cm gap
    region = interaction_region("bridge", [a, b])
    # Centred between the facing top edges (-0.05 and 0.07) at the higher top (0.1),
    # half-span 6 cm, side-by-side overlap 10 cm: grid-exact, 1 mm requirement.
    np.testing.assert_allclose(region.centroid, [0.01, 0.3, 0.1], atol=1e-3)
    np.testing.assert_allclose(np.abs(region.R_WRegion[:, 0]), [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(region.extent, [0.06, 0.05, 0.0], atol=1e-3)
    p_WO = sample_translations(region, 200, np.random.default_rng(3), object_half_height=0.01)
    assert np.all(region.contains(_bottoms(region, p_WO, 0.025)))


def test_gap_region_lies_between_the_supports_below_their_tops():
    a = box_points([0.0, -0.1, 0.05], [0.1, 0.1, 0.1])
    b = box_points([0.0, 0.1, 0.06], [0.1, 0.1, 0.12])
    region = interaction_region("in_gap", [a, b])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * region.extent
    corners_W = region.centroid + corners @ region.R_WRegion.T
    # Between the facing sides (y = -0.05 and 0.05), from the table to the lower top
    # (0.1), over the shared 10 cm of x: grid-exact up to 1e-6.
    assert np.all(np.abs(corners_W[:, 1]) <= 0.05 + 1e-6)
    assert corners_W[:, 2].max() <= 0.1 + 1e-6 and corners_W[:, 2].min() >= -1e-6
    np.testing.assert_allclose(region.centroid, [0, 0, 0.05], atol=1e-3)
    # Released from just above the lower top, clearance 1.5 cm.
    p_WO = sample_translations(region, 100, np.random.default_rng(4), object_half_height=0.02)
    np.testing.assert_allclose(p_WO[:, 2], 0.1 + 0.015 + 0.02, atol=1e-9)
    assert np.all(region.contains(_bottoms(region, p_WO, 0.035)))


def test_sampling_is_reproducible():
    region = interaction_region("on", [box_points([0, 0, 0.05], [0.1, 0.1, 0.1])])
    a = sample_translations(region, 50, np.random.default_rng(9))
    np.testing.assert_array_equal(a, sample_translations(region, 50, np.random.default_rng(9)))  # exact


def test_relation_names_match_the_taskspec():
    taskspec = pytest.importorskip("drake_twin.perception.taskspec", reason="TaskSpec module not importable here")
    assert REGION_RELATIONS == taskspec.TARGETS_PER_RELATION


def test_bad_input_errors():
    box = box_points([0, 0, 0.05], [0.1, 0.1, 0.1])
    with pytest.raises(DrakeTwinError, match="Valid relations: 'bridge', 'in', 'in_gap', 'on', 'stack_on'"):
        interaction_region("under", [box])
    with pytest.raises(DrakeTwinError, match="'bridge' needs 2 target"):
        interaction_region("bridge", [box])
    with pytest.raises(DrakeTwinError, match="'on' needs 1 target"):
        interaction_region("on", [box, box])
    with pytest.raises(DrakeTwinError, match=r"non-empty \(N, 3\)"):
        interaction_region("on", [np.zeros((0, 3))])
    with pytest.raises(DrakeTwinError, match="NaN"):
        interaction_region("on", [np.full((3, 3), np.nan)])
    with pytest.raises(DrakeTwinError, match="zero length"):
        interaction_region("in", [TargetGeometry(box, up_axis_W=np.zeros(3))])
    overlapping = box_points([0.05, 0, 0.05], [0.1, 0.1, 0.1])
    with pytest.raises(PlanningError, match="no gap"):
        interaction_region("in_gap", [box, overlapping])
    with pytest.raises(PlanningError, match="same place"):
        interaction_region("bridge", [box, box])
    region = interaction_region("on", [box])
    with pytest.raises(DrakeTwinError, match="numpy.random.Generator"):
        sample_translations(region, 5, 0)
    with pytest.raises(DrakeTwinError, match="non-negative integer"):
        sample_translations(region, -2, np.random.default_rng(0))
    tiny = interaction_region("in", [box], RegionConfig(rim_margin=0.2))
    with pytest.raises(PlanningError, match="footprint is empty"):
        sample_translations(tiny, 5, np.random.default_rng(0))


def test_bridge_between_diagonal_supports_points_along_the_diagonal():
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    yaw = np.pi / 4
    a = box_points(-0.15 * d + [0, 0, 0.05], [0.1, 0.1, 0.1], yaw=yaw)
    b = box_points(0.15 * d + [0, 0, 0.05], [0.1, 0.1, 0.1], yaw=yaw)
    region = interaction_region("bridge", [a, b])
    # Facing edges at -0.1 and 0.1 along the diagonal: centred at the origin on the
    # tops, half-span 0.1 m, side-by-side half-width 0.05 m (grid-exact; 1 mm
    # requirement); x axis along the diagonal (1e-9: rounding).
    np.testing.assert_allclose(region.centroid, [0, 0, 0.1], atol=1e-3)
    np.testing.assert_allclose(np.abs(region.R_WRegion[:, 0]), np.abs(d), atol=1e-9)
    np.testing.assert_allclose(region.extent[:2], [0.1, 0.05], atol=1e-3)


@pytest.mark.parametrize("relation, open_top", [("on", False), ("in", True)])
def test_region_frame_and_samples_survive_round_off_and_point_order(relation, open_top):
    # A rectangle's four edges give the same minimum-area rectangle; the chosen frame
    # must not depend on which hull vertex comes first, or a 1e-15 m change in the
    # twin's pose redraws every candidate translation (seen in repeated plan() runs).
    p = box_points([0.4, 0.1, 0.04], [0.15, 0.12, 0.08], yaw=0.3, open_top=open_top)
    rng = np.random.default_rng(0)
    q = p[rng.permutation(len(p))] + rng.normal(0.0, 1e-15, p.shape)
    a, b = interaction_region(relation, [p]), interaction_region(relation, [q])
    np.testing.assert_allclose(a.R_WRegion, b.R_WRegion, atol=1e-9)
    np.testing.assert_allclose(sample_translations(a, 40, np.random.default_rng(1)),
                               sample_translations(b, 40, np.random.default_rng(1)), atol=1e-9)
    assert a.R_WRegion[0, 0] > 0.7  # x axis the nearest of the four to world +x (yaw 0.3 rad)


def test_centred_share_of_translations_gathers_at_the_region_centre():
    top = np.array([[x, y, 0.045] for x in (-0.0225, 0.0225) for y in (-0.0225, 0.0225)] * 4) + [0.4, 0.1, 0.0]
    region = interaction_region("stack_on", [TargetGeometry(np.vstack([top, top - [0, 0, 0.045]]))])
    rng = np.random.default_rng(0)
    p = sample_translations(region, 2000, rng, clearance=0.0, centred_fraction=0.5, centred_sigma=0.3)
    r = np.abs(region.to_region(p)[:, :2]) / region.extent[:2]
    assert np.all(r <= 1 + 1e-9)  # every release inside the region (round-off)
    centred, uniform = r[:1000].max(axis=1), r[1000:].max(axis=1)
    # within the inner 30 % of the half-extents: uniform 0.3^2 = 9 %, a normal of sigma 0.3 about
    # 47 % (P(|z| < 1)^2 = 0.68^2, renormalised to the box); 1000 samples each: +-3 % noise
    assert abs(np.mean(uniform < 0.3) - 0.09) < 0.03
    assert np.mean(centred < 0.3) > 0.40
    with pytest.raises(DrakeTwinError, match="centred_fraction"):
        sample_translations(region, 10, rng, centred_fraction=1.5)
