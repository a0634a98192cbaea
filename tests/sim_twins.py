"""Twin SDFs for the sim / rollout / executor tests: boxes written through
:func:`drake_twin.twin.sdf.write_sdf` exactly as the twin builder emits them
(compliant hydroelastic convex collision, mass and inertia of a solid box)."""

from __future__ import annotations

import pathlib

import numpy as np
import trimesh

from drake_twin.geometry import make_transform
from drake_twin.sim.scene import SceneSpec, SimSettings, TableSpec, TwinSpec
from drake_twin.twin.sdf import SdfModel, write_sdf


def box_twin_sdf(folder: pathlib.Path, name: str, size, *, mass: float = 0.1, mu: float = 0.6,
                 rgba=(0.9, 0.8, 0.1, 1.0), modulus: float = 1e6) -> pathlib.Path:
    """A box twin with frame O at the centre of its bottom face (the objects convention)."""
    size = np.asarray(size, dtype=float)
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation([0.0, 0.0, size[2] / 2.0])
    src = folder / "src" / f"{name}.obj"
    src.parent.mkdir(parents=True, exist_ok=True)
    src.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    a, b, c = size
    I = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return write_sdf(SdfModel(name=name, visual_mesh=src, collision_meshes=[src], mass=mass,
                              p_OCom=(0.0, 0.0, c / 2.0), I_Com=I, mu_static=mu, mu_dynamic=mu * 5 / 6,
                              hydroelastic_modulus=modulus, dissipation=2.0, rgba=rgba,
                              resolution_hint=0.01), folder / "twins")


CUBE = (0.045, 0.045, 0.045)
SUPPORT = (0.08, 0.12, 0.08)


def cube_on_box_spec(folder: pathlib.Path, *, robot=None, settings: SimSettings | None = None,
                     table_height: float = 0.0) -> SceneSpec:
    """A yellow cube twin (manipulated) and a support box twin resting on the table at (0.4, 0)."""
    cube = box_twin_sdf(folder, "cube", CUBE, mass=0.08)
    support = box_twin_sdf(folder, "support", SUPPORT, mass=0.3, rgba=(0.2, 0.3, 0.9, 1.0))
    return SceneSpec(
        twins=(TwinSpec("cube", cube, make_transform(p=[0.25, -0.25, table_height]), manipulated=True),
               TwinSpec("support", support, make_transform(p=[0.40, 0.0, table_height]))),
        table=TableSpec(height=table_height),
        robot=robot,
        settings=settings or SimSettings(),
    )
