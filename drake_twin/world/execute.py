"""Execute a Plan in the world with the world's own (true) physics.

How the world executes, and why:

- **Arm: kinematic.** The arm is position-controlled with perfect tracking: the
  plant's arm joints are set along the plan's piecewise-linear trajectory (sampled
  every ``_DT`` s). Contact of the robot, or of the held object, with anything else
  deeper than ``_COLLISION_DEPTH`` is a failure ("collision") — a real arm would
  have pushed that object away or stopped.
- **Grasp: attach at the true relative pose.** When the plan closes the gripper the
  world checks geometrically which object lies between the finger pads (true
  surface samples inside the pad slab given by the robot config's pad geometry in
  the tool frame G) and whether it fits (object width between the gripper's
  min and max opening). If so, the object is attached at its true ``X_GO`` at that
  moment plus small execution noise; otherwise the grasp fails with the reason.
  Attaching is far more robust than simulating finger friction on a kinematic arm,
  and it keeps the trial's outcome about *where* the planner grasps and places,
  which is what the paper measures.
- **Release + settle: contact simulation.** At the ``open`` command the object is
  detached at its current pose with zero velocity and every free object is
  simulated (discrete SAP, compliant hydroelastic objects on a rigid table,
  ``scenario.sim.time_step``) with the robot's geometry
  filtered out of contact (the fingers open away from the object); the robot has
  no gravity and no actuation, so with zero velocity it stays put (Joint::Lock
  crashed drake 1.51 here). Simulation runs until every
  speed is below ``scenario.sim.rest_speed`` or the horizon ends. Success is the
  scenario's condition on the settled true state.
"""

from __future__ import annotations

import logging
import pathlib
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drake_twin.errors import PlanFormatError, ScenarioError, choices
from drake_twin.geometry import make_transform, pose_to_dict, rotation_from_axis_angle, invert, transform_points
from drake_twin.plan import Plan
from drake_twin.world import kinematics as kin
from drake_twin.world.score import score

log = logging.getLogger(__name__)

__all__ = ["ExecutionReport", "execute_plan", "settle"]

_DT = 0.02  # s between kinematic samples of the trajectory
_COLLISION_DEPTH = 0.003  # m of penetration that counts as a collision


@dataclass
class ExecutionReport:
    phase: str
    success: bool  # the phase did what it should (grasp: object held; place: task solved)
    reason: str
    held: str | None = None
    task_success: bool | None = None  # place phase: the ground-truth condition
    predicates: dict[str, bool] = field(default_factory=dict)
    X_WO: dict[str, np.ndarray] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    outcome_image: pathlib.Path | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "phase": self.phase, "success": self.success, "reason": self.reason, "held": self.held,
            "task_success": self.task_success, "predicates": self.predicates,
            "X_WO": {n: pose_to_dict(X) for n, X in self.X_WO.items()},
            "timings": {k: round(v, 4) for k, v in self.timings.items()},
            "outcome_image": None if self.outcome_image is None else str(self.outcome_image),
        }


def _check_plan(session, plan: Plan) -> None:
    world = session.world
    if world.robot is None:
        raise ScenarioError(f"scenario '{world.scenario.name}' has no robot to execute a plan with")
    if plan.robot != world.scenario.robot.config:
        raise PlanFormatError(f"plan is for robot {plan.robot!r} but the world has {world.scenario.robot.config!r}")
    arm = kin.arm_joint_names(world)
    unknown = [n for n in plan.trajectory.joint_names if n not in arm]
    if unknown:
        raise PlanFormatError(f"plan trajectory names unknown joint {unknown[0]!r}. Arm joints: {choices(arm)}")
    expected = {"grasp": "observed", "place": "holding"}[plan.phase]
    if session.phase != expected:
        need = "an object in the gripper (execute a grasp plan first)" if plan.phase == "place" else "a fresh scene (the gripper already holds or the trial is done)"
        raise ScenarioError(f"cannot execute a {plan.phase} plan in session phase {session.phase!r}: it needs {need}")


def _surface_points(world, name: str) -> np.ndarray:
    cache = world.extra.setdefault("surface_points", {})
    if name not in cache:
        import trimesh

        mesh = trimesh.load(world.objects[name].visual_mesh, force="mesh")
        points, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
        cache[name] = np.vstack([np.asarray(points), mesh.vertices])
    return cache[name]


def _between_pads(world, X_WG: np.ndarray, open_width: float) -> tuple[str | None, float, str]:
    """Which object the closing fingers catch: ``(name, width across the pads, reason)``.
    The pad slab is the robot config's pad geometry (``RobotConfig.pad``) in the tool frame."""
    cfg = world.robot_config
    pad = cfg.pad
    centre = np.asarray(pad.center_in_tool, dtype=float)
    closing = np.asarray(pad.closing_axis_in_tool, dtype=float)
    approach = np.asarray(pad.approach_axis_in_tool, dtype=float)
    across = np.cross(approach, closing)
    X_GW = invert(X_WG)
    best, best_count, best_width, nearest = None, 0, 0.0, (np.inf, None)
    for name, X_WO in world.object_poses().items():
        p = transform_points(X_GW @ X_WO, _surface_points(world, name)) - centre
        d = float(np.min(np.linalg.norm(p, axis=1)))
        nearest = min(nearest, (d, name), key=lambda t: t[0])
        c, a, w = p @ closing, p @ approach, p @ across
        inside = (np.abs(w) <= pad.width / 2) & (np.abs(a) <= pad.depth / 2) & (np.abs(c) <= open_width / 2)
        if inside.sum() > best_count:
            best, best_count, best_width = name, int(inside.sum()), float(c[inside].max() - c[inside].min())
    if best is None or best_count < 10:
        return None, 0.0, f"gripper closed on nothing: no object between the pads (nearest: {nearest[1]!r}, {nearest[0] * 1000:.0f} mm from the pad centre)"
    if best_width <= max(cfg.min_gripper_width, 0.002):
        return None, best_width, f"'{best}' is only {best_width * 1000:.1f} mm across the pads: the fingers slip off"
    return best, best_width, f"holding '{best}' ({best_width * 1000:.1f} mm across the pads)"


def _collision(world, held: str | None, ignore: set[str]) -> str | None:
    """A description of the deepest robot/held-object penetration beyond the threshold, or None."""
    inspector = world.query_object().inspector()
    plant = world.plant
    robot_bodies = set(int(i) for i in plant.GetBodyIndices(world.robot.model_instance))
    welded = set(int(b.index()) for b in plant.GetBodiesWeldedTo(plant.world_body()))
    try:
        pairs = world.query_object().ComputePointPairPenetration()
    except RuntimeError as exc:  # an unsupported shape pair: report once, do not guess
        log.warning("collision check skipped: %s", exc)
        return None
    for pair in sorted(pairs, key=lambda p: -p.depth):
        if pair.depth < _COLLISION_DEPTH:
            break
        names = []
        for gid in (pair.id_A, pair.id_B):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            index = int(body.index())
            names.append(("robot" if index in robot_bodies else world.label_names.get(index, body.name()), index))
        kinds = {n for n, _ in names}
        movers = {"robot"} | ({held} if held else set())
        if not (kinds & movers) or kinds <= movers or kinds & ignore:
            continue
        if "table" in kinds and any(i in welded for n, i in names if n == "robot"):
            continue  # the robot base stands on the table
        return f"{names[0][0]} hits {names[1][0]} ({pair.depth * 1000:.1f} mm deep)"
    return None


def settle(world) -> tuple[float, int]:
    """Simulate the free objects until at rest (or the horizon). Returns (sim time s, steps)."""
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
    from pydrake.systems.analysis import Simulator

    plant, sim = world.plant, world.scenario.sim
    declaration_id = None
    if world.robot is not None:
        bodies = [plant.get_body(i) for i in plant.GetBodyIndices(world.robot.model_instance)]
        robot_set = plant.CollectRegisteredGeometries(bodies)
        everything = GeometrySet(world.query_object().inspector().GetAllGeometryIds())
        manager = world.scene_graph.collision_filter_manager(world.sg_context)
        declaration_id = manager.ApplyTransient(CollisionFilterDeclaration().ExcludeBetween(robot_set, everything))
        v_robot = np.zeros(plant.num_velocities(world.robot.model_instance))
        plant.SetVelocities(world.plant_context, world.robot.model_instance, v_robot)
    simulator = Simulator(world.diagram, world.context)
    simulator.Initialize()
    t0 = world.context.get_time()
    steps = 0
    try:
        while world.context.get_time() - t0 < sim.settle_horizon:
            simulator.AdvanceTo(world.context.get_time() + 0.05)
            steps += 1
            v = plant.GetVelocities(world.plant_context)
            if world.context.get_time() - t0 > 0.2 and np.max(np.abs(v)) < sim.rest_speed:
                break
    finally:
        if declaration_id is not None:
            world.scene_graph.collision_filter_manager(world.sg_context).RemoveDeclaration(declaration_id)
    return world.context.get_time() - t0, steps


def _noisy(X_GO: np.ndarray, session) -> np.ndarray:
    noise = session.scenario.noise
    rng = session.rng(7)
    axis = rng.standard_normal(3)
    R = rotation_from_axis_angle(axis, rng.normal(0.0, noise.grasp_rotation_sigma))
    return make_transform(R, rng.normal(0.0, noise.grasp_position_sigma, 3)) @ X_GO


def execute_plan(session, plan: Plan, *, out: str | pathlib.Path | None = None) -> ExecutionReport:
    """Execute ``plan`` (grasp or place phase) in ``session``'s world, update the true
    state, write the next Episode to ``out`` (when given) and an outcome picture and
    report to the session folder (when it has one)."""
    _check_plan(session, plan)
    world = session.world
    step = session.step
    start = time.perf_counter()
    traj = plan.trajectory
    events = sorted(plan.gripper, key=lambda c: c.time)
    times = np.unique(np.concatenate([np.arange(traj.times[0], traj.times[-1], _DT), [traj.times[-1]],
                                      [c.time for c in events]]))
    report = ExecutionReport(phase=plan.phase, success=False, reason="")
    target_ignore: set[str] = set()
    pending = list(events)
    failure = None
    for t in times:
        kin.set_arm_positions(world, dict(zip(traj.joint_names, traj.value(t))))
        session.sync_held()
        while pending and pending[0].time <= t + 1e-9:
            cmd = pending.pop(0)
            if cmd.action == "close" and session.held is None:
                name, width, why = _between_pads(world, kin.tool_pose(world), kin.gripper_width(world))
                if name is None:
                    failure = failure or why
                    kin.set_gripper_width(world, world.robot_config.min_gripper_width)
                else:
                    X_GO = invert(kin.tool_pose(world)) @ world.object_poses()[name]
                    session.held = (name, _noisy(X_GO, session))
                    kin.set_gripper_width(world, width)
                    report.reason = why
                    session.sync_held()
            elif cmd.action == "open":
                if session.held is not None:
                    name = session.held[0]
                    session.held = None
                    kin.set_gripper_width(world, cmd.width if cmd.width is not None else world.robot_config.max_gripper_width)
                    target_ignore.add(name)  # the released object may touch the opening fingers
                    before = world.object_poses()
                    try:
                        report.timings["settle_sim_s"], _ = settle(world)
                    except RuntimeError as exc:  # NaN from a diverging contact solve
                        world.set_object_poses(before)
                        failure = failure or f"the world's contact simulation diverged after the release ({exc})"
                else:
                    kin.set_gripper_width(world, cmd.width if cmd.width is not None else world.robot_config.max_gripper_width)
        if failure is None:
            hit = _collision(world, session.held[0] if session.held else None, target_ignore)
            if hit is not None:
                failure = f"collision at t={t:.2f} s: {hit}"
        if failure is not None:
            break
    report.timings["execute_s"] = time.perf_counter() - start
    _finish(session, plan, report, failure)
    if session.path is not None:
        from drake_twin.runtime.files import atomic_write_yaml

        report.outcome_image = _outcome_picture(session, session.path / f"outcome_{step}.png")
        atomic_write_yaml(session.path / f"report_{step}.yaml", report.to_dict())
    if out is not None:
        session.observe(out)
    return report


def _finish(session, plan: Plan, report: ExecutionReport, failure: str | None) -> None:
    world = session.world
    report.X_WO = world.object_poses()
    if plan.phase == "grasp":
        if failure is None and session.held is None:
            failure = "the plan never closed the gripper on an object"
        report.success = failure is None
        report.held = None if session.held is None else session.held[0]
        if failure is not None:
            session.held = None
        session.phase = "holding" if report.success else "done"
    else:
        if failure is None and session.held is not None:
            failure = "the plan never opened the gripper: the object is still held"
        ok, details = score(world)
        report.task_success, report.predicates = bool(ok and failure is None), details
        report.success = report.task_success
        session.phase = "done"
        if failure is None:
            failure = "task condition holds" if ok else f"task condition fails: {details}"
    report.reason = failure if failure is not None else report.reason
    session.history.append({"phase": plan.phase, "success": report.success, "reason": report.reason})
    session.step += 1


def _outcome_picture(session, path: pathlib.Path) -> pathlib.Path:
    import cv2

    from drake_twin.runtime.files import atomic_write_bytes
    from drake_twin.world.observe import render_camera

    view = render_camera(session.world, "base")
    ok, png = cv2.imencode(".png", cv2.cvtColor(view.view.color, cv2.COLOR_RGB2BGR))
    return atomic_write_bytes(path, png.tobytes())
