"""The robot as configuration: a ``robot.yaml`` names the model file, its base and
tool frames, the arm joints and how the gripper's opening width maps to joint
positions. :func:`add_robot` parses the model into an existing MultibodyPlant.

Built-in robots live in ``models/<name>/robot.yaml`` (``drake_twin.paths.models_dir()``);
the default is ``kinova_gen3_lite`` (Kinova Gen3 Lite + 2F gripper as a parallel jaw,
see ``models/kinova_gen3_lite/gen3_lite_2f.sdf`` for how it maps to the vendor gripper).

Example::

    config = load_robot_config("kinova_gen3_lite")
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.001)
    robot = add_robot(plant, config)
    plant.Finalize()
    q_arm = plant.GetPositions(context)[robot.arm_position_indices(plant)]
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np

from drake_twin.config import load_config
from drake_twin.errors import ConfigError, ModelError, choices
from drake_twin.paths import models_dir

__all__ = ["PadGeometry", "RobotConfig", "RobotHandles", "load_robot_config", "available_robots", "add_robot",
           "gripper_positions", "gripper_width"]

_WIDTH_SLACK = 1e-9  # m: widths this far outside [min, max] are rounding, clipped silently


@dataclass(frozen=True)
class PadGeometry:
    """Finger-pad geometry for grasp samplers, in metres, axes in the tool frame."""

    depth: float  # along the approach axis
    width: float  # across: perpendicular to closing and approach
    thickness: float  # along the closing axis
    center_in_tool: tuple[float, float, float] = (0.0, 0.0, 0.0)
    closing_axis_in_tool: tuple[float, float, float] = (1.0, 0.0, 0.0)
    approach_axis_in_tool: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self):
        if min(self.depth, self.width, self.thickness) <= 0:
            raise ValueError(f"pad depth, width and thickness must be > 0, got {self.depth}, {self.width}, {self.thickness}")
        for name in ("closing_axis_in_tool", "approach_axis_in_tool"):
            if abs(np.linalg.norm(getattr(self, name)) - 1.0) > 1e-6:
                raise ValueError(f"pad.{name} must be a unit vector, got {getattr(self, name)}")

    def X_TG(self) -> np.ndarray:
        """The grasp frame G of the grasp samplers (``drake_twin.perception.grasps``:
        origin at the pads' centre, +y the closing axis, +z the approach, x = y × z)
        expressed in the tool frame T. A grasp pose ``X_WG`` becomes the tool target
        ``X_WT = X_WG @ inv(X_TG)``."""
        y = np.asarray(self.closing_axis_in_tool, dtype=float)
        z = np.asarray(self.approach_axis_in_tool, dtype=float)
        if abs(float(y @ z)) > 1e-6:
            raise ValueError("pad.closing_axis_in_tool and approach_axis_in_tool must be perpendicular")
        X = np.eye(4)
        X[:3, :3] = np.column_stack([np.cross(y, z), y, z])
        X[:3, 3] = self.center_in_tool
        return X


@dataclass(frozen=True)
class RobotConfig:
    """A robot model with a tool frame and a gripper whose joints are linear in the width."""

    name: str
    model: pathlib.Path  # SDF/URDF; relative paths are relative to the robot.yaml
    base_frame: str
    tool_frame: str
    arm_joints: tuple[str, ...]
    gripper_joints: tuple[str, ...]
    gripper_joint_scale: tuple[float, ...]  # joint position = scale * width + offset
    gripper_joint_offset: tuple[float, ...]
    min_gripper_width: float  # m between the pads
    max_gripper_width: float
    home_q: dict[str, float]  # rad (or m) per arm joint
    home_gripper_width: float
    pad: PadGeometry
    source: pathlib.Path | None = field(default=None, compare=False)  # the robot.yaml, if any

    def __post_init__(self):
        n = len(self.gripper_joints)
        if len(self.gripper_joint_scale) != n or len(self.gripper_joint_offset) != n:
            raise ValueError(f"gripper_joint_scale and gripper_joint_offset need one value per gripper joint ({n})")
        if any(s == 0 for s in self.gripper_joint_scale):
            raise ValueError("gripper_joint_scale values must be non-zero")
        if not self.min_gripper_width < self.max_gripper_width:
            raise ValueError(f"min_gripper_width {self.min_gripper_width} must be < max_gripper_width {self.max_gripper_width}")
        if not self.min_gripper_width <= self.home_gripper_width <= self.max_gripper_width:
            raise ValueError(f"home_gripper_width {self.home_gripper_width} is outside [min, max] gripper width")
        if set(self.home_q) != set(self.arm_joints):
            raise ValueError(f"home_q must give exactly the arm joints {list(self.arm_joints)}, got {list(self.home_q)}")

    @property
    def home_arm_positions(self) -> np.ndarray:
        """``(n_arm,)`` home positions in ``arm_joints`` order."""
        return np.array([self.home_q[j] for j in self.arm_joints], dtype=float)


@dataclass(frozen=True)
class RobotHandles:
    """What :func:`add_robot` added. Position indices need the plant finalized."""

    model_instance: object  # ModelInstanceIndex
    base_frame: object  # Frame
    tool_frame: object  # Frame
    arm_joints: tuple  # JointIndex per arm joint, in config order
    gripper_joints: tuple  # JointIndex per gripper joint, in config order

    def arm_position_indices(self, plant) -> np.ndarray:
        """``(n_arm,)`` int indices of the arm joints in the plant's full position vector."""
        return self._indices(plant, self.arm_joints)

    def gripper_position_indices(self, plant) -> np.ndarray:
        return self._indices(plant, self.gripper_joints)

    def arm_position_slice(self, plant) -> slice:
        """The arm's positions as a slice (they are contiguous for a serial chain)."""
        idx = self.arm_position_indices(plant)
        if not np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
            raise ModelError(f"arm joint positions are not contiguous in the plant: {idx.tolist()}")
        return slice(int(idx[0]), int(idx[-1]) + 1)

    @staticmethod
    def _indices(plant, joints) -> np.ndarray:
        if not plant.is_finalized():
            raise ModelError("position indices need the plant finalized: call plant.Finalize() first")
        return np.array([plant.get_joint(j).position_start() for j in joints], dtype=int)


def available_robots() -> list[str]:
    """Names of built-in robots: folders of ``models_dir()`` holding a ``robot.yaml``."""
    root = models_dir()
    return sorted(p.parent.name for p in root.glob("*/robot.yaml")) if root.is_dir() else []


def load_robot_config(name_or_path: str | pathlib.Path = "kinova_gen3_lite") -> RobotConfig:
    """Load a built-in robot by name (``models/<name>/robot.yaml``) or a robot.yaml path."""
    text = str(name_or_path)
    if isinstance(name_or_path, pathlib.Path) or text.endswith((".yaml", ".yml")) or "/" in text:
        path = pathlib.Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"robot config file '{path}' does not exist. Built-in robots: {choices(available_robots())}")
    else:
        path = models_dir() / text / "robot.yaml"
        if not path.is_file():
            raise ConfigError(f"unknown robot '{text}'. Available robots: {choices(available_robots())}")
    config = load_config(RobotConfig, path)
    model = config.model if config.model.is_absolute() else path.parent / config.model
    return dataclasses.replace(config, model=model.resolve(), source=path.resolve())


def _by_name(kind: str, wanted: str, names: list[str], config: RobotConfig) -> None:
    if wanted not in names:
        raise ModelError(f"robot '{config.name}': {kind} '{wanted}' does not exist in {config.model.name}. "
                         f"Available {kind}s: {choices(names)}")


def add_robot(plant, config: RobotConfig, X_WB=None, *, model_name: str | None = None) -> RobotHandles:
    """Parse ``config.model`` into ``plant`` (not finalized) and weld its base frame at ``X_WB``.

    X_WB : RigidTransform or (4, 4) float, base in world; identity by default.
    model_name : model instance name (default: the model's own); give distinct names to add
        the same robot twice."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser

    if plant.is_finalized():
        raise ModelError("add_robot needs a plant that is not finalized yet")
    if not config.model.is_file():
        raise ModelError(f"robot '{config.name}': model file '{config.model}' does not exist")
    parser = Parser(plant, model_name) if model_name else Parser(plant)
    try:
        (instance,) = parser.AddModels(str(config.model))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"robot '{config.name}': cannot parse '{config.model}': {exc}") from None
    frames = [plant.get_frame(i).name() for i in plant.GetFrameIndices(instance)]
    joints = {plant.get_joint(i).name(): i for i in plant.GetJointIndices(instance)}
    for frame in (config.base_frame, config.tool_frame):
        _by_name("frame", frame, frames, config)
    for joint in (*config.arm_joints, *config.gripper_joints):
        _by_name("joint", joint, list(joints), config)
    _check_gripper_limits(plant, config, joints)
    X = RigidTransform() if X_WB is None else (X_WB if isinstance(X_WB, RigidTransform) else RigidTransform(np.asarray(X_WB, dtype=float)))
    base = plant.GetFrameByName(config.base_frame, instance)
    plant.WeldFrames(plant.world_frame(), base, X)
    return RobotHandles(instance, base, plant.GetFrameByName(config.tool_frame, instance),
                        tuple(joints[j] for j in config.arm_joints), tuple(joints[j] for j in config.gripper_joints))


def _check_gripper_limits(plant, config: RobotConfig, joints: dict) -> None:
    """The configured width range must map inside every gripper joint's limits."""
    for k, name in enumerate(config.gripper_joints):
        joint = plant.get_joint(joints[name])
        lo, hi = float(joint.position_lower_limits()[0]), float(joint.position_upper_limits()[0])
        ends = [config.gripper_joint_scale[k] * w + config.gripper_joint_offset[k]
                for w in (config.min_gripper_width, config.max_gripper_width)]
        if min(ends) < lo - 1e-9 or max(ends) > hi + 1e-9:
            raise ModelError(f"robot '{config.name}': gripper width [{config.min_gripper_width}, {config.max_gripper_width}] m "
                             f"maps to {name} positions {ends}, outside its limits [{lo}, {hi}]")


def gripper_positions(config: RobotConfig, width: float) -> np.ndarray:
    """``(n_gripper,)`` joint positions for an opening ``width`` (m between the pads).

    Raises ModelError outside [min_gripper_width, max_gripper_width] (beyond 1e-9 m rounding)."""
    width = float(width)
    lo, hi = config.min_gripper_width, config.max_gripper_width
    if not math.isfinite(width) or width < lo - _WIDTH_SLACK or width > hi + _WIDTH_SLACK:
        raise ModelError(f"gripper width {width} m is outside robot '{config.name}' range [{lo}, {hi}] m")
    width = min(max(width, lo), hi)
    return np.asarray(config.gripper_joint_scale) * width + np.asarray(config.gripper_joint_offset)


def gripper_width(config: RobotConfig, positions) -> float:
    """Opening width (m) from gripper joint positions: ``(n_gripper,)`` in ``gripper_joints``
    order, or a dict joint name -> position. Mean of the per-joint widths (for two fingers
    at width/2 each: their sum)."""
    if isinstance(positions, dict):
        missing = [j for j in config.gripper_joints if j not in positions]
        if missing:
            raise ModelError(f"gripper positions lack {missing}; robot '{config.name}' gripper joints: {choices(config.gripper_joints)}")
        positions = [positions[j] for j in config.gripper_joints]
    q = np.asarray(positions, dtype=float).reshape(-1)
    if q.shape != (len(config.gripper_joints),):
        raise ModelError(f"expected {len(config.gripper_joints)} gripper positions ({list(config.gripper_joints)}), got {q.shape[0]}")
    widths = (q - np.asarray(config.gripper_joint_offset)) / np.asarray(config.gripper_joint_scale)
    return float(np.mean(widths))
