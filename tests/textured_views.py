"""Synthetic textured observations for the selection and spin tests: a mesh rendered lit by
MeshRenderer (its headlight) from a 320x240 camera, brightened and offset (x 1.4 + 15) so the
camera's lights are not the renderer's, with 1 mm depth noise."""

from __future__ import annotations

import numpy as np

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics, invert, look_at
from drake_twin.twin.align import Observation
from drake_twin.twin.render import MeshRenderer

X_WC = look_at([0.45, -0.35, 0.5], [0.0, 0.0, 0.05])
INTRINSICS = CameraIntrinsics.from_fov_y(320, 240, np.radians(45.0))


def observe(mesh, X_WO, rng, scale: float) -> Observation:
    """The unit ``mesh`` scaled by ``scale`` at ``X_WO`` seen by the camera at ``X_WC``."""
    renderer = MeshRenderer(mesh)
    X_OC = invert(X_WO) @ X_WC
    depth = renderer.render_depth(X_OC, INTRINSICS, scale=scale, near=0.05, far=3.0)
    color = renderer.render_color(X_OC, INTRINSICS, scale=scale, near=0.05, far=3.0)
    color = np.clip(1.4 * color.astype(float) + 15.0, 0, 255).astype(np.uint8)
    depth = (depth + rng.normal(0.0, 0.001, depth.shape)).astype(np.float32)
    return Observation(np.isfinite(depth), CameraView(color, depth, CameraInfo(INTRINSICS, X_WC)))
