"""drake_twin.planning (see docs/architecture.md)."""

from drake_twin.planning.ranker import RankerConfig, SuccessRanker, pose_features
from drake_twin.planning.regions import (
    REGION_RELATIONS,
    InteractionRegion,
    RegionConfig,
    TargetGeometry,
    interaction_region,
    sample_translations,
)
from drake_twin.planning.rotations import (
    CANONICAL_FACES,
    DOWN_AXIS_O,
    RotationSet,
    canonical_rotations,
    quaternions_to_rotations,
    sample_rotations,
    super_fibonacci_rotations,
    uniform_rotations,
)

__all__ = [
    # GP success ranker over SE(3)
    "RankerConfig",
    "SuccessRanker",
    "pose_features",
    # candidate rotations
    "CANONICAL_FACES",
    "DOWN_AXIS_O",
    "RotationSet",
    "canonical_rotations",
    "quaternions_to_rotations",
    "sample_rotations",
    "super_fibonacci_rotations",
    "uniform_rotations",
    # interaction regions -> translation prior
    "REGION_RELATIONS",
    "InteractionRegion",
    "RegionConfig",
    "TargetGeometry",
    "interaction_region",
    "sample_translations",
]

# task -> success condition, judges, candidates, trajectories, the plan() orchestrator
from drake_twin.planning.candidates import CandidateConfig, PlaceCandidates, check_reachability, sample_place_candidates
from drake_twin.planning.judges import BothJudge, GeometricJudge, JudgeConfig, TwinGeometry, VLMJudge, make_judge
from drake_twin.planning.planner import PlanConfig, decide_phase, plan
from drake_twin.planning.prior import GraspPrior, load_grasp_prior, predict_X_GO, refine_held_pose
from drake_twin.planning.taskmap import ORIENTATION_PREDICATES, RELATION_PREDICATES, success_condition
from drake_twin.planning.trajectory import SceneChecker, Segment, TrajectoryConfig, solve_waypoints
from drake_twin.planning._phases import episode_robot_mask

__all__ += [
    "CandidateConfig", "PlaceCandidates", "check_reachability", "sample_place_candidates",
    "BothJudge", "GeometricJudge", "JudgeConfig", "TwinGeometry", "VLMJudge", "make_judge",
    "PlanConfig", "decide_phase", "plan",
    "GraspPrior", "load_grasp_prior", "predict_X_GO", "refine_held_pose",
    "ORIENTATION_PREDICATES", "RELATION_PREDICATES", "success_condition",
    "SceneChecker", "Segment", "TrajectoryConfig", "solve_waypoints",
    "episode_robot_mask",
]
