"""The Plan format: what the planner emits and the robot (or the world) executes.

A plan is one phase of the paper's two-phase loop:

- ``phase: grasp`` — approach, close the gripper on the manipulated object, lift.
  ``grasp`` holds the tool pose ``X_WG`` at closure and the commanded width.
- ``phase: place`` — carry, place the held object at ``place.X_WO``, release, retreat.

Both carry a joint-space trajectory (piecewise linear in time over the robot's
arm joints) with gripper commands at given times, the predicted success
probability, and ranked alternatives. JSON, versioned (``format`` and
``version``); :func:`load_plan` validates everything and names what is wrong.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from drake_twin.errors import PlanFormatError, choices
from drake_twin.geometry import pose_from_dict, pose_to_dict
from drake_twin.runtime.files import atomic_write_json

__all__ = [
    "PLAN_FORMAT",
    "PLAN_VERSION",
    "GripperCommand",
    "JointTrajectory",
    "GraspTarget",
    "PlaceTarget",
    "Alternative",
    "Plan",
    "load_plan",
    "save_plan",
]

PLAN_FORMAT = "drake_twin.plan"
PLAN_VERSION = 1
PHASES = ("grasp", "place")
GRIPPER_ACTIONS = ("open", "close")


@dataclass(frozen=True)
class GripperCommand:
    """At ``time`` (s, trajectory clock) command the gripper to ``action``; ``width``
    (m) is the target opening for ``open`` and the expected object width for ``close``."""

    time: float
    action: Literal["open", "close"]
    width: float | None = None


@dataclass(frozen=True)
class JointTrajectory:
    """Piecewise-linear joint trajectory. ``times (T,)`` strictly increasing seconds
    from 0; ``positions (T, n)`` radians for ``joint_names (n)``."""

    joint_names: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        q = np.asarray(self.positions, dtype=float)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", q)
        if t.ndim != 1 or len(t) < 1:
            raise PlanFormatError("trajectory.times must be a non-empty list of seconds")
        if q.shape != (len(t), len(self.joint_names)):
            raise PlanFormatError(
                f"trajectory.positions must be {len(t)} rows of {len(self.joint_names)} joint values, got shape {q.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise PlanFormatError("trajectory contains NaN or infinite values")
        if len(t) > 1 and np.any(np.diff(t) <= 0):
            raise PlanFormatError("trajectory.times must be strictly increasing")

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def value(self, t: float) -> np.ndarray:
        """Joint positions at time ``t`` (clamped to the ends)."""
        return np.array([np.interp(t, self.times, self.positions[:, j]) for j in range(self.positions.shape[1])])


@dataclass(frozen=True)
class GraspTarget:
    """Tool pose ``X_WG`` at closure, commanded width (m), object name, and
    optionally the expected ``X_GO`` of the object in the gripper."""

    object: str
    X_WG: np.ndarray
    width: float
    X_GO: np.ndarray | None = None


@dataclass(frozen=True)
class PlaceTarget:
    """Where the held object should be released: object pose ``X_WO`` at release,
    and the tool pose ``X_WG`` that puts it there."""

    object: str
    X_WO: np.ndarray
    X_WG: np.ndarray


@dataclass(frozen=True)
class Alternative:
    """A lower-ranked candidate: a tool pose ``X_WG`` (grasp) or object pose ``X_WO``
    (place) with its predicted success probability."""

    X: np.ndarray
    success_probability: float


@dataclass(frozen=True)
class Plan:
    phase: Literal["grasp", "place"]
    robot: str
    trajectory: JointTrajectory
    gripper: tuple[GripperCommand, ...]
    grasp: GraspTarget | None = None
    place: PlaceTarget | None = None
    success_probability: float | None = None
    alternatives: tuple[Alternative, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.phase not in PHASES:
            raise PlanFormatError(f"plan phase {self.phase!r} is invalid. Valid choices: {choices(PHASES)}")
        if self.phase == "grasp" and self.grasp is None:
            raise PlanFormatError("a grasp plan needs a 'grasp' target")
        if self.phase == "place" and self.place is None:
            raise PlanFormatError("a place plan needs a 'place' target")
        p = self.success_probability
        if p is not None and not (0.0 <= p <= 1.0):
            raise PlanFormatError(f"success_probability must be in [0, 1], got {p}")
        for cmd in self.gripper:
            if cmd.action not in GRIPPER_ACTIONS:
                raise PlanFormatError(f"gripper action {cmd.action!r} is invalid. Valid choices: {choices(GRIPPER_ACTIONS)}")
            if not (self.trajectory.times[0] <= cmd.time <= self.trajectory.times[-1]):
                raise PlanFormatError(
                    f"gripper command at t={cmd.time} s lies outside the trajectory "
                    f"[{self.trajectory.times[0]}, {self.trajectory.times[-1]}] s"
                )

    def to_dict(self) -> dict:
        data: dict[str, Any] = {
            "format": PLAN_FORMAT,
            "version": PLAN_VERSION,
            "phase": self.phase,
            "robot": self.robot,
            "success_probability": self.success_probability,
            "trajectory": {
                "joint_names": list(self.trajectory.joint_names),
                "times": self.trajectory.times.tolist(),
                "positions": self.trajectory.positions.tolist(),
            },
            "gripper": [{"time": c.time, "action": c.action, "width": c.width} for c in self.gripper],
            "alternatives": [
                {"X": pose_to_dict(a.X), "success_probability": a.success_probability} for a in self.alternatives
            ],
            "metadata": self.metadata,
        }
        if self.grasp is not None:
            g = {"object": self.grasp.object, "X_WG": pose_to_dict(self.grasp.X_WG), "width": self.grasp.width}
            if self.grasp.X_GO is not None:
                g["X_GO"] = pose_to_dict(self.grasp.X_GO)
            data["grasp"] = g
        if self.place is not None:
            data["place"] = {
                "object": self.place.object,
                "X_WO": pose_to_dict(self.place.X_WO),
                "X_WG": pose_to_dict(self.place.X_WG),
            }
        return data

    @classmethod
    def from_dict(cls, data: Any, *, where: str = "plan") -> "Plan":
        if not isinstance(data, dict):
            raise PlanFormatError(f"{where}: expected a JSON object")
        if data.get("format") != PLAN_FORMAT:
            raise PlanFormatError(f"{where}: 'format' must be {PLAN_FORMAT!r}, got {data.get('format')!r}")
        if data.get("version") != PLAN_VERSION:
            raise PlanFormatError(f"{where}: unsupported plan version {data.get('version')!r}; this version reads {PLAN_VERSION}")
        valid = {"format", "version", "phase", "robot", "success_probability", "trajectory", "gripper",
                 "alternatives", "metadata", "grasp", "place"}
        unknown = set(data) - valid
        if unknown:
            raise PlanFormatError(f"{where}: unknown key {sorted(unknown)[0]!r}. Valid keys: {choices(valid)}")
        for key in ("phase", "robot", "trajectory"):
            if key not in data:
                raise PlanFormatError(f"{where}: required key {key!r} is missing")
        try:
            tr = data["trajectory"]
            trajectory = JointTrajectory(tuple(tr["joint_names"]), np.asarray(tr["times"], float), np.asarray(tr["positions"], float))
            gripper = tuple(
                GripperCommand(float(c["time"]), c["action"], None if c.get("width") is None else float(c["width"]))
                for c in data.get("gripper", [])
            )
            grasp = place = None
            if "grasp" in data:
                g = data["grasp"]
                grasp = GraspTarget(
                    object=str(g["object"]),
                    X_WG=pose_from_dict(g["X_WG"], where=f"{where}: grasp.X_WG"),
                    width=float(g["width"]),
                    X_GO=pose_from_dict(g["X_GO"], where=f"{where}: grasp.X_GO") if "X_GO" in g else None,
                )
            if "place" in data:
                p = data["place"]
                place = PlaceTarget(
                    object=str(p["object"]),
                    X_WO=pose_from_dict(p["X_WO"], where=f"{where}: place.X_WO"),
                    X_WG=pose_from_dict(p["X_WG"], where=f"{where}: place.X_WG"),
                )
            alternatives = tuple(
                Alternative(pose_from_dict(a["X"], where=f"{where}: alternatives[{i}]"), float(a["success_probability"]))
                for i, a in enumerate(data.get("alternatives", []))
            )
            prob = data.get("success_probability")
            return cls(
                phase=data["phase"],
                robot=str(data["robot"]),
                trajectory=trajectory,
                gripper=gripper,
                grasp=grasp,
                place=place,
                success_probability=None if prob is None else float(prob),
                alternatives=alternatives,
                metadata=dict(data.get("metadata") or {}),
            )
        except PlanFormatError as exc:
            raise PlanFormatError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFormatError(f"{where}: malformed field ({type(exc).__name__}: {exc})") from None
        except Exception as exc:  # pose errors from geometry
            raise PlanFormatError(f"{where}: {exc}") from None


def save_plan(plan: Plan, path: str | pathlib.Path) -> pathlib.Path:
    """Write ``plan`` as JSON atomically."""
    return atomic_write_json(path, plan.to_dict())


def load_plan(path: str | pathlib.Path) -> Plan:
    """Read and validate a plan.json."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise PlanFormatError(f"plan file '{path}' does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path}: not valid JSON ({exc})") from None
    return Plan.from_dict(data, where=str(path))
