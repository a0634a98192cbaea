"""The robot in the world, kinematically: set arm joints and gripper opening, read the
tool pose ``X_WG``, and a small inverse-kinematics helper (Drake
``InverseKinematics``) to turn tool poses into joint positions for hand-written plans.

The world executes a plan's arm trajectory *kinematically* (a position-controlled
arm with perfect tracking): the plant's arm joints are set along the trajectory.
"""

from __future__ import annotations

import numpy as np

from drake_twin.errors import DrakeTwinError, PlanningError
from drake_twin.geometry import pose_from_dict

__all__ = ["tool_frame", "arm_joint_names", "set_home", "set_arm_positions", "arm_positions", "set_gripper_width",
           "gripper_width", "tool_pose", "wrist_camera_in_tool", "solve_ik"]


def _require_robot(world):
    if world.robot is None:
        raise DrakeTwinError(f"scenario '{world.scenario.name}' has no robot")
    return world.robot


def tool_frame(world):
    return _require_robot(world).tool_frame


def arm_joint_names(world) -> tuple[str, ...]:
    _require_robot(world)
    return tuple(world.robot_config.arm_joints)


def _joint(world, name: str):
    return world.plant.GetJointByName(name, world.robot.model_instance)


def _set(joint, context, value: float) -> None:
    (joint.set_angle if hasattr(joint, "set_angle") else joint.set_translation)(context, float(value))


def _get(joint, context) -> float:
    return float((joint.get_angle if hasattr(joint, "get_angle") else joint.get_translation)(context))


def set_arm_positions(world, q) -> None:
    """Set arm joints from a dict name -> rad or an array in ``arm_joint_names`` order."""
    names = arm_joint_names(world)
    values = q if isinstance(q, dict) else dict(zip(names, np.asarray(q, dtype=float)))
    for name, value in values.items():
        _set(_joint(world, name), world.plant_context, value)


def arm_positions(world) -> dict[str, float]:
    return {n: _get(_joint(world, n), world.plant_context) for n in arm_joint_names(world)}


def set_gripper_width(world, width: float) -> None:
    """Open the fingers to ``width`` m between the pads (clamped to the gripper's range)."""
    from drake_twin.sim.robot import gripper_positions

    cfg = world.robot_config
    width = float(np.clip(width, cfg.min_gripper_width, cfg.max_gripper_width))
    positions = gripper_positions(cfg, width)
    values = positions if isinstance(positions, dict) else dict(zip(cfg.gripper_joints, np.atleast_1d(positions)))
    for name, value in values.items():
        _set(_joint(world, name), world.plant_context, value)


def gripper_width(world) -> float:
    from drake_twin.sim.robot import gripper_width as width_of

    cfg = world.robot_config
    values = {}
    for name in cfg.gripper_joints:
        values[name] = _get(_joint(world, name), world.plant_context)
    return float(width_of(cfg, values))


def set_home(world) -> None:
    cfg = world.robot_config
    spec_q = world.scenario.robot.q if world.scenario.robot is not None else None
    set_arm_positions(world, spec_q if spec_q is not None else dict(cfg.home_q))
    set_gripper_width(world, getattr(cfg, "home_gripper_width", cfg.max_gripper_width))


def tool_pose(world) -> np.ndarray:
    """``X_WG`` of the tool frame in the current state."""
    return tool_frame(world).CalcPoseInWorld(world.plant_context).GetAsMatrix4()


def wrist_camera_in_tool(world) -> np.ndarray:
    spec = world.scenario.cameras.wrist
    if spec is None:
        raise DrakeTwinError(f"scenario '{world.scenario.name}' has no wrist camera")
    return pose_from_dict(spec.X_GC, where="cameras.wrist.X_GC")


def solve_ik(world, X_WG: np.ndarray, q_seed=None, *, position_tol: float = 1e-3,
             angle_tol: float = 0.01, restarts: int = 4, rng: np.random.Generator | None = None) -> np.ndarray:
    """Arm joint positions (rad, ``arm_joint_names`` order) putting the tool frame at
    ``X_WG`` within ``position_tol`` m and ``angle_tol`` rad. Other joints stay at their
    current values. Raises :class:`PlanningError` when no solution is found."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    plant = world.plant
    frame = tool_frame(world)
    names = arm_joint_names(world)
    idx = [_joint(world, n).position_start() for n in names]
    q_now = plant.GetPositions(world.plant_context)
    seed = q_now.copy()
    if q_seed is not None:
        seed[idx] = np.asarray(q_seed, dtype=float)
    X = RigidTransform(np.asarray(X_WG))
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    rng = rng or np.random.default_rng(0)
    for attempt in range(restarts + 1):
        ik = InverseKinematics(plant, world.plant_context, with_joint_limits=True)
        q = ik.q()
        tol = np.full(3, position_tol)
        ik.AddPositionConstraint(frame, np.zeros(3), plant.world_frame(), X.translation() - tol, X.translation() + tol)
        ik.AddOrientationConstraint(frame, RotationMatrix(), plant.world_frame(), X.rotation(), angle_tol)
        prog = ik.get_mutable_prog()
        fixed = [i for i in range(plant.num_positions()) if i not in idx]
        for i in fixed:  # only the arm moves
            prog.AddBoundingBoxConstraint(q_now[i], q_now[i], q[i])
        prog.AddQuadraticErrorCost(np.eye(len(idx)), seed[idx], q[idx])
        start = seed.copy()
        if attempt > 0:
            lo = np.where(np.isfinite(lower[idx]), lower[idx], -np.pi)
            hi = np.where(np.isfinite(upper[idx]), upper[idx], np.pi)
            start[idx] = rng.uniform(lo, hi)
        result = Solve(prog, start)
        if result.is_success():
            return np.asarray(result.GetSolution(q))[idx]
    raise PlanningError(f"no IK solution for tool pose xyz={np.round(X.translation(), 3).tolist()} after {restarts + 1} tries")
