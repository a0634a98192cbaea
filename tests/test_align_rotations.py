"""Principal-axis hypotheses of the coarse stage (drake_twin/twin/align/rotations.py):
the elongation measure and the rotations that put a model's long axis on the observed one."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import rotation_from_quaternion
from drake_twin.twin.align import AlignConfig
from drake_twin.twin.align.rotations import elongation, principal_axis_rotations, rotation_distances


def _ellipsoid_cloud(rng, n=3000, radii=(0.3, 0.1, 0.05)):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * np.asarray(radii)


def test_elongation_is_the_ratio_of_the_two_largest_principal_spreads():
    rng = np.random.default_rng(0)
    # points on an ellipsoid with radii 0.3 / 0.1 / 0.05: spreads in the ratio 3 : 1, up to
    # sampling (3000 points: a few %)
    assert elongation(_ellipsoid_cloud(rng)) == pytest.approx(3.0, rel=0.05)
    assert elongation(_ellipsoid_cloud(rng, radii=(0.1, 0.1, 0.1))) == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_principal_axis_rotations_hold_the_true_rotation_within_half_a_spin(seed):
    rng = np.random.default_rng(seed)
    p_O = _ellipsoid_cloud(rng) + [0.02, 0.0, 0.0]  # off-centre: the axes, not the origin, matter
    R_true = rotation_from_quaternion(rng.normal(size=4))
    p_V = _ellipsoid_cloud(rng) @ R_true.T + [0.1, -0.2, 0.9]  # another sampling, turned and moved
    R = principal_axis_rotations(p_O, p_V, 12)
    assert R.shape == (24, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    # the long axis lands on the observed one (two samplings' axes agree within ~1 deg) and
    # the turn about it is a multiple of 30 deg: the nearest member is at most 15 deg away
    angles = rotation_distances(R, R_true[None])[:, 0]
    assert np.degrees(angles.min()) < 15.0 + 2.0, np.degrees(angles.min())


def test_principal_axis_settings_are_checked():
    with pytest.raises(DrakeTwinError, match="spins must be a positive integer"):
        principal_axis_rotations(np.eye(3), np.eye(3), 0)
    with pytest.raises(ValueError, match="principal_axis_elongation >= 1"):
        AlignConfig(principal_axis_elongation=0.5)


def test_negative_corrections_are_a_clear_error():
    with pytest.raises(ValueError, match="coarse_corrections and local_corrections must be >= 0"):
        AlignConfig(local_corrections=-1)
