"""Candidate release rotations ``R_WO`` of the manipulated object.

Two families, combined by :func:`sample_rotations`:

- a (near-)uniform cover of SO(3): seeded Haar-random rotations from normalised
  Gaussian quaternions (:func:`uniform_rotations`), or the deterministic
  super-Fibonacci spiral of Alexa (CVPR 2022, "Super-Fibonacci Spirals: Fast,
  Low-Discrepancy Sampling of SO(3)") (:func:`super_fibonacci_rotations`);
- the canonical face-down set (:func:`canonical_rotations`): the object upright, upside
  down, or lying on each side (its +x, -x, +y or -y axis pointing down), each turned
  by ``yaw_steps`` evenly spaced yaw angles about world +z. These are the attitudes a
  dropped object ends in, so they deserve samples of their own.

Rotations are ``(M, 3, 3)`` float arrays; ``R_WO`` maps object-frame vectors to the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from drake_twin.errors import DrakeTwinError, choices
from drake_twin.geometry import rotation_from_axis_angle

__all__ = [
    "CANONICAL_FACES",
    "DOWN_AXIS_O",
    "RotationSet",
    "canonical_rotations",
    "quaternions_to_rotations",
    "sample_rotations",
    "super_fibonacci_rotations",
    "uniform_rotations",
]

CANONICAL_FACES: tuple[str, ...] = ("upright", "upside_down", "+x_down", "-x_down", "+y_down", "-y_down")

#: For each canonical face, the object-frame axis that points along world -z.
DOWN_AXIS_O: dict[str, np.ndarray] = {
    "upright": np.array([0.0, 0.0, -1.0]),
    "upside_down": np.array([0.0, 0.0, 1.0]),
    "+x_down": np.array([1.0, 0.0, 0.0]),
    "-x_down": np.array([-1.0, 0.0, 0.0]),
    "+y_down": np.array([0.0, 1.0, 0.0]),
    "-y_down": np.array([0.0, -1.0, 0.0]),
}

# R_WO of each face at zero yaw: R_WO @ DOWN_AXIS_O[face] == [0, 0, -1].
_FACE_R_WO: dict[str, np.ndarray] = {
    "upright": np.eye(3),
    "upside_down": rotation_from_axis_angle([1, 0, 0], np.pi),
    "+x_down": rotation_from_axis_angle([0, 1, 0], np.pi / 2),
    "-x_down": rotation_from_axis_angle([0, 1, 0], -np.pi / 2),
    "+y_down": rotation_from_axis_angle([1, 0, 0], -np.pi / 2),
    "-y_down": rotation_from_axis_angle([1, 0, 0], np.pi / 2),
}

UNIFORM_LABEL = "uniform"


@dataclass(frozen=True)
class RotationSet:
    """Candidate rotations with where each came from.

    R_WO : (M, 3, 3) float
    labels : (M,) str, a :data:`CANONICAL_FACES` name or ``"uniform"``
    yaws : (M,) float, the yaw (radians) of canonical ones about world +z, NaN for uniform
    """

    R_WO: np.ndarray
    labels: tuple[str, ...]
    yaws: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


def quaternions_to_rotations(q_wxyz: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations from ``(N, 4)`` quaternions ``[w, x, y, z]`` (normalised here)."""
    q = np.asarray(q_wxyz, dtype=float).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)


def _check_count(n: int, name: str) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise DrakeTwinError(f"{name} must be a non-negative integer, got {n!r}")


def uniform_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3, 3)`` Haar-uniform random rotations (normalised 4-D Gaussian quaternions)."""
    _check_count(n, "n")
    if not isinstance(rng, np.random.Generator):
        raise DrakeTwinError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return quaternions_to_rotations(rng.standard_normal((n, 4))) if n else np.zeros((0, 3, 3))


def super_fibonacci_rotations(n: int) -> np.ndarray:
    """``(n, 3, 3)`` deterministic low-discrepancy rotations (super-Fibonacci spiral)."""
    _check_count(n, "n")
    phi = np.sqrt(2.0)
    psi = 1.533751168755204288118041  # the real root of psi^4 = psi + 4 (Alexa 2022)
    s = np.arange(n) + 0.5
    r = np.sqrt(s / n)
    big_r = np.sqrt(1.0 - s / n)
    alpha = 2.0 * np.pi * s / phi
    beta = 2.0 * np.pi * s / psi
    q_xyzw = np.column_stack([r * np.sin(alpha), r * np.cos(alpha), big_r * np.sin(beta), big_r * np.cos(beta)])
    return quaternions_to_rotations(q_xyzw[:, [3, 0, 1, 2]]) if n else np.zeros((0, 3, 3))


def canonical_rotations(yaw_steps: int, faces: tuple[str, ...] = CANONICAL_FACES) -> RotationSet:
    """Each face in ``faces`` turned by ``yaw_steps`` yaws ``2 pi k / yaw_steps`` about
    world +z: ``R_WO = Rz(yaw) R_face``, ``len(faces) * yaw_steps`` rotations, face-major."""
    _check_count(yaw_steps, "yaw_steps")
    unknown = [f for f in faces if f not in _FACE_R_WO]
    if unknown:
        raise DrakeTwinError(f"unknown canonical face {unknown[0]!r}. Valid faces: {choices(CANONICAL_FACES)}")
    yaws = 2.0 * np.pi * np.arange(yaw_steps) / max(yaw_steps, 1)
    R, labels, out_yaws = [], [], []
    for face in faces:
        for yaw in yaws:
            R.append(rotation_from_axis_angle([0, 0, 1], yaw) @ _FACE_R_WO[face])
            labels.append(face)
            out_yaws.append(yaw)
    return RotationSet(np.array(R).reshape(-1, 3, 3), tuple(labels), np.array(out_yaws, dtype=float))


def sample_rotations(n_uniform: int, *, yaw_steps: int, rng: np.random.Generator | None = None,
                     include_canonical: bool = True,
                     uniform: Literal["random", "super_fibonacci"] = "random") -> RotationSet:
    """The canonical set (``6 * yaw_steps``, if ``include_canonical``) followed by
    ``n_uniform`` uniform ones (``rng`` required for ``uniform="random"``)."""
    _check_count(n_uniform, "n_uniform")
    if uniform == "random":
        if n_uniform and rng is None:
            raise DrakeTwinError("sample_rotations(uniform='random') needs rng, a numpy.random.Generator")
        R_uniform = uniform_rotations(n_uniform, rng) if n_uniform else np.zeros((0, 3, 3))
    elif uniform == "super_fibonacci":
        R_uniform = super_fibonacci_rotations(n_uniform)
    else:
        raise DrakeTwinError(f"unknown uniform rotation method {uniform!r}. Valid choices: {choices(('random', 'super_fibonacci'))}")
    canonical = canonical_rotations(yaw_steps) if include_canonical else RotationSet(np.zeros((0, 3, 3)), (), np.zeros(0))
    return RotationSet(
        np.concatenate([canonical.R_WO, R_uniform]),
        canonical.labels + (UNIFORM_LABEL,) * n_uniform,
        np.concatenate([canonical.yaws, np.full(n_uniform, np.nan)]),
    )
