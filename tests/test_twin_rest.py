"""A twin built from a world-rendered Episode, dropped on a table, comes to rest where
the true object stands, and the sim-to-sim gap to the true object is bounded.

Setup (NOTES-drake.md): a fresh MultibodyPlant, discrete SAP at h = 2 ms,
contact_model hydroelastic_with_fallback, a rigid hydroelastic table box; the twin's
SDF declares compliant hydroelastic convex collision. Dropped from 2 cm above its
estimated pose, simulated <= 1.5 s with an early stop once |v| < 1e-2 m/s.

Why the bounds: the resting pose differs from the estimated one only by the 2 cm
fall and the hydroelastic penetration (sub-millimetre at 1e6-5e6 Pa for ~50-100 g),
because the fitted mesh's bottom is the table plane; the estimate itself is within
a few mm of the truth (test_twin_builder.py). So the rest position is within 1 cm of
the true object's (measured: 1-3 mm) and the twin stays upright (tilt < 5 degrees).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drake_twin.geometry import rotation_angle, transform_points
from drake_twin.twin import build_twin, load_materials
from twin_scenes import LABELS, render_scene

TIME_STEP = 0.002
REST_SPEED = 1e-2
# Mean symmetric surface distance twin <-> truth. Cube: a fitted box of 45 mm, off by
# the ~1 mm noise bias of its faces -> 2 mm. Cup: the completed twin is a closed solid
# (its opening capped, no inner wall) while the true cup's inner wall lies ~3-35 mm
# inside the twin's surface: the inner-wall samples alone give a ~5 mm mean -> 7 mm.
CHAMFER_TOL = {"yellow_cube": 0.002, "blue_cup": 0.007}


@pytest.fixture(scope="module")
def scene():
    return render_scene(3)


def drop_on_table(sdf_path, X_WO, *, height=0.02, horizon=1.5):
    """Final ``(X_WO, |v|, t)`` of the SDF model dropped from ``height`` above ``X_WO``."""
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties, Box, ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=TIME_STEP, contact_model="hydroelastic_with_fallback",
                                                      discrete_contact_approximation="sap"), builder)
    props = ProximityProperties()
    AddContactMaterial(dissipation=1.0, friction=CoulombFriction(0.6, 0.5), properties=props)
    AddRigidHydroelasticProperties(0.01, props)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.35, 0.0, -0.025]), Box(1.0, 1.2, 0.05),
                                    "table", props)
    (model,) = Parser(plant).AddModels(str(sdf_path))
    body = plant.GetBodyByName("body", model)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    X_start = np.array(X_WO, dtype=float)
    X_start[2, 3] += height
    plant.SetFreeBodyPose(context, body, RigidTransform(X_start))
    # Speed of the fastest point of the body: |v_WCom| + |w_WB| r, r the largest distance
    # of a collision vertex from the COM. Angular rates alone are not a speed: a resting
    # box on SAP keeps a ~0.2 rad/s micro-rocking of sub-micrometre amplitude.
    radius = _body_radius(plant, body, context)
    t = 0.0
    speed = np.inf
    while t < horizon:
        t += 0.05
        simulator.AdvanceTo(t)
        V = plant.EvalBodySpatialVelocityInWorld(context, body)
        speed = float(np.linalg.norm(V.translational()) + np.linalg.norm(V.rotational()) * radius)
        if t > 0.1 and speed < REST_SPEED:
            break
    return plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4(), speed, t


def _body_radius(plant, body, context) -> float:
    """Largest distance (m) from the body's COM to a point of its collision geometry."""
    from pydrake.geometry import Convex

    inspector = plant.EvalSceneGraphInspector(context)
    p_BCom = body.CalcCenterOfMassInBodyFrame(context)
    radius = 0.0
    for geometry_id in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(geometry_id)
        if isinstance(shape, Convex):
            hull = shape.GetConvexHull()
            vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
            radius = max(radius, float(np.linalg.norm(vertices - p_BCom, axis=1).max()))
    return radius


def chamfer(mesh_a, X_WA, mesh_b, X_WB, rng, n=4000) -> float:
    """Mean symmetric surface distance (m) of two meshes placed in the world."""
    from scipy.spatial import cKDTree

    a = transform_points(X_WA, trimesh.sample.sample_surface(mesh_a, n, seed=int(rng.integers(1 << 30)))[0])
    b = transform_points(X_WB, trimesh.sample.sample_surface(mesh_b, n, seed=int(rng.integers(1 << 30)))[0])
    return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


@pytest.mark.parametrize("name", ["yellow_cube", "blue_cup"])
def test_twin_dropped_on_a_table_comes_to_rest_at_the_true_pose(scene, name, tmp_path):
    view, objects, poses = scene
    truth, X_true = objects[name], poses[name]
    twin = build_twin(view.view, view.mask(name), LABELS[name], rng=np.random.default_rng(0), out_dir=tmp_path)
    X_rest, speed, t = drop_on_table(twin.sdf_path, twin.X_WO)
    assert speed < REST_SPEED and t < 1.5, (speed, t)  # it settled before the horizon
    position_error = float(np.linalg.norm(X_rest[:3, 3] - X_true[:3, 3]))
    tilt = rotation_angle(X_rest[:3, :3] @ twin.X_WO[:3, :3].T)
    assert position_error < 0.01, position_error  # see the module docstring
    assert tilt < np.radians(5.0), np.degrees(tilt)
    up_error = np.arccos(np.clip(X_rest[:3, 2] @ X_true[:3, 2], -1.0, 1.0))
    assert up_error < np.radians(5.0), np.degrees(up_error)  # upright like the true object

    # Sim-to-sim gap (reported in benchmarks/results/alignment.md): geometry, see CHAMFER_TOL ...
    gap = chamfer(trimesh.load(twin.mesh_path, force="mesh"), X_rest,
                  trimesh.load(truth.visual_mesh, force="mesh"), X_true, np.random.default_rng(1))
    print(f"GAP {name}: chamfer {gap*1e3:.2f} mm, rest position error {position_error*1e3:.2f} mm, "
          f"mass {twin.mass:.4f} vs {truth.mass:.4f} kg, mu_s {twin.mu_static} vs {truth.static_friction}, "
          f"mu_d {twin.mu_dynamic} vs {truth.dynamic_friction}, settled in {t:.2f} s, |v| {speed:.4f}")
    assert gap < CHAMFER_TOL[name], gap
    # ... mass and friction from the offline material guess: 'yellow cube' -> plastic
    # (the true cube is wood, 1.75x lighter) and 'blue cup' -> thin-walled plastic, whose
    # shell over the closed completed surface weighs ~1.6x the true 40 g cup. Both are
    # label ambiguities, inside a factor 2; friction within the material's spread x 3.
    material = load_materials()[twin.material]
    assert 0.5 < twin.mass / truth.mass < 2.0, (twin.mass, truth.mass)
    assert abs(twin.mu_static - truth.static_friction) < 3 * material.friction_rel_std * truth.static_friction
