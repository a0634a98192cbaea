"""drake_twin.planning (see docs/architecture.md)."""

from drake_twin.planning.ranker import RankerConfig, SuccessRanker, pose_features

__all__ = [
    # GP success ranker over SE(3)
    "RankerConfig",
    "SuccessRanker",
    "pose_features",
]
