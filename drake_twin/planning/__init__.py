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
