"""The object library: specs from ``models/objects/library.yaml``, meshes generated
and cached, mass properties from the geometry scaled to the true mass.

Cache layout: ``cache_dir()/objects/<name>-<hash>/`` with ``visual.obj`` (plus
``visual.mtl`` and a texture for YCB meshes), ``collision_NN.obj`` (convex) and
``meta.json``. The hash covers the spec, the generator version and (YCB) the source
file's size and mtime, so a changed spec regenerates; the folder is created by one
rename, so readers never see a half-written one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import pathlib
import shutil
import tempfile

import numpy as np
import trimesh

from drake_twin.config import from_dict, read_yaml, to_dict
from drake_twin.errors import ConfigError, ModelError, ScenarioError, choices
from drake_twin.objects.shapes import ShapeMeshes, ShapeSpec, make_shape
from drake_twin.paths import cache_dir, models_dir

__all__ = ["ObjectSpec", "LibraryObject", "list_objects", "get_object", "load_library",
           "library_object_sdf", "library_path"]

_log = logging.getLogger(__name__)
_GENERATOR_VERSION = "2"


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One entry of library.yaml (see the file's header for units)."""

    shape: ShapeSpec
    mass: float
    mu_static: float
    mu_dynamic: float
    hydroelastic_modulus: float
    dissipation: float
    material: str
    is_container: bool
    rgba: tuple[float, float, float, float] | None = None
    opening_axis_O: tuple[float, float, float] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.mass > 0:
            raise ValueError(f"mass must be positive, got {self.mass}")
        if not 0 <= self.mu_dynamic <= self.mu_static:
            raise ValueError(f"need 0 <= mu_dynamic <= mu_static, got {self.mu_dynamic}, {self.mu_static}")
        if not self.hydroelastic_modulus > 0 or self.dissipation < 0:
            raise ValueError("hydroelastic_modulus must be > 0 and dissipation >= 0")
        if self.rgba is not None and not all(0 <= c <= 1 for c in self.rgba):
            raise ValueError(f"rgba values must be in [0, 1], got {self.rgba}")
        if self.is_container != (self.opening_axis_O is not None):
            raise ValueError("a container needs an opening_axis_O, and only a container has one")
        if self.opening_axis_O is not None and abs(np.linalg.norm(self.opening_axis_O) - 1) > 1e-6:
            raise ValueError(f"opening_axis_O must be a unit vector, got {self.opening_axis_O}")
        if self.shape.kind in ("open_box", "open_cylinder") and not self.is_container:
            raise ValueError(f"shape kind {self.shape.kind!r} is an open container: set is_container: true")


@dataclasses.dataclass(frozen=True)
class _LibraryFile:
    objects: dict[str, ObjectSpec]


@dataclasses.dataclass(frozen=True, eq=False)
class LibraryObject:
    """A generated library object. Frame O: see :mod:`drake_twin.objects`.

    ``mass`` kg (the true mass); ``p_OCom (3,)`` m and ``I_Com (3, 3)`` kg m² about
    the COM, expressed in O, from the collision pieces' union (a shell for
    containers); ``size (3,)`` bounding-box extents of the visual mesh in O;
    ``rgba`` ``None`` for textured meshes; ``opening_axis_O`` unit vector or None.
    """

    name: str
    visual_mesh: pathlib.Path
    collision_meshes: list[pathlib.Path]
    mass: float
    p_OCom: np.ndarray
    I_Com: np.ndarray
    mu_static: float
    mu_dynamic: float
    hydroelastic_modulus: float
    dissipation: float
    rgba: tuple[float, float, float, float] | None
    material: str
    is_container: bool
    opening_axis_O: np.ndarray | None
    size: np.ndarray
    shape: str
    description: str = ""

    def vertices_O(self) -> np.ndarray:
        """``(N, 3)`` vertices of the visual mesh in O."""
        return np.load(self.visual_mesh.parent / "vertices_O.npy")


def library_path() -> pathlib.Path:
    return models_dir() / "objects" / "library.yaml"


def load_library(path: pathlib.Path | None = None) -> dict[str, ObjectSpec]:
    """All specs of a library file (default :func:`library_path`), by name."""
    path = pathlib.Path(path) if path is not None else library_path()
    if not path.is_file():
        raise ModelError(f"object library '{path}' does not exist")
    try:
        return from_dict(_LibraryFile, read_yaml(path, what="object library")).objects
    except ConfigError as exc:
        raise ModelError(f"object library '{path}': {exc}") from None


def list_objects(path: pathlib.Path | None = None) -> list[str]:
    """Names of the objects that can be built here (YCB names only with the data folder)."""
    from drake_twin.objects.ycb import ycb_available

    return sorted(n for n, s in load_library(path).items() if s.shape.kind != "ycb" or ycb_available(s.shape.source))


def get_object(name: str, *, path: pathlib.Path | None = None) -> LibraryObject:
    """Build (or load from the cache) the library object ``name``."""
    specs = load_library(path)
    if name not in specs:
        raise ScenarioError(f"unknown object {name!r}. Valid objects: {choices(list_objects(path))}")
    spec = specs[name]
    folder = _cached_folder(name, spec)
    meta = json.loads((folder / "meta.json").read_text())
    return LibraryObject(
        name=name,
        visual_mesh=folder / meta["visual"],
        collision_meshes=[folder / f for f in meta["collision"]],
        mass=spec.mass,
        p_OCom=np.array(meta["p_OCom"]),
        I_Com=np.array(meta["I_Com"]) * spec.mass,
        mu_static=spec.mu_static,
        mu_dynamic=spec.mu_dynamic,
        hydroelastic_modulus=spec.hydroelastic_modulus,
        dissipation=spec.dissipation,
        rgba=spec.rgba,
        material=spec.material,
        is_container=spec.is_container,
        opening_axis_O=None if spec.opening_axis_O is None else np.array(spec.opening_axis_O, dtype=float),
        size=np.array(meta["size"]),
        shape=spec.shape.kind,
        description=spec.description,
    )


def library_object_sdf(obj: LibraryObject, out_dir: pathlib.Path) -> pathlib.Path:
    """Write ``obj`` as an SDF (see :func:`drake_twin.twin.sdf.write_sdf`); returns its path."""
    from drake_twin.twin.sdf import SdfModel, write_sdf

    resolution = float(np.clip(0.25 * np.min(obj.size), 0.002, 0.02))
    return write_sdf(SdfModel(
        name=obj.name, visual_mesh=obj.visual_mesh, collision_meshes=list(obj.collision_meshes),
        mass=obj.mass, p_OCom=obj.p_OCom, I_Com=obj.I_Com, mu_static=obj.mu_static,
        mu_dynamic=obj.mu_dynamic, hydroelastic_modulus=obj.hydroelastic_modulus,
        dissipation=obj.dissipation, rgba=obj.rgba, resolution_hint=resolution,
    ), out_dir)


def _fingerprint(spec: ObjectSpec) -> str:
    data = {"version": _GENERATOR_VERSION, "shape": to_dict(spec.shape)}
    if spec.shape.kind == "ycb":
        from drake_twin.objects.ycb import ycb_source_files

        data["files"] = [[str(p), p.stat().st_size, p.stat().st_mtime_ns] for p in ycb_source_files(spec.shape.source)]
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def _cached_folder(name: str, spec: ObjectSpec) -> pathlib.Path:
    folder = cache_dir() / "objects" / f"{name}-{_fingerprint(spec)}"
    if (folder / "meta.json").is_file():
        return folder
    _log.info("generating object %r into %s", name, folder)
    if spec.shape.kind == "ycb":
        from drake_twin.objects.ycb import load_ycb

        meshes = load_ycb(spec.shape.source)
    else:
        meshes = make_shape(spec.shape)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        _write_meshes(meshes, tmp)
        try:
            os.rename(tmp, folder)
        except OSError:  # another process finished first: keep its folder
            if not (folder / "meta.json").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _export_obj(mesh: trimesh.Trimesh, path: pathlib.Path) -> None:
    textured = isinstance(mesh.visual, trimesh.visual.TextureVisuals) and mesh.visual.uv is not None
    if not textured:
        mesh = mesh.copy()
        mesh.visual = trimesh.visual.ColorVisuals()
        mesh = mesh.smooth_shaded  # split vertices at sharp edges: flat faces render flat
    text, files = trimesh.exchange.obj.export_obj(
        mesh, include_normals=True, include_color=False, include_texture=textured,
        return_texture=True, mtl_name=f"{path.stem}.mtl")
    for file_name, data in files.items():
        (path.parent / file_name).write_bytes(data)
    path.write_text(text)


def _write_meshes(meshes: ShapeMeshes, folder: pathlib.Path) -> None:
    union = trimesh.util.concatenate([c for c in meshes.collision])
    if not union.is_volume:
        raise ModelError("collision pieces do not form a closed volume; cannot compute mass properties")
    volume = union.volume
    _export_obj(meshes.visual, folder / "visual.obj")
    names = []
    for i, piece in enumerate(meshes.collision):
        names.append(f"collision_{i:02d}.obj")
        _export_obj(piece, folder / names[-1])
    np.save(folder / "vertices_O.npy", np.asarray(meshes.visual.vertices, dtype=float))
    lo, hi = meshes.visual.bounds
    meta = {
        "visual": "visual.obj",
        "collision": names,
        "p_OCom": union.center_mass.tolist(),
        "I_Com": (union.moment_inertia / volume).tolist(),  # per unit mass
        "size": (hi - lo).tolist(),
        "collision_volume": volume,
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=2))
