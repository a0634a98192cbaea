"""SE(3) helpers and camera geometry on plain numpy arrays (no Drake).

Poses are ``(4, 4)`` float homogeneous transforms named in Drake's monogram
notation: ``X_WC`` is frame C expressed in frame W, so ``p_W = X_WC @ p_C``.
Quaternions are ``[w, x, y, z]`` (unit). Points are ``(N, 3)`` float arrays.
Camera frames follow Drake and OpenCV: +x right, +y down, +z along the optical axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from drake_twin.errors import DrakeTwinError

__all__ = [
    "CameraIntrinsics",
    "make_transform",
    "invert",
    "transform_points",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "rotation_from_axis_angle",
    "rotation_between",
    "rotation_angle",
    "pose_to_dict",
    "pose_from_dict",
    "look_at",
    "depth_to_points",
    "project_points",
]


def make_transform(R: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """``(4, 4)`` transform from rotation ``R (3, 3)`` and translation ``p (3,)``."""
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = np.asarray(p, dtype=float).reshape(3)
    return X


def invert(X_AB: np.ndarray) -> np.ndarray:
    """``X_BA`` from ``X_AB``."""
    R = X_AB[:3, :3]
    return make_transform(R.T, -R.T @ X_AB[:3, 3])


def transform_points(X_AB: np.ndarray, p_BQ: np.ndarray) -> np.ndarray:
    """``p_AQ (N, 3)`` from points ``p_BQ (N, 3)`` in frame B."""
    p = np.asarray(p_BQ, dtype=float).reshape(-1, 3)
    return p @ X_AB[:3, :3].T + X_AB[:3, 3]


def rotation_from_rpy(rpy) -> np.ndarray:
    """Rotation from roll-pitch-yaw (radians), ``R = Rz(yaw) Ry(pitch) Rx(roll)``
    (URDF / Drake ``RollPitchYaw`` convention)."""
    r, p, y = np.asarray(rpy, dtype=float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rpy_from_rotation(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw (radians) of ``R``; inverse of :func:`rotation_from_rpy`."""
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) > 1e-9:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def rotation_from_quaternion(q_wxyz) -> np.ndarray:
    """Rotation from a quaternion ``[w, x, y, z]`` (normalised here)."""
    q = np.asarray(q_wxyz, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise DrakeTwinError(f"quaternion {q.tolist()} has zero or non-finite norm")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` for rotation ``R``."""
    m = np.asarray(R, dtype=float)
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_from_axis_angle(axis, angle: float) -> np.ndarray:
    """Rotation of ``angle`` radians about unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rotation_between(u, v) -> np.ndarray:
    """The smallest rotation taking direction ``u`` to direction ``v`` (a half turn
    about a perpendicular axis, the y x u one when possible, when they are opposite)."""
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    v = np.asarray(v, dtype=float) / np.linalg.norm(v)
    axis = np.cross(u, v)
    if np.linalg.norm(axis) < 1e-9:
        if u @ v > 0:
            return np.eye(3)
        axis = np.cross(u, [0.0, 1.0, 0.0] if abs(u[1]) < 0.9 else [1.0, 0.0, 0.0])
        return rotation_from_axis_angle(axis, np.pi)
    return rotation_from_axis_angle(axis, float(np.arccos(np.clip(u @ v, -1.0, 1.0))))


def rotation_angle(R_AB: np.ndarray) -> float:
    """Angle (radians, in [0, pi]) of the rotation ``R_AB``."""
    return float(np.arccos(np.clip((np.trace(R_AB) - 1.0) / 2.0, -1.0, 1.0)))


def look_at(p_WEye, p_WTarget, up_W=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera pose ``X_WC`` at ``p_WEye`` looking at ``p_WTarget`` (+z forward,
    +y down, image up towards ``up_W``)."""
    eye = np.asarray(p_WEye, dtype=float)
    z = np.asarray(p_WTarget, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_W, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise DrakeTwinError("look_at: viewing direction is parallel to the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


def pose_to_dict(X: np.ndarray) -> dict:
    """YAML/JSON form of a pose: ``{xyz: [x, y, z], wxyz: [w, x, y, z]}`` (metres)."""
    return {
        "xyz": [float(v) for v in X[:3, 3]],
        "wxyz": [float(v) for v in quaternion_from_rotation(X[:3, :3])],
    }


def pose_from_dict(data: Mapping[str, Any], *, where: str = "pose") -> np.ndarray:
    """Pose from ``{xyz, wxyz}``, ``{xyz, rpy}`` (radians) or ``{matrix: 4x4}``."""
    if not isinstance(data, Mapping):
        raise DrakeTwinError(f"{where}: expected a mapping with 'xyz' and 'wxyz' or 'rpy', got {data!r}")
    keys = set(data)
    valid = [{"xyz", "wxyz"}, {"xyz", "rpy"}, {"matrix"}, {"xyz"}]
    if keys not in valid:
        raise DrakeTwinError(
            f"{where}: keys {sorted(keys)} are not a pose. Valid forms: "
            "{xyz, wxyz}, {xyz, rpy}, {matrix}"
        )
    try:
        if "matrix" in data:
            X = np.asarray(data["matrix"], dtype=float).reshape(4, 4)
            R = X[:3, :3]
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(X[3], [0, 0, 0, 1]):
                raise DrakeTwinError(f"{where}: matrix is not a rigid transform")
            return X
        p = np.asarray(data["xyz"], dtype=float).reshape(3)
        if "wxyz" in data:
            R = rotation_from_quaternion(np.asarray(data["wxyz"], dtype=float).reshape(4))
        elif "rpy" in data:
            R = rotation_from_rpy(np.asarray(data["rpy"], dtype=float).reshape(3))
        else:
            R = np.eye(3)
    except (TypeError, ValueError) as exc:
        raise DrakeTwinError(f"{where}: malformed numbers ({exc})") from None
    if not np.all(np.isfinite(p)):
        raise DrakeTwinError(f"{where}: translation {p.tolist()} is not finite")
    return make_transform(R, p)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics. ``K`` is ``(3, 3)``; pixels are ``(u, v)`` = (column, row)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K, width: int, height: int) -> "CameraIntrinsics":
        K = np.asarray(K, dtype=float).reshape(3, 3)
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @classmethod
    def from_fov_y(cls, width: int, height: int, fov_y: float) -> "CameraIntrinsics":
        """Square-pixel intrinsics with vertical field of view ``fov_y`` (radians)."""
        f = height / (2.0 * np.tan(fov_y / 2.0))
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, mask: np.ndarray | None = None,
                    *, return_pixels: bool = False):
    """Back-project a depth image (metres, ``(H, W)``; 0 or NaN = no return) to
    camera-frame points ``p_CP (N, 3)``, optionally only where ``mask`` is true.
    With ``return_pixels`` also returns the ``(N, 2)`` int ``(v, u)`` pixel indices."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(float)
    x = (u - intrinsics.cx) * z / intrinsics.fx
    y = (v - intrinsics.cy) * z / intrinsics.fy
    points = np.column_stack([x, y, z])
    if return_pixels:
        return points, np.column_stack([v, u])
    return points


def project_points(p_CP: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` float ``(u, v)`` of camera-frame points (z > 0)."""
    p = np.asarray(p_CP, dtype=float).reshape(-1, 3)
    z = p[:, 2]
    return np.column_stack([intrinsics.fx * p[:, 0] / z + intrinsics.cx, intrinsics.fy * p[:, 1] / z + intrinsics.cy])
