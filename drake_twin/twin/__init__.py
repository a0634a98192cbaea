"""drake_twin.twin (see docs/architecture.md)."""

# materials, mass properties (drake_twin.twin.materials, .inertia)
from drake_twin.twin.collision import convex_collision, simplified_hull
from drake_twin.twin.inertia import MassProperties, mass_properties
from drake_twin.twin.materials import Material, guess_material, load_materials, material_from_vlm

__all__ = [
    "Material", "load_materials", "guess_material", "material_from_vlm",
    "MassProperties", "mass_properties",
    "convex_collision", "simplified_hull",
]
