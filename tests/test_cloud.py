"""World-frame back-projection (drake_twin.perception.cloud)."""

import numpy as np
import pytest

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics, invert, look_at, transform_points
from drake_twin.perception.cloud import PerceptionError, pixels_to_mask, voxel_downsample, world_cloud


def _plane_view(X_WC, height=0.0, w=64, h=48):
    """Analytic depth of the plane z_W = height seen by a camera at X_WC."""
    K = CameraIntrinsics(w, h, 60.0, 62.0, 31.5, 23.5)
    v, u = np.mgrid[0:h, 0:w]
    rays_C = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], axis=-1)
    rays_W = rays_C @ X_WC[:3, :3].T
    t = (height - X_WC[2, 3]) / rays_W[..., 2]  # depth = z_C = t because rays have z_C = 1
    color = np.zeros((h, w, 3), np.uint8)
    color[..., 0] = (u * 4).astype(np.uint8)
    camera = CameraInfo(intrinsics=K, X_WC=X_WC, depth_scale=1.0, depth_file="depth.npy")
    return CameraView(color=color, depth=t.astype(np.float64), camera=camera)


def test_plane_points_land_on_the_plane():
    X_WC = look_at([0.6, -0.2, 0.8], [0.0, 0.1, 0.0])
    view = _plane_view(X_WC, height=0.05)
    cloud = world_cloud(view)
    # float64 depth, analytic rays: only rounding error remains (1e-6 m asked, ~1e-15 seen)
    assert len(cloud) == 64 * 48
    assert np.max(np.abs(cloud.p_W[:, 2] - 0.05)) < 1e-6
    # each point re-projects to its own pixel: pixels and points are in the same order
    p_C = transform_points(invert(X_WC), cloud.p_W)
    u = p_C[:, 0] / p_C[:, 2] * 60.0 + 31.5
    assert np.max(np.abs(u - cloud.pixels[:, 1])) < 1e-6
    assert np.array_equal(cloud.rgb[:, 0], (cloud.pixels[:, 1] * 4).astype(np.uint8))


def test_box_top_at_known_pose():
    """A camera straight above a box top at z = 0.1: every point of the top is at
    z = 0.1 and inside the top's footprint."""
    X_WC = look_at([0.2, 0.3, 1.0], [0.2, 0.3, 0.0], up_W=(1.0, 0.0, 0.0))
    view = _plane_view(X_WC, height=0.0)
    p = world_cloud(view).p_W
    top = (np.abs(p[:, 0] - 0.2) < 0.05) & (np.abs(p[:, 1] - 0.3) < 0.05)
    depth = view.depth.copy()
    mask = pixels_to_mask(world_cloud(view).pixels[top], depth.shape)
    depth[mask] = 0.9  # camera at 1.0 m, optical axis straight down
    view.depth = depth
    cloud = world_cloud(view, mask)
    assert len(cloud) == int(top.sum())
    assert np.max(np.abs(cloud.p_W[:, 2] - 0.1)) < 1e-6  # analytic, float rounding only
    assert np.max(np.abs(cloud.p_W[:, :2] - [0.2, 0.3])) < 0.05 * 0.9 + 1e-6  # top seen 10 % smaller


def test_holes_range_and_voxels():
    X_WC = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up_W=(1.0, 0.0, 0.0))
    view = _plane_view(X_WC)
    depth = view.depth.copy()
    depth[0, :] = np.nan
    depth[1, :] = 0.0
    depth[2, :] = np.inf
    depth[3, :] = 5.0
    view.depth = depth
    full = world_cloud(view)
    assert len(full) == 64 * 45  # NaN, 0 and inf rows dropped exactly
    near = world_cloud(view, depth_range=(0.1, 2.0))
    assert len(near) == 64 * 44  # and the 5 m row by the range
    down = voxel_downsample(near, 0.05)
    keys = np.floor(down.p_W / 0.05).astype(int)
    assert len(np.unique(keys, axis=0)) == len(down)  # one point per voxel, exactly
    assert len(down) < len(near)


def test_bad_inputs_raise_clear_errors():
    view = _plane_view(look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up_W=(1.0, 0.0, 0.0)))
    with pytest.raises(PerceptionError, match=r"mask has shape \(10, 10\).*\(48, 64\)"):
        world_cloud(view, np.ones((10, 10), bool))
    with pytest.raises(PerceptionError, match="no pixel inside the mask has valid depth"):
        world_cloud(view, np.zeros((48, 64), bool))
    view.depth = np.full((48, 64), np.nan)
    with pytest.raises(PerceptionError, match="no pixel in the image has valid depth"):
        world_cloud(view)
    with pytest.raises(PerceptionError, match="depth_range"):
        world_cloud(_plane_view(np.eye(4) @ look_at([0, 0, 1.0], [0, 0, 0], up_W=(1, 0, 0))), depth_range=(2.0, 1.0))
    with pytest.raises(PerceptionError, match="voxel_size must be a positive"):
        voxel_downsample(world_cloud(_plane_view(look_at([0, 0, 1.0], [0, 0, 0], up_W=(1, 0, 0)))), 0.0)
