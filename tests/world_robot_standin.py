"""A minimal stand-in for ``drake_twin.sim.robot`` used by the world tests while (or
where) the real Gen3 Lite model is absent: a 6-DoF gantry (x, y, z prismatic, then
yaw-pitch-roll revolute) carrying a palm and two prismatic fingers. Tool frame G
between the pads: +z approach, fingers close along y."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RobotConfig:
    name: str = "kinova_gen3_lite"
    arm_joints: tuple[str, ...] = ("gx", "gy", "gz", "yaw", "pitch", "roll")
    gripper_joints: tuple[str, ...] = ("finger_left", "finger_right")
    home_q: dict = field(default_factory=lambda: {"gx": 0.25, "gy": 0.0, "gz": 0.35, "yaw": 0.0, "pitch": np.pi, "roll": 0.0})
    min_gripper_width: float = 0.005
    max_gripper_width: float = 0.085
    tool_frame: str = "tool_frame"


@dataclass
class RobotHandles:
    model_instance: object
    tool_frame: object


def load_robot_config(name: str = "kinova_gen3_lite") -> RobotConfig:
    return RobotConfig(name=name)


def gripper_positions(config: RobotConfig, width: float) -> dict[str, float]:
    return {"finger_left": width / 2.0, "finger_right": width / 2.0}


def gripper_width(config: RobotConfig, positions: dict[str, float]) -> float:
    return float(positions["finger_left"] + positions["finger_right"])


def add_robot(plant, config: RobotConfig, X_WB) -> RobotHandles:
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import CoulombFriction
    from pydrake.multibody.tree import FixedOffsetFrame, PrismaticJoint, RevoluteJoint, SpatialInertia, UnitInertia

    robot = plant.AddModelInstance("robot")
    inertia = SpatialInertia(0.1, np.zeros(3), UnitInertia.SolidBox(0.02, 0.02, 0.02))
    base = plant.AddRigidBody("base", robot, inertia)
    plant.WeldFrames(plant.world_frame(), base.body_frame(), X_WB)
    parent = base
    axes = {"gx": [1, 0, 0], "gy": [0, 1, 0], "gz": [0, 0, 1], "yaw": [0, 0, 1], "pitch": [0, 1, 0], "roll": [1, 0, 0]}
    limits = {"gx": (-0.3, 0.9), "gy": (-0.7, 0.7), "gz": (-0.2, 0.9)}
    for name in config.arm_joints:
        child = plant.AddRigidBody(f"{name}_link", robot, inertia)
        if name in limits:
            plant.AddJoint(PrismaticJoint(name, parent.body_frame(), child.body_frame(), axes[name], *limits[name]))
        else:
            plant.AddJoint(RevoluteJoint(name, parent.body_frame(), child.body_frame(), axes[name], -2 * np.pi, 2 * np.pi))
        parent = child
    hand = parent
    grey, friction = np.array([0.3, 0.3, 0.35, 1.0]), CoulombFriction(0.8, 0.8)
    X_palm = RigidTransform([0.0, 0.0, -0.035])
    plant.RegisterVisualGeometry(hand, X_palm, Box(0.03, 0.11, 0.02), "palm", grey)
    plant.RegisterCollisionGeometry(hand, X_palm, Box(0.03, 0.11, 0.02), "palm", friction)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = plant.AddRigidBody(f"finger_{side}", robot, inertia)
        plant.AddJoint(PrismaticJoint(f"finger_{side}", hand.body_frame(), finger.body_frame(), [0, sign, 0], 0.0, 0.05))
        X_F = RigidTransform([0.0, sign * 0.005, 0.0])
        plant.RegisterVisualGeometry(finger, X_F, Box(0.02, 0.01, 0.045), f"finger_{side}", grey)
        plant.RegisterCollisionGeometry(finger, X_F, Box(0.02, 0.01, 0.045), f"finger_{side}", friction)
    tool = plant.AddFrame(FixedOffsetFrame(config.tool_frame, hand.body_frame(), RigidTransform()))
    return RobotHandles(model_instance=robot, tool_frame=tool)


def install_if_missing() -> bool:
    """Register this module as ``drake_twin.sim.robot`` when the real one is absent.
    Returns True when the stand-in is in use."""
    try:
        import drake_twin.sim.robot as real  # noqa: F401

        return False
    except ImportError:
        module = types.ModuleType("drake_twin.sim.robot")
        for name in ("RobotConfig", "RobotHandles", "load_robot_config", "gripper_positions", "gripper_width", "add_robot"):
            setattr(module, name, globals()[name])
        sys.modules["drake_twin.sim.robot"] = module
        return True
