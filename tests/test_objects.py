"""drake_twin.objects: the generated library, parsed and simulated in Drake."""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pytest

from drake_twin.errors import DrakeTwinError, ScenarioError
from drake_twin.objects import get_object, library_object_sdf, list_objects, load_library
from drake_twin.twin.sdf import SDF_LINK_NAME

PROCEDURAL = sorted(n for n, s in load_library().items() if s.shape.kind != "ycb")
TASK_OBJECTS = {"banana", "lemon", "white_cup", "white_box", "yellow_cube", "green_cube", "blue_can", "basket",
                "cutlery_box", "support_box_a", "support_box_b", "wooden_box", "blue_cup"}


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory):
    """Procedural objects are generated into a fresh cache (a few seconds), so the
    tests exercise generation, not a stale cache."""
    old = os.environ.get("DRAKE_TWIN_CACHE")
    os.environ["DRAKE_TWIN_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        del os.environ["DRAKE_TWIN_CACHE"]
    else:
        os.environ["DRAKE_TWIN_CACHE"] = old


def _parse(sdf: pathlib.Path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.001)
    (instance,) = Parser(plant).AddModels(str(sdf))
    plant.Finalize()
    return plant, instance


def test_library_holds_the_nine_tasks_objects():
    assert TASK_OBJECTS <= set(list_objects())


@pytest.mark.parametrize("name", PROCEDURAL)
def test_object_parses_in_drake_with_true_mass_and_valid_inertia(name, tmp_path):
    obj = get_object(name)
    plant, instance = _parse(library_object_sdf(obj, tmp_path))
    body = plant.GetBodyByName(SDF_LINK_NAME, instance)
    assert body.default_mass() == load_library()[name].mass  # exact: written losslessly
    spatial = body.default_spatial_inertia()
    assert spatial.IsPhysicallyValid()
    moments = np.linalg.eigvalsh(obj.I_Com)
    # relative slack 1e-9 covers float rounding of thin-shell inertias; anything
    # non-physical violates these by orders of magnitude more
    assert moments[0] > 0 and moments[2] <= (moments[0] + moments[1]) * (1 + 1e-9)
    np.testing.assert_allclose(spatial.get_com(), obj.p_OCom, atol=1e-15)  # lossless round trip
    # frame convention: bounding box bottom-face centre at the origin (float noise only)
    lo, hi = obj.vertices_O().min(axis=0), obj.vertices_O().max(axis=0)
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(hi - lo, obj.size, atol=1e-12)


def test_unknown_object_error_lists_valid_names():
    with pytest.raises(ScenarioError, match=r"unknown object 'unicorn'.*'yellow_cube'"):
        get_object("unicorn")
    assert issubclass(ScenarioError, DrakeTwinError)


# --- mass properties against analytic values -------------------------------------

_PRIMITIVES_YAML = """
objects:
  {name}:
    shape: {shape}
    mass: 2.0
    mu_static: 0.5
    mu_dynamic: 0.4
    hydroelastic_modulus: 1.0e+6
    dissipation: 1.0
    material: wood
    is_container: false
"""


def _custom(tmp_path, name: str, shape: str):
    path = tmp_path / f"{name}.yaml"
    path.write_text(_PRIMITIVES_YAML.format(name=name, shape=shape))
    return get_object(name, path=path), path


def test_box_inertia_is_analytic(tmp_path):
    obj, _ = _custom(tmp_path, "box", "{kind: box, size: [0.3, 0.2, 0.1]}")
    m, (a, b, c) = 2.0, (0.3, 0.2, 0.1)
    expected = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    # a box mesh is the exact box: only float rounding
    np.testing.assert_allclose(obj.I_Com, expected, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(obj.p_OCom, [0, 0, 0.05], atol=1e-12)


def test_cylinder_inertia_matches_analytic_within_discretisation(tmp_path):
    obj, _ = _custom(tmp_path, "cyl", "{kind: cylinder, radius: 0.04, height: 0.12, segments: 32}")
    m, r, h = 2.0, 0.04, 0.12
    expected = np.diag([m * (3 * r * r + h * h) / 12] * 2 + [m * r * r / 2])
    # The 32-gon inscribed in the circle has a second moment per unit area smaller by
    # about (2/3)(pi/32)^2 = 0.6 % (radial terms); allow 1 %.
    np.testing.assert_allclose(np.diag(obj.I_Com), np.diag(expected), rtol=1e-2)
    np.testing.assert_allclose(obj.p_OCom, [0, 0, h / 2], atol=1e-12)
    assert np.abs(obj.I_Com - np.diag(np.diag(obj.I_Com))).max() < 1e-12  # symmetric shape: no products


def test_sphere_inertia_matches_analytic_within_discretisation(tmp_path):
    obj, _ = _custom(tmp_path, "ball", "{kind: ellipsoid, radii: [0.05, 0.05, 0.05]}")
    m, r = 2.0, 0.05
    # The collision polyhedron is a 320-face icosphere inscribed in the sphere: its
    # faces sit up to 2.4 % inside the radius, so the mass-weighted r^2 is smaller
    # (measured 2.3 %); allow 3 %.
    np.testing.assert_allclose(np.diag(obj.I_Com), 0.4 * m * r * r, rtol=3e-2)
    np.testing.assert_allclose(obj.p_OCom, [0, 0, r], atol=1e-9)


def test_container_inertia_is_a_shell_not_a_solid():
    cup = get_object("white_cup")
    spec = load_library()["white_cup"].shape
    r, h = spec.radius_top, spec.height
    solid_zz = cup.mass * r * r / 2  # a solid frustum of this cup has less: its radius is <= r
    # a thin wall carries its mass at the rim (I_zz -> m r^2, twice the solid's); the
    # bottom disc pulls it down (measured 1.37 x solid_zz); a solid could not exceed 1.0
    assert cup.I_Com[2, 2] > 1.2 * solid_zz
    assert cup.p_OCom[2] > 0.35 * h  # the open top has no lid: the COM is not at the bottom


# --- open containers are open and large enough -----------------------------------

def _outside_by(piece_path: pathlib.Path, points: np.ndarray) -> float:
    """Largest margin by which a face plane of the convex piece separates ``points``
    (all on its outer side); a positive value proves no penetration."""
    import trimesh

    piece = trimesh.load(piece_path, force="mesh")
    normals = piece.face_normals
    offsets = np.einsum("ij,ij->i", normals, piece.triangles[:, 0, :])
    return float(np.max(np.min(points @ normals.T - offsets, axis=0)))


CONTAINERS = {"white_box": ("yellow_cube", (0, 1, 2)), "blue_can": ("yellow_cube", (0, 1, 2)),
              "white_cup": ("lemon", (1, 2, 0)),  # the lemon stands on its end
              "basket": ("banana", (0, 1, 2))}


@pytest.mark.parametrize("container", sorted(CONTAINERS))
def test_container_is_open_and_holds_its_task_object(container):
    box = get_object(container)
    import trimesh

    z_floor = trimesh.load(box.collision_meshes[0], force="mesh").bounds[1, 2]
    # 1) a 1 cm sphere at the bottom centre touches no piece (plane margin >= 0.5 mm)
    radius = 0.01
    centre = np.array([[0.0, 0.0, z_floor + radius + 1e-3]])
    for piece in box.collision_meshes:
        assert _outside_by(piece, centre) > radius + 5e-4, f"{container}: {piece.name} blocks the interior"
    # 2) the task object (its vertices; their hull contains it, so a separating face
    #    plane proves no penetration), resting 1 mm above the floor at the centre,
    #    clears every wall by 3 mm (a gripper releases with millimetre-scale error;
    #    the walls' inner chords are part of the pieces tested)
    content, axes = CONTAINERS[container]
    p = get_object(content).vertices_O()[:, list(axes)]  # cyclic permutation = a rotation
    lo, hi = p.min(axis=0), p.max(axis=0)
    corners = p - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - z_floor - 1e-3]
    assert _outside_by(box.collision_meshes[0], corners) > 5e-4  # resting 1 mm above the floor
    for piece in box.collision_meshes[1:]:
        assert _outside_by(piece, corners) > 3e-3, f"{content} does not fit in {container} ({piece.name})"
    # and the opening is +z
    np.testing.assert_array_equal(box.opening_axis_O, [0.0, 0.0, 1.0])


# --- files and cache ---------------------------------------------------------------

def test_meshes_are_obj_with_normals_and_the_cache_is_reused(tmp_path):
    obj, path = _custom(tmp_path, "cached", "{kind: box, size: [0.05, 0.05, 0.05]}")
    for mesh in [obj.visual_mesh, *obj.collision_meshes]:
        assert mesh.suffix == ".obj"
        assert any(line.startswith("vn ") for line in mesh.read_text().splitlines())
    mtime = obj.visual_mesh.stat().st_mtime_ns
    again = get_object("cached", path=path)
    assert again.visual_mesh == obj.visual_mesh and again.visual_mesh.stat().st_mtime_ns == mtime
    path.write_text(path.read_text().replace("0.05, 0.05, 0.05", "0.06, 0.05, 0.05"))
    changed = get_object("cached", path=path)
    assert changed.visual_mesh.parent != obj.visual_mesh.parent
    np.testing.assert_allclose(changed.size, [0.06, 0.05, 0.05], atol=1e-12)


@pytest.mark.parametrize("shape, message", [
    ("{kind: box, radius: 0.1}", "needs 'size'"),
    ("{kind: cylinder, radius: 0.1, height: 0.1, size: [1, 1, 1]}", "does not take 'size'"),
    ("{kind: torus, radius: 0.1}", "Valid choices"),
    ("{kind: open_box, size: [0.1, 0.1, 0.1], wall: 0.06, bottom: 0.01}", "no interior"),
])
def test_bad_shape_spec_is_a_clear_error(tmp_path, shape, message):
    from drake_twin.errors import ModelError

    with pytest.raises(ModelError, match=message):
        _custom(tmp_path, "bad", shape)


# --- a dropped object comes to rest on the table -----------------------------------

def _drop(obj, tmp_path, *, time_step: float = 0.005, X_WO_z: float = 0.01, rpy=(0.0, 0.0, 0.0)):
    """Drop ``obj`` from ``X_WO_z`` onto a rigid-hydroelastic table top at z = 0
    (``time_step`` s, hydroelastic_with_fallback); returns (X_WO, max |v|, t)."""
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties, Box, ProximityProperties
    from pydrake.math import RigidTransform, RollPitchYaw
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, contact_model="hydroelastic_with_fallback"), builder)
    props = ProximityProperties()
    AddRigidHydroelasticProperties(0.05, props)
    AddContactMaterial(dissipation=1.0, friction=CoulombFriction(0.5, 0.5), properties=props)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.05]), Box(1.0, 1.0, 0.1), "table", props)
    (instance,) = Parser(plant).AddModels(str(library_object_sdf(obj, tmp_path)))
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    body = plant.GetBodyByName(SDF_LINK_NAME, instance)
    plant.SetFreeBodyPose(context, body, RigidTransform(RollPitchYaw(rpy), [0, 0, X_WO_z]))
    t, speed = 0.0, np.inf
    while t < 1.5:
        t += 0.05
        simulator.AdvanceTo(t)
        speed = float(np.abs(plant.GetVelocities(context, instance)).max())
        if t > 0.1 and speed < 1e-2:
            break
    return plant.EvalBodyPoseInWorld(context, body), speed, t


# Measured: thin compliant pieces (the 3-6 mm bottom plates of the containers; also a
# plain 80x80x4 mm plate, mesh or Drake Box primitive) bounce or tunnel through the
# table at h = 5 ms (|v| ~ 3 m/s after 1 s) and settle at h = 1 ms. Solid objects
# settle at 5 ms. So containers are tested, and must be simulated, at 1 ms.
@pytest.mark.parametrize("name, time_step", [("yellow_cube", 0.005), ("cutlery_box", 0.005),
                                             ("blue_cup", 0.001), ("white_box", 0.001)])
def test_dropped_object_settles_upright_on_the_table(name, time_step, tmp_path):
    obj = get_object(name)
    X_WO, speed, t = _drop(obj, tmp_path, time_step=time_step)
    assert speed < 1e-2, f"{name} still moving at {speed:.3g} after {t:.2f} s"
    # O's origin is the bottom face: it rests at the table top, within the 2 mm the
    # compliant layer may sink plus float noise (measured sink: tens of micrometres)
    assert abs(X_WO.translation()[2]) < 2e-3
    # and it stays upright (within 1 degree)
    assert X_WO.rotation().matrix()[2, 2] > np.cos(np.radians(1.0))


# --- YCB meshes from the data folder ---------------------------------------------

def _need_ycb():
    from drake_twin.paths import data_dir

    if not (data_dir() / "ycb_meshes_isaacgymenvs").is_dir() or not (data_dir() / "ycb_meshes_robotlocomotion").is_dir():
        pytest.skip(f"YCB meshes not found under {data_dir()} (set DRAKE_TWIN_DATA)")


@pytest.mark.needs_data
@pytest.mark.parametrize("source, height", [
    ("isaacgymenvs/025_mug", 0.081),            # YCB mug: about 8 cm tall (cm -> m conversion)
    ("robotlocomotion/005_tomato_soup_can", 0.102),  # YCB soup can: 66 x 102 mm (metres, glTF y-up)
    ("robotlocomotion/004_sugar_box", 0.176),   # YCB sugar box: 38 x 89 x 175 mm, standing
])
def test_ycb_meshes_load_at_metric_scale_upright(source, height):
    _need_ycb()
    from drake_twin.objects.ycb import load_ycb_visual

    mesh = load_ycb_visual(source)
    lo, hi = mesh.bounds
    # 5 mm: scan noise and the rounding of the published dimensions
    assert abs((hi[2] - lo[2]) - height) < 5e-3
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0.0, atol=1e-9)  # frame O


@pytest.mark.needs_data
def test_ycb_object_has_simplified_hull_and_published_mass(tmp_path):
    _need_ycb()
    obj = get_object("ycb_soup_can")
    assert obj.mass == 0.349  # YCB published mass, exact from the YAML
    (hull,) = obj.collision_meshes
    n_faces = sum(1 for line in hull.read_text().splitlines() if line.startswith("f "))
    assert n_faces <= 250  # MAX_HULL_FACES: hydroelastic cost bound (NOTES-drake.md)
    plant, instance = _parse(library_object_sdf(obj, tmp_path))
    assert plant.GetBodyByName(SDF_LINK_NAME, instance).default_mass() == 0.349


def test_ycb_without_data_is_a_clear_error(monkeypatch, tmp_path):
    from drake_twin.errors import ModelError

    monkeypatch.setenv("DRAKE_TWIN_DATA", str(tmp_path / "nowhere"))
    assert "ycb_mug" not in list_objects() and "yellow_cube" in list_objects()
    with pytest.raises(ModelError, match="real-data folder .* is absent"):
        get_object("ycb_mug")
