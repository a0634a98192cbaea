"""Deterministic near-uniform rotation sets covering SO(3) for pose hypotheses."""

from __future__ import annotations

import numpy as np

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import rotation_from_quaternion

__all__ = ["super_fibonacci_rotations", "rotation_distances", "covering_radius"]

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
    return np.stack([rotation_from_quaternion(qi) for qi in q])


def rotation_distances(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angles (radians) between every rotation of ``R_a (n, 3, 3)`` and
    ``R_b (m, 3, 3)``: an ``(n, m)`` array."""
    traces = np.einsum("nij,mij->nm", R_a, R_b)  # trace(R_a^T R_b)
    return np.arccos(np.clip((traces - 1.0) / 2.0, -1.0, 1.0))


def covering_radius(rotations: np.ndarray, rng: np.random.Generator, *, samples: int = 20000) -> float:
    """Monte-Carlo estimate (radians) of the covering radius of ``rotations``: the largest
    angle from a uniformly random rotation to its nearest member of the set."""
    q = rng.normal(size=(samples, 4))
    R = np.stack([rotation_from_quaternion(qi) for qi in q])
    return float(rotation_distances(R, rotations).min(axis=1).max())
