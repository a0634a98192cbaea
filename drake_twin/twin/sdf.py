"""SDFormat emission for one rigid object: library objects and estimated twins alike.

:func:`write_sdf` renders ``sdf_templates/rigid_object.sdf`` (and one
``rigid_object_collision.sdf`` fragment per convex collision piece) with
:class:`string.Template`. The SDF has one model with one link named
:data:`SDF_LINK_NAME`; the link frame is the object frame O (see
:mod:`drake_twin.objects` for the convention). Every collision piece is a mesh
with ``<drake:declare_convex/>`` and compliant hydroelastic proximity properties:
NOTES-drake.md measured that point contact between convex meshes does not settle,
while compliant objects on a rigid hydroelastic table under
``contact_model="hydroelastic_with_fallback"`` do.

Meshes are copied beside the SDF (into ``<slug>_meshes/``, with the OBJ's
``mtllib`` and texture files) and referenced by relative URI, so an output folder
can be moved as a whole. All files are written atomically; the SDF last.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
import string
import unicodedata
from typing import Literal
from xml.sax.saxutils import escape

import numpy as np

from drake_twin.errors import ModelError
from drake_twin.paths import sdf_templates_dir
from drake_twin.runtime.files import atomic_write_bytes, atomic_write_text

__all__ = ["SdfModel", "write_sdf", "sanitize_name", "SDF_LINK_NAME"]

SDF_LINK_NAME = "body"
"""Name of the single link of every emitted model (its frame is the object frame O)."""


@dataclasses.dataclass
class SdfModel:
    """Everything an SDF of one rigid object needs, in the object frame O.

    ``mass`` kg; ``p_OCom (3,)`` m; ``I_Com (3, 3)`` kg m² about the COM, expressed
    in O; ``hydroelastic_modulus`` Pa; ``dissipation`` Hunt-Crossley s/m;
    ``rgba`` in [0, 1], or ``None`` to keep the visual mesh's own material
    (textured meshes); ``resolution_hint`` m (Drake ignores it for convex meshes
    but requires it for compliant geometry).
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
    rgba: tuple[float, float, float, float] | None = None
    resolution_hint: float = 0.01
    hydroelastic: Literal["compliant", "rigid"] = "compliant"

    def __post_init__(self) -> None:
        self.visual_mesh = pathlib.Path(self.visual_mesh)
        self.collision_meshes = [pathlib.Path(p) for p in self.collision_meshes]
        self.p_OCom = np.asarray(self.p_OCom, dtype=float).reshape(3)
        self.I_Com = np.asarray(self.I_Com, dtype=float).reshape(3, 3)
        what = f"SdfModel {self.name!r}"
        if not self.collision_meshes:
            raise ModelError(f"{what}: needs at least one collision mesh")
        for path in [self.visual_mesh, *self.collision_meshes]:
            if not path.is_file():
                raise ModelError(f"{what}: mesh file '{path}' does not exist")
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ModelError(f"{what}: mass must be positive and finite, got {self.mass}")
        if not np.all(np.isfinite(self.p_OCom)) or not np.all(np.isfinite(self.I_Com)):
            raise ModelError(f"{what}: p_OCom and I_Com must be finite")
        if not np.allclose(self.I_Com, self.I_Com.T, atol=1e-12):
            raise ModelError(f"{what}: I_Com must be symmetric, got {self.I_Com.tolist()}")
        moments = np.linalg.eigvalsh(self.I_Com)
        if moments[0] <= 0 or moments[2] > (moments[0] + moments[1]) * (1 + 1e-9):
            raise ModelError(f"{what}: I_Com must be positive definite and satisfy the "
                             f"triangle inequality, principal moments {moments.tolist()}")
        if not (0 <= self.mu_dynamic <= self.mu_static):
            raise ModelError(f"{what}: need 0 <= mu_dynamic <= mu_static, got "
                             f"{self.mu_dynamic} and {self.mu_static}")
        if self.hydroelastic not in ("compliant", "rigid"):
            raise ModelError(f"{what}: hydroelastic must be one of 'compliant', 'rigid', got {self.hydroelastic!r}")
        if self.hydroelastic == "compliant" and not self.hydroelastic_modulus > 0:
            raise ModelError(f"{what}: hydroelastic_modulus must be positive, got {self.hydroelastic_modulus}")
        if self.dissipation < 0 or self.resolution_hint <= 0:
            raise ModelError(f"{what}: dissipation must be >= 0 and resolution_hint > 0")
        if self.rgba is not None:
            rgba = tuple(float(c) for c in self.rgba)
            if len(rgba) != 4 or not all(0.0 <= c <= 1.0 for c in rgba):
                raise ModelError(f"{what}: rgba must be 4 values in [0, 1], got {self.rgba}")
            self.rgba = rgba


def sanitize_name(name: str) -> str:
    """A model name safe for SDF and Drake scoped names: letters and digits of any
    script, ``_`` and ``-`` are kept, every other run of characters becomes ``_``.
    Never empty (``"object"``)."""
    text = unicodedata.normalize("NFC", str(name))
    out = re.sub(r"[^\w\-]+", "_", text, flags=re.UNICODE).strip("_")
    return out or "object"


def _file_slug(name: str) -> str:
    """ASCII-only version of :func:`sanitize_name` for file names."""
    ascii_name = unicodedata.normalize("NFKD", sanitize_name(name)).encode("ascii", "ignore").decode()
    return re.sub(r"[^A-Za-z0-9_\-]+", "_", ascii_name).strip("_") or "object"


def _num(x: float) -> str:
    return repr(float(x))


def _copy_mesh(src: pathlib.Path, dst_dir: pathlib.Path, dst_name: str) -> str:
    """Copy ``src`` (and, for an OBJ, its mtllib and textures) into ``dst_dir``;
    returns the new file name. An OBJ's ``mtllib`` line is rewritten to the copy."""
    data = src.read_bytes()
    if src.suffix.lower() == ".obj":
        lines = data.decode("utf-8", errors="replace").splitlines()
        for i, line in enumerate(lines):
            if line.startswith("mtllib "):
                mtl_src = src.parent / line[len("mtllib "):].strip()
                if mtl_src.is_file():
                    mtl_name = f"{pathlib.Path(dst_name).stem}.mtl"
                    _copy_mtl(mtl_src, dst_dir, mtl_name)
                    lines[i] = f"mtllib {mtl_name}"
        data = ("\n".join(lines) + "\n").encode("utf-8")
    atomic_write_bytes(dst_dir / dst_name, data)
    return dst_name


def _copy_mtl(mtl_src: pathlib.Path, dst_dir: pathlib.Path, mtl_name: str) -> None:
    text = mtl_src.read_text(errors="replace")
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0].startswith("map_"):
            tex = mtl_src.parent / parts[-1]
            if tex.is_file() and not (dst_dir / tex.name).exists():
                atomic_write_bytes(dst_dir / tex.name, tex.read_bytes())
    atomic_write_text(dst_dir / mtl_name, text)


def _template(name: str) -> string.Template:
    path = sdf_templates_dir() / name
    if not path.is_file():
        raise ModelError(f"SDF template '{path}' does not exist (sdf_templates_dir() = {sdf_templates_dir()})")
    return string.Template(path.read_text())


def write_sdf(model: SdfModel, out_dir: pathlib.Path) -> pathlib.Path:
    """Write ``<out_dir>/<slug>.sdf`` and its meshes (``<out_dir>/<slug>_meshes/``).

    Returns the SDF path. The model name is :func:`sanitize_name` of
    ``model.name`` (XML-escaped); the link is :data:`SDF_LINK_NAME`.
    """
    out_dir = pathlib.Path(out_dir)
    slug = _file_slug(model.name)
    mesh_dir_name = f"{slug}_meshes"
    mesh_dir = out_dir / mesh_dir_name
    mesh_dir.mkdir(parents=True, exist_ok=True)

    visual_name = _copy_mesh(model.visual_mesh, mesh_dir, f"visual{model.visual_mesh.suffix.lower()}")
    collision_fragment = _template("rigid_object_collision.sdf")
    modulus = ("" if model.hydroelastic == "rigid" else
               f"\n          <drake:hydroelastic_modulus>{_num(model.hydroelastic_modulus)}</drake:hydroelastic_modulus>")
    collisions = []
    for i, path in enumerate(model.collision_meshes):
        file_name = _copy_mesh(path, mesh_dir, f"collision_{i:02d}{path.suffix.lower()}")
        collisions.append(collision_fragment.substitute(
            collision_name=f"collision_{i:02d}",
            collision_uri=escape(f"{mesh_dir_name}/{file_name}"),
            hydroelastic_type=model.hydroelastic,
            hydroelastic_modulus=modulus,
            resolution_hint=_num(model.resolution_hint),
            dissipation=_num(model.dissipation),
            mu_static=_num(model.mu_static),
            mu_dynamic=_num(model.mu_dynamic),
        ).rstrip("\n"))

    material = ""
    if model.rgba is not None:
        rgba = " ".join(_num(c) for c in model.rgba)
        material = f"\n        <material>\n          <diffuse>{rgba}</diffuse>\n        </material>"
    I = model.I_Com
    text = _template("rigid_object.sdf").substitute(
        model_name=escape(sanitize_name(model.name), {'"': "&quot;"}),
        link_name=SDF_LINK_NAME,
        p_OCom=" ".join(_num(c) for c in model.p_OCom),
        mass=_num(model.mass),
        ixx=_num(I[0, 0]), ixy=_num(I[0, 1]), ixz=_num(I[0, 2]),
        iyy=_num(I[1, 1]), iyz=_num(I[1, 2]), izz=_num(I[2, 2]),
        visual_uri=escape(f"{mesh_dir_name}/{visual_name}"),
        visual_material=material,
        collisions="\n".join(collisions),
    )
    return atomic_write_text(out_dir / f"{slug}.sdf", text)
