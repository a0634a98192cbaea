"""Alignment of a source mesh (unit scale, its own frame) to an observed partial cloud:
the paper's two-stage method and the direct RANSAC + ICP baseline."""

from drake_twin.twin.align.contact import GraspContact, contact_residual, contact_residuals
from drake_twin.twin.align.coarse import CoarseResult, CropView, coarse_search, make_crop, score_depth
from drake_twin.twin.align.features import DinoV2Features
from drake_twin.twin.align.pipeline import align_direct, align_two_stage, initial_scale
from drake_twin.twin.align.select import (TextureSampler, albedo_image, box_turn_seeds, chroma_agreement,
                                          color_agreement, texture_agreement, view_score)
from drake_twin.twin.align.rotations import covering_radius, rotation_distances, super_fibonacci_rotations
from drake_twin.twin.align.types import (AlignConfig, AlignmentError, AlignmentResult, ExcludeFn, MovedView,
                                         Observation, as_exclude_fn, boxes_exclude_fn)

__all__ = [
    "AlignConfig", "AlignmentError", "AlignmentResult", "ExcludeFn", "MovedView", "Observation", "as_exclude_fn",
    "boxes_exclude_fn", "align_two_stage", "align_direct", "initial_scale", "super_fibonacci_rotations",
    "rotation_distances", "covering_radius", "CropView", "make_crop", "coarse_search", "CoarseResult",
    "score_depth", "DinoV2Features", "box_turn_seeds", "view_score", "color_agreement",
    "TextureSampler", "albedo_image", "chroma_agreement", "texture_agreement",
    "GraspContact", "contact_residual", "contact_residuals",
]
