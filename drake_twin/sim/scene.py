"""The planning plant: digital twins (SDF files) + a table + the robot, built ONCE.

A :class:`SceneSpec` is a plain, picklable description (twin SDF paths and their
estimated poses, the table plane, the robot and its base pose, the simulation
settings); :func:`build_scene` turns it into a :class:`PlanningScene` holding one
diagram (MultibodyPlant, discrete SAP + SceneGraph with a headless VTK renderer)
and one context. Every candidate rollout reuses that diagram and context: it sets
positions, zeroes velocities and resets time and parameters (see
:mod:`drake_twin.sim.rollout`); nothing is rebuilt per candidate.

Contact model (why, NOTES-drake.md and ``tests/test_rollout.py``): the twins'
collision pieces are compliant hydroelastic convex meshes (as ``write_sdf`` emits
them), the table is a compliant hydroelastic box (a rigid one chattered),
``contact_model = "hydroelastic_with_fallback"``, ``time_step = 5 ms`` and a SAP
relaxation time of 50 ms (measurements in :class:`SimSettings`). Point contact
between two convex meshes yields one contact point per pair, so a box resting on a box keeps
rocking instead of settling (``benchmarks/rollouts.py``: still moving after 1.5 s at 1 and 5 ms);
20 ms steps let objects fall through the table.

Only twins are simulated here, never the world's true objects; this module does
not import :mod:`drake_twin.world`.
"""

from __future__ import annotations

import logging
import pathlib
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from drake_twin.errors import ModelError, choices

log = logging.getLogger(__name__)

__all__ = ["SimSettings", "TableSpec", "TwinSpec", "RobotSpec", "SceneSpec", "PlanningScene", "build_scene"]

RENDERER = "planning_vtk"
"""Name of the scene's render engine (used by :mod:`drake_twin.sim.camera`)."""


@dataclass(frozen=True)
class SimSettings:
    """Simulation settings of the planning plant (a config dataclass; YAML-loadable).

    ``time_step`` s (discrete SAP); ``horizon`` s of simulated time at most per
    rollout; the rollout stops early once every twin's speed (m/s and rad/s) is below
    ``rest_speed`` after at least ``min_settle_time`` s, checked every
    ``check_interval`` s; ``penetration_tolerance`` m: a candidate whose initial
    state has a deeper overlap is rejected; ``fell_margin`` m: a twin whose origin
    ends this far below the table top, or outside the table's footprint, fell off.

    ``relaxation_time`` s: SAP's linear dissipation time scale, given to every
    proximity geometry that does not set ``drake:relaxation_time`` itself;
    ``table_hydroelastic`` / ``table_modulus`` Pa: the table's contact model.

    Measured here (12 tumbling drops of a 45 mm compliant cube twin on the table and
    on a support box, 1-6 cm; cube-on-box 2 cm drop height error): a *rigid* table
    chattered (4-6 of 12 at rest after 2 s at h = 2-5 ms); a compliant table
    (1e7 Pa) with tau = 5 ms: 4/12; 20 ms: 8/12; 50 ms: 12/12 at rest (median
    0.55 s, 0.18 s wall at h = 5 ms; 0.07 s at 10 ms), height error 0.8 mm;
    tau = 0.1 s (Drake's default): 12/12 but 1.8 mm low. Defaults follow.
    """

    time_step: float = 0.005
    contact_model: Literal["hydroelastic_with_fallback", "point", "hydroelastic"] = "hydroelastic_with_fallback"
    horizon: float = 2.0
    rest_speed: float = 0.01
    min_settle_time: float = 0.1
    check_interval: float = 0.02
    penetration_tolerance: float = 0.002
    fell_margin: float = 0.02
    relaxation_time: float = 0.05
    table_hydroelastic: Literal["rigid", "compliant"] = "compliant"
    table_modulus: float = 1e7

    def __post_init__(self):
        if not 0 < self.time_step <= 0.02:
            raise ValueError(f"time_step must be in (0, 0.02] s, got {self.time_step}")
        if min(self.horizon, self.check_interval, self.rest_speed, self.table_modulus) <= 0:
            raise ValueError("horizon, check_interval, rest_speed and table_modulus must be positive")
        if min(self.min_settle_time, self.penetration_tolerance, self.fell_margin, self.relaxation_time) < 0:
            raise ValueError("min_settle_time, penetration_tolerance, fell_margin and relaxation_time must be >= 0")


@dataclass(frozen=True)
class TableSpec:
    """Box table: top surface at z = ``height`` m (the perceived table plane),
    ``size`` (x, y, thickness) m centred at ``center_xy``; Coulomb friction."""

    height: float = 0.0
    size: tuple[float, float, float] = (1.0, 1.2, 0.05)
    center_xy: tuple[float, float] = (0.35, 0.0)
    mu_static: float = 0.6
    mu_dynamic: float = 0.5
    rgba: tuple[float, float, float, float] = (0.78, 0.76, 0.72, 1.0)

    def __post_init__(self):
        if min(self.size) <= 0:
            raise ValueError(f"table size must be positive (m), got {list(self.size)}")
        if not 0 <= self.mu_dynamic <= self.mu_static:
            raise ValueError(f"need 0 <= mu_dynamic <= mu_static, got {self.mu_dynamic}, {self.mu_static}")


@dataclass(frozen=True)
class TwinSpec:
    """One twin: ``sdf`` written by :func:`drake_twin.twin.sdf.write_sdf` (one model,
    one link whose frame is the object frame O), its estimated pose ``X_WO (4, 4)``,
    whether it is the manipulated object, and whether it is welded to the world
    (``fixed``; free is more faithful: a bridge can push its support box)."""

    name: str
    sdf: pathlib.Path
    X_WO: np.ndarray
    manipulated: bool = False
    fixed: bool = False

    def __post_init__(self):
        object.__setattr__(self, "sdf", pathlib.Path(self.sdf))
        X = np.asarray(self.X_WO, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            raise ModelError(f"twin {self.name!r}: X_WO must be a finite 4x4 transform")
        object.__setattr__(self, "X_WO", X)
        if self.manipulated and self.fixed:
            raise ModelError(f"twin {self.name!r}: the manipulated twin cannot be fixed")


@dataclass(frozen=True)
class RobotSpec:
    """The robot: a config name for :func:`drake_twin.sim.robot.load_robot_config`
    and its base pose ``X_WB (4, 4)``."""

    name: str = "kinova_gen3_lite"
    X_WB: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass(frozen=True)
class SceneSpec:
    """Everything needed to build a :class:`PlanningScene`; picklable, so a worker
    process can build its own copy (:mod:`drake_twin.runtime.executors`)."""

    twins: tuple[TwinSpec, ...]
    table: TableSpec = field(default_factory=TableSpec)
    robot: RobotSpec | None = field(default_factory=RobotSpec)
    settings: SimSettings = field(default_factory=SimSettings)

    def __post_init__(self):
        object.__setattr__(self, "twins", tuple(self.twins))
        names = [t.name for t in self.twins]
        if not names:
            raise ModelError("a planning scene needs at least one twin")
        if len(set(names)) != len(names):
            raise ModelError(f"twin names must be unique, got {names}")
        manipulated = [t.name for t in self.twins if t.manipulated]
        if len(manipulated) != 1:
            raise ModelError(f"exactly one twin must be flagged manipulated, got {manipulated or 'none'} "
                             f"among {choices(names)}")
        for t in self.twins:
            if not t.sdf.is_file():
                raise ModelError(f"twin {t.name!r}: SDF file '{t.sdf}' does not exist")

    @property
    def manipulated(self) -> str:
        return next(t.name for t in self.twins if t.manipulated)


@dataclass
class PlanningScene:
    """A built planning plant. Use it through :func:`drake_twin.sim.rollout.rollout`;
    ``rollouts`` counts them (the diagram is never rebuilt)."""

    spec: SceneSpec
    diagram: object
    plant: object
    scene_graph: object
    context: object
    plant_context: object
    sg_context: object
    simulator: object
    bodies: dict[str, object]  # twin name -> RigidBody
    default_mass: dict[str, float]
    robot_config: object | None
    robot: object | None  # RobotHandles
    body_owner: dict[int, str]  # body index -> twin name, "table" or "robot"
    build_seconds: float
    rollouts: int = 0
    friction_scale: float = 1.0  # the scale currently applied in sg_context
    default_proximity: dict = field(default_factory=dict)  # GeometryId -> ProximityProperties as built

    @property
    def manipulated(self) -> str:
        return self.spec.manipulated

    @property
    def twin_names(self) -> list[str]:
        return list(self.bodies)

    def twin_poses(self) -> dict[str, np.ndarray]:
        """Current ``X_WO (4, 4)`` of every twin."""
        return {n: self.plant.EvalBodyPoseInWorld(self.plant_context, b).GetAsMatrix4() for n, b in self.bodies.items()}

    def query_object(self):
        return self.scene_graph.get_query_output_port().Eval(self.sg_context)


def _proximity(mu_s: float, mu_d: float, *, hydroelastic: str, resolution: float = 0.02, modulus: float = 1e7,
               dissipation: float = 1.0):
    from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial,
                                  AddRigidHydroelasticProperties, ProximityProperties)
    from pydrake.multibody.plant import CoulombFriction

    props = ProximityProperties()
    AddContactMaterial(dissipation=dissipation, friction=CoulombFriction(mu_s, mu_d), properties=props)
    if hydroelastic == "compliant":
        AddCompliantHydroelasticProperties(resolution, modulus, props)
    else:
        AddRigidHydroelasticProperties(resolution, props)
    return props


def _add_table(plant, table: TableSpec, hydroelastic: str, modulus: float) -> None:
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform

    X_WT = RigidTransform([table.center_xy[0], table.center_xy[1], table.height - table.size[2] / 2.0])
    box = Box(*table.size)
    world = plant.world_body()
    plant.RegisterVisualGeometry(world, X_WT, box, "table_visual", np.asarray(table.rgba, dtype=float))
    plant.RegisterCollisionGeometry(world, X_WT, box, "table_collision",
                                    _proximity(table.mu_static, table.mu_dynamic, hydroelastic=hydroelastic,
                                               modulus=modulus))


def _add_twin(plant, parser, twin: TwinSpec):
    from pydrake.math import RigidTransform

    from drake_twin.twin.sdf import SDF_LINK_NAME

    try:
        parser.SetAutoRenaming(True)
        instances = parser.AddModels(str(twin.sdf))
    except RuntimeError as exc:
        raise ModelError(f"twin {twin.name!r}: Drake cannot parse '{twin.sdf}': {exc}") from None
    if len(instances) != 1:
        raise ModelError(f"twin {twin.name!r}: '{twin.sdf}' holds {len(instances)} models, expected one")
    (instance,) = instances
    bodies = plant.GetBodyIndices(instance)
    if len(bodies) != 1:
        raise ModelError(f"twin {twin.name!r}: '{twin.sdf}' has {len(bodies)} links, expected one ({SDF_LINK_NAME!r})")
    body = plant.get_body(bodies[0])
    if twin.fixed:
        plant.WeldFrames(plant.world_frame(), body.body_frame(), RigidTransform(twin.X_WO))
    return body


def _set_relaxation_time(plant, scene_graph, tau: float) -> None:
    from pydrake.geometry import ProximityProperties, Role, RoleAssign

    inspector = scene_graph.model_inspector()
    for gid in inspector.GetAllGeometryIds(Role.kProximity):
        props = inspector.GetProximityProperties(gid)
        if props.HasProperty("material", "relaxation_time"):
            continue
        new = ProximityProperties(props)
        new.AddProperty("material", "relaxation_time", float(tau))
        scene_graph.AssignRole(plant.get_source_id(), gid, new, RoleAssign.kReplace)


def build_scene(spec: SceneSpec) -> PlanningScene:
    """Build the planning diagram and its one context (130-270 ms; do it once)."""
    from pydrake.geometry import Role

    from drake_twin.sim.render import add_vtk_renderer
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    start = time.perf_counter()
    s = spec.settings
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=s.time_step, contact_model=s.contact_model,
                             discrete_contact_approximation="sap"), builder)
    add_vtk_renderer(scene_graph, RENDERER)

    robot_config = robot = None
    if spec.robot is not None:
        from drake_twin.sim.robot import add_robot, load_robot_config

        robot_config = load_robot_config(spec.robot.name)
        robot = add_robot(plant, robot_config, RigidTransform(np.asarray(spec.robot.X_WB, dtype=float)))
        # The arm is placed kinematically (IK configuration) and is filtered out of
        # contact while the twins settle: no gravity on it, so it stays put.
        plant.mutable_gravity_field().set_enabled(robot.model_instance, False)
    _add_table(plant, spec.table, s.table_hydroelastic, s.table_modulus)
    parser = Parser(plant)
    bodies = {t.name: _add_twin(plant, parser, t) for t in spec.twins}
    _set_relaxation_time(plant, scene_graph, s.relaxation_time)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)

    owner = {int(plant.world_body().index()): "table"}
    owner.update({int(b.index()): n for n, b in bodies.items()})
    if robot is not None:
        owner.update({int(i): "robot" for i in plant.GetBodyIndices(robot.model_instance)})
    inspector = scene_graph.model_inspector()
    proximity = {gid: inspector.GetProximityProperties(gid) for gid in inspector.GetAllGeometryIds(Role.kProximity)}
    scene = PlanningScene(
        spec=spec, diagram=diagram, plant=plant, scene_graph=scene_graph, context=context,
        plant_context=plant_context, sg_context=sg_context, simulator=simulator, bodies=bodies,
        default_mass={n: b.default_mass() for n, b in bodies.items()}, robot_config=robot_config, robot=robot,
        body_owner=owner, build_seconds=0.0, default_proximity=proximity,
    )
    scene.build_seconds = time.perf_counter() - start
    log.debug("built planning scene with %d twins in %.3f s", len(bodies), scene.build_seconds)
    return scene
