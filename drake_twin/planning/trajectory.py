"""Joint trajectories through tool-pose waypoints, checked for collisions.

Waypoints (tool poses ``X_WG``) are solved by IK one after the other, each warm-
started from the previous solution (:func:`drake_twin.sim.ik.solve_ik`), and joined
piecewise-linearly in joint space. Every segment is checked at a fine resolution
(``joint_step`` rad of the largest joint change, which is <= ~1.5 cm at the Gen3
Lite's ~0.75 m reach) against the planning scene: robot and held twin vs the other
twins and the table, deeper than ``penetration_tolerance``; joint limits are enforced
by the IK and re-checked. Each segment lasts long enough that no joint exceeds
``speed_fraction`` of its velocity limit (at least ``min_segment_time`` s).

Phases (the callers in :mod:`.planner`):

- grasp: current → pre-grasp (``approach_distance`` back along the approach axis) →
  grasp (straight in, ``cartesian_steps`` IK steps) → close → lift (``lift`` m up);
- place: current → pre-place (``approach_distance`` above) → place (straight down)
  → open → retreat (back along the approach axis). When the straight joint-space move
  to pre-place collides (the arm sweeps low over a target), it goes through via points
  instead: ``via_heights`` m above pre-place, or above both the current tool pose and
  pre-place (:func:`via_sequences`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from drake_twin.errors import PlanningError
from drake_twin.geometry import make_transform

__all__ = ["TrajectoryConfig", "SceneChecker", "Segment", "solve_waypoints", "time_segments", "lifted", "backed_off",
           "via_sequences"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrajectoryConfig:
    """Distances m, angles rad, times s."""

    approach_distance: float = 0.10
    lift: float = 0.10
    retreat: float = 0.10
    cartesian_steps: int = 4
    joint_step: float = 0.02
    speed_fraction: float = 0.3
    min_segment_time: float = 0.3
    gripper_time: float = 0.5
    penetration_tolerance: float = 0.001
    via_heights: tuple[float, ...] = (0.10, 0.20)

    def __post_init__(self):
        if any(h <= 0 for h in self.via_heights):
            raise ValueError("trajectory via_heights must be positive")
        if min(self.approach_distance, self.joint_step, self.speed_fraction, self.min_segment_time,
               self.gripper_time) <= 0 or self.cartesian_steps < 1:
            raise ValueError("trajectory distances, joint_step, speed_fraction and times must be positive, "
                             "cartesian_steps >= 1")


def lifted(X_WG: np.ndarray, dz: float) -> np.ndarray:
    """``X_WG`` moved ``dz`` m along world +z."""
    X = np.array(X_WG, dtype=float)
    X[2, 3] += dz
    return X


def backed_off(X_WG: np.ndarray, distance: float, approach_G=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``X_WG`` moved ``distance`` m back along its approach axis (in G)."""
    return np.asarray(X_WG, dtype=float) @ make_transform(None, -distance * np.asarray(approach_G, dtype=float))


def via_sequences(X_WG_from: np.ndarray, X_WG_to: np.ndarray, heights) -> list[list[np.ndarray]]:
    """Tool-pose via points to try, in order, when the straight move ``from → to`` collides:
    for each height h, [h above ``to``], then [h above ``from``, h above ``to``]."""
    out = []
    for h in heights:
        out.append([lifted(X_WG_to, h)])
        out.append([lifted(X_WG_from, h), lifted(X_WG_to, h)])
    return out


@dataclass
class Segment:
    """Joint configurations ``q (K, n)`` of one stretch; ``held``: the twin carried
    (``(name, X_GO)``) or None; ``ignore``: twin names the robot may touch here."""

    q: np.ndarray
    held: tuple[str, np.ndarray] | None = None
    ignore: frozenset[str] = frozenset()
    gripper_width: float | None = None
    label: str = ""


class SceneChecker:
    """Kinematic collision queries on a :class:`~drake_twin.sim.scene.PlanningScene`
    (its one context; rollouts reset it, so use one at a time)."""

    def __init__(self, scene, *, penetration_tolerance: float = 0.001):
        if scene.robot is None:
            raise PlanningError("the planning scene has no robot: trajectories need one")
        self.scene, self.tol = scene, penetration_tolerance
        plant = scene.plant
        self.arm = scene.robot.arm_position_indices(plant)
        self.fingers = scene.robot.gripper_position_indices(plant)
        self.lower = plant.GetPositionLowerLimits()[self.arm]
        self.upper = plant.GetPositionUpperLimits()[self.arm]
        self.v_max = plant.GetVelocityUpperLimits()[scene.robot.arm_position_indices(plant)]
        self._robot_bodies = {int(i) for i in plant.GetBodyIndices(scene.robot.model_instance)}
        self._welded = {int(b.index()) for b in plant.GetBodiesWeldedTo(plant.world_body())}
        self._home = {n: X.copy() for n, X in ((t.name, t.X_WO) for t in scene.spec.twins)}
        self.checks = 0

    def set_state(self, q_arm: np.ndarray, gripper_width: float | None = None,
                  held: tuple[str, np.ndarray] | None = None) -> np.ndarray:
        """Place the arm (and gripper, and the held twin in the tool frame); returns X_WG."""
        from pydrake.math import RigidTransform

        from drake_twin.sim.robot import gripper_positions

        s = self.scene
        plant, ctx, cfg = s.plant, s.plant_context, s.robot_config
        q = plant.GetPositions(ctx).copy()
        q[~np.isfinite(q)] = 0.0  # a diverged rollout leaves NaN twin poses; every free twin is reset below
        q[self.arm] = q_arm
        q[self.fingers] = gripper_positions(cfg, cfg.max_gripper_width if gripper_width is None else gripper_width)
        plant.SetPositions(ctx, q)
        for t in s.spec.twins:
            if not t.fixed:
                plant.SetFreeBodyPose(ctx, s.bodies[t.name], RigidTransform(self._home[t.name]))
        X_WG = plant.CalcRelativeTransform(ctx, plant.world_frame(), s.robot.tool_frame).GetAsMatrix4()
        if held is not None:
            plant.SetFreeBodyPose(ctx, s.bodies[held[0]], RigidTransform(X_WG @ held[1]))
        return X_WG

    def set_twin_pose(self, name: str, X_WO: np.ndarray) -> None:
        """Where a free twin sits during the following checks (e.g. after release)."""
        self._home[name] = np.array(X_WO, dtype=float)

    def collisions(self, ignore: frozenset[str] = frozenset(), held: str | None = None) -> list[tuple[str, str, float]]:
        """Penetrations deeper than the tolerance between a mover (robot, held twin) and the rest."""
        s = self.scene
        self.checks += 1
        qo = s.query_object()
        inspector = qo.inspector()
        movers = {"robot"} | ({held} if held else set())
        out = []
        for pair in qo.ComputePointPairPenetration():
            if pair.depth <= self.tol:
                continue
            bodies = [s.plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in (pair.id_A, pair.id_B)]
            names = [s.body_owner.get(int(b.index()), b.name()) for b in bodies]
            kinds = set(names)
            if not (kinds & movers) or kinds <= movers or names[0] == names[1]:
                continue
            if "robot" in kinds and kinds & set(ignore):
                continue
            if "table" in kinds and "robot" in kinds and any(int(b.index()) in self._welded and int(b.index()) in
                                                           self._robot_bodies for b in bodies):
                continue  # the base stands on the table
            out.append((names[0], names[1], float(pair.depth)))
        return out

    def check_segment(self, segment: Segment, joint_step: float) -> str | None:
        """None when the whole segment is free and within limits; else why not."""
        q = np.asarray(segment.q, dtype=float)
        if np.any(q < self.lower - 1e-6) or np.any(q > self.upper + 1e-6):
            return f"{segment.label}: joint limits exceeded"
        held = segment.held[0] if segment.held else None
        for a, b in zip(q[:-1], q[1:]):
            steps = max(1, int(np.ceil(np.max(np.abs(b - a)) / joint_step)))
            for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
                self.set_state(a + s * (b - a), segment.gripper_width, segment.held)
                hits = self.collisions(segment.ignore, held)
                if hits:
                    return f"{segment.label}: {hits[0][0]} hits {hits[0][1]} ({hits[0][2] * 1000:.1f} mm)"
        if len(q) == 1:
            self.set_state(q[0], segment.gripper_width, segment.held)
            hits = self.collisions(segment.ignore, held)
            if hits:
                return f"{segment.label}: {hits[0][0]} hits {hits[0][1]} ({hits[0][2] * 1000:.1f} mm)"
        return None


def solve_waypoints(scene, X_list, q_start: np.ndarray, *, ik_config, rng: np.random.Generator) -> np.ndarray | None:
    """Arm configurations ``(len(X_list), n)`` through tool poses, each IK seeded by
    the previous; None when one is unreachable or jumps (> pi/2 on a joint)."""
    from drake_twin.sim.ik import solve_ik

    plant, ctx = scene.plant, scene.plant_context
    arm = scene.robot.arm_position_indices(plant)
    q_prev = np.asarray(q_start, dtype=float)
    out = []
    for X in X_list:
        seed = plant.GetPositions(ctx).copy()
        seed[arm] = q_prev
        result = solve_ik(plant, ctx, scene.robot.tool_frame, X, arm, config=ik_config, q_seed=seed, rng=rng)
        if not result.success or np.max(np.abs(result.q_arm - q_prev)) > np.pi / 2 and out:
            return None
        out.append(result.q_arm)
        q_prev = result.q_arm
    return np.array(out)


def time_segments(q_path: np.ndarray, v_max: np.ndarray, config: TrajectoryConfig) -> np.ndarray:
    """Times (s) of the configurations ``q_path (T, n)``: each step as slow as its
    slowest joint at ``speed_fraction`` of its limit, at least ``min_segment_time``
    per step (steps of zero length get ``min_segment_time`` too: dwell for the gripper)."""
    v = np.where(np.isfinite(v_max) & (v_max > 0), v_max, 1.0) * config.speed_fraction
    dt = [max(config.min_segment_time, float(np.max(np.abs(b - a) / v))) for a, b in zip(q_path[:-1], q_path[1:])]
    return np.concatenate([[0.0], np.cumsum(dt)])
