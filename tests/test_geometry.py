"""SE(3) and camera helpers, checked against Drake and by their algebraic properties."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.common.eigen_geometry import Quaternion

from drake_twin.geometry import (
    CameraIntrinsics,
    depth_to_points,
    invert,
    look_at,
    make_transform,
    pose_from_dict,
    pose_to_dict,
    project_points,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_rpy,
    rpy_from_rotation,
    transform_points,
)

angles = st.floats(-3.0, 3.0, allow_nan=False)
rpys = st.tuples(angles, st.floats(-1.5, 1.5), angles)
EPS = 1e-9  # double-precision round-off on unit-scale rotations


@settings(max_examples=60, deadline=None)
@given(rpy=rpys)
def test_rpy_matches_drake_and_round_trips(rpy):
    R = rotation_from_rpy(rpy)
    assert np.allclose(R, RollPitchYaw(rpy).ToRotationMatrix().matrix(), atol=EPS)
    assert np.allclose(rotation_from_rpy(rpy_from_rotation(R)), R, atol=1e-7)  # near gimbal lock arcsin loses ~1e-8


@settings(max_examples=60, deadline=None)
@given(rpy=rpys)
def test_quaternion_matches_drake_and_sign_is_canonical(rpy):
    R = rotation_from_rpy(rpy)
    q = quaternion_from_rotation(R)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < EPS
    assert np.allclose(Quaternion(q / np.linalg.norm(q)).rotation(), R, atol=1e-8)
    assert np.allclose(rotation_from_quaternion(-q), R, atol=EPS)  # q and -q are the same rotation


@settings(max_examples=40, deadline=None)
@given(rpy=rpys, p=st.tuples(angles, angles, angles))
def test_invert_and_transform_points_agree_with_drake(rpy, p):
    X = make_transform(rotation_from_rpy(rpy), p)
    assert np.allclose(invert(X) @ X, np.eye(4), atol=EPS)
    pts = np.array([[0.1, -0.2, 0.3], [1.0, 2.0, -3.0]])
    ref = RigidTransform(RollPitchYaw(rpy), np.array(p)).multiply(pts.T).T
    assert np.allclose(transform_points(X, pts), ref, atol=EPS)
    assert np.allclose(pose_from_dict(pose_to_dict(X)), X, atol=1e-8)


def test_pose_dict_forms():
    X = pose_from_dict({"xyz": [1, 2, 3], "rpy": [0, 0, np.pi / 2]})
    assert np.allclose(X[:3, 0], [0, 1, 0], atol=EPS) and np.allclose(X[:3, 3], [1, 2, 3])
    assert np.allclose(pose_from_dict({"matrix": X.tolist()}), X)


def test_depth_back_projection_inverts_projection():
    K = CameraIntrinsics.from_fov_y(64, 48, np.deg2rad(60))
    depth = np.full((48, 64), 0.8, dtype=np.float32)
    depth[0, 0] = np.nan
    depth[1, 1] = 0.0
    pts, pix = depth_to_points(depth, K, return_pixels=True)
    assert len(pts) == 64 * 48 - 2  # NaN and 0 are "no return"
    uv = project_points(pts, K)
    assert np.allclose(uv[:, 0], pix[:, 1], atol=1e-4) and np.allclose(uv[:, 1], pix[:, 0], atol=1e-4)  # float32 depth


def test_look_at_points_the_optical_axis_at_the_target():
    X_WC = look_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    z = X_WC[:3, 2]
    assert np.allclose(z, -np.array([1.0, 0.0, 0.5]) / np.linalg.norm([1.0, 0.0, 0.5]))
    assert X_WC[2, 1] < 0  # image +y (down) points to world -z: the image is upright
