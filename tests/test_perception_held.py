"""drake_twin.perception.held: the held object's mask from depth points near the tool
frame, on an analytic ray-cast view (a box hanging under a downward tool, a box on
the table beside it)."""

import numpy as np
import pytest

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics, invert, look_at, make_transform, transform_points
from drake_twin.perception.cloud import PerceptionError
from drake_twin.perception.held import observe_held_object, wrist_capsule_fn

# tool 25 cm above the table, approach (+z of G) pointing down
X_WG = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.25])
HELD = ([-0.02, -0.02, 0.12], [0.02, 0.02, 0.24])  # hangs from 1 cm to 13 cm below the tool
ON_TABLE = ([0.05, -0.03, 0.0], [0.09, 0.03, 0.06])  # within held_radius of the tool, but on the table


def _hit_box(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((t_near <= t_far) & (t_near > 0), t_near, np.inf)


def _view(boxes, size=(200, 150), f=180.0):
    """Depth (m) and label image (0 table, k box k) of ``boxes`` on the table z = 0."""
    X_WC = look_at([0.45, 0.0, 0.45], [0.0, 0.0, 0.12])
    w, h = size
    K = CameraIntrinsics(w, h, f, f, (w - 1) / 2, (h - 1) / 2)
    v, u = np.mgrid[0:h, 0:w]
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones((h, w))], axis=-1).reshape(-1, 3) @ X_WC[:3, :3].T
    o = np.broadcast_to(X_WC[:3, 3], d.shape)
    ts = np.stack([np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)] + [_hit_box(o, d, *b) for b in boxes])
    label = np.argmin(ts, axis=0)
    depth = ts[label, np.arange(len(d))].reshape(h, w)  # ray z_C = 1: t is the depth
    camera = CameraInfo(intrinsics=K, X_WC=X_WC, depth_scale=1.0, depth_file="depth.npy")
    view = CameraView(color=np.full((h, w, 3), 128, np.uint8), depth=np.where(np.isfinite(depth), depth, np.nan).astype(np.float32),
                      camera=camera)
    return view, label.reshape(h, w)


def _points(view):
    """World point of every pixel (H, W, 3)."""
    k = view.intrinsics
    v, u = np.mgrid[0:k.height, 0:k.width]
    z = view.depth.astype(float)
    p_C = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=-1).reshape(-1, 3)
    return transform_points(view.X_WC, p_C).reshape(k.height, k.width, 3)


def test_held_box_mask_is_the_box_below_the_wrist():
    view, label = _view([HELD, ON_TABLE])
    mask = observe_held_object(view, X_WG, table_height=0.0)
    # precision: every masked pixel is the held box (float32 depth on a box face: exact labels)
    assert mask.sum() > 100 and np.all(label[mask] == 1)
    # recall: the wrist capsule ends flat 3 cm behind the tool, so all of the box
    # within held_radius is kept (here: 8-10 cm below the tool, the part a round cap
    # would have reached first); 1 % of edge pixels may straddle faces
    p_G = transform_points(invert(X_WG), _points(view).reshape(-1, 3)).reshape(label.shape + (3,))
    deep = (label == 1) & (p_G[..., 2] > 0.0) & (p_G[..., 2] < 0.10)  # well inside held_radius (12 cm)
    assert deep.sum() > 50 and mask[deep].mean() >= 0.99
    # the box on the table lies within held_radius of the tool but is not held
    assert not mask[label == 2].any()


def test_wrist_capsule_and_exclude_fn_remove_points():
    view, label = _view([HELD])
    full = observe_held_object(view, X_WG, table_height=0.0)
    capsule = wrist_capsule_fn(X_WG)
    # on the tool axis 5 cm behind the tool; 2 cm behind (before the flat near end at
    # 3 cm); 2 cm in front (the held object's place); 5 cm off-axis 10 cm behind
    p_W = np.array([[0.0, 0.0, 0.30], [0.0, 0.0, 0.27], [0.0, 0.0, 0.23], [0.05, 0.0, 0.35]])
    np.testing.assert_array_equal(capsule(p_W), [True, False, False, True])  # 6 cm radius
    # an exclude_fn dropping everything below z = 0.16 leaves only the box's upper part
    upper = observe_held_object(view, X_WG, table_height=0.0, exclude_fn=lambda p: p[:, 2] < 0.16)
    p = _points(view)
    assert upper.sum() < full.sum() and np.all(p[upper][:, 2] >= 0.16 - 1e-6)  # float32 depth round-off


def test_nothing_held_and_bad_input_errors():
    view, _ = _view([ON_TABLE])
    with pytest.raises(PerceptionError, match="is the gripper holding something"):
        observe_held_object(view, X_WG, table_height=0.0)
    with pytest.raises(PerceptionError, match="4x4"):
        observe_held_object(view, np.eye(3), table_height=0.0)
    with pytest.raises(PerceptionError, match="held_radius"):
        observe_held_object(view, X_WG, table_height=0.0, held_radius=0.0)


def test_held_support_height_is_the_lowest_seen_point():
    from drake_twin.perception.held import held_support_height

    short = ([-0.02, -0.02, 0.17], [0.02, 0.02, 0.24])  # all of it within held_radius of the tool
    view, _ = _view([short])
    mask = observe_held_object(view, X_WG, table_height=0.0)
    # the box's bottom is at z = 0.17 m; its lowest seen points are the side faces'
    # bottom edges, within a pixel's footprint (0.5 m / 180 px = 2.8 mm) of it
    assert abs(held_support_height(view, mask) - 0.17) < 0.005
    with pytest.raises(PerceptionError, match="differs from the depth image"):
        held_support_height(view, mask[:10])


def test_robot_mask_covers_the_base_column_and_the_wrist():
    from drake_twin.perception.held import BASE_RADIUS, robot_mask_fn

    X_WB = make_transform(None, [0.01, -0.02, 0.0])
    is_robot = robot_mask_fn(X_WB, X_WG)
    p_W = np.array([[0.01 + 0.9 * BASE_RADIUS, -0.02, 0.03],  # the base column, just inside its radius
                    [0.01 + 1.1 * BASE_RADIUS, -0.02, 0.03],  # just outside it
                    [0.0, 0.0, 0.30],                          # the wrist, 5 cm behind the tool (also over the base)
                    [0.40, 0.10, 0.05]])                       # an object on the table
    np.testing.assert_array_equal(is_robot(p_W), [True, False, True, False])
    wrist_only = robot_mask_fn(make_transform(None, [1.0, 1.0, 0.0]), X_WG)  # base far away: only the wrist counts
    np.testing.assert_array_equal(wrist_only(p_W), [False, False, True, False])
    fingers = robot_mask_fn(make_transform(None, [1.0, 1.0, 0.0]), X_WG, exclude_fn=lambda p: p[:, 0] > 0.35)
    np.testing.assert_array_equal(fingers(p_W), [False, False, True, True])  # exclude_fn's points are the robot's


def test_exclude_mask_keeps_table_objects_out():
    beside = ([0.03, -0.02, 0.0], [0.07, 0.02, 0.16])  # a tall box beside the held one, within held_radius
    view, label = _view([HELD, beside])
    with_it = observe_held_object(view, X_WG, table_height=0.0)
    assert with_it[label == 2].sum() > 20  # without the table objects' mask its top is taken for the held object
    mask = observe_held_object(view, X_WG, table_height=0.0, exclude_mask=label == 2)
    assert not mask[label == 2].any() and mask.sum() == with_it[label == 1].sum()  # the held box's pixels unchanged
    with pytest.raises(PerceptionError, match="exclude_mask shape"):
        observe_held_object(view, X_WG, table_height=0.0, exclude_mask=np.zeros((2, 2), bool))
