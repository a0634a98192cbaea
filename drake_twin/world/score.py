"""Ground-truth success: the scenario's condition evaluated by
:mod:`drake_twin.predicates` on the world's true object poses and geometry."""

from __future__ import annotations

import numpy as np

from drake_twin.predicates import Body, evaluate

__all__ = ["true_bodies", "score"]


def _table_points(world) -> np.ndarray:
    t = world.scenario.table
    sx, sy, sz = (v / 2.0 for v in t.size)
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    return corners + [t.center_xy[0], t.center_xy[1], t.height - sz]


def true_bodies(world, poses: dict[str, np.ndarray] | None = None) -> dict[str, Body]:
    """Predicate bodies of every object (true mesh vertices at the true pose) and the table."""
    poses = world.object_poses() if poses is None else poses
    bodies = {name: Body(name, poses[name], obj.vertices_O, obj.opening_axis_O) for name, obj in world.objects.items()}
    bodies["table"] = Body("table", np.eye(4), _table_points(world), None)
    return bodies


def score(world, poses: dict[str, np.ndarray] | None = None) -> tuple[bool, dict[str, bool]]:
    """``(success, predicate values)`` of the scenario's success condition."""
    return evaluate(world.scenario.success, true_bodies(world, poses))
