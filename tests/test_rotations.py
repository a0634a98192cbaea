"""Candidate rotations: uniformity of the random set, covering radius of the
super-Fibonacci set, the canonical face-down set, and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import quaternion_from_rotation, rotation_angle, rotation_from_quaternion
from drake_twin.planning.rotations import (
    CANONICAL_FACES,
    DOWN_AXIS_O,
    canonical_rotations,
    quaternions_to_rotations,
    sample_rotations,
    super_fibonacci_rotations,
    uniform_rotations,
)


def _assert_rotations(R: np.ndarray) -> None:
    # Orthonormal with det +1 to float64 rounding (entries of order 1: 1e-12).
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def _covering_radius(R: np.ndarray, n_probe: int, rng: np.random.Generator) -> float:
    """Largest angle (radians) from a random probe rotation to its nearest set member:
    a lower estimate of the covering radius."""
    Q = np.array([quaternion_from_rotation(r) for r in R])
    P = rng.standard_normal((n_probe, 4))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    nearest = np.abs(P @ Q.T).max(axis=1)
    return float(2 * np.arccos(np.clip(nearest, -1.0, 1.0)).max())


def test_quaternions_to_rotations_matches_geometry():
    q = np.random.default_rng(0).standard_normal((50, 4))
    expected = np.array([rotation_from_quaternion(qi) for qi in q])
    np.testing.assert_allclose(quaternions_to_rotations(q), expected, atol=1e-14)  # same formula, rounding only


def test_uniform_rotations_are_haar_distributed():
    n = 4000
    R = uniform_rotations(n, np.random.default_rng(0))
    _assert_rotations(R)
    # Under the Haar measure E[R] = 0 and every entry has variance 1/3, so the sample
    # mean of an entry has standard error sqrt(1/(3n)) = 0.0091; 4.5 sigma over the 9.
    np.testing.assert_allclose(R.mean(axis=0), 0.0, atol=4.5 * np.sqrt(1 / (3 * n)))
    # The rotation angle has CDF (theta - sin theta) / pi; a KS test at p > 0.001
    # rejects a wrong sampler (e.g. uniform Euler angles) with certainty at n = 4000.
    theta = np.array([rotation_angle(r) for r in R])
    assert stats.kstest(theta, lambda t: (t - np.sin(t)) / np.pi).pvalue > 1e-3


def test_uniform_rotations_are_reproducible_from_the_generator():
    a = uniform_rotations(10, np.random.default_rng(7))
    b = uniform_rotations(10, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)  # same seed, same numbers: exact


@pytest.mark.parametrize("n", [64, 512])
def test_super_fibonacci_covers_so3(n):
    R = super_fibonacci_rotations(n)
    _assert_rotations(R)
    np.testing.assert_array_equal(R, super_fibonacci_rotations(n))  # deterministic
    rng = np.random.default_rng(1)
    covering = _covering_radius(R, 20000, rng)
    # Volume bound: a ball of radius r holds a fraction (r - sin r) / pi ~ r^3 / (6 pi)
    # of SO(3), so n balls cover it only if r >= (6 pi / n)^(1/3) (38 / 19 deg).
    # Measured 1.5x that bound; a Haar-random set of the same size 2.2x. 1.75x
    # separates the two with room for the probe estimate's spread.
    bound = (6 * np.pi / n) ** (1 / 3)
    assert bound <= covering < 1.75 * bound, np.degrees([covering, bound])
    random_covering = _covering_radius(uniform_rotations(n, np.random.default_rng(2)), 20000, rng)
    assert covering < random_covering


def test_canonical_set_has_six_faces_times_yaws_with_the_right_axis_down():
    yaw_steps = 8
    rs = canonical_rotations(yaw_steps)
    assert len(rs) == 6 * yaw_steps and rs.R_WO.shape == (48, 3, 3)
    _assert_rotations(rs.R_WO)
    assert sorted(set(rs.labels)) == sorted(CANONICAL_FACES)
    assert all(rs.labels.count(face) == yaw_steps for face in CANONICAL_FACES)
    for R, face, yaw in zip(rs.R_WO, rs.labels, rs.yaws):
        # The named object axis points straight down; rounding only (1e-12).
        np.testing.assert_allclose(R @ DOWN_AXIS_O[face], [0, 0, -1], atol=1e-12)
    # Within a face the yaws are the 8 evenly spaced angles: consecutive members differ
    # by a 45 deg turn about world z (1e-9 rad: arccos near cos = 0.7 is well conditioned).
    upright = rs.R_WO[np.array(rs.labels) == "upright"]
    for a, b in zip(upright[:-1], upright[1:]):
        assert abs(rotation_angle(b @ a.T) - np.pi / 4) < 1e-9
        np.testing.assert_allclose((b @ a.T)[2], [0, 0, 1], atol=1e-12)
    # All 48 are distinct (closest pair at least 45 deg apart, minus rounding).
    angles = [rotation_angle(a.T @ b) for i, a in enumerate(rs.R_WO) for b in rs.R_WO[i + 1:]]
    assert min(angles) > np.pi / 4 - 1e-9


def test_sample_rotations_combines_and_labels():
    rs = sample_rotations(20, yaw_steps=4, rng=np.random.default_rng(0))
    assert len(rs) == 24 + 20 and rs.R_WO.shape == (44, 3, 3)
    assert rs.labels[:24] == canonical_rotations(4).labels and rs.labels[24:] == ("uniform",) * 20
    assert np.all(np.isnan(rs.yaws[24:])) and np.all(np.isfinite(rs.yaws[:24]))
    only_fib = sample_rotations(30, yaw_steps=4, include_canonical=False, uniform="super_fibonacci")
    np.testing.assert_array_equal(only_fib.R_WO, super_fibonacci_rotations(30))  # exact: same function
    assert len(sample_rotations(0, yaw_steps=2)) == 12


def test_bad_input_errors():
    with pytest.raises(DrakeTwinError, match="needs rng"):
        sample_rotations(5, yaw_steps=2)
    with pytest.raises(DrakeTwinError, match="Valid choices: 'random', 'super_fibonacci'"):
        sample_rotations(5, yaw_steps=2, uniform="halton")
    with pytest.raises(DrakeTwinError, match="non-negative integer"):
        sample_rotations(-1, yaw_steps=2)
    with pytest.raises(DrakeTwinError, match="yaw_steps must be"):
        canonical_rotations(2.5)
    with pytest.raises(DrakeTwinError, match="Valid faces: '\\+x_down'"):
        canonical_rotations(2, faces=("sideways",))
    with pytest.raises(DrakeTwinError, match="numpy.random.Generator"):
        uniform_rotations(3, 42)
