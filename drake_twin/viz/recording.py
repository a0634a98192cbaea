"""Animate a Plan in a review scene: a Meshcat recording of the arm along the plan's
joint trajectory, the gripper following its commands and the manipulated twin
carried between grasp and release.

Frames are published at ``frames_per_second`` over the whole trajectory and at every
knot, then ``PublishRecording()`` sends the animation (it loops in the browser and in
the static page). The held object's pose in the tool frame ``X_TO`` is taken where
the plan says the object is: at the ``close`` command (grasp phase: the twin's pose
then) or at the ``open`` command (place phase: ``place.X_WO``); before a grasp and
after a release the twin rests where it was / was placed.
"""

from __future__ import annotations

import logging

import numpy as np

from drake_twin.geometry import invert
from drake_twin.plan import Plan
from drake_twin.viz.scene import ReviewScene, VizError, set_robot

log = logging.getLogger(__name__)

__all__ = ["record_plan", "gripper_width_at"]

_RAMP = 0.3  # s: a gripper command is drawn as a linear ramp this long (the real one takes ~1 s)


def gripper_width_at(plan: Plan, t: float, initial: float, *, min_width: float, max_width: float) -> float:
    """Gripper opening (m) at trajectory time ``t``: ramps from the previous width to
    each command's width (``open`` without a width: ``max_width``; ``close``: its
    width, or ``min_width``) over :data:`_RAMP` s."""
    width = float(initial)
    for cmd in sorted(plan.gripper, key=lambda c: c.time):
        if t <= cmd.time:
            break
        goal = cmd.width if cmd.width is not None else (max_width if cmd.action == "open" else min_width)
        goal = float(np.clip(goal, min_width, max_width))
        s = min(1.0, (t - cmd.time) / _RAMP)
        width = width + s * (goal - width)
    return width


def _arm_columns(scene: ReviewScene, plan: Plan) -> np.ndarray:
    cfg = scene.robot_config
    names = list(plan.trajectory.joint_names)
    missing = [j for j in cfg.arm_joints if j not in names]
    if missing:
        raise VizError(f"plan trajectory lacks arm joints {missing} of robot '{cfg.name}'; it has {names}")
    return np.array([names.index(j) for j in cfg.arm_joints])


def _tool_pose(scene: ReviewScene, q_arm: np.ndarray) -> np.ndarray:
    set_robot(scene, q_arm)
    return scene.plant.CalcRelativeTransform(scene.plant_context, scene.plant.world_frame(),
                                             scene.robot.tool_frame).GetAsMatrix4()


def _held_schedule(scene: ReviewScene, plan: Plan, columns: np.ndarray, X_WO_start: np.ndarray | None):
    """(t_grab, t_release, X_TO): the object moves with the tool for t in [t_grab, t_release]."""
    traj = plan.trajectory
    q_at = lambda t: traj.value(t)[columns]  # noqa: E731
    if plan.phase == "grasp":
        closes = [c.time for c in plan.gripper if c.action == "close"]
        if not closes or X_WO_start is None:
            return None
        t_grab = closes[0]
        return t_grab, np.inf, invert(_tool_pose(scene, q_at(t_grab))) @ X_WO_start
    opens = [c.time for c in plan.gripper if c.action == "open"]
    t_release = opens[0] if opens else traj.times[-1]
    return -np.inf, t_release, invert(_tool_pose(scene, q_at(t_release))) @ plan.place.X_WO


def record_plan(scene: ReviewScene, plan: Plan, *, frames_per_second: float = 30.0,
                initial_gripper_width: float | None = None) -> float:
    """Record ``plan`` into ``scene.meshcat`` and publish it; returns its duration (s).

    ``initial_gripper_width`` m: the opening before the first command (default: the
    robot's home width for a grasp plan, its minimum for a place plan, i.e. holding)."""
    from pydrake.math import RigidTransform

    if scene.robot is None:
        raise VizError("recording a plan needs a scene with a robot (build_review_scene(..., robot=...))")
    if frames_per_second <= 0:
        raise VizError(f"frames_per_second must be positive, got {frames_per_second}")
    if plan.robot != scene.robot_config.name:
        log.warning("plan is for robot %r, the scene shows %r", plan.robot, scene.robot_config.name)
    cfg = scene.robot_config
    traj = plan.trajectory
    columns = _arm_columns(scene, plan)
    plant, ctx = scene.plant, scene.plant_context
    body = scene.twin_bodies.get(scene.manipulated) if scene.manipulated else None
    X_WO_start = body and plant.EvalBodyPoseInWorld(ctx, body).GetAsMatrix4()
    schedule = _held_schedule(scene, plan, columns, X_WO_start) if body is not None else None
    if initial_gripper_width is None:
        initial_gripper_width = cfg.home_gripper_width if plan.phase == "grasp" else cfg.min_gripper_width
    t0, t1 = float(traj.times[0]), float(traj.times[-1])
    n = max(2, int(np.ceil((t1 - t0) * frames_per_second)) + 1)
    times = np.unique(np.concatenate([np.linspace(t0, t1, n), traj.times]))

    scene.visualizer.DeleteRecording()
    scene.visualizer.StartRecording(set_transforms_while_recording=False)
    X_WO_rest = X_WO_start
    for t in times:
        q_arm = traj.value(t)[columns]
        width = gripper_width_at(plan, t, initial_gripper_width, min_width=cfg.min_gripper_width,
                                 max_width=cfg.max_gripper_width)
        set_robot(scene, q_arm, width)
        if schedule is not None:
            t_grab, t_release, X_TO = schedule
            if t_grab <= t <= t_release:
                X_WO = _tool_pose(scene, q_arm) @ X_TO
                X_WO_rest = X_WO
            elif t > t_release:
                X_WO = plan.place.X_WO if plan.place is not None else X_WO_rest
            else:
                X_WO = X_WO_start
            plant.SetFreeBodyPose(ctx, body, RigidTransform(X_WO))
        scene.context.SetTime(float(t - t0))
        scene.diagram.ForcedPublish(scene.context)
    scene.visualizer.StopRecording()
    animation = scene.visualizer.get_mutable_recording()
    animation.set_loop_mode(animation.LoopMode.kLoopRepeat)
    animation.set_repetitions(1_000_000)  # loop "forever" in the review page
    scene.visualizer.PublishRecording()
    # Leave the live scene at the start of the plan.
    set_robot(scene, traj.value(t0)[columns], initial_gripper_width)
    if body is not None:
        plant.SetFreeBodyPose(ctx, body, RigidTransform(X_WO_start))
    scene.context.SetTime(0.0)
    scene.diagram.ForcedPublish(scene.context)
    scene.recording_duration = t1 - t0
    log.debug("recorded %d frames over %.2f s", len(times), t1 - t0)
    return scene.recording_duration
