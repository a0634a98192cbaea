"""drake_twin.sim (see docs/architecture.md)."""

from drake_twin.sim.robot import (
    PadGeometry,
    RobotConfig,
    RobotHandles,
    add_robot,
    available_robots,
    gripper_positions,
    gripper_width,
    load_robot_config,
)

__all__ = [
    "PadGeometry",
    "RobotConfig",
    "RobotHandles",
    "add_robot",
    "available_robots",
    "gripper_positions",
    "gripper_width",
    "load_robot_config",
]
