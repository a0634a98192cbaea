"""drake_twin.perception (see docs/architecture.md)."""

from drake_twin.perception.parser import (
    RelationCue,
    parse_instruction,
    parse_object_phrase,
    parse_relation_cue,
    resolve_relation,
)
from drake_twin.perception.taskspec import (
    ORIENTATIONS,
    QUALIFIERS,
    RELATIONS,
    TARGETS_PER_RELATION,
    ObjectRef,
    TaskSpec,
)

# point clouds, offline segmentation, object descriptors, real-data loaders
from drake_twin.perception.cloud import Cloud, PerceptionError, pixels_to_mask, voxel_downsample, world_cloud
from drake_twin.perception.descriptors import (
    COLOUR_NAMES,
    SHAPE_CLASSES,
    ObjectDescriptors,
    colour_names,
    describe_object,
    name_colour,
    table_frame,
)
from drake_twin.perception.real_data import (
    M2T2_SCENES,
    RealCapture,
    load_6dof_graspnet_capture,
    load_graspnet_example,
    load_m2t2_scene,
    m2t2_robot_mask_fn,
    match_masks_iou,
)
from drake_twin.perception.segment import (
    SceneSegmentation,
    Segment,
    SegmenterConfig,
    TablePlane,
    cluster_points,
    fit_table_plane,
    segment_scene,
)

# grounding, grasps, grasp check, the perceive pipeline (heavy imports stay inside functions)
from drake_twin.perception.held import (BASE_RADIUS, HELD_RADIUS, MIN_HELD_POINTS, held_support_height,
                                        observe_held_object, robot_mask_fn, wrist_capsule_fn)
from drake_twin.perception.grasp_check import (
    GraspCheck,
    GraspCheckConfig,
    check_grasp_geometric,
    check_grasp_vlm,
    points_between_pads,
)
from drake_twin.perception.grasps import (
    GraspConfig,
    GraspSet,
    GripperGeometry,
    grasp_distances,
    instance_filter,
    points_in_gripper,
    sample_antipodal_grasps,
)
from drake_twin.perception.grounding import (
    NOUN_PRIORS,
    GroundedObject,
    Grounding,
    GroundingConfig,
    describe_segments,
    ground_taskspec,
    score_refs,
)
from drake_twin.perception.pipeline import (
    AnyGraspConfig,
    AnyGraspSource,
    Perception,
    PerceptionConfig,
    draw_grasps,
    load_perceive_input,
    perceive,
    write_perception,
)

__all__ = [
    # grounding, grasps, grasp check, perceive
    "NOUN_PRIORS",
    "AnyGraspConfig",
    "AnyGraspSource",
    "GraspCheck",
    "GraspCheckConfig",
    "GraspConfig",
    "GraspSet",
    "GripperGeometry",
    "GroundedObject",
    "Grounding",
    "GroundingConfig",
    "Perception",
    "PerceptionConfig",
    "check_grasp_geometric",
    "check_grasp_vlm",
    "describe_segments",
    "draw_grasps",
    "grasp_distances",
    "ground_taskspec",
    "instance_filter",
    "load_perceive_input",
    "perceive",
    "points_between_pads",
    "points_in_gripper",
    "sample_antipodal_grasps",
    "score_refs",
    "write_perception",
    # the held object in the place phase
    "BASE_RADIUS",
    "HELD_RADIUS",
    "MIN_HELD_POINTS",
    "held_support_height",
    "observe_held_object",
    "robot_mask_fn",
    "wrist_capsule_fn",
    # instruction → TaskSpec
    "ORIENTATIONS",
    "QUALIFIERS",
    "RELATIONS",
    "TARGETS_PER_RELATION",
    "ObjectRef",
    "RelationCue",
    "TaskSpec",
    "parse_instruction",
    "parse_object_phrase",
    "parse_relation_cue",
    "resolve_relation",
    # point clouds, segmentation, descriptors, real data
    "COLOUR_NAMES",
    "SHAPE_CLASSES",
    "Cloud",
    "M2T2_SCENES",
    "ObjectDescriptors",
    "PerceptionError",
    "RealCapture",
    "SceneSegmentation",
    "Segment",
    "SegmenterConfig",
    "TablePlane",
    "cluster_points",
    "colour_names",
    "describe_object",
    "fit_table_plane",
    "load_6dof_graspnet_capture",
    "load_graspnet_example",
    "load_m2t2_scene",
    "m2t2_robot_mask_fn",
    "match_masks_iou",
    "name_colour",
    "pixels_to_mask",
    "segment_scene",
    "table_frame",
    "voxel_downsample",
    "world_cloud",
]
