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
    ``X_WG`` within ``position_tol`` m and ``angle_tol`` rad (``drake_twin.sim.ik``
    without the collision constraint). Other joints stay at their current values.
    Raises :class:`PlanningError` when no solution is found."""
    from drake_twin.sim.ik import IKConfig, solve_ik as solve_tool_ik

    names = arm_joint_names(world)
    idx = np.array([_joint(world, n).position_start() for n in names])
    seed = world.plant.GetPositions(world.plant_context).copy()
    if q_seed is not None:
        seed[idx] = np.asarray(q_seed, dtype=float)
    config = IKConfig(position_tolerance=position_tol, orientation_tolerance=angle_tol, min_distance=0.0,
                      restarts=restarts)
    result = solve_tool_ik(world.plant, world.plant_context, tool_frame(world), np.asarray(X_WG, dtype=float), idx,
                           config=config, q_seed=seed, rng=rng or np.random.default_rng(0))
    if not result.success:
        raise PlanningError(f"no IK solution for tool pose xyz={np.round(np.asarray(X_WG)[:3, 3], 3).tolist()} "
                            f"after {result.attempts} tries")
    return result.q_arm
