"""Table plane, clustering, descriptors and the offline segmenter
(drake_twin.perception.segment, .descriptors), on analytic ray-cast scenes and
on the real M2T2 scenes when ../shared/data is present."""

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.episode import CameraInfo, CameraView
from drake_twin.errors import ConfigError
from drake_twin.geometry import CameraIntrinsics, look_at
from drake_twin.paths import data_dir
from drake_twin.perception.cloud import Cloud, PerceptionError, world_cloud
from drake_twin.perception.descriptors import COLOUR_NAMES, describe_object, name_colour
from drake_twin.perception.refine import (ImageWarp, dropped_blobs, estimate_image_shift, estimate_image_warp,
                                         fill_enclosed, flat_dark_masks, grabcut_refine, regrow_flat, shift_mask)
from drake_twin.perception.segment import SegmenterConfig, cluster_points, fit_table_plane, segment_scene

# ---------------------------------------------------------------- ray casting


def _hit_box(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)


def _hit_sphere(o, d, c, r):
    oc = o - c
    a = np.einsum("ij,ij->i", d, d)  # rays are not unit: z_C = 1
    b = np.einsum("ij,ij->i", d, oc)
    disc = b * b - a * (np.einsum("ij,ij->i", oc, oc) - r * r)
    t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _hit_cylinder(o, d, c, r, z0, z1):
    oc = o[:, :2] - c
    a = np.sum(d[:, :2] ** 2, axis=1)
    b = np.sum(d[:, :2] * oc, axis=1)
    disc = b * b - a * (np.sum(oc * oc, axis=1) - r * r)
    t_side = (-b - np.sqrt(np.maximum(disc, 0))) / np.maximum(a, 1e-12)
    z = o[:, 2] + t_side * d[:, 2]
    t_side = np.where((disc >= 0) & (t_side > 0) & (z >= z0) & (z <= z1), t_side, np.inf)
    t_cap = (z1 - o[:, 2]) / d[:, 2]
    xy = o[:, :2] + t_cap[:, None] * d[:, :2]
    t_cap = np.where((t_cap > 0) & (np.sum((xy - c) ** 2, axis=1) <= r * r), t_cap, np.inf)
    return np.minimum(t_side, t_cap)


def _render(X_WC, shapes, *, size=(160, 120), f=140.0, table=True, noise=0.0, rng=None):
    """Depth (metres) and label image of ``shapes`` [(kind, params, rgb)] on the
    table z = 0, seen by a pinhole camera at X_WC. Label 0 = table / nothing."""
    w, h = size
    K = CameraIntrinsics(w, h, f, f, (w - 1) / 2, (h - 1) / 2)
    v, u = np.mgrid[0:h, 0:w]
    d_C = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones((h, w))], axis=-1).reshape(-1, 3)
    d = d_C @ X_WC[:3, :3].T
    o = np.broadcast_to(X_WC[:3, 3], d.shape)
    ts = [np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf) if table else np.full(len(d), np.inf)]
    colors = [(150, 110, 70)]
    for kind, p, rgb in shapes:
        ts.append({"box": _hit_box, "sphere": _hit_sphere, "cylinder": _hit_cylinder}[kind](o, d, *p))
        colors.append(rgb)
    ts = np.stack(ts)
    label = np.argmin(ts, axis=0)
    t = ts[label, np.arange(len(d))]  # ray z_C = 1, so t is the depth
    depth = np.where(np.isfinite(t), t, np.nan).reshape(h, w)
    if noise:
        depth = depth + rng.normal(0, noise, depth.shape)
    color = np.asarray(colors, np.uint8)[label].reshape(h, w, 3)
    label = np.where(np.isfinite(t), label, 0).reshape(h, w)
    camera = CameraInfo(intrinsics=K, X_WC=X_WC, depth_scale=1.0, depth_file="depth.npy")
    return CameraView(color=color, depth=depth.astype(np.float32), camera=camera), label


def _oblique_camera(target=(0.0, 0.0, 0.03), distance=0.6, elevation_deg=45.0):
    e = np.radians(elevation_deg)
    eye = np.asarray(target) + distance * np.array([-np.cos(e), 0.0, np.sin(e)])
    return look_at(eye, target)


# ---------------------------------------------------------------- table plane


def test_ransac_recovers_tilted_table_in_clutter():
    rng = np.random.default_rng(0)
    R = np.array([[1, 0, 0], [0, np.cos(0.1), -np.sin(0.1)], [0, np.sin(0.1), np.cos(0.1)]])  # table tilted 5.7 deg
    n_true = R[:, 2]
    table = rng.uniform(-0.4, 0.4, (6000, 2))
    p_table = np.column_stack([table, rng.normal(0, 0.002, 6000)]) @ R.T + [0, 0, 0.7]
    clutter = rng.uniform([-0.3, -0.3, 0.75], [0.3, 0.3, 1.0], (3000, 3))  # a third of the points off the plane
    plane = fit_table_plane(np.vstack([p_table, clutter]), distance=0.008, iterations=300, rng=rng, up_W=(0, 0, 1))
    # 6000 inliers with 2 mm noise: least squares leaves ~2e-3/sqrt(6000) m and
    # ~0.005 deg; 1 mm and 0.5 deg (the required accuracy) are generous.
    assert np.degrees(np.arccos(plane.normal_W @ n_true)) < 0.5
    assert abs(plane.height(np.array([[0.0, 0.0, 0.7]]))[0]) < 1e-3
    assert plane.inlier_fraction == pytest.approx(6000 / 9000, abs=0.02)


def test_ransac_rejects_a_wall_when_up_is_known():
    rng = np.random.default_rng(1)
    wall = np.column_stack([rng.normal(0, 0.001, 5000), rng.uniform(-1, 1, (5000, 2))])  # plane x = 0
    floor = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.normal(0, 0.001, 2000)])
    plane = fit_table_plane(np.vstack([wall, floor]), distance=0.005, iterations=300, rng=rng, up_W=(0, 0, 1))
    assert plane.normal_W[2] > np.cos(np.radians(0.5))  # the floor wins although the wall has more points
    with pytest.raises(PerceptionError, match="no plane within 20"):
        fit_table_plane(wall, distance=0.005, iterations=100, rng=rng, up_W=(0, 0, 1))


def test_ransac_on_rendered_scene():
    rng = np.random.default_rng(2)
    boxes = [("box", ((0.0, -0.05, 0), (0.08, 0.05, 0.1)), (200, 30, 30))]
    view, _ = _render(_oblique_camera(), boxes, noise=0.001, rng=rng)
    cloud = world_cloud(view)
    plane = fit_table_plane(cloud.p_W, distance=0.005, iterations=300, rng=rng)
    # 1 mm depth noise over ~15k table pixels: sub-mm offset, < 0.5 deg tilt (brief's accuracy)
    assert np.degrees(np.arccos(plane.normal_W[2])) < 0.5
    assert abs(plane.offset) < 1e-3


# ---------------------------------------------------------------- clustering


def test_clustering_separates_boxes_two_centimetres_apart():
    rng = np.random.default_rng(3)
    shapes = [("box", ((-0.05, -0.07, 0), (0.05, -0.01, 0.06)), (220, 40, 40)),
              ("box", ((-0.05, 0.01, 0), (0.05, 0.07, 0.06)), (40, 60, 220))]  # 2 cm gap in y
    view, label = _render(_oblique_camera(distance=0.7), shapes, noise=0.0005, rng=rng)
    cfg = load_config(SegmenterConfig, "cluster_voxel: 0.008\nmin_cluster_voxels: 10\nclosing_px: 0")
    result = segment_scene(view, cfg, rng=rng)
    assert len(result.segments) == 2
    for k in (1, 2):
        truth = label == k
        iou = max((s.mask & truth).sum() / (s.mask | truth).sum() for s in result.segments)
        # the only pixels lost are those within min_height + attach distance of the table on the sides
        assert iou > 0.9
    colours = sorted(s.descriptors.colour for s in result.segments)
    assert colours == ["blue", "red"]


def test_cluster_points_counts_components():
    a = np.random.default_rng(4).uniform(0, 0.05, (500, 3))
    labels, count = cluster_points(np.vstack([a, a + [0.2, 0, 0]]), 0.01)
    assert count == 2  # 15 cm gap >> one voxel: exactly two components
    assert len(set(labels[:500])) == 1 and labels[0] != labels[-1]


# ---------------------------------------------------------------- descriptors


def _seen_cloud(shapes, rng, elevation_deg=45.0):
    view, label = _render(_oblique_camera(elevation_deg=elevation_deg), shapes, size=(200, 150), f=200.0,
                          noise=0.0005, rng=rng)
    cloud = world_cloud(view, label > 0)
    return cloud, label > 0, view.color


OPEN_BOX = [  # 12 x 10 x 8 cm, 5 mm walls, open at the top
    ("box", ((-0.06, -0.05, 0.0), (0.06, 0.05, 0.005)), (230, 230, 230)),
    ("box", ((-0.06, -0.05, 0.0), (-0.055, 0.05, 0.08)), (230, 230, 230)),
    ("box", ((0.055, -0.05, 0.0), (0.06, 0.05, 0.08)), (230, 230, 230)),
    ("box", ((-0.06, -0.05, 0.0), (0.06, -0.045, 0.08)), (230, 230, 230)),
    ("box", ((-0.06, 0.045, 0.0), (0.06, 0.05, 0.08)), (230, 230, 230)),
]
BANANA = [("sphere", ((0.09 * np.sin(a), 0.09 * (1 - np.cos(a)) - 0.03, 0.018), 0.018), (240, 210, 40))
          for a in np.linspace(-1.0, 1.0, 15)]  # an arc of 36 mm balls, 18 cm long, bowed 4 cm


# Size tolerance: 1 cm covers pixel quantisation (~3 mm at 0.6 m) and noise; the
# sphere's back half is unseen from 45 deg, so its footprint is ~2 cm short in one axis.
@pytest.mark.parametrize("shapes, expected, size, tol", [
    ([("box", ((-0.05, -0.04, 0), (0.05, 0.04, 0.06)), (200, 30, 30))], "box", (0.10, 0.08, 0.06), 0.01),
    ([("cylinder", ((0.0, 0.0), 0.035, 0.0, 0.1), (30, 60, 200))], "cylinder", (0.07, 0.07, 0.10), 0.01),
    ([("sphere", ((0.0, 0.0, 0.04), 0.04), (30, 180, 40))], "sphere", (0.08, 0.08, 0.08), 0.025),
    (BANANA, "elongated", (0.18, 0.076, 0.036), 0.01),
    (OPEN_BOX, "container", (0.12, 0.10, 0.08), 0.01),
], ids=["box", "cylinder", "sphere", "banana", "open_box"])
def test_shape_classes_on_rendered_clouds(shapes, expected, size, tol):
    rng = np.random.default_rng(5)
    cloud, mask, color = _seen_cloud(shapes, rng)
    d = describe_object(cloud, np.array([0.0, 0.0, 1.0]), 0.0, color, mask)
    assert d.shape == expected, d.features
    assert np.allclose(d.extents, size, atol=tol), d.extents
    assert d.height == pytest.approx(size[2], abs=0.005)  # the top is seen: noise + 1 pixel


@pytest.mark.parametrize("rgb, name", [
    ((220, 30, 30), "red"), ((240, 140, 20), "orange"), ((235, 220, 40), "yellow"), ((40, 170, 60), "green"),
    ((30, 60, 210), "blue"), ((130, 40, 190), "purple"), ((240, 120, 200), "pink"), ((120, 70, 30), "brown"),
    ((245, 245, 245), "white"), ((128, 128, 128), "grey"), ((15, 15, 20), "black"),
])
def test_colour_names_of_hsv_patches(rgb, name):
    rng = np.random.default_rng(6)
    patch = np.clip(np.asarray(rgb) + rng.normal(0, 6, (400, 3)), 0, 255).astype(np.uint8)  # sensor-like noise
    dominant, hist = name_colour(patch)
    assert dominant == name
    assert hist[name] > 0.8  # noise of 6/255 moves few pixels across a palette border
    assert sum(hist.values()) == pytest.approx(1.0, abs=1e-9) and set(hist) == set(COLOUR_NAMES)


def test_dark_flat_object_without_depth_is_found_by_colour():
    rng = np.random.default_rng(7)
    shapes = [("box", ((0.0, 0.02, 0), (0.06, 0.08, 0.06)), (200, 40, 40))]
    view, _ = _render(_oblique_camera(distance=0.7), shapes, noise=0.0005, rng=rng)
    cable = np.zeros(view.depth.shape, bool)
    cable[75:82, 30:90] = True  # a 7 x 60 px black strip on the table, no depth (a cable)
    view.color[cable] = (15, 15, 15)
    view.depth[cable] = np.nan
    cfg = load_config(SegmenterConfig, "min_cluster_voxels: 10\nclosing_px: 0\nflat_min_area: 0.005")
    result = segment_scene(view, cfg, rng=rng)
    assert len(result.segments) == 2  # the box (depth) and the strip (colour)
    iou = max((s.mask & cable).sum() / (s.mask | cable).sum() for s in result.segments)
    # the opening and 15 px closing round the strip's corners: a few pixels of 420
    assert iou > 0.9
    off = segment_scene(view, load_config(SegmenterConfig, "min_cluster_voxels: 10\nclosing_px: 0\nflat_dark_value: 0"),
                        rng=rng)
    assert len(off.segments) == 1  # without the colour step, depth alone cannot see it


def test_dark_flat_depth_segment_joins_the_flat_object_it_touches():
    rng = np.random.default_rng(15)
    shapes = [("box", ((0.0, 0.02, 0), (0.06, 0.08, 0.06)), (200, 40, 40))]
    X_WC = _oblique_camera(distance=0.7)
    view, _ = _render(X_WC, shapes, noise=0.0005, rng=rng)
    cable = np.zeros(view.depth.shape, bool)
    cable[75:82, 30:90] = True
    view.color[cable] = (15, 15, 15)
    view.depth[75:82, 30:60] = np.nan  # no return on half the cable ...
    # ... and the other half returns depth 2.5 cm above the table (a coil), along the same rays
    view.depth[75:82, 60:90] *= 1 - 0.025 / X_WC[2, 3]
    base = "min_cluster_voxels: 10\nclosing_px: 0\nflat_min_area: 0.005\ncolour_split_delta: 0\n"
    apart = segment_scene(view, load_config(SegmenterConfig, base + "flat_max_height: 0"), rng=rng)
    assert len(apart.segments) == 3  # the box, the raised half (depth), the dark half (colour)
    result = segment_scene(view, load_config(SegmenterConfig, base + "flat_max_height: 0.04"), rng=rng)
    assert len(result.segments) == 2
    iou = max((s.mask & cable).sum() / (s.mask | cable).sum() for s in result.segments)
    # one cable: the closing rounds the corners and the depth half loses its edge pixels
    # to min_height / attach rounding: a few % of its 420 px
    assert iou > 0.85, iou


def test_touching_cylinders_are_split_by_their_footprint():
    rng = np.random.default_rng(8)
    shapes = [("cylinder", ((0.0, -0.04), 0.04, 0.0, 0.08), (200, 40, 40)),
              ("cylinder", ((0.0, 0.04), 0.04, 0.0, 0.08), (40, 40, 200))]  # touching at one line
    view, label = _render(_oblique_camera(distance=0.7), shapes, size=(200, 150), f=200.0, noise=0.0005, rng=rng)
    base = "min_cluster_voxels: 10\nclosing_px: 0\ngrabcut_iterations: 0\ncolour_split_delta: 0\n"  # footprint alone
    assert len(segment_scene(view, load_config(SegmenterConfig, base + "split_min_dynamic: 0"), rng=rng).segments) == 1
    result = segment_scene(view, load_config(SegmenterConfig, base + "split_min_dynamic: 0.015"), rng=rng)
    assert len(result.segments) == 2
    for k in (1, 2):
        truth = label == k
        iou = max((s.mask & truth).sum() / (s.mask | truth).sum() for s in result.segments)
        # the watershed line sits within a few mm of the contact; bottom rims are cut by min_height
        assert iou > 0.8, iou


def test_touching_pieces_of_one_colour_are_not_split():
    rng = np.random.default_rng(11)
    grey = (200, 200, 200)  # one white object, shaded differently on its two lobes: chroma alike
    shapes = [("cylinder", ((0.0, -0.04), 0.04, 0.0, 0.08), grey), ("cylinder", ((0.0, 0.04), 0.04, 0.0, 0.08), grey)]
    view, label = _render(_oblique_camera(distance=0.7), shapes, size=(200, 150), f=200.0, noise=0.0005, rng=rng)
    view.color[label == 2] = (150, 150, 150)
    base = "min_cluster_voxels: 10\nclosing_px: 0\ngrabcut_iterations: 0\nsplit_min_dynamic: 0.015\n"
    # the footprint alone cuts the waist (the two-colour test above); equal chroma keeps one object
    assert len(segment_scene(view, load_config(SegmenterConfig, base), rng=rng).segments) == 1
    shape_alone = base + "split_min_colour_delta: 0\njoin_alike_delta: 0"
    assert len(segment_scene(view, load_config(SegmenterConfig, shape_alone), rng=rng).segments) == 2


def _cup_before_box(cup_z0=0.0):
    return [("box", ((0.0, -0.06, 0.0), (0.05, 0.06, 0.12)), (200, 30, 30)),  # red box
            ("cylinder", ((-0.035, 0.0), 0.035, cup_z0, cup_z0 + 0.07), (230, 200, 40))]  # yellow, touching its front


def test_object_in_front_of_another_is_cut_by_colour_and_crease():
    rng = np.random.default_rng(13)
    view, label = _render(_oblique_camera(distance=0.7), _cup_before_box(), size=(200, 150), f=200.0, noise=0.0005,
                          rng=rng)
    base = "min_cluster_voxels: 10\nclosing_px: 0\ngrabcut_iterations: 0\nsplit_min_dynamic: 0\n"
    assert len(segment_scene(view, load_config(SegmenterConfig, base + "colour_split_delta: 0"), rng=rng).segments) == 1
    result = segment_scene(view, load_config(SegmenterConfig, base + "colour_split_delta: 12"), rng=rng)
    assert len(result.segments) == 2
    for k in (1, 2):
        truth = label == k
        iou = max((s.mask & truth).sum() / (s.mask | truth).sum() for s in result.segments)
        # the cut follows the voxel graph (6 mm voxels ~ 2 px here) along the contact;
        # bottom rims below min_height are lost, as for every segment
        assert iou > 0.85, iou


def test_coloured_part_that_does_not_reach_the_table_stays_with_its_object():
    rng = np.random.default_rng(14)
    # the same yellow cylinder, but held 4 cm above the table against the box's face: a part
    view, label = _render(_oblique_camera(distance=0.7), _cup_before_box(cup_z0=0.04), size=(200, 150), f=200.0,
                          noise=0.0005, rng=rng)
    cfg = load_config(SegmenterConfig, "min_cluster_voxels: 10\nclosing_px: 0\ngrabcut_iterations: 0\n"
                                       "split_min_dynamic: 0\ncolour_split_delta: 12")
    result = segment_scene(view, cfg, rng=rng)
    assert len(result.segments) == 1
    truth = label > 0
    # one segment covering box and part: only the rims below min_height are missing
    assert (result.segments[0].mask & truth).sum() / (result.segments[0].mask | truth).sum() > 0.9


def test_touching_clusters_of_one_colour_are_joined():
    from drake_twin.perception.split import join_alike_touching

    rng = np.random.default_rng(17)
    blob = rng.uniform(0, 0.03, (300, 3))
    p_W = np.vstack([blob, blob + [0.04, 0, 0], blob + [0.12, 0, 0]])  # gaps of 1 cm and 5 cm
    labels = np.repeat([0, 1, 2], 300)
    red, orange = np.array([200, 40, 30]), np.array([205, 50, 30])  # chromaticity 3 apart: alike
    rgb = np.vstack([np.tile(red, (300, 1)), np.tile(orange, (300, 1)), np.tile(red, (300, 1))]).astype(np.uint8)
    out = join_alike_touching(p_W, labels, rgb, link=0.012, max_colour_delta=12.0)
    # 0 and 1 touch (1 cm < link) and are alike: one; 2 is 5 cm away: stays apart
    assert len(np.unique(out[:600])) == 1 and out[600] != out[0] and len(np.unique(out)) == 2
    rgb[300:600] = (230, 200, 40)  # yellow: 40+ apart in chromaticity, touching or not, stays apart
    assert len(np.unique(join_alike_touching(p_W, labels, rgb, link=0.012, max_colour_delta=12.0))) == 3


# ---------------------------------------------------------------- depth-to-colour registration


def _blocks_image(rng):
    """A 240 x 320 colour image of four flat blocks on a textured table, and their label image."""
    color = np.clip(rng.normal((140, 100, 60), 8, (240, 320, 3)), 0, 255).astype(np.uint8)  # wood-like noise
    labels = np.zeros((240, 320), np.int32)
    for k, (v0, u0, v1, u1, rgb) in enumerate([(40, 30, 110, 100, (210, 40, 40)), (60, 160, 150, 220, (40, 60, 200)),
                                               (150, 60, 210, 140, (230, 210, 40)), (130, 240, 200, 300, (240, 240, 240))]):
        color[v0:v1, u0:u1] = rgb
        labels[v0:v1, u0:u1] = k + 1
    return color, labels


@pytest.mark.parametrize("shift", [(5, -7), (-12, 3), (0, 9)])
def test_image_shift_is_recovered_from_colour_edges(shift):
    color, labels = _blocks_image(np.random.default_rng(9))
    # depth masks drawn 'shift' px off the colour: the estimate moves them back
    misregistered = np.roll(labels, (-shift[0], -shift[1]), axis=(0, 1))
    dv, du = estimate_image_shift(color, misregistered, 16)
    # block edges are sharp and straight: the chamfer minimum is at the true shift (1 px: rounding of the blurred edge)
    assert abs(dv - shift[0]) <= 1 and abs(du - shift[1]) <= 1, (dv, du)
    moved = shift_mask(misregistered > 0, dv, du)
    assert (moved & (labels > 0)).sum() / (moved | (labels > 0)).sum() > 0.95  # within 1 px on 60-90 px blocks


def test_registered_images_are_not_shifted():
    color, labels = _blocks_image(np.random.default_rng(10))
    # outlines already on the (3 px wide) edges: no shift, although +-1 px scores alike
    assert estimate_image_shift(color, labels, 16) == (0, 0)
    assert estimate_image_shift(color, np.zeros_like(labels), 16) == (0, 0)  # no outline: nothing to tell
    assert estimate_image_shift(color, labels, 0) == (0, 0)  # off


def test_image_scale_and_shift_are_recovered_from_colour_edges():
    import cv2

    color, labels = _blocks_image(np.random.default_rng(12))
    truth = ImageWarp(scale_v=0.96, scale_u=1.04, dv=4, du=-6, centre_v=119.5, centre_u=159.5)
    # depth labels drawn through the inverse of 'truth': colour = truth(depth)
    M = np.array([[truth.scale_u, 0, (1 - truth.scale_u) * truth.centre_u + truth.du],
                  [0, truth.scale_v, (1 - truth.scale_v) * truth.centre_v + truth.dv]])
    depth_labels = cv2.warpAffine(labels.astype(np.float32), cv2.invertAffineTransform(M), (320, 240),
                                  flags=cv2.INTER_NEAREST).astype(np.int32)
    warp = estimate_image_warp(color, depth_labels, 16, max_scale=0.06, scale_step=0.005)
    corners = np.array([[40, 30], [40, 300], [210, 30], [210, 300]])  # (v, u) corners of the blocks' extent
    error = np.abs(warp.apply_pixels(corners, (240, 320)) - truth.apply_pixels(corners, (240, 320)))
    # the colour edges are ~3 px wide, so warps that move every outline pixel by less than
    # ~1.5 px score alike: 2 px at the blocks' extreme corners (a shift alone: 4-6 px)
    assert error.max() <= 2, (warp, error)
    def iou(m):
        return (m & (labels > 0)).sum() / (m | (labels > 0)).sum()

    moved = warp.apply_mask(depth_labels > 0)
    # up to 2 px off on 60-90 px blocks: IoU about 1 - 2 * 2 / 75 - corners, so 0.93
    assert iou(moved) > 0.93
    shift_only = shift_mask(depth_labels > 0, *estimate_image_shift(color, depth_labels, 16))
    # the scale matters: a shift alone leaves the far block edges ~4 px off, which
    # costs several hundredths of IoU on these blocks (measured 0.947 vs 0.864)
    assert iou(moved) - iou(shift_only) > 0.03, (iou(moved), iou(shift_only))
    # registered images stay as they are, with the scale search on
    assert estimate_image_warp(color, labels, 16, max_scale=0.06).is_identity


def test_grabcut_that_disagrees_with_the_depth_mask_is_not_taken():
    rng = np.random.default_rng(16)
    color = np.clip(rng.normal((140, 100, 60), 6, (120, 160, 3)), 0, 255).astype(np.uint8)  # wood-like
    color[40:80, 40:80] = (210, 40, 40)  # a red square
    square = np.zeros((120, 160), bool)
    square[40:80, 40:80] = True
    depth_mask = square.copy()
    depth_mask[40:80, 80:92] = True  # the depth mask also covers a 12 px strip of table
    trimmed = grabcut_refine(color, depth_mask, 3, 15)  # 15 px erosion: the strip is not sure foreground
    # sharp colour edge: GrabCut keeps the square to within its 1-2 px border
    assert (trimmed & square).sum() / (trimmed | square).sum() > 0.95
    # ... which overlaps the depth mask by 1600 / 2080 = 0.77 < 0.8: the depth mask wins
    kept = grabcut_refine(color, depth_mask, 3, 15, min_agreement=0.8)
    assert np.array_equal(kept, depth_mask)


def test_dark_blobs_grabcut_drops_stay_in_the_mask():
    import cv2

    # a red toy (40 x 40 px) with a black tyre (20 x 20) under it and a grey part (20 x 20)
    # beside it; the depth mask covers all three and a 3 px rim of table; GrabCut kept the red
    color = np.full((120, 160, 3), (140, 100, 60), np.uint8)  # wood-like
    color[30:70, 40:80] = (210, 40, 40)
    color[70:90, 45:65] = (15, 15, 20)  # the tyre: brightest channel 20 < 50
    color[40:60, 80:100] = (120, 120, 120)  # the grey part: not dark
    kept = np.zeros((120, 160), bool)
    kept[30:70, 40:80] = True
    tyre = np.zeros_like(kept)
    tyre[70:90, 45:65] = True
    depth_mask = kept | tyre
    depth_mask[40:60, 80:100] = True
    depth_mask = cv2.dilate(depth_mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    back = dropped_blobs(color, depth_mask, kept, min_px=200, dark_value=50)
    # the tyre comes back (the 7 px opening takes off its corners, the dilation back to the
    # dropped pixels restores all but a few), with at most some rim next to it (within 6 px:
    # where the rims of toy and tyre meet, the opening keeps a little more): the grey part
    # is not dark, and the rim elsewhere is thinner than the opening
    assert back[tyre].mean() > 0.97, back[tyre].mean()
    near_tyre = cv2.dilate(tyre.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
    assert not (back & ~near_tyre).any(), np.argwhere(back & ~near_tyre)[:5]
    # the tyre's blob (400 px, with its rim ~ 470) is too small at min_px 600
    assert not dropped_blobs(color, depth_mask, kept, min_px=600, dark_value=50).any()


# ---------------------------------------------------------------- bad input


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ConfigError, match="unknown key 'min_hieght'"):
        load_config(SegmenterConfig, "min_hieght: 0.01")
    with pytest.raises(ConfigError, match="min_height <= core_height"):
        load_config(SegmenterConfig, "min_height: 0.05\ncore_height: 0.02")
    with pytest.raises(ConfigError, match="split_min_colour_delta must be >= 0"):
        load_config(SegmenterConfig, "split_min_colour_delta: -1")
    with pytest.raises(ConfigError, match="align_max_shift_px must be >= 0"):
        load_config(SegmenterConfig, "align_max_shift_px: -1")
    with pytest.raises(ConfigError, match="0 <= align_max_scale < 0.5"):
        load_config(SegmenterConfig, "align_max_scale: -0.01")
    with pytest.raises(ConfigError, match="join_alike_delta must be >= 0"):
        load_config(SegmenterConfig, "join_alike_delta: -1")
    with pytest.raises(ConfigError, match="colour_split_delta and join_alike_delta must be >= 0"):
        load_config(SegmenterConfig, "colour_split_delta: -1")
    with pytest.raises(ConfigError, match="colour_split_crease"):
        load_config(SegmenterConfig, "colour_split_crease: 0")
    with pytest.raises(ConfigError, match="flat_grow_px and grabcut_keep_dark_px must be >= 0"):
        load_config(SegmenterConfig, "flat_grow_px: -1")
    with pytest.raises(ConfigError, match="flat_grow_px and grabcut_keep_dark_px must be >= 0"):
        load_config(SegmenterConfig, "grabcut_keep_dark_px: -5")
    with pytest.raises(ConfigError, match="flat_dark_value <= 255"):
        load_config(SegmenterConfig, "flat_dark_value: 300")
    with pytest.raises(PerceptionError, match="need at least 5 points"):
        describe_object(Cloud(np.zeros((2, 3)), np.zeros((2, 3), np.uint8), np.zeros((2, 2), int)), np.array([0, 0, 1.0]), 0.0)
    with pytest.raises(PerceptionError, match="no pixels to name"):
        name_colour(np.zeros((0, 3), np.uint8))
    view, _ = _render(_oblique_camera(), [])
    view.depth = np.full_like(view.depth, np.nan)
    with pytest.raises(PerceptionError, match="no pixel in the image has valid depth"):
        segment_scene(view, rng=np.random.default_rng(0))
    view, _ = _render(_oblique_camera(), [("box", ((0, 0, 0), (0.05, 0.05, 0.05)), (0, 0, 0))])
    with pytest.raises(PerceptionError, match="robot_mask_fn must return one bool per point"):
        segment_scene(view, rng=np.random.default_rng(0), robot_mask_fn=lambda p: np.zeros(3, bool))


def test_fill_enclosed_fills_holes_but_not_other_objects():
    ring = np.zeros((40, 40), bool)
    ring[5:35, 5:35] = True
    ring[12:28, 12:28] = False  # 16 x 16 hole: a bowl's inside without depth
    inner = np.zeros_like(ring)
    inner[16:24, 16:24] = True  # an 8 x 8 object seen inside it
    bowl, cube = fill_enclosed([ring, inner])
    # exact pixel counts (no tolerance needed): 30 x 30 minus the 8 x 8 object inside
    assert bowl.sum() == 30 * 30 - 64 and not (bowl & inner).any()
    assert np.array_equal(cube, inner)  # no hole, unchanged
    open_ring = ring.copy()
    open_ring[18:22, 28:35] = False  # a channel to the outside: not enclosed, not filled
    assert fill_enclosed([open_ring])[0].sum() == open_ring.sum()
    assert fill_enclosed([]) == []


def test_fill_enclosed_keeps_out_the_table_seen_inside_a_coil():
    coil = np.zeros((40, 40), bool)
    coil[5:35, 5:35] = True
    coil[12:28, 12:28] = False  # 16 x 16 hole: the table seen through a cable coil
    table = np.zeros_like(coil)
    table[14:26, 14:26] = True  # 12 x 12 of the hole returns table depth, its rim none
    kept, = fill_enclosed([coil], keep_out=[table])
    # exact pixel counts: the rim of the hole without table depth (16^2 - 12^2) is filled, the table is not
    assert kept.sum() == coil.sum() + 16 * 16 - 12 * 12 and not (kept & table).any()
    # a None entry fills as before (a bowl: its floor is the bowl's, whatever its depth)
    assert fill_enclosed([coil], keep_out=[None])[0].sum() == 30 * 30


def test_regrow_flat_reaches_what_grabcut_freed_but_not_the_table():
    color = np.full((40, 60, 3), 200, np.uint8)
    color[10:30, 5:55] = 20  # a dark band: a cable (value 20 < 50)
    flat = np.zeros((40, 60), bool)
    flat[10:30, 5:15] = True  # the flat mask found so far: the cable's left end
    bottle = np.zeros_like(flat)
    bottle[0:40, 30:34] = True  # a final mask crossing the band (GrabCut took the cable out of it)
    table = np.zeros_like(flat)
    table[10:30, 22:25] = True  # table depth in the band: a dark shadow on the wood, not cable
    grown, = regrow_flat(color, [flat], np.zeros_like(flat), bottle, dark_value=50, grow_px=100, gap_px=2)
    # it grows along the band up to 2 px before the bottle (u = 27), never into the bright image
    assert grown[10:30, 5:28].all() and not grown[:, 28:].any() and not grown[:10].any() and not grown[30:].any()
    walled, = regrow_flat(color, [flat], table, bottle, dark_value=50, grow_px=100, gap_px=2)
    # table depth stops it (exact: the band up to u = 21)
    assert walled[10:30, 5:22].all() and not walled[:, 22:].any()
    short, = regrow_flat(color, [flat], np.zeros_like(flat), bottle, dark_value=50, grow_px=5, gap_px=2)
    assert np.flatnonzero(short.any(axis=0)).max() == 14 + 5  # 5 one-pixel steps
    assert regrow_flat(color, [], table, bottle, dark_value=50, grow_px=5, gap_px=2) == []


def test_flat_dark_mask_grows_past_the_table_region():
    # a dark cable (value 20) across a bright image; valid table depth on the left only,
    # none on the cable itself: the part beyond the table's (closed) region is found only
    # by growing the mask into touching dark pixels without table depth
    color = np.full((60, 200, 3), 200, np.uint8)
    color[25:35, 20:180] = 20
    on_table = np.zeros((60, 200), bool)
    on_table[:, :100] = True
    on_table[25:35, 20:180] = False
    claimed = np.zeros((60, 200), np.int32)
    plain = flat_dark_masks(color, on_table, claimed, dark_value=50, min_area=1e-3)
    grown = flat_dark_masks(color, on_table, claimed, dark_value=50, min_area=1e-3, grow_px=25)
    assert len(plain) == 1 and len(grown) == 1
    # the 41 px closing reaches ~20 px past the table's edge at u = 100; growth adds 25 px
    # more, every added pixel cable (2 px slack for the opening / closing at the ends)
    right = lambda m: np.flatnonzero(m.any(axis=0)).max()
    assert abs(right(grown[0]) - right(plain[0]) - 25) <= 2, (right(plain[0]), right(grown[0]))
    assert not (grown[0] & (color[:, :, 0] > 50)).any()


# ---------------------------------------------------------------- real M2T2 scene


def _segment_m2t2(scene: str):
    """``(capture, segmentation, IoU per GT object)`` of one M2T2 capture with the default
    segmenter (the capture's workspace and hand mask); skips when the data is absent."""
    import dataclasses

    from drake_twin.perception.real_data import load_m2t2_scene, m2t2_robot_mask_fn, match_masks_iou

    if not (data_dir() / "m2t2_real_world" / scene).is_dir():
        pytest.skip(f"M2T2 real scenes not found under {data_dir()} (set DRAKE_TWIN_DATA)")
    capture = load_m2t2_scene(scene)
    cfg = dataclasses.replace(SegmenterConfig(), workspace_W=tuple(capture.workspace_W))
    result = segment_scene(capture.episode.view, cfg, rng=np.random.default_rng(0),
                           robot_mask_fn=m2t2_robot_mask_fn(capture.episode.robot_state.X_WG))
    return capture, result, match_masks_iou(capture.instance_masks, [s.mask for s in result.segments])


@pytest.mark.needs_data
def test_real_m2t2_scene_01_iou():
    capture, result, ious = _segment_m2t2("01")
    # the table is z ~ -3 mm in the robot base frame (SOURCE.txt: table at z ~ 0)
    assert np.degrees(np.arccos(result.table.normal_W[2])) < 1.0
    assert abs(result.table.offset) < 0.01
    # measured 0.851 over 8 objects (benchmarks/results/segmentation.md); 0.05 margin
    # for GrabCut / RANSAC differences across OpenCV and BLAS builds
    assert np.mean(list(ious.values())) > 0.80, ious
    # the black cable (59 % valid depth, flat) comes from the dark-flat-object step plus
    # the coil's depth segment it absorbs, grown again after GrabCut with the table seen
    # inside the coil left out of its filled holes: measured 0.729 (0.706 without the
    # regrowth), 0.1 margin
    assert ious["obj_6"] > 0.63, ious
    # the four labelled parts come out as one object; its black wheels, which GrabCut takes
    # for their shadow, stay in the mask (grabcut_keep_dark_px): measured 0.904 (0.871
    # without); 0.02 margin for OpenCV / BLAS differences, below which the step did nothing
    assert ious["toy_plane"] > 0.884, ious
    # the granola box held in the gripper is not a table object
    held = capture.held_masks["obj_9"]
    assert max((s.mask & held).sum() / max(held.sum(), 1) for s in result.segments) < 0.1


@pytest.mark.needs_data
def test_real_m2t2_scene_00_cable_past_the_table_edge():
    capture, result, ious = _segment_m2t2("00")
    # the cable coil behind the mustard bottle lies mostly past the table's depth region;
    # flat_grow_px follows its dark pixels there: measured 0.504 (0.276 without); the second
    # growth after GrabCut (flat_regrow_gap_px) reaches the strands beside the bottle: 0.583.
    # 0.06 margin: above 0.52 the regrowth did something
    assert ious["obj_9"] > 0.52, ious
    # measured 0.836 over 9 objects; 0.05 margin for GrabCut / RANSAC differences
    assert np.mean(list(ious.values())) > 0.78, ious


@pytest.mark.needs_data
def test_real_m2t2_scene_03_touching_objects_are_cut():
    capture, result, ious = _segment_m2t2("03")
    # the cheez-it box, the yellow cup in front of it and the bowl touching the cup are one
    # depth cluster; the colour-and-crease split cuts them (0 for the cup before it).
    # Measured 0.934 / 0.962 / 0.978 (the bowl's inside, without depth, is a hole the
    # mask encloses and fill_holes fills; 0.803 before); 0.1 margin for OpenCV / BLAS differences
    assert ious["obj_1"] > 0.83 and ious["obj_2"] > 0.86 and ious["obj_3"] > 0.87, ious
    # the spray bottle behind the granola box shows only its top, in the box's cluster;
    # GrabCut takes it out of the box's mask and behind.parts_behind makes it an object:
    # measured 0.766 (0 before; the box 0.908 -> 0.917), 0.1 margin for OpenCV / BLAS differences
    assert ious["obj_6"] > 0.66 and ious["obj_4"] > 0.85, ious
    # measured 0.911 over 5 objects (0.756 before the step); 0.05 margin
    assert np.mean(list(ious.values())) > 0.86, ious
