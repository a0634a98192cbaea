"""Observation: render the world's cameras through SceneGraph's QueryObject (no
Simulator) and add the sensor noise of a RealSense-like depth camera.

Noise model (per pixel, seeded generator):

- depth: ``z + N(0, sigma(z)^2)`` with ``sigma(z) = a + b z^2`` (stereo depth error grows
  with the square of the distance);
- no return where the true range is outside ``[min_range, max_range]``;
- dropout with probability ``edge_dropout`` next to a depth discontinuity larger than
  ``edge_jump`` (stereo matching fails at occlusion boundaries);
- random holes (discs of ``hole_radius_px``) started at a ``hole_fraction`` of pixels;
- colour: ``N(0, color_sigma^2)`` per channel, clipped to 0-255.

The label image is the ground-truth instance map; it never enters an Episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics
from drake_twin.world.builder import RENDERER, World, base_camera_pose
from drake_twin.world.scenario import NoiseSpec

__all__ = ["RenderedView", "render_camera", "depth_sigma", "add_depth_noise", "add_color_noise", "camera_pose"]


@dataclass
class RenderedView:
    """A camera's images: ``view`` (what an Episode holds, maybe noisy), the noise-free
    depth (m, NaN = no return) and the label image mapped to object names."""

    view: CameraView
    true_depth: np.ndarray
    labels: np.ndarray  # (H, W) int: render label per pixel
    label_names: dict[int, str]

    def mask(self, name: str) -> np.ndarray:
        """(H, W) bool: pixels where object ``name`` is the visible surface."""
        values = [k for k, v in self.label_names.items() if v == name]
        return np.isin(self.labels, values)


def depth_sigma(z: np.ndarray | float, noise: NoiseSpec) -> np.ndarray | float:
    """Depth noise standard deviation (m) at range ``z`` (m)."""
    return noise.depth_sigma_a + noise.depth_sigma_b * np.square(z)


def add_depth_noise(depth: np.ndarray, noise: NoiseSpec, rng: np.random.Generator) -> np.ndarray:
    """Noisy copy of ``depth (H, W)`` metres (NaN = no return) under ``noise``."""
    z = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(z) & (z >= noise.min_range) & (z <= noise.max_range)
    filled = np.where(np.isfinite(z), z, noise.max_range * 10)
    jump = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        d = np.abs(np.diff(filled, axis=axis)) > noise.edge_jump
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        jump[tuple(lo)] |= d
        jump[tuple(hi)] |= d
    drop = jump & (rng.random(z.shape) < noise.edge_dropout)
    if noise.hole_fraction > 0:
        seeds = rng.random(z.shape) < noise.hole_fraction
        r = noise.hole_radius_px
        holes = seeds.copy()
        for dv in range(-r, r + 1):
            for du in range(-r, r + 1):
                if dv * dv + du * du <= r * r:
                    holes |= np.roll(np.roll(seeds, dv, axis=0), du, axis=1)
        drop |= holes
    noisy = z + rng.standard_normal(z.shape) * depth_sigma(np.where(valid, z, 0.0), noise)
    return np.where(valid & ~drop, noisy, np.nan).astype(np.float32)


def add_color_noise(color: np.ndarray, noise: NoiseSpec, rng: np.random.Generator) -> np.ndarray:
    c = np.asarray(color, dtype=np.float64) + rng.standard_normal(color.shape) * noise.color_sigma
    return np.clip(np.round(c), 0, 255).astype(np.uint8)


def camera_pose(world: World, camera: str) -> tuple[np.ndarray, object, np.ndarray]:
    """``(X_WC, parent_frame_id, X_PC)`` of ``camera`` ('base' or 'wrist')."""
    from pydrake.math import RigidTransform

    if camera == "base":
        X_WC = base_camera_pose(world.scenario)
        return X_WC, world.scene_graph.world_frame_id(), X_WC
    if camera == "wrist":
        from drake_twin.world.kinematics import tool_frame, wrist_camera_in_tool

        frame = tool_frame(world)
        X_BG = frame.GetFixedPoseInBodyFrame().GetAsMatrix4()
        X_PC = X_BG @ wrist_camera_in_tool(world)
        X_WB = world.plant.EvalBodyPoseInWorld(world.plant_context, frame.body()).GetAsMatrix4()
        return X_WB @ X_PC, world.plant.GetBodyFrameIdOrThrow(frame.body().index()), X_PC
    raise ValueError(f"unknown camera {camera!r}; valid: 'base', 'wrist'")


def _intrinsics(world: World, camera: str) -> tuple[CameraIntrinsics, float, float]:
    spec = world.scenario.cameras.base if camera == "base" else world.scenario.cameras.wrist
    return CameraIntrinsics.from_fov_y(spec.width, spec.height, math.radians(spec.fov_y_deg)), spec.near, spec.far


def render_camera(world: World, camera: str = "base", *, rng: np.random.Generator | None = None) -> RenderedView:
    """Render ``camera`` in the world's current state. With ``rng`` the scenario's sensor
    noise is applied (when enabled); without it the images are noise-free."""
    from pydrake.geometry import ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera, RenderCameraCore
    from pydrake.math import RigidTransform
    from pydrake.systems.sensors import CameraInfo as DrakeCameraInfo

    K, near, far = _intrinsics(world, camera)
    X_WC, parent_id, X_PC = camera_pose(world, camera)
    core = RenderCameraCore(RENDERER, DrakeCameraInfo(K.width, K.height, K.fx, K.fy, K.cx, K.cy),
                            ClippingRange(near, far), RigidTransform())
    color_camera = ColorRenderCamera(core, False)
    depth_camera = DepthRenderCamera(core, DepthRange(near * 1.001, far * 0.999))
    qo = world.query_object()
    X_PC_drake = RigidTransform(X_PC)
    rgba = np.array(qo.RenderColorImage(color_camera, parent_id, X_PC_drake).data, copy=True)
    depth = np.array(qo.RenderDepthImage(depth_camera, parent_id, X_PC_drake).data, copy=True)[:, :, 0]
    labels = np.array(qo.RenderLabelImage(color_camera, parent_id, X_PC_drake).data, copy=True)[:, :, 0].astype(int)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    color = rgba[:, :, :3].astype(np.uint8)
    noise = world.scenario.noise
    if rng is not None and noise.enabled:
        noisy_depth = add_depth_noise(depth, noise, rng)
        color = add_color_noise(color, noise, rng)
    else:
        noisy_depth = depth
    info = CameraInfo(intrinsics=K, X_WC=X_WC, distortion_model="none", depth_scale=0.001, depth_file="depth.png")
    return RenderedView(CameraView(color=color, depth=noisy_depth, camera=info), depth, labels, dict(world.label_names))
