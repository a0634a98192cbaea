"""Containers the instruction puts something *in* stand opening-up.

A container's end-to-end flip is a near-tie of the aligner's hypotheses: from above,
the seen outer wall fits the mesh either way up, and the rim, the floor and the
hollow differ by a few millimetres of depth. An ``in`` relation needs the target's
opening up, so a target twin aligned opening-down is turned over (the smallest
rotation taking its opening axis to world +z, about its bounding-box centre), put
down on its support (lowest vertex at the support height) and refined locally by
point-to-plane ICP of the observed cloud — accepted only while it stays upright.
"""

from __future__ import annotations

import logging

import numpy as np

from drake_twin.geometry import invert, make_transform, rotation_between

__all__ = ["opening_up", "turn_upright"]

log = logging.getLogger(__name__)


def opening_up(X_WO: np.ndarray, opening_axis_O) -> float:
    """World z component of the twin's unit opening axis (1: straight up)."""
    a = np.asarray(opening_axis_O, dtype=float)
    return float((np.asarray(X_WO, dtype=float)[:3, :3] @ (a / np.linalg.norm(a)))[2])


def turn_upright(points_O: np.ndarray, X_WO: np.ndarray, opening_axis_O, p_W_seen: np.ndarray,
                 support_height: float, *, rng: np.random.Generator, max_move: float = 0.03,
                 min_up: float = 0.9) -> tuple[np.ndarray, dict]:
    """``(X_WO', info)``: the twin with surface points ``points_O (N, 3)`` (its vertices
    and an even sample of its surface, for the ICP) turned opening-up
    and resting on the plane z = ``support_height`` (m), then ICP-refined onto the seen
    cloud ``p_W_seen (M, 3)`` when the refinement keeps the opening within
    ``acos(min_up)`` of vertical and moves it less than ``max_move`` m."""
    from drake_twin.twin.align.refine import register
    from drake_twin.twin.align.types import AlignConfig

    X_WO = np.asarray(X_WO, dtype=float)
    v = np.asarray(points_O, dtype=float)
    p_W = v @ X_WO[:3, :3].T + X_WO[:3, 3]
    centre = 0.5 * (p_W.min(axis=0) + p_W.max(axis=0))
    a = np.asarray(opening_axis_O, dtype=float)
    R_turn = rotation_between(X_WO[:3, :3] @ a, [0.0, 0.0, 1.0])
    X_turn = make_transform(None, centre) @ make_transform(R_turn, None) @ make_transform(None, -centre) @ X_WO
    lowest = float((v @ X_turn[:3, :3].T + X_turn[:3, 3])[:, 2].min())
    X_turn[2, 3] += support_height - lowest
    info = {"turned": True, "up_before": round(opening_up(X_WO, a), 3), "refined": False}
    p_W_seen = np.asarray(p_W_seen, dtype=float).reshape(-1, 3)
    if len(p_W_seen) >= 30:
        model = v @ X_turn[:3, :3].T + X_turn[:3, 3]
        (reg,) = register(p_W_seen, model, AlignConfig(), rng, voxel=0.004, use_ransac=False, include_identity=True)
        X_ref = invert(reg.T_W) @ X_turn
        moved = float(np.linalg.norm(X_ref[:3, 3] - X_turn[:3, 3]))
        info.update(icp_fitness=round(float(reg.fitness), 3), icp_moved_m=round(moved, 4))
        if opening_up(X_ref, a) >= min_up and moved < max_move:
            X_turn, info["refined"] = X_ref, True
    info["up_after"] = round(opening_up(X_turn, a), 3)
    log.info("twin turned opening-up: up %.2f -> %.2f (ICP %s)", info["up_before"], info["up_after"],
             "kept" if info["refined"] else "not kept")
    return X_turn, info
