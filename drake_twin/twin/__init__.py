"""drake_twin.twin (see docs/architecture.md)."""

# materials, mass properties (drake_twin.twin.materials, .inertia)
from drake_twin.twin.collision import convex_collision, simplified_hull
from drake_twin.twin.fit import FitConfig, FittedMesh, fit_mesh, table_frame
from drake_twin.twin.inertia import MassProperties, mass_properties
from drake_twin.twin.materials import Material, guess_material, load_materials, material_from_vlm
from drake_twin.twin.mesh_source import MeshSource, MeshSourceConfig, SourceMesh, make_mesh_source

__all__ = [
    "Material", "load_materials", "guess_material", "material_from_vlm",
    "MassProperties", "mass_properties",
    "convex_collision", "simplified_hull",
    "FitConfig", "FittedMesh", "fit_mesh", "table_frame",
    "MeshSource", "MeshSourceConfig", "SourceMesh", "make_mesh_source",
]

# alignment of a source mesh to an observed cloud (drake_twin.twin.align, .render)
from drake_twin.twin.align import (AlignConfig, AlignmentError, AlignmentResult, Observation, align_direct,
                                   align_two_stage, boxes_exclude_fn)
from drake_twin.twin.render import MeshRenderer

__all__ += [
    "AlignConfig", "AlignmentError", "AlignmentResult", "Observation", "align_two_stage", "align_direct",
    "boxes_exclude_fn", "MeshRenderer",
]

# end-to-end twin building (drake_twin.twin.builder, .batch)
from drake_twin.twin.batch import MaskedObject, build_twins, load_perception_masks, read_mask
from drake_twin.twin.builder import Twin, TwinConfig, TwinError, build_twin, grasp_contact, gripper_exclude_fn

__all__ += [
    "Twin", "TwinConfig", "TwinError", "build_twin", "gripper_exclude_fn", "grasp_contact",
    "MaskedObject", "build_twins", "load_perception_masks", "read_mask",
]

# BOP-style pose metrics (MSSD, ADD, ADD-S) and BOP-like frame folders (drake_twin.twin.bop)
from drake_twin.twin.bop import (SYMMETRY_KINDS, BopError, BopFrame, PoseErrors, load_bop_frame, model_points,
                                 pose_errors, symmetry_transforms, write_bop_frame)

__all__ += [
    "SYMMETRY_KINDS", "BopError", "BopFrame", "PoseErrors", "load_bop_frame", "model_points", "pose_errors",
    "symmetry_transforms", "write_bop_frame",
]
