"""Deterministic near-uniform rotation sets covering SO(3) for pose hypotheses."""

from __future__ import annotations

import numpy as np

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import rotation_from_axis_angle

__all__ = ["super_fibonacci_rotations", "rotation_distances", "covering_radius", "principal_axis_rotations",
           "elongation"]

# Alexa, "Super-Fibonacci Spirals: Fast, Low-Discrepancy Sampling of SO(3)", CVPR 2022.
_PHI = np.sqrt(2.0)
_PSI = 1.533751168755204288118041


def super_fibonacci_rotations(n: int) -> np.ndarray:
    """``(n, 3, 3)`` rotations of the super-Fibonacci spiral: deterministic, near-uniform
    over SO(3) for every ``n`` (no random choice, so no generator)."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise DrakeTwinError(f"number of rotations must be a positive integer, got {n!r}")
    s = np.arange(n) + 0.5
    t = s / n
    r, R = np.sqrt(t), np.sqrt(1.0 - t)
    alpha, beta = 2.0 * np.pi * s / _PHI, 2.0 * np.pi * s / _PSI
    q = np.column_stack([r * np.sin(alpha), r * np.cos(alpha), R * np.sin(beta), R * np.cos(beta)])
    return _rotations_from_quaternions(q)


def _rotations_from_quaternions(q_wxyz: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` rotations of quaternions ``(n, 4)`` ``[w, x, y, z]`` (normalised here):
    :func:`drake_twin.geometry.rotation_from_quaternion` for all rows at once."""
    q = np.asarray(q_wxyz, dtype=float)
    norm = np.linalg.norm(q, axis=1)
    if not np.all(np.isfinite(norm) & (norm >= 1e-12)):
        raise DrakeTwinError("quaternions must have a finite, non-zero norm")
    w, x, y, z = (q / norm[:, None]).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def rotation_distances(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angles (radians) between every rotation of ``R_a (n, 3, 3)`` and
    ``R_b (m, 3, 3)``: an ``(n, m)`` array."""
    traces = np.einsum("nij,mij->nm", R_a, R_b)  # trace(R_a^T R_b)
    return np.arccos(np.clip((traces - 1.0) / 2.0, -1.0, 1.0))


def covering_radius(rotations: np.ndarray, rng: np.random.Generator, *, samples: int = 20000) -> float:
    """Monte-Carlo estimate (radians) of the covering radius of ``rotations``: the largest
    angle from a uniformly random rotation to its nearest member of the set."""
    R = _rotations_from_quaternions(rng.normal(size=(samples, 4)))
    return float(rotation_distances(R, rotations).min(axis=1).max())


def _principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations ``(3,)`` along the principal axes, largest first, and the axes
    as the columns of ``(3, 3)``."""
    centred = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    values, vectors = np.linalg.eigh(centred.T @ centred / max(len(centred), 1))
    order = np.argsort(values)[::-1]
    return np.sqrt(np.maximum(values[order], 0.0)), vectors[:, order]


def elongation(points: np.ndarray) -> float:
    """Ratio of the largest to the second-largest principal standard deviation of ``points (N, 3)``."""
    std, _ = _principal_axes(points)
    return float(std[0] / max(std[1], 1e-12))


def principal_axis_rotations(points_O: np.ndarray, points_V: np.ndarray, spins: int) -> np.ndarray:
    """``(2 spins, 3, 3)`` rotations ``R_VO`` that turn the long principal axis of the
    model's points ``points_O`` onto that of the observed points ``points_V``, either way
    round, each turned about that axis in ``spins`` steps of ``360 / spins`` degrees. For an
    elongated object (a banana) a turn of a degree or two about a short axis swings its tip
    off the silhouette: a uniform set's nearest member (20-30 degrees away with 240) scores
    no better than a wrong one, and the local search starts from no slope; the observed
    cloud's long axis is seen even in a partial view."""
    if not isinstance(spins, (int, np.integer)) or spins < 1:
        raise DrakeTwinError(f"spins must be a positive integer, got {spins!r}")
    _, A_O = _principal_axes(points_O)
    _, A_V = _principal_axes(points_V)
    out = []
    for sign in (1.0, -1.0):
        # an orthonormal frame of O's axes onto one of V's: the long axis onto +-the observed long axis
        B_V = np.column_stack([sign * A_V[:, 0], A_V[:, 1], np.cross(sign * A_V[:, 0], A_V[:, 1])])
        B_O = np.column_stack([A_O[:, 0], A_O[:, 1], np.cross(A_O[:, 0], A_O[:, 1])])
        R_align = B_V @ B_O.T
        for k in range(spins):
            out.append(rotation_from_axis_angle(B_V[:, 0], 2.0 * np.pi * k / spins) @ R_align)
    return np.asarray(out)
