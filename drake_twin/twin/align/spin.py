"""Turns about a near-symmetry axis: the last search of the two-stage alignment.

A mug whose handle is hidden (behind its body, past the fingers) shows a body of
revolution. Every turn of it about the body's axis fits the observed cloud alike, so
ICP cannot choose among them and the coarse grid's scores are flat along that family
(Table I's held mug: the refined starts differed from the truth by 11-90 degrees about
O's z, each at the same coarse score, while the truth's selection score — the texture,
what little of the handle shows — was far higher). The family is one-dimensional, so it
is searched directly: the best refined poses are turned about the axis in steps of
``360 / steps`` degrees, each turn judged by the selection score, and the best local
maxima are refined further by the caller
(:func:`~drake_twin.twin.align.pipeline.align_two_stage`: one ICP round each).
:func:`fine_turn` turns a pose by a few degrees either way about the same axis
(``AlignConfig.fine_turn_top_k``): the selection score, which sees the print, can peak a few
degrees from where ICP, held only by a handle's few points along the axis, leaves the turn.
The caller turns only when the best pose hides the part that breaks the symmetry
(:func:`asymmetric_faces`, ``AlignConfig.hidden_part_fraction``): a handle in view has
set the turn already.

:func:`symmetry_axes` finds the axes once per mesh: a box axis of the unit mesh is a
near-symmetry axis when turning the mesh's surface samples by 45 degrees about a line
along it maps them onto the surface (a distance quantile within a factor of the
sampling's own). The line's position is fitted, not taken from the bounding box, whose
centre a handle pulls off the body's axis. A box's quarter turns are not continuous
symmetries (its corners move by 41 % of the half-diagonal at 45 degrees) and are left to
the box-turn seeds (:func:`~drake_twin.twin.align.select.box_turn_seeds`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from drake_twin.geometry import make_transform, rotation_from_axis_angle

__all__ = ["SymmetryAxis", "symmetry_axes", "half_turn_axes", "asymmetric_faces", "spin_about", "spin_search",
           "fine_turn"]


@dataclass(frozen=True)
class SymmetryAxis:
    """A line of the unit mesh's frame O: direction ``axis_O`` (unit) through ``point_O``;
    ``residual``: the turned samples' distance quantile over the sampling's own
    (:func:`symmetry_axes`; 1 = a perfect symmetry)."""

    axis_O: np.ndarray
    point_O: np.ndarray
    residual: float


def _turn_residual(points_O: np.ndarray, tree: cKDTree, axis: np.ndarray, point: np.ndarray, angle: float,
                   quantile: float) -> float:
    R = rotation_from_axis_angle(axis, angle)
    turned = (points_O - point) @ R.T + point
    return float(np.quantile(tree.query(turned)[0], quantile))


def symmetry_axes(points_O: np.ndarray, center_O: np.ndarray, radius_O: float, *, tolerance: float,
                  quantile: float = 0.75, grid: int = 3, span: float = 0.05) -> list[SymmetryAxis]:
    """Near-symmetry axes among the box axes of a unit mesh. ``points_O (N, 3)``: surface
    samples (split in two halves: one turned, the other queried); ``center_O`` /
    ``radius_O``: bounding-box centre and half-diagonal. The line along an axis passes
    through the samples' median in the perpendicular plane (a handle pulls a mean or the
    box centre off the body's axis), adjusted on a ``grid x grid`` lattice of
    ``+-span * radius_O``. An axis qualifies when a 45-degree turn about the best line
    leaves the ``quantile`` of the turned half's distances to the other half within
    ``tolerance`` times the same quantile without the turn (the sampling's own spacing).
    A quantile, not the mean: a mug's handle (a tenth of the surface) may move, its body
    (the rest) must not; not the median either: a flat box's two big faces (55 % of its
    surface) stay in their planes when it turns about their normal."""
    points_O = np.asarray(points_O, dtype=float)
    turned, queried = points_O[0::2], points_O[1::2]
    tree = cKDTree(queried)
    floor = max(float(np.quantile(tree.query(turned)[0], quantile)), 1e-12)
    offsets = np.linspace(-span, span, grid) * radius_O
    found = []
    for axis in np.eye(3):
        u, v = np.roll(axis, 1), np.roll(axis, 2)
        origin = np.asarray(center_O, dtype=float) @ axis * axis + np.median(points_O @ u) * u + np.median(points_O @ v) * v
        best, best_point = np.inf, origin
        for a in offsets:
            for b in offsets:
                point = origin + a * u + b * v
                residual = _turn_residual(turned, tree, axis, point, np.pi / 4.0, quantile)
                if residual < best:
                    best, best_point = residual, point
        if best <= tolerance * floor:
            found.append(SymmetryAxis(axis, best_point, best / floor))
    return found


def half_turn_axes(points_O: np.ndarray, center_O: np.ndarray, *, tolerance: float, quantile: float = 0.75) -> list[int]:
    """Indices of the box axes of a unit mesh about which a 180-degree turn through the box
    centre ``center_O`` is a near-symmetry: the ``quantile`` of the turned half of the
    surface samples ``points_O (N, 3)`` to the other half within ``tolerance`` times the
    sampling's own (as :func:`symmetry_axes`, at half a turn). Table I's generated meshes,
    residual over the floor about x / y / z: boxes 1.06-1.58 on every axis, the mustard
    bottle 1.13 about its long axis (4.3 about the others), the banana 7.6-20, the mug 2.7-5."""
    points_O = np.asarray(points_O, dtype=float)
    turned, queried = points_O[0::2], points_O[1::2]
    tree = cKDTree(queried)
    floor = max(float(np.quantile(tree.query(turned)[0], quantile)), 1e-12)
    center_O = np.asarray(center_O, dtype=float)
    return [a for a, axis in enumerate(np.eye(3))
            if _turn_residual(turned, tree, axis, center_O, np.pi, quantile) <= tolerance * floor]


def asymmetric_faces(centroids_O: np.ndarray, points_O: np.ndarray, axis: SymmetryAxis, distance: float) -> np.ndarray:
    """``(F,)`` bool: the faces (centroids ``(F, 3)`` of the unit mesh) that break the
    near-symmetry about ``axis`` — a mug's handle. A face is such a part when its centroid
    turned a quarter turn either way about the axis lies more than ``distance`` from every
    surface sample ``points_O``: the body maps onto itself, the handle onto empty space. Two
    turns, both far: a body face turned onto where the handle joins still lands on the body.
    (Table I's generated mugs, ``distance`` 0.1 of the half-diagonal: 260-330 of 3000 faces,
    the handle and its joins; the mesh noise of the body stays under it.)"""
    centroids_O = np.asarray(centroids_O, dtype=float)
    tree = cKDTree(np.asarray(points_O, dtype=float))
    near = np.full(len(centroids_O), np.inf)
    for angle in (np.pi / 2.0, -np.pi / 2.0):
        R = rotation_from_axis_angle(axis.axis_O, angle)
        near = np.minimum(near, tree.query((centroids_O - axis.point_O) @ R.T + axis.point_O)[0])
    return near > distance


def spin_about(X_WO: np.ndarray, scale: float, axis: SymmetryAxis, angle: float) -> np.ndarray:
    """``X_WO`` turned by ``angle`` (rad) about ``axis`` (a line of O): the line stays where
    it is in the world (``p_W = X_WO @ (scale p_O)``)."""
    R = rotation_from_axis_angle(axis.axis_O, angle)
    p = scale * np.asarray(axis.point_O, dtype=float)
    return X_WO @ make_transform(R, p - R @ p)


def spin_search(score_fn, X_WO: np.ndarray, scale: float, axis: SymmetryAxis, steps: int,
                keep: int) -> list[tuple[np.ndarray, float]]:
    """The ``keep`` best turns ``(X_WO turned, score)`` of ``X_WO`` about ``axis``, best
    first, among the ``steps - 1`` turns of ``360 / steps`` degrees (``X_WO`` itself not
    included); ``score_fn(X_WO) -> float``, higher is better. Only local maxima of the
    circular sequence of scores are kept: a turn next to a better one is its shoulder."""
    angles = 2.0 * np.pi * np.arange(steps) / steps
    poses = [spin_about(X_WO, scale, axis, a) for a in angles]
    scores = np.array([-np.inf] + [score_fn(X) for X in poses[1:]])  # the base is no result and blocks no peak
    peaks = [k for k in range(1, steps) if scores[k] >= scores[k - 1] and scores[k] >= scores[(k + 1) % steps]]
    peaks.sort(key=lambda k: -scores[k])
    return [(poses[k], float(scores[k])) for k in peaks[:keep]]


def fine_turn(score_fn, X_WO: np.ndarray, scale: float, axes: list[SymmetryAxis], step: float, steps: int,
              score: float) -> tuple[np.ndarray, float]:
    """The best of ``X_WO`` (whose score is ``score``) and its turns about each of ``axes``
    by ``+-k step`` (rad, ``k = 1 .. steps``), then about the same axis by ``+-step / 2``
    from the best turn: ``(pose, score)``; ``score_fn(X_WO) -> float``, higher is better.
    ``2 * steps * len(axes)`` scores and 2 more (2 per axis where no turn beats ``X_WO``:
    the half steps are then taken about ``X_WO`` on every axis). A unimodal peak within
    ``steps * step`` of ``X_WO`` is found within a quarter step of it."""
    best, best_score, best_axis = X_WO, float(score), None
    for axis in axes:
        for k in range(1, steps + 1):
            for sign in (1.0, -1.0):
                X = spin_about(X_WO, scale, axis, sign * k * step)
                value = float(score_fn(X))
                if value > best_score:
                    best, best_score, best_axis = X, value, axis
    centre = best
    for axis in axes if best_axis is None else [best_axis]:
        for sign in (1.0, -1.0):
            X = spin_about(centre, scale, axis, sign * step / 2.0)
            value = float(score_fn(X))
            if value > best_score:
                best, best_score = X, value
    return best, best_score
