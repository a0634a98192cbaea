"""Placement candidates: release poses of the held object and the tool poses that
put it there.

Rotations ``R_WO``: a share ``canonical_fraction`` drawn from the canonical
face-down set (:func:`~drake_twin.planning.rotations.canonical_rotations`, the
attitudes a dropped object ends in), a share ``aligned_fraction`` from the same faces
turned so that the object's axes lie along the interaction region's axes (a bridge
needs the long side along the line between the supports, a gap across it, a box its
sides along the container's walls; :func:`region_aligned_rotations`), the rest
uniform on SO(3). When the instruction asks for an orientation (upright / upside
down), a share ``oriented_fraction`` instead has the asked axis straight up, half of
them at the region-aligned yaws and half at uniform yaws
(:func:`oriented_rotations`); the rest stay uniform, so the ranker still sees
failures around them. Translations from
the interaction region's prior (:func:`~drake_twin.planning.regions.sample_translations`):
each sample is where the rotated object's horizontal bounding-box centre and its
lowest point go, ``clearance`` above the region's release height. The tool pose is
``X_WG = X_WO @ inv(X_GO)`` with ``X_GO`` the held object's estimated pose in the
gripper. :func:`check_reachability` marks the ones the arm reaches (IK).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from drake_twin.errors import ConfigError, DrakeTwinError
from drake_twin.geometry import invert, make_transform
from drake_twin.planning.regions import InteractionRegion, sample_translations
from drake_twin.planning.rotations import canonical_rotations, uniform_rotations

__all__ = ["CandidateConfig", "PlaceCandidates", "sample_place_candidates", "check_reachability",
           "region_aligned_rotations", "oriented_rotations"]

ReachFn = Callable[[np.ndarray], "tuple[bool, np.ndarray | None]"]


@dataclass(frozen=True)
class CandidateConfig:
    """``num_candidates`` release poses; ``canonical_fraction`` of them canonical
    (``yaw_steps`` yaws per face); ``clearance`` m between the object's lowest point
    and the region's release height (the drop); ``centred_fraction`` of the translations
    drawn about the region's centre (``centred_sigma`` x its half-extents, see
    :func:`~drake_twin.planning.regions.sample_translations`)."""

    num_candidates: int = 128
    canonical_fraction: float = 0.5
    aligned_fraction: float = 0.25
    oriented_fraction: float = 0.75
    centred_fraction: float = 0.5
    centred_sigma: float = 0.3
    yaw_steps: int = 8
    clearance: float = 0.01

    def __post_init__(self):
        if self.num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {self.num_candidates}")
        if not (0.0 <= self.canonical_fraction <= 1.0 and 0.0 <= self.aligned_fraction <= 1.0
                and self.canonical_fraction + self.aligned_fraction <= 1.0 + 1e-12):
            raise ValueError(f"canonical_fraction and aligned_fraction must be in [0, 1] with a sum <= 1, got "
                             f"{self.canonical_fraction} and {self.aligned_fraction}")
        if not 0.0 <= self.oriented_fraction <= 1.0 or not 0.0 <= self.centred_fraction <= 1.0:
            raise ValueError(f"oriented_fraction and centred_fraction must be in [0, 1], got "
                             f"{self.oriented_fraction}, {self.centred_fraction}")
        if self.centred_sigma <= 0:
            raise ValueError(f"centred_sigma must be > 0 (a fraction of the region's half-extents), got {self.centred_sigma}")
        if self.yaw_steps < 1 or self.clearance < 0:
            raise ValueError("yaw_steps must be >= 1 and clearance >= 0 metres")


@dataclass
class PlaceCandidates:
    """``X_WO (N, 4, 4)`` release poses, ``X_WG (N, 4, 4)`` tool poses, ``rotation``
    (N,) where each rotation came from (a canonical face or 'uniform'), ``reachable``
    (N,) bool and ``q_arm (N, n)`` the IK solution (NaN where unreachable)."""

    X_WO: np.ndarray
    X_WG: np.ndarray
    rotation: tuple[str, ...]
    reachable: np.ndarray | None = None
    q_arm: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.X_WO)


def region_aligned_rotations(R_WRegion: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """``(24, 3, 3)`` rotations and labels: each canonical face turned by 0, 90, 180 and
    270 degrees about the region's z axis from the region's frame, so the object's
    frame axes lie along the region's x and y axes (``R_WRegion`` (3, 3), z up)."""
    from drake_twin.geometry import rotation_from_axis_angle

    faces = canonical_rotations(1)
    R_region = np.asarray(R_WRegion, dtype=float)
    out, labels = [], []
    for R_face, face in zip(faces.R_WO, faces.labels):
        for k in range(4):
            out.append(R_region @ rotation_from_axis_angle([0.0, 0.0, 1.0], k * np.pi / 2) @ R_face)
            labels.append(f"{face}|aligned")
    return np.array(out), tuple(labels)


def oriented_rotations(up_axis_O, R_WRegion: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3, 3)`` rotations with the object-frame axis ``up_axis_O`` along world +z:
    the even-indexed ones at the region's yaws (0, 90, 180, 270 degrees from its x axis,
    cycled), the odd-indexed ones at uniform random yaws."""
    from drake_twin.geometry import rotation_between, rotation_from_axis_angle

    z = np.array([0.0, 0.0, 1.0])
    R_up = rotation_between(up_axis_O, z)
    x = np.asarray(R_WRegion, dtype=float)[:, 0]
    yaw_region = float(np.arctan2(x[1], x[0]))
    yaws = np.where(np.arange(n) % 2 == 0, yaw_region + (np.arange(n) // 2 % 4) * np.pi / 2,
                    rng.uniform(-np.pi, np.pi, n))
    return np.array([rotation_from_axis_angle(z, y) @ R_up for y in yaws]).reshape(n, 3, 3)


def sample_place_candidates(region: InteractionRegion, points_O: np.ndarray, X_GO: np.ndarray,
                            config: CandidateConfig, rng: np.random.Generator, *,
                            up_axis_O=None) -> PlaceCandidates:
    """Candidates for releasing the object with vertices ``points_O (M, 3)`` (its frame
    O, metres) held at ``X_GO (4, 4)`` into ``region``. ``up_axis_O``: the object-frame
    axis the instruction wants pointing up (its opening axis for 'upright', minus it for
    'upside down'), or None."""
    if not isinstance(rng, np.random.Generator):
        raise DrakeTwinError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    points_O = np.asarray(points_O, dtype=float).reshape(-1, 3)
    X_GO = np.asarray(X_GO, dtype=float)
    if len(points_O) < 4 or X_GO.shape != (4, 4) or not np.all(np.isfinite(X_GO)):
        raise ConfigError("sample_place_candidates needs >= 4 object points and a finite 4x4 X_GO")
    n = config.num_candidates
    if up_axis_O is not None:
        n_oriented = int(round(n * config.oriented_fraction))
        R = np.concatenate([oriented_rotations(up_axis_O, region.R_WRegion, n_oriented, rng),
                            uniform_rotations(n - n_oriented, rng)])
        labels = ("oriented",) * n_oriented + ("uniform",) * (n - n_oriented)
        return _place(region, points_O, X_GO, R, labels, config, rng)
    n_canonical = int(round(n * config.canonical_fraction))
    n_aligned = min(int(round(n * config.aligned_fraction)), n - n_canonical)
    canonical = canonical_rotations(config.yaw_steps)
    pick = rng.choice(len(canonical), n_canonical, replace=n_canonical > len(canonical))
    R_aligned, aligned_labels = region_aligned_rotations(region.R_WRegion)
    pick_aligned = rng.choice(len(R_aligned), n_aligned, replace=n_aligned > len(R_aligned))
    n_uniform = n - n_canonical - n_aligned
    R = np.concatenate([canonical.R_WO[pick], R_aligned[pick_aligned], uniform_rotations(n_uniform, rng)])
    labels = (tuple(canonical.labels[i] for i in pick) + tuple(aligned_labels[i] for i in pick_aligned)
              + ("uniform",) * n_uniform)
    return _place(region, points_O, X_GO, R, labels, config, rng)


def _place(region, points_O, X_GO, R, labels, config, rng) -> PlaceCandidates:
    """Translations from the region's prior for the rotations ``R (n, 3, 3)``."""
    n = len(R)
    p_target = sample_translations(region, n, rng, object_half_height=0.0, clearance=config.clearance,
                                   centred_fraction=config.centred_fraction, centred_sigma=config.centred_sigma)
    p_target = p_target[rng.permutation(n)]  # centred and uniform translations across every rotation family
    X_GO_inv = invert(X_GO)
    X_WO = np.empty((n, 4, 4))
    X_WG = np.empty((n, 4, 4))
    for i in range(n):
        q = points_O @ R[i].T  # rotated vertices about O
        centre_xy = 0.5 * (q[:, :2].min(axis=0) + q[:, :2].max(axis=0))
        p_WO = p_target[i] - np.r_[centre_xy, q[:, 2].min()]
        X_WO[i] = make_transform(R[i], p_WO)
        X_WG[i] = X_WO[i] @ X_GO_inv
    return PlaceCandidates(X_WO, X_WG, labels)


def check_reachability(candidates: PlaceCandidates, reach_fn: ReachFn) -> PlaceCandidates:
    """Fill ``reachable`` and ``q_arm`` with ``reach_fn(X_WG) -> (ok, q_arm)``."""
    oks, qs = [], []
    for X in candidates.X_WG:
        ok, q = reach_fn(X)
        oks.append(bool(ok))
        qs.append(None if q is None else np.asarray(q, dtype=float))
    width = max((len(q) for q in qs if q is not None), default=0)
    candidates.reachable = np.array(oks, dtype=bool)
    candidates.q_arm = np.array([q if (q is not None and ok) else np.full(width, np.nan) for q, ok in zip(qs, oks)])
    return candidates
