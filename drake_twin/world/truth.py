"""The true objects of a scenario: geometry and physics the world simulates.

An object comes from the object library (``drake_twin.objects.get_object``) or from
a mesh path in the scenario; either way it becomes a :class:`TrueObject` with the
scenario's physics overrides applied. Mesh files handed to Drake always carry
normals (Drake's OBJ loader needs them), written once to the cache.
"""

from __future__ import annotations

import hashlib
import logging
import pathlib
from dataclasses import dataclass

import numpy as np

from drake_twin.errors import ModelError, ScenarioError
from drake_twin.paths import cache_dir
from drake_twin.world.scenario import ObjectSpec, Scenario

log = logging.getLogger(__name__)

__all__ = ["TrueObject", "resolve_objects"]


@dataclass(frozen=True)
class TrueObject:
    """Geometry in the object frame O (bottom-face centre, +z up) and true physics:
    mass kg, ``p_OCom`` m, ``I_Com (3, 3)`` kg m^2 about the CoM in O's axes."""

    name: str
    visual_mesh: pathlib.Path
    collision_meshes: tuple[pathlib.Path, ...]
    vertices_O: np.ndarray
    mass: float
    p_OCom: np.ndarray
    I_Com: np.ndarray
    static_friction: float
    dynamic_friction: float
    hydroelastic_modulus: float
    dissipation: float
    rgba: tuple[float, float, float, float] | None  # None: the mesh's own texture
    opening_axis_O: np.ndarray | None = None


def _with_normals(path: pathlib.Path) -> pathlib.Path:
    """A copy of mesh ``path`` as an OBJ with vertex normals (cached by content hash)."""
    import trimesh

    digest = hashlib.sha1(path.read_bytes()).hexdigest()[:16]
    out = cache_dir() / "world_meshes" / f"{path.stem}-{digest}.obj"
    if not out.is_file():
        mesh = trimesh.load(path, force="mesh", process=False)
        out.parent.mkdir(parents=True, exist_ok=True)
        from drake_twin.runtime.files import atomic_write_text

        atomic_write_text(out, trimesh.exchange.obj.export_obj(mesh, include_normals=True, include_texture=False))
    return out


def _convex_hull(path: pathlib.Path) -> pathlib.Path:
    import trimesh

    digest = hashlib.sha1(path.read_bytes()).hexdigest()[:16]
    out = cache_dir() / "world_meshes" / f"{path.stem}-{digest}-hull.obj"
    if not out.is_file():
        hull = trimesh.load(path, force="mesh").convex_hull
        out.parent.mkdir(parents=True, exist_ok=True)
        from drake_twin.runtime.files import atomic_write_text

        atomic_write_text(out, trimesh.exchange.obj.export_obj(hull, include_normals=True))
    return out


def _from_mesh(key: str, spec: ObjectSpec) -> TrueObject:
    import trimesh

    mesh = trimesh.load(spec.mesh, force="mesh")
    mass = float(spec.physics.mass)
    # Inertia of a uniform solid of the mesh's shape, scaled from unit density to the true mass.
    solid = mesh if mesh.is_watertight else mesh.convex_hull
    I_Com = np.asarray(solid.moment_inertia) * mass / max(float(solid.mass), 1e-12)
    return TrueObject(
        name=key,
        visual_mesh=_with_normals(spec.mesh),
        collision_meshes=(_convex_hull(spec.mesh),),
        vertices_O=np.asarray(mesh.vertices, dtype=float),
        mass=mass,
        p_OCom=np.asarray(solid.center_mass, dtype=float),
        I_Com=I_Com,
        static_friction=spec.physics.static_friction if spec.physics.static_friction is not None else 0.6,
        dynamic_friction=spec.physics.dynamic_friction if spec.physics.dynamic_friction is not None else 0.5,
        hydroelastic_modulus=spec.physics.hydroelastic_modulus or 1e6,
        dissipation=1.0,
        rgba=tuple(spec.rgba),
        opening_axis_O=None,
    )


def _from_library(key: str, spec: ObjectSpec) -> TrueObject:
    try:
        from drake_twin.objects import get_object
    except ImportError as exc:  # the library package is part of the product; say what is missing
        raise ModelError(f"object '{key}': the object library (drake_twin.objects) cannot be imported: {exc}") from None
    name = spec.library or key
    try:
        obj = get_object(name)
    except ScenarioError as exc:
        raise ScenarioError(f"object '{key}': {exc}") from None
    ph = spec.physics
    mass = ph.mass if ph.mass is not None else float(obj.mass)
    I_Com = np.asarray(obj.I_Com, dtype=float).reshape(3, 3) * (mass / float(obj.mass))
    mu_s = ph.static_friction if ph.static_friction is not None else float(obj.mu_static)
    mu_d = ph.dynamic_friction if ph.dynamic_friction is not None else float(obj.mu_dynamic)
    axis = obj.opening_axis_O
    return TrueObject(
        name=key,
        visual_mesh=pathlib.Path(obj.visual_mesh),  # the library writes OBJs with normals
        collision_meshes=tuple(pathlib.Path(p) for p in obj.collision_meshes),
        vertices_O=np.asarray(obj.vertices_O(), dtype=float),
        mass=mass,
        p_OCom=np.asarray(obj.p_OCom, dtype=float).reshape(3),
        I_Com=I_Com,
        static_friction=mu_s,
        dynamic_friction=min(mu_d, mu_s),
        hydroelastic_modulus=ph.hydroelastic_modulus or float(obj.hydroelastic_modulus),
        dissipation=float(obj.dissipation),
        rgba=None if obj.rgba is None else tuple(float(v) for v in obj.rgba),
        opening_axis_O=None if axis is None else np.asarray(axis, dtype=float).reshape(3),
    )


def resolve_objects(scenario: Scenario) -> dict[str, TrueObject]:
    """The :class:`TrueObject` of every scenario object, keyed by scenario name."""
    return {
        key: _from_mesh(key, spec) if spec.mesh is not None else _from_library(key, spec)
        for key, spec in scenario.objects.items()
    }
