"""Task relations on object poses and geometry — pure numpy, shared by the world
(ground truth) and the planner's geometric judge (on simulated twins).

A :class:`Body` is an object's geometry ``points_O (N, 3)`` (mesh vertices in its
own frame O) at pose ``X_WO``, with an optional opening axis (cups, containers;
unit vector in O). World +z is up. Relations:

- ``inside(a, b)``     a is in container b: a's footprint lies within b's, a's
  centre is below b's rim and a does not stick out under b's floor; b's opening
  (when it has one) faces up.
- ``on(a, b)``         a rests on top of b: a's lowest points meet b's top,
  a's centre lies over b's footprint.
- ``stacked(a, b)``    ``on`` for stacking (same test; a separate name for clarity).
- ``bridge(a, b, c)``  a rests on both b and c and spans the space between them.
- ``in_gap(a, b, c)``  a lies between b and c, below their tops, on neither.
- ``upright(a)`` / ``upside_down(a)``  a's opening axis points up / down within
  ``tilt_tol`` radians.

:func:`evaluate` reads a condition tree such as
``{"all": [{"on": ["blue_cup", "wooden_box"]}, {"upright": ["blue_cup"]}]}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from drake_twin.errors import ConfigError, choices

__all__ = [
    "Body",
    "Tolerances",
    "inside",
    "on",
    "stacked",
    "bridge",
    "in_gap",
    "upright",
    "upside_down",
    "evaluate",
    "PREDICATES",
]


@dataclass(frozen=True)
class Tolerances:
    """Distances in metres, angles in radians.

    ``contact``: gap allowed between a's bottom and b's top for "resting on" (covers
    mesh faceting and contact compliance, a few mm, plus settling noise).
    ``penetration``: how far a's bottom may sit below b's top and still be "on".
    ``footprint_margin``: slack on footprint containment (mesh faceting).
    ``tilt``: the largest tilt of the opening axis from vertical for upright / upside-down.
    """

    contact: float = 0.015
    penetration: float = 0.01
    footprint_margin: float = 0.005
    tilt: float = np.deg2rad(30.0)
    inside_fraction: float = 0.9


@dataclass(frozen=True)
class Body:
    """An object's geometry at a pose. ``points_O (N, 3)`` in O; ``X_WO (4, 4)``."""

    name: str
    X_WO: np.ndarray
    points_O: np.ndarray
    opening_axis_O: np.ndarray | None = None

    def __post_init__(self):
        pts = np.asarray(self.points_O, dtype=float).reshape(-1, 3)
        if len(pts) < 4 or not np.all(np.isfinite(pts)):
            raise ConfigError(f"body {self.name!r}: needs at least 4 finite points, got {len(pts)}")
        X = np.asarray(self.X_WO, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            raise ConfigError(f"body {self.name!r}: X_WO must be a finite 4x4 transform")
        object.__setattr__(self, "points_O", pts)
        object.__setattr__(self, "X_WO", X)

    @property
    def points_W(self) -> np.ndarray:
        return self.points_O @ self.X_WO[:3, :3].T + self.X_WO[:3, 3]

    def opening_axis_W(self) -> np.ndarray | None:
        if self.opening_axis_O is None:
            return None
        a = np.asarray(self.opening_axis_O, dtype=float)
        return self.X_WO[:3, :3] @ (a / np.linalg.norm(a))


class _Footprint:
    """Convex hull of a body's points projected on the world xy-plane."""

    def __init__(self, p_W: np.ndarray):
        xy = p_W[:, :2]
        try:
            hull = ConvexHull(xy)
            self._eq = hull.equations  # rows (nx, ny, d): n·x + d <= 0 inside
        except QhullError:  # degenerate (a flat sliver): fall back to its bounding box
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            self._eq = np.array([[-1, 0, lo[0]], [1, 0, -hi[0]], [0, -1, lo[1]], [0, 1, -hi[1]]], dtype=float)

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: points within the footprint grown by ``margin`` (negative shrinks)."""
        xy = np.atleast_2d(xy)
        return np.all(xy @ self._eq[:, :2].T + self._eq[:, 2] <= margin, axis=1)


def _centre(p_W: np.ndarray) -> np.ndarray:
    """Centre of the axis-aligned bounding box (robust to uneven vertex density)."""
    return 0.5 * (p_W.min(axis=0) + p_W.max(axis=0))


def _rests_on(pa: np.ndarray, pb: np.ndarray, tol: Tolerances) -> bool:
    """a's points above b's footprint reach down to b's top."""
    fb = _Footprint(pb)
    over = fb.contains(pa[:, :2], tol.footprint_margin)
    if not over.any():
        return False
    gap = pa[over, 2].min() - pb[:, 2].max()
    return bool(-tol.penetration <= gap <= tol.contact)


def on(a: Body, b: Body, tol: Tolerances = Tolerances()) -> bool:
    """a rests on top of b, its centre over b's footprint."""
    pa, pb = a.points_W, b.points_W
    if not _Footprint(pb).contains(_centre(pa)[:2], tol.footprint_margin)[0]:
        return False
    gap = pa[:, 2].min() - pb[:, 2].max()
    return bool(-tol.penetration <= gap <= tol.contact)


def stacked(a: Body, b: Body, tol: Tolerances = Tolerances()) -> bool:
    """a stacked on b (the same test as :func:`on`)."""
    return on(a, b, tol)


def inside(a: Body, b: Body, tol: Tolerances = Tolerances()) -> bool:
    """a is inside container b."""
    axis = b.opening_axis_W()
    if axis is not None and axis[2] < np.cos(tol.tilt):
        return False  # a container lying on its side or upside down holds nothing
    pa, pb = a.points_W, b.points_W
    fb = _Footprint(pb)
    frac = fb.contains(pa[:, :2], tol.footprint_margin).mean()
    if frac < tol.inside_fraction:
        return False
    centre = _centre(pa)
    return bool(centre[2] < pb[:, 2].max() and pa[:, 2].min() >= pb[:, 2].min() - tol.penetration)


def bridge(a: Body, b: Body, c: Body, tol: Tolerances = Tolerances()) -> bool:
    """a rests on both b and c, spanning the space between them."""
    pa, pb, pc = a.points_W, b.points_W, c.points_W
    if not (_rests_on(pa, pb, tol) and _rests_on(pa, pc, tol)):
        return False
    # a must not be supported from below anywhere lower than the supports' tops.
    return bool(pa[:, 2].min() >= min(pb[:, 2].max(), pc[:, 2].max()) - tol.penetration)


def in_gap(a: Body, b: Body, c: Body, tol: Tolerances = Tolerances()) -> bool:
    """a lies in the gap between b and c: between them, below their tops, on neither."""
    pa, pb, pc = a.points_W, b.points_W, c.points_W
    cb, cc, ca = _centre(pb)[:2], _centre(pc)[:2], _centre(pa)[:2]
    span = cc - cb
    length = np.linalg.norm(span)
    if length < 1e-6:
        return False
    u = span / length
    t = (ca - cb) @ u / length
    lateral = abs((ca - cb) @ np.array([-u[1], u[0]]))
    half_width = 0.5 * max(np.ptp(pb[:, :2] @ np.array([-u[1], u[0]])), np.ptp(pc[:, :2] @ np.array([-u[1], u[0]])))
    if not (0.0 < t < 1.0 and lateral <= half_width + tol.footprint_margin):
        return False
    if pa[:, 2].max() > min(pb[:, 2].max(), pc[:, 2].max()) + tol.contact:
        return False
    on_b = _Footprint(pb).contains(pa[:, :2], -tol.footprint_margin).mean()
    on_c = _Footprint(pc).contains(pa[:, :2], -tol.footprint_margin).mean()
    return bool(on_b < 0.1 and on_c < 0.1)


def _axis_z(a: Body) -> float:
    axis = a.opening_axis_W()
    if axis is None:
        raise ConfigError(f"object {a.name!r} has no opening axis, so upright / upside_down are undefined for it")
    return float(axis[2])


def upright(a: Body, tol: Tolerances = Tolerances()) -> bool:
    """a's opening axis points up (within ``tol.tilt``)."""
    return _axis_z(a) >= np.cos(tol.tilt)


def upside_down(a: Body, tol: Tolerances = Tolerances()) -> bool:
    """a's opening axis points down (within ``tol.tilt``)."""
    return _axis_z(a) <= -np.cos(tol.tilt)


PREDICATES: dict[str, tuple[Callable[..., bool], int]] = {
    "in": (inside, 2),
    "on": (on, 2),
    "stacked": (stacked, 2),
    "bridge": (bridge, 3),
    "in_gap": (in_gap, 3),
    "upright": (upright, 1),
    "upside_down": (upside_down, 1),
}
_COMBINATORS = ("all", "any", "not")


def validate_condition(condition: Any, names: set[str] | None = None, *, where: str = "success") -> None:
    """Check a condition tree's structure (and object names when given)."""
    if not isinstance(condition, Mapping) or len(condition) != 1:
        raise ConfigError(
            f"{where}: a condition is a mapping with one key, one of {choices(list(PREDICATES) + list(_COMBINATORS))}; got {condition!r}"
        )
    (key, arg), = condition.items()
    if key in ("all", "any"):
        if not isinstance(arg, list) or not arg:
            raise ConfigError(f"{where}.{key}: expected a non-empty list of conditions")
        for i, sub in enumerate(arg):
            validate_condition(sub, names, where=f"{where}.{key}[{i}]")
    elif key == "not":
        validate_condition(arg, names, where=f"{where}.not")
    elif key in PREDICATES:
        arity = PREDICATES[key][1]
        if not isinstance(arg, list) or len(arg) != arity or not all(isinstance(n, str) for n in arg):
            raise ConfigError(f"{where}.{key}: expected a list of {arity} object name(s), got {arg!r}")
        if names is not None:
            for n in arg:
                if n not in names:
                    raise ConfigError(f"{where}.{key}: unknown object {n!r}. Objects in the scene: {choices(names)}")
    else:
        raise ConfigError(
            f"{where}: unknown predicate {key!r}. Valid choices: {choices(list(PREDICATES) + list(_COMBINATORS))}"
        )


def evaluate(condition: Mapping, bodies: Mapping[str, Body], tol: Tolerances = Tolerances()) -> tuple[bool, dict[str, bool]]:
    """Evaluate a condition tree on ``bodies``. Returns the result and every
    predicate's value keyed like ``"on(blue_cup, wooden_box)"``."""
    validate_condition(condition, set(bodies))
    details: dict[str, bool] = {}

    def run(cond: Mapping) -> bool:
        (key, arg), = cond.items()
        if key == "all":
            return all([run(c) for c in arg])  # evaluate every branch for the details
        if key == "any":
            return any([run(c) for c in arg])
        if key == "not":
            return not run(arg)
        fn = PREDICATES[key][0]
        value = bool(fn(*[bodies[n] for n in arg], tol))
        details[f"{key}({', '.join(arg)})"] = value
        return value

    return run(condition), details
