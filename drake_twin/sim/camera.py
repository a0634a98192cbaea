"""The outcome camera: a fixed, front-facing RGB camera tilted 60° down (the paper's
setup) aimed at the interaction region, rendering each rollout's final state for the
VLM judge and the review.

It renders through the scene's QueryObject with the scene's VTK engine
(:data:`drake_twin.sim.scene.RENDERER`), passing its pose ``X_WC`` each time: no
sensor system in the diagram, and moving it costs nothing (NOTES-drake.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_twin.errors import ConfigError
from drake_twin.geometry import CameraIntrinsics, look_at, project_points, transform_points, invert

__all__ = ["OutcomeCameraConfig", "OutcomeCamera", "outcome_camera_pose"]


@dataclass(frozen=True)
class OutcomeCameraConfig:
    """``distance`` m from the region centre; ``tilt_deg`` the optical axis' angle to
    the horizontal (negative = looking down); ``azimuth_deg`` where the camera stands
    around the centre (0 = on +x, looking back at the robot: front-facing)."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 45.0
    distance: float = 0.6
    tilt_deg: float = -60.0
    azimuth_deg: float = 0.0
    near: float = 0.05
    far: float = 3.0

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0 or not 0 < self.fov_y_deg < 180:
            raise ValueError("width, height must be positive and fov_y_deg in (0, 180)")
        if self.distance <= self.near or self.far <= self.near or self.near <= 0:
            raise ValueError(f"need 0 < near < distance and near < far, got near={self.near}, "
                             f"distance={self.distance}, far={self.far}")
        if not -90 < self.tilt_deg < 0:
            raise ValueError(f"tilt_deg must be in (-90, 0) (looking down), got {self.tilt_deg}")


def outcome_camera_pose(p_W_center, distance: float, *, tilt_deg: float = -60.0,
                        azimuth_deg: float = 0.0) -> np.ndarray:
    """``X_WC`` of a camera ``distance`` m from ``p_W_center (3,)`` looking at it with
    its optical axis ``tilt_deg`` below the horizontal, image up towards +z."""
    el, az = math.radians(-tilt_deg), math.radians(azimuth_deg)
    center = np.asarray(p_W_center, dtype=float).reshape(3)
    if not np.all(np.isfinite(center)) or not distance > 0:
        raise ConfigError(f"camera centre must be finite and distance positive, got {center.tolist()}, {distance}")
    eye = center + distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return look_at(eye, center)


class OutcomeCamera:
    """A fixed RGB camera aimed at ``p_W_center``; :meth:`render` returns ``(H, W, 3) uint8``."""

    def __init__(self, p_W_center, config: OutcomeCameraConfig = OutcomeCameraConfig()):
        from pydrake.geometry import ClippingRange, ColorRenderCamera, RenderCameraCore
        from pydrake.math import RigidTransform
        from pydrake.systems.sensors import CameraInfo

        from drake_twin.sim.scene import RENDERER

        self.config = config
        self.X_WC = outcome_camera_pose(p_W_center, config.distance, tilt_deg=config.tilt_deg,
                                        azimuth_deg=config.azimuth_deg)
        self.intrinsics = CameraIntrinsics.from_fov_y(config.width, config.height, math.radians(config.fov_y_deg))
        k = self.intrinsics
        info = CameraInfo(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
        self._camera = ColorRenderCamera(RenderCameraCore(RENDERER, info, ClippingRange(config.near, config.far),
                                                          RigidTransform()))
        self._X_WC = RigidTransform(self.X_WC)

    def project(self, p_WP) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` ``(u, v)`` of world points ``p_WP (N, 3)``."""
        return project_points(transform_points(invert(self.X_WC), p_WP), self.intrinsics)

    def render(self, scene) -> np.ndarray:
        """RGB of ``scene``'s current state, ``(H, W, 3) uint8``."""
        query = scene.query_object()
        image = query.RenderColorImage(self._camera, scene.scene_graph.world_frame_id(), self._X_WC)
        return np.array(image.data[:, :, :3], dtype=np.uint8, copy=True)
