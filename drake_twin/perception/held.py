"""The object the gripper holds, seen in a view: its pixel mask.

In the place phase the held object hangs in the gripper, above the table, where the
table-top segmenter does not look. Its mask is made of the depth points within
``held_radius`` of the tool frame, above the table, that are neither the gripper
(``exclude_fn``: finger and palm boxes, e.g. :func:`drake_twin.twin.gripper_exclude_fn`)
nor the wrist and arm behind the pads (:func:`wrist_capsule_fn`).

    mask = observe_held_object(view, X_WG, table_height=h, exclude_fn=fingers)
    h_held = held_support_height(view, mask)   # the plane a twin fit may rest it on

A twin fit assumes its object rests on a support plane and extends the shape down to
it; a held object rests on nothing, so its fit gets the plane through its lowest
seen point (:func:`held_support_height`) instead of the table.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from drake_twin.geometry import invert, transform_points
from drake_twin.perception.cloud import PerceptionError, world_cloud

__all__ = ["HELD_RADIUS", "MIN_HELD_POINTS", "BASE_RADIUS", "wrist_capsule_fn", "robot_mask_fn", "observe_held_object",
           "held_support_height"]

HELD_RADIUS = 0.12
"""m: points farther than this from the tool frame are not the held object (the
paper's objects are at most ~20 cm long and grasped near their middle)."""

MIN_HELD_POINTS = 30
"""Fewer depth points than this near the tool: nothing is held (a 3 cm cube at
0.6 m gives several hundred on a 640 x 480 view)."""


def wrist_capsule_fn(X_WG: np.ndarray, radius: float = 0.06, length: float = 0.25, *,
                     start: float = 0.03) -> Callable[[np.ndarray], np.ndarray]:
    """``is_robot(p_W (N, 3)) -> (N,) bool``: points of the wrist and arm behind the
    pads: within ``radius`` m of the tool's z axis (G: +z approach), from ``start`` m
    behind the tool frame back to ``length`` m, with a round end at the far side only.
    The near end is flat: a round cap there would reach ``radius - start`` in front of
    the pads and swallow the held object (a 5 cm cube held at its centre lost ~90 %
    of its points to it)."""
    X_GW = invert(np.asarray(X_WG, dtype=float))

    def is_robot(p_W):
        p_G = transform_points(X_GW, p_W)
        t = np.clip(p_G[:, 2], -length, -start)
        d = np.linalg.norm(p_G - np.column_stack([np.zeros_like(t), np.zeros_like(t), t]), axis=1)
        return (d < radius) & (p_G[:, 2] <= -start)

    return is_robot


BASE_RADIUS = 0.07
"""m: the robot's base column, as a vertical cylinder about the base frame (the Gen3
Lite's is ~9 cm across; objects stand >= 0.25 m from it)."""


def robot_mask_fn(X_WB: np.ndarray, X_WG: np.ndarray | None = None, *, base_radius: float = BASE_RADIUS,
                  exclude_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """``is_robot(p_W (N, 3)) -> (N,) bool`` for the segmenter: the robot's base column
    (within ``base_radius`` m of the vertical through the base frame ``X_WB``'s origin)
    and, with the tool pose ``X_WG``, the wrist behind the pads
    (:func:`wrist_capsule_fn`), and the points of ``exclude_fn`` (the gripper's finger
    and palm boxes: fingers near the table look like an object resting on it). The
    arm in between hangs above the table, where the segmenter keeps only clusters
    that rest on it."""
    p_WB = np.asarray(X_WB, dtype=float)[:3, 3]
    wrist = None if X_WG is None else wrist_capsule_fn(X_WG)

    def is_robot(p_W):
        p = np.asarray(p_W, dtype=float).reshape(-1, 3)
        robot = np.hypot(p[:, 0] - p_WB[0], p[:, 1] - p_WB[1]) < base_radius
        if wrist is not None:
            robot |= wrist(p)
        if exclude_fn is not None:
            robot |= np.asarray(exclude_fn(p), dtype=bool)
        return robot

    return is_robot


def observe_held_object(view, X_WG: np.ndarray, *, table_height: float,
                        exclude_fn: Callable[[np.ndarray], np.ndarray] | None = None,
                        exclude_mask: np.ndarray | None = None,
                        held_radius: float = HELD_RADIUS, min_points: int = MIN_HELD_POINTS) -> np.ndarray:
    """``(H, W)`` bool mask of the object held at tool pose ``X_WG (4, 4)`` in ``view``
    (a :class:`drake_twin.episode.CameraView`). Points count when within
    ``held_radius`` m of the tool frame, 1 cm above ``table_height`` (m, world z),
    not in ``exclude_fn`` (the gripper's boxes), not in the wrist capsule and not on
    ``exclude_mask (H, W)`` pixels (the objects resting on the table: the top of a
    cube beside the tool lies within ``held_radius`` too). Raises PerceptionError when
    fewer than ``min_points`` remain."""
    X_WG = np.asarray(X_WG, dtype=float)
    if X_WG.shape != (4, 4) or not np.all(np.isfinite(X_WG)):
        raise PerceptionError(f"X_WG must be a finite 4x4 transform, got shape {X_WG.shape}")
    if not held_radius > 0:
        raise PerceptionError(f"held_radius must be > 0 m, got {held_radius}")
    cloud = world_cloud(view, with_colors=False)
    p = cloud.p_W
    near = np.linalg.norm(p - X_WG[:3, 3], axis=1) < held_radius
    near &= p[:, 2] > table_height + 0.01
    if exclude_fn is not None:
        near &= ~np.asarray(exclude_fn(p), dtype=bool)
    near &= ~wrist_capsule_fn(X_WG)(p)
    if exclude_mask is not None:
        exclude_mask = np.asarray(exclude_mask, dtype=bool)
        if exclude_mask.shape != view.depth.shape:
            raise PerceptionError(f"exclude_mask shape {exclude_mask.shape} differs from the depth image's {view.depth.shape}")
        near &= ~exclude_mask[cloud.pixels[:, 0], cloud.pixels[:, 1]]
    if near.sum() < min_points:
        raise PerceptionError(f"no held object seen near the gripper ({int(near.sum())} depth points within "
                              f"{held_radius} m of the tool frame, {min_points} needed): is the gripper holding something?")
    h, w = view.depth.shape
    pix = cloud.pixels[near]
    pix = pix[(pix[:, 0] >= 0) & (pix[:, 0] < h) & (pix[:, 1] >= 0) & (pix[:, 1] < w)]
    mask = np.zeros((h, w), bool)
    mask[pix[:, 0], pix[:, 1]] = True
    return mask


def held_support_height(view, mask: np.ndarray, *, percentile: float = 1.0) -> float:
    """World height (m) of the lowest depth points of ``mask (H, W)`` in ``view``: the
    ``percentile``-th percentile of their z (robust to a few flying pixels)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != view.depth.shape:
        raise PerceptionError(f"mask shape {mask.shape} differs from the depth image's {view.depth.shape}")
    z = world_cloud(view, mask, with_colors=False).p_W[:, 2]
    if len(z) == 0:
        raise PerceptionError("the held object's mask has no valid depth")
    return float(np.percentile(z, percentile))
