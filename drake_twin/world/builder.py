"""Build the world's Drake diagram once per session: MultibodyPlant (discrete SAP,
hydroelastic with fallback) + SceneGraph with a headless VTK renderer, the table,
the robot and the true objects as free bodies.

Contact model: every object's convex collision pieces are *compliant* hydroelastic
and the table is *rigid* hydroelastic; point contact between rigid boxes does not
settle (NOTES-drake.md).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from drake_twin.errors import ModelError
from drake_twin.geometry import CameraIntrinsics, look_at, pose_from_dict
from drake_twin.world.scenario import Scenario
from drake_twin.world.truth import TrueObject, resolve_objects

log = logging.getLogger(__name__)

__all__ = ["World", "build_world", "base_camera_pose"]

RENDERER = "world_vtk"


@dataclass
class World:
    """A built world: diagram, contexts and handles. Poses are set on ``plant_context``."""

    scenario: Scenario
    objects: dict[str, TrueObject]
    diagram: object
    plant: object
    scene_graph: object
    context: object
    plant_context: object
    sg_context: object
    bodies: dict[str, object]  # object name -> RigidBody
    label_names: dict[int, str]  # render label value -> object name ("table", "robot")
    robot_config: object | None = None
    robot: object | None = None  # RobotHandles from drake_twin.sim.robot
    build_seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    def set_object_poses(self, X_WO: dict[str, np.ndarray]) -> None:
        from pydrake.math import RigidTransform

        for name, X in X_WO.items():
            self.plant.SetFreeBodyPose(self.plant_context, self.bodies[name], RigidTransform(np.asarray(X)))
            self.plant.SetFreeBodySpatialVelocity(self.plant_context, self.bodies[name], _zero_velocity())

    def object_poses(self) -> dict[str, np.ndarray]:
        return {n: self.plant.EvalBodyPoseInWorld(self.plant_context, b).GetAsMatrix4() for n, b in self.bodies.items()}

    def query_object(self):
        return self.scene_graph.get_query_output_port().Eval(self.sg_context)


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def base_camera_pose(scenario: Scenario) -> np.ndarray:
    """``X_WC`` of the base camera from its target, distance, azimuth and elevation."""
    cam = scenario.cameras.base
    az, el = math.radians(cam.azimuth_deg), math.radians(cam.elevation_deg)
    target = np.asarray(cam.target, dtype=float)
    eye = target + cam.distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return look_at(eye, target)


def _proximity(mu_s: float, mu_d: float, *, compliant: bool, modulus: float = 1e6, dissipation: float = 1.0,
               resolution: float = 0.01):
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial,
                                  AddRigidHydroelasticProperties, ProximityProperties)
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, friction=CoulombFriction(mu_s, mu_d), properties=props)
    if compliant:
        AddCompliantHydroelasticProperties(resolution, modulus, props)
    else:
        AddRigidHydroelasticProperties(resolution, props)
    return props


# Largest hydroelastic pressure gradient E / half-thickness (Pa/m) of a collision piece.
# Drake's compliant field rises from 0 at the surface to E at the piece's interior, so a
# 2 mm wall at E = 1e7 is 1e10 Pa/m: a 60 g can on it blew up at h = 2 ms; at 1e8 Pa/m a
# cube dropped into the 80 g white box still flipped it in 2 of 6 seeds; 3e7 Pa/m (a 4.5 cm
# cube at 6.8e5 Pa, a 2 mm wall at 3e4 Pa) settled 6/6 in 0.25 s and sinks a resting
# cube only ~10 um.
MAX_PRESSURE_GRADIENT = 3e7


def _piece_modulus(piece, modulus: float) -> float:
    """``modulus`` capped so the piece's pressure gradient stays <= MAX_PRESSURE_GRADIENT."""
    import trimesh

    extents = trimesh.load(piece, force="mesh").bounding_box_oriented.primitive.extents
    return float(min(modulus, MAX_PRESSURE_GRADIENT * float(np.min(extents)) / 2.0))


def _add_object(plant, obj: TrueObject):
    from pydrake.geometry import Convex, Mesh
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import RotationalInertia, SpatialInertia

    instance = plant.AddModelInstance(obj.name)
    I = obj.I_Com
    inertia = SpatialInertia.MakeFromCentralInertia(
        obj.mass, obj.p_OCom, RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))
    body = plant.AddRigidBody(obj.name, instance, inertia)
    if obj.rgba is not None:
        plant.RegisterVisualGeometry(body, RigidTransform(), Mesh(str(obj.visual_mesh)), f"{obj.name}_visual",
                                     np.asarray(obj.rgba, dtype=float))
    else:  # textured mesh: default roles, the OBJ's material supplies the colour
        from pydrake.geometry import GeometryInstance

        plant.RegisterVisualGeometry(body, GeometryInstance(RigidTransform(), Mesh(str(obj.visual_mesh)), f"{obj.name}_visual"))
    for i, piece in enumerate(obj.collision_meshes):
        props = _proximity(obj.static_friction, obj.dynamic_friction, compliant=True,
                           modulus=_piece_modulus(piece, obj.hydroelastic_modulus), dissipation=obj.dissipation)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Convex(str(piece)), f"{obj.name}_collision_{i}", props)
    return body


def _add_table(plant, scenario: Scenario):
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform

    t = scenario.table
    X_WT = RigidTransform([t.center_xy[0], t.center_xy[1], t.height - t.size[2] / 2.0])
    box = Box(*t.size)
    world = plant.world_body()
    plant.RegisterVisualGeometry(world, X_WT, box, "table_visual", np.asarray(t.rgba, dtype=float))
    plant.RegisterCollisionGeometry(world, X_WT, box, "table_collision",
                                    _proximity(t.static_friction, t.dynamic_friction, compliant=False))


def build_world(scenario: Scenario, objects: dict[str, TrueObject] | None = None) -> World:
    """Build the diagram for ``scenario`` (objects resolved unless given)."""
    from drake_twin.sim.render import add_vtk_renderer
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    start = time.perf_counter()
    objects = resolve_objects(scenario) if objects is None else objects
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=scenario.sim.time_step, contact_model="hydroelastic_with_fallback",
                             discrete_contact_approximation="sap"), builder)
    add_vtk_renderer(scene_graph, RENDERER)

    robot_config = robot = None
    if scenario.robot is not None:
        try:
            from drake_twin.sim.robot import add_robot, load_robot_config
        except ImportError as exc:
            raise ModelError(f"the robot model (drake_twin.sim.robot) cannot be imported: {exc}") from None
        robot_config = load_robot_config(scenario.robot.config)
        X_WB = pose_from_dict(scenario.robot.base_pose, where="robot.base_pose")
        robot = add_robot(plant, robot_config, RigidTransform(X_WB))
        # The arm is kinematic (see execute.py): no gravity on it, so during a settle
        # simulation it stays exactly where the trajectory left it.
        plant.mutable_gravity_field().set_enabled(robot.model_instance, False)
    _add_table(plant, scenario)
    bodies = {name: _add_object(plant, obj) for name, obj in objects.items()}
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)

    # Render labels: MultibodyPlant labels perception geometry with its body index.
    label_names: dict[int, str] = {int(plant.world_body().index()): "table"}
    for name, body in bodies.items():
        label_names[int(body.index())] = name
    if robot is not None:
        for index in plant.GetBodyIndices(robot.model_instance):
            label_names[int(index)] = "robot"
    world = World(scenario, objects, diagram, plant, scene_graph, context, plant_context, sg_context, bodies,
                  label_names, robot_config, robot)
    if robot is not None:
        from drake_twin.world.kinematics import set_home

        set_home(world)
    world.build_seconds = time.perf_counter() - start
    log.debug("built world '%s' in %.3f s", scenario.name, world.build_seconds)
    return world


def intrinsics_of(width: int, height: int, fov_y_deg: float) -> CameraIntrinsics:
    return CameraIntrinsics.from_fov_y(width, height, math.radians(fov_y_deg))
