"""World-frame point clouds from an RGB-D :class:`~drake_twin.episode.CameraView`.

A :class:`Cloud` keeps, for every point, the pixel it came from, so anything
decided on the cloud (a cluster, a plane) maps back to an image mask exactly.

Example::

    cloud = world_cloud(episode.view, depth_range=(0.1, 2.0), voxel_size=0.005)
    cloud.p_W      # (N, 3) float metres, world frame
    cloud.pixels   # (N, 2) int (v, u) = (row, column)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_twin.episode import CameraView
from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import depth_to_points, transform_points

__all__ = ["PerceptionError", "Cloud", "world_cloud", "voxel_downsample", "pixels_to_mask"]


class PerceptionError(DrakeTwinError):
    """Bad input to a perception step (mask of the wrong shape, no valid depth, empty cloud)."""

    exit_code = 5


@dataclass(frozen=True)
class Cloud:
    """Points in world with their colour and source pixel.

    p_W : (N, 3) float, metres, world frame
    rgb : (N, 3) uint8, or None when colours were not asked for
    pixels : (N, 2) int, (v, u) = (row, column) of the pixel each point came from
    """

    p_W: np.ndarray
    rgb: np.ndarray | None
    pixels: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.p_W)
        if self.p_W.shape != (n, 3) or self.pixels.shape != (n, 2):
            raise PerceptionError(f"Cloud: p_W must be (N, 3) and pixels (N, 2); got {self.p_W.shape}, {self.pixels.shape}")
        if self.rgb is not None and self.rgb.shape != (n, 3):
            raise PerceptionError(f"Cloud: rgb must be (N, 3) like p_W; got {self.rgb.shape} for N = {n}")

    def __len__(self) -> int:
        return len(self.p_W)

    def select(self, index: np.ndarray) -> "Cloud":
        """The sub-cloud at ``index`` (a boolean mask or integer indices)."""
        return Cloud(self.p_W[index], None if self.rgb is None else self.rgb[index], self.pixels[index])


def world_cloud(view: CameraView, mask: np.ndarray | None = None, *, with_colors: bool = True,
                depth_range: tuple[float, float] | None = None, voxel_size: float | None = None) -> Cloud:
    """Back-project ``view.depth`` (metres; 0 / NaN / inf = no return) through the
    view's intrinsics and ``X_WC`` into a world-frame :class:`Cloud`.

    mask : (H, W) bool, optional; only these pixels are used
    depth_range : (near, far) metres along the optical axis; returns outside are dropped
    voxel_size : metres; when given, :func:`voxel_downsample` is applied

    Raises :class:`PerceptionError` when the mask does not match the image, the
    depth range is malformed, or no pixel has valid depth (the message says which).
    """
    depth = np.asarray(view.depth, dtype=np.float32)
    h, w = view.intrinsics.height, view.intrinsics.width
    if depth.shape != (h, w):
        raise PerceptionError(f"depth image is {depth.shape[1]}x{depth.shape[0]} but the camera is {w}x{h}")
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != (h, w):
            raise PerceptionError(f"mask has shape {mask.shape} but the image is (H, W) = {(h, w)}")
        valid &= mask.astype(bool)
    if depth_range is not None:
        near, far = (float(v) for v in depth_range)
        if not (0 <= near < far):
            raise PerceptionError(f"depth_range must be (near, far) with 0 <= near < far metres, got {depth_range!r}")
        with np.errstate(invalid="ignore"):
            valid &= (depth >= near) & (depth <= far)
    if not valid.any():
        what = "inside the mask" if mask is not None else "in the image"
        raise PerceptionError(f"no pixel {what} has valid depth (all zero, NaN or outside depth_range {depth_range})")
    p_CP, pixels = depth_to_points(depth, view.intrinsics, valid, return_pixels=True)
    p_W = transform_points(view.X_WC, p_CP)
    rgb = None
    if with_colors:
        color = np.asarray(view.color)
        if color.shape[:2] != (h, w):
            raise PerceptionError(f"color image is {color.shape[1]}x{color.shape[0]} but the camera is {w}x{h}")
        rgb = color[pixels[:, 0], pixels[:, 1], :3].astype(np.uint8)
    cloud = Cloud(p_W, rgb, pixels.astype(np.int64))
    return voxel_downsample(cloud, voxel_size) if voxel_size else cloud


def voxel_downsample(cloud: Cloud, voxel_size: float) -> Cloud:
    """One point per occupied voxel of edge ``voxel_size`` metres: the point nearest
    the voxel's mean (so its pixel and colour stay real measurements, not averages)."""
    if not voxel_size > 0:
        raise PerceptionError(f"voxel_size must be a positive number of metres, got {voxel_size!r}")
    if len(cloud) == 0:
        raise PerceptionError("cannot downsample an empty cloud")
    keys = np.floor(cloud.p_W / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    means = np.zeros((len(counts), 3))
    np.add.at(means, inverse, cloud.p_W)
    means /= counts[:, None]
    dist = np.linalg.norm(cloud.p_W - means[inverse], axis=1)
    order = np.lexsort((dist, inverse))  # by voxel, nearest first
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return cloud.select(np.sort(order[first]))


def pixels_to_mask(pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask that is true at the ``(v, u)`` ``pixels`` (N, 2)."""
    mask = np.zeros(shape, dtype=bool)
    if len(pixels):
        mask[pixels[:, 0], pixels[:, 1]] = True
    return mask
