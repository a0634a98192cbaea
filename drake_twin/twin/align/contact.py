"""Grasp-contact prior for held objects: a held object touches both finger pads.

What a real robot knows of its grasp: the tool pose, the measured gripper opening and
its model's pad geometry (:class:`drake_twin.sim.robot.PadGeometry`). From them
:class:`GraspContact` holds the pad frame P in the world (origin midway between the pad
faces, +y the closing axis, +z the approach axis, as ``PadGeometry.X_TG``), the opening
and the pad size. A pose of the object is consistent with the grasp when, inside the
pads' footprint (``|x| <= across / 2``, ``|z| <= depth / 2`` in P), its surface reaches
exactly to both pad faces ``y = +-width / 2``: :func:`contact_residual` is the summed
distance of the two faces from the object's extreme footprint points — zero when it
touches both, the gap where it misses a pad, the depth where it would penetrate one.
A wrong pose of a mug (handle turned behind the body) spans 73-119 mm along the closing
axis or sits 7 mm off-centre in a 94 mm opening. No rendering: surface samples of the
model (:func:`~drake_twin.twin.align.prefilter.surface_samples`) moved by the pose.

Used by the two-stage alignment (``align_two_stage(..., grasp=)``): contact-consistent
turns of the best coarse hypotheses are rendered (:func:`contact_hypotheses`, coarse
stage) and the residual is a term of the refined selection (``AlignConfig.contact_weight``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_twin.geometry import invert, rotation_from_axis_angle
from drake_twin.twin.align.types import AlignmentError

__all__ = ["GraspContact", "contact_residual", "contact_residuals", "centre_between_pads", "contact_turns",
           "grasp_scaled", "grasp_scaled_many"]


@dataclass(frozen=True)
class GraspContact:
    """The gripper's pads at a grasp. ``X_WP`` (4, 4): pad frame in the world (+y closing,
    +z approach, origin midway between the pad faces); ``width``: the measured opening
    between the pad faces (m); ``pad_size``: (across x, thickness y, depth z) of one pad (m)."""

    X_WP: np.ndarray
    width: float
    pad_size: tuple[float, float, float]

    def __post_init__(self):
        X = np.asarray(self.X_WP, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            raise AlignmentError(f"GraspContact.X_WP must be a finite (4, 4) pose, got shape {X.shape}")
        if not np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-6):
            raise AlignmentError("GraspContact.X_WP's rotation is not orthonormal")
        if not (np.isfinite(self.width) and self.width > 0):
            raise AlignmentError(f"GraspContact.width (the gripper opening) must be > 0 m, got {self.width}")
        size = np.asarray(self.pad_size, dtype=float).reshape(-1)
        if size.shape != (3,) or not np.all(size > 0):
            raise AlignmentError(f"GraspContact.pad_size must be 3 positive lengths (across, thickness, depth) in m, "
                                 f"got {self.pad_size}")
        object.__setattr__(self, "X_WP", X)
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "pad_size", tuple(float(v) for v in size))

    @classmethod
    def from_tool(cls, X_WT: np.ndarray, width: float, pad) -> "GraspContact":
        """From the tool pose ``X_WT``, the measured opening and a robot's
        :class:`~drake_twin.sim.robot.PadGeometry`."""
        return cls(np.asarray(X_WT, dtype=float) @ pad.X_TG(), width, (pad.width, pad.thickness, pad.depth))


def _pad_coordinates(points_O: np.ndarray, X_WO: np.ndarray, scale, grasp: GraspContact) -> np.ndarray:
    """``(n, N, 3)`` points in P for ``X_WO (n, 4, 4)`` and ``scale (n,)``."""
    X_PO = invert(grasp.X_WP)[None] @ X_WO
    return np.einsum("nij,pj->npi", X_PO[:, :3, :3] * np.asarray(scale, dtype=float)[:, None, None],
                     points_O) + X_PO[:, None, :3, 3]


def _extremes(p_P: np.ndarray, grasp: GraspContact) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pose: lowest and highest y of the points inside the pads' footprint, and
    whether any point is there."""
    across, _, depth = grasp.pad_size
    inside = (np.abs(p_P[..., 0]) <= across / 2) & (np.abs(p_P[..., 2]) <= depth / 2)
    y = p_P[..., 1]
    lo = np.where(inside, y, np.inf).min(axis=1)
    hi = np.where(inside, y, -np.inf).max(axis=1)
    return lo, hi, inside.any(axis=1)


def contact_residuals(points_O: np.ndarray, X_WO: np.ndarray, scale, grasp: GraspContact) -> np.ndarray:
    """:func:`contact_residual` of many poses at once: ``X_WO (n, 4, 4)``, ``scale`` scalar
    or ``(n,)``; returns ``(n,)`` metres."""
    X_WO = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
    scale = np.broadcast_to(np.asarray(scale, dtype=float), (len(X_WO),))
    lo, hi, any_inside = _extremes(_pad_coordinates(np.asarray(points_O, dtype=float), X_WO, scale, grasp), grasp)
    half = grasp.width / 2
    residual = np.abs(half - hi) + np.abs(half + lo)
    return np.where(any_inside, residual, grasp.width)  # nothing between the pads: both faces miss by width / 2


def contact_residual(points_O: np.ndarray, X_WO: np.ndarray, scale: float, grasp: GraspContact) -> float:
    """How far the model's surface points ``points_O (N, 3)`` (its own frame, unit scale),
    posed at ``p_W = X_WO (scale p_O)``, are from touching both pads of ``grasp`` (m):
    ``|w/2 - max y| + |w/2 + min y|`` over the points inside the pads' footprint (y along
    the closing axis in the pad frame). 0: touches both faces; a gap, an off-centre object
    or a point inside a pad all add their distance; nothing between the pads: ``width``."""
    return float(contact_residuals(points_O, X_WO, scale, grasp)[0])


def centre_between_pads(points_O: np.ndarray, X_WO: np.ndarray, scale, grasp: GraspContact) -> np.ndarray:
    """``X_WO (n, 4, 4)`` moved along the closing axis so the footprint points sit midway
    between the pads, as closing fingers push a held object (the footprint does not change
    under that move, so the residual becomes ``|width - extent|``). Poses with nothing
    between the pads are returned unchanged."""
    X_WO = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4).copy()
    scale = np.broadcast_to(np.asarray(scale, dtype=float), (len(X_WO),))
    lo, hi, any_inside = _extremes(_pad_coordinates(np.asarray(points_O, dtype=float), X_WO, scale, grasp), grasp)
    shift = np.where(any_inside, -(lo + hi) / 2, 0.0)
    X_WO[:, :3, 3] += shift[:, None] * grasp.X_WP[:3, 1][None]
    return X_WO


def grasp_scaled(points_O: np.ndarray, X_WO: np.ndarray, scale: float, center_O: np.ndarray, grasp: GraspContact,
                 *, iterations: int = 4) -> tuple[np.ndarray, float] | None:
    """The pose's rotation at the scale the grasp measures: the scale at which the model's
    footprint extent along the closing axis equals the opening, the object's box centre
    ``center_O`` (unit-scale model frame) kept and the footprint centred between the pads
    (:func:`centre_between_pads`). The footprint depends on the scale, so it is found by
    ``iterations`` fixed-point steps. ``(X_WO, scale)``, or ``None`` when nothing of the
    model lies between the pads. What the opening says of a held object's size does not
    depend on how much of it the fingers hide: on Table I's held foam brick the opening's
    scale at the true pose is 1.00-1.08 of the truth (the generated mesh's smoothed edges
    fall short of the pads), the bounding-box scale of the seen part 0.68-1.12."""
    X = np.asarray(X_WO, dtype=float).copy()
    points_O, center_O = np.asarray(points_O, dtype=float), np.asarray(center_O, dtype=float)
    c_W = X[:3, :3] @ (scale * center_O) + X[:3, 3]
    for _ in range(iterations):
        lo, hi, any_inside = _extremes(_pad_coordinates(points_O, X[None], np.array([scale]), grasp), grasp)
        if not any_inside[0] or not hi[0] > lo[0]:
            return None
        scale = grasp.width * scale / float(hi[0] - lo[0])
        X[:3, 3] = c_W - X[:3, :3] @ (scale * center_O)
        X = centre_between_pads(points_O, X, scale, grasp)[0]
        c_W = X[:3, :3] @ (scale * center_O) + X[:3, 3]
    return X, float(scale)


def _offset_extremes(q: np.ndarray, s: np.ndarray, c_P: np.ndarray, grasp: GraspContact):
    """:func:`_extremes` of the points ``s q + c_P`` (``q (n, N, 3)`` pad-frame offsets from
    the box centre at unit scale, ``s (n,)``, ``c_P (n, 3)``)."""
    across, _, depth = grasp.pad_size
    p = s[:, None, None] * q + c_P[:, None, :]
    inside = (np.abs(p[..., 0]) <= across / 2) & (np.abs(p[..., 2]) <= depth / 2)
    return (np.where(inside, p[..., 1], np.inf).min(axis=1), np.where(inside, p[..., 1], -np.inf).max(axis=1),
            inside.any(axis=1))


def grasp_scaled_many(points_O: np.ndarray, X_WO: np.ndarray, scale, center_O: np.ndarray, grasp: GraspContact,
                      *, iterations: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`grasp_scaled` of many poses at once (the coarse stage's whole rotation grid):
    ``X_WO (n, 4, 4)``, ``scale`` scalar or ``(n,)``. Returns ``(X_WO (n, 4, 4), scale (n,),
    ok (n,) bool)``; where ``ok`` is False (nothing between the pads) the pose and scale are
    the given ones. :func:`grasp_scaled`'s steps (to rounding), from the points' pad-frame
    offsets from the box centre, transformed once: a scale about the kept centre and a
    shift along the closing axis move every point alike, so a step is a few array
    operations (transforming 6000 points for 240 poses at every step took ~3 s here)."""
    X_given = np.asarray(X_WO, dtype=float).reshape(-1, 4, 4)
    n = len(X_given)
    s = np.array(np.broadcast_to(np.asarray(scale, dtype=float), (n,)))
    center_O = np.asarray(center_O, dtype=float)
    X_PO = invert(grasp.X_WP)[None] @ X_given
    R_PO = X_PO[:, :3, :3]
    d = np.asarray(points_O, dtype=float) - center_O
    q = (R_PO[:, None, :, 0] * d[None, :, 0, None] + R_PO[:, None, :, 1] * d[None, :, 1, None]
         + R_PO[:, None, :, 2] * d[None, :, 2, None])  # (n, N, 3): R_PO d, unit scale
    c_P = R_PO @ center_O * s[:, None] + X_PO[:, :3, 3]  # box centre in P: kept, but centred between the pads
    ok = np.ones(n, dtype=bool)
    for _ in range(iterations):
        lo, hi, inside = _offset_extremes(q, s, c_P, grasp)
        ok &= inside & (hi > lo)
        s = np.where(ok, grasp.width * s / np.where(ok, hi - lo, 1.0), s)
        lo, hi, inside = _offset_extremes(q, s, c_P, grasp)  # the footprint at the new scale, centred
        c_P[:, 1] -= np.where(ok & inside, (np.where(inside, lo, 0.0) + np.where(inside, hi, 0.0)) / 2, 0.0)
    X = X_given.copy()
    p_WC = (grasp.X_WP[:3, :3] @ c_P.T).T + grasp.X_WP[:3, 3]  # the box centre back in the world
    X[:, :3, 3] = p_WC - X_given[:, :3, :3] @ center_O * s[:, None]
    return np.where(ok[:, None, None], X, X_given), np.where(ok, s, np.broadcast_to(np.asarray(scale, float), (n,))), ok


def contact_turns(X_WO: np.ndarray, center_O: np.ndarray, scale: float, grasp: GraspContact, steps: int) -> np.ndarray:
    """Turns of one pose that a held object could take: ``steps - 1`` turns by ``2 pi k /
    steps`` about the closing axis (through the pad frame's origin: the object turns
    between the pads) and about each of the object's box axes (through its box centre
    ``center_O``, unit-scale model frame). ``(4 * (steps - 1), 4, 4)`` poses."""
    X_WO = np.asarray(X_WO, dtype=float)
    out = []
    angles = 2.0 * np.pi * np.arange(1, steps) / steps
    y_W, p_WP = grasp.X_WP[:3, 1], grasp.X_WP[:3, 3]
    for a in angles:
        R = rotation_from_axis_angle(y_W, a)
        X = np.eye(4)
        X[:3, :3] = R @ X_WO[:3, :3]
        X[:3, 3] = p_WP + R @ (X_WO[:3, 3] - p_WP)
        out.append(X)
    c_W = X_WO[:3, :3] @ (scale * np.asarray(center_O, dtype=float)) + X_WO[:3, 3]
    for axis in np.eye(3):
        for a in angles:
            X = np.eye(4)
            X[:3, :3] = X_WO[:3, :3] @ rotation_from_axis_angle(axis, a)
            X[:3, 3] = c_W - X[:3, :3] @ (scale * np.asarray(center_O, dtype=float))
            out.append(X)
    return np.asarray(out)
