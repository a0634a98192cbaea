"""drake_twin.sim (see docs/architecture.md): planning plants built from twin SDFs
+ the robot, IK, contact rollouts and the outcome camera. Decides nothing."""

from drake_twin.sim.camera import OutcomeCamera, OutcomeCameraConfig, outcome_camera_pose
from drake_twin.sim.ik import IKConfig, IKResult, solve_ik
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
from drake_twin.sim.rollout import (
    Candidate,
    CandidateResult,
    Outcome,
    Perturbation,
    PerturbationConfig,
    evaluate_candidate,
    rollout,
    sample_perturbations,
)
from drake_twin.sim.scene import PlanningScene, RobotSpec, SceneSpec, SimSettings, TableSpec, TwinSpec, build_scene

__all__ = [
    "PadGeometry",
    "RobotConfig",
    "RobotHandles",
    "add_robot",
    "available_robots",
    "gripper_positions",
    "gripper_width",
    "load_robot_config",
    "OutcomeCamera",
    "OutcomeCameraConfig",
    "outcome_camera_pose",
    "IKConfig",
    "IKResult",
    "solve_ik",
    "PlanningScene",
    "RobotSpec",
    "SceneSpec",
    "SimSettings",
    "TableSpec",
    "TwinSpec",
    "build_scene",
    "Candidate",
    "CandidateResult",
    "Outcome",
    "Perturbation",
    "PerturbationConfig",
    "evaluate_candidate",
    "rollout",
    "sample_perturbations",
]
