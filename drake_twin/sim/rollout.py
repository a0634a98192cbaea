"""Contact rollouts of a candidate release in the planning scene.

:func:`rollout` puts the twins at their estimated poses and the manipulated twin at
the candidate release pose ``X_WO_release`` (zero velocity: the gripper opens),
the robot at its release configuration (or out of the way), rejects the candidate
if anything starts in penetration, and otherwise simulates until every twin is at
rest or the horizon ends. It reuses the scene's one diagram, context and
simulator: positions, velocities, time, masses and friction are reset each time.

Robot during the settle: it is placed kinematically and then filtered out of
contact (transiently, in the scene's context), as if it opened and retracted at
once; its pose still counts for the initial penetration check.

Perturbations (:class:`Perturbation`): pose noise on the release (6-D) and on the
free target twins (planar x, y, yaw: they stay on their support); mass scaled in
the plant context (``RigidBody.SetMass``); friction scaled in the SceneGraph
context (``SceneGraph.AssignRole(context, ..., RoleAssign.kReplace)``, which the
plant reads at every step; ~2 ms per geometry, only when the scale changes).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from drake_twin.errors import ConfigError
from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.sim.scene import PlanningScene

log = logging.getLogger(__name__)

__all__ = ["Perturbation", "PerturbationConfig", "Outcome", "Candidate", "CandidateResult",
           "sample_perturbations", "rollout", "evaluate_candidate"]


@dataclass(frozen=True)
class Perturbation:
    """One perturbed world: ``pose_noise`` = (position sigma m, rotation sigma rad)
    of the Gaussian pose noise drawn per rollout; ``friction_scale`` multiplies every
    twin's and the table's friction; ``mass_scale`` every twin's mass."""

    pose_noise: tuple[float, float] = (0.0, 0.0)
    friction_scale: float = 1.0
    mass_scale: float = 1.0

    def __post_init__(self):
        if len(self.pose_noise) != 2 or min(self.pose_noise) < 0:
            raise ConfigError(f"pose_noise must be (metres, radians) >= 0, got {self.pose_noise}")
        if not (self.friction_scale > 0 and self.mass_scale > 0):
            raise ConfigError(f"friction_scale and mass_scale must be positive, got "
                              f"{self.friction_scale}, {self.mass_scale}")


@dataclass(frozen=True)
class PerturbationConfig:
    """K perturbations per candidate: the first is nominal (``include_nominal``), the
    others draw friction and mass scales uniformly from the ranges and carry the pose
    noise sigmas (m, rad)."""

    count: int = 4
    include_nominal: bool = True
    position_sigma: float = 0.003
    rotation_sigma: float = 0.03
    friction_range: tuple[float, float] = (0.7, 1.3)
    mass_range: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self):
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")
        for name in ("friction_range", "mass_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {(lo, hi)}")
        if self.position_sigma < 0 or self.rotation_sigma < 0:
            raise ValueError("position_sigma and rotation_sigma must be >= 0")


def sample_perturbations(config: PerturbationConfig, rng: np.random.Generator) -> list[Perturbation]:
    out = [Perturbation()] if config.include_nominal else []
    while len(out) < config.count:
        out.append(Perturbation((config.position_sigma, config.rotation_sigma),
                                float(rng.uniform(*config.friction_range)), float(rng.uniform(*config.mass_range))))
    return out


@dataclass
class Outcome:
    """The end state of one rollout. ``X_WO`` final and ``X_WO_start`` initial
    ``(4, 4)`` poses of every twin; ``settle_time`` simulated s; ``at_rest`` whether
    every speed fell below the rest speed before the horizon; ``penetrations`` the
    initial overlaps deeper than the tolerance ``(name, name, depth m)``;
    ``fallen`` the twins that ended off the table; ``image`` the outcome camera's
    RGB ``(H, W, 3) uint8`` when a camera was given."""

    X_WO: dict[str, np.ndarray]
    X_WO_start: dict[str, np.ndarray]
    settle_time: float
    at_rest: bool
    started_in_penetration: bool
    penetrations: tuple[tuple[str, str, float], ...]
    fallen: tuple[str, ...]
    max_speed: float
    perturbation: Perturbation
    wall_seconds: float = 0.0
    image: np.ndarray | None = None

    @property
    def fell_off_table(self) -> bool:
        return bool(self.fallen)


@dataclass(frozen=True)
class Candidate:
    """A release to simulate: ``X_WO (4, 4)`` of the manipulated twin and the arm
    positions ``q_robot`` (radians, the robot config's arm joint order) or None."""

    X_WO: np.ndarray
    q_robot: np.ndarray | None = None


@dataclass
class CandidateResult:
    """K outcomes of one candidate; ``successes`` and ``label`` (their mean, the
    success fraction) are None when no judge was given."""

    index: int
    outcomes: list[Outcome]
    successes: list[float] | None = None
    label: float | None = None
    extra: dict = field(default_factory=dict)


def _noise_pose(X: np.ndarray, sigmas: tuple[float, float], rng, *, planar: bool) -> np.ndarray:
    sp, sr = sigmas
    if planar:
        dp = np.array([*rng.normal(0.0, sp, 2), 0.0])
        R = rotation_from_axis_angle([0.0, 0.0, 1.0], rng.normal(0.0, sr))
        X_new = X.copy()
        X_new[:3, :3] = R @ X[:3, :3]
        X_new[:3, 3] += dp
        return X_new
    axis = rng.standard_normal(3)
    return make_transform(rotation_from_axis_angle(axis, rng.normal(0.0, sr)), rng.normal(0.0, sp, 3)) @ X


def _set_friction(scene: PlanningScene, scale: float) -> None:
    if scale == scene.friction_scale:
        return
    from pydrake.geometry import ProximityProperties, RoleAssign
    from pydrake.multibody.plant import CoulombFriction

    robot = {"robot"}
    source = scene.plant.get_source_id()
    inspector = scene.scene_graph.model_inspector()
    for gid, props in scene.default_proximity.items():
        body = scene.plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        if scene.body_owner.get(int(body.index())) in robot:
            continue
        f = props.GetProperty("material", "coulomb_friction")
        new = ProximityProperties(props)
        new.UpdateProperty("material", "coulomb_friction",
                           CoulombFriction(f.static_friction() * scale, f.dynamic_friction() * scale))
        scene.scene_graph.AssignRole(scene.sg_context, source, gid, new, RoleAssign.kReplace)
    scene.friction_scale = scale


def _reset(scene: PlanningScene, X_WO_release: np.ndarray, q_robot, perturbation: Perturbation, rng) -> dict:
    from pydrake.math import RigidTransform

    plant, ctx = scene.plant, scene.plant_context
    scene.context.SetTime(0.0)
    noisy = perturbation.pose_noise != (0.0, 0.0)
    X_start = {}
    for twin in scene.spec.twins:
        body = scene.bodies[twin.name]
        if twin.manipulated:
            X = _noise_pose(X_WO_release, perturbation.pose_noise, rng, planar=False) if noisy else X_WO_release
        else:
            X = _noise_pose(twin.X_WO, perturbation.pose_noise, rng, planar=True) if noisy and not twin.fixed else twin.X_WO
        if not twin.fixed:
            plant.SetFreeBodyPose(ctx, body, RigidTransform(X))
        body.SetMass(ctx, scene.default_mass[twin.name] * perturbation.mass_scale)
        X_start[twin.name] = np.array(X)
    plant.SetVelocities(ctx, np.zeros(plant.num_velocities()))
    if scene.robot is not None:
        _place_robot(scene, q_robot)
    _set_friction(scene, perturbation.friction_scale)
    return X_start


def _place_robot(scene: PlanningScene, q_robot) -> None:
    from drake_twin.sim.robot import gripper_positions

    plant, cfg, handles = scene.plant, scene.robot_config, scene.robot
    q = plant.GetPositions(scene.plant_context).copy()
    arm = handles.arm_position_indices(plant)
    if q_robot is None:
        q[arm] = cfg.home_arm_positions
    else:
        q_robot = np.asarray(q_robot, dtype=float).reshape(-1)
        if q_robot.shape != arm.shape:
            raise ConfigError(f"q_robot has {q_robot.size} values, the arm has {arm.size} joints: {list(cfg.arm_joints)}")
        q[arm] = q_robot
    q[handles.gripper_position_indices(plant)] = gripper_positions(cfg, cfg.max_gripper_width)
    plant.SetPositions(scene.plant_context, q)


def _penetrations(scene: PlanningScene, check_robot: bool) -> list[tuple[str, str, float]]:
    """Initial overlaps deeper than the tolerance between a mover (the manipulated
    twin; the robot when placed) and anything else."""
    qo = scene.query_object()
    inspector = qo.inspector()
    plant = scene.plant
    movers = {scene.manipulated} | ({"robot"} if check_robot else set())
    welded = {int(b.index()) for b in plant.GetBodiesWeldedTo(plant.world_body())}
    out = []
    for pair in qo.ComputePointPairPenetration():
        if pair.depth <= scene.spec.settings.penetration_tolerance:
            continue
        bodies = [plant.GetBodyFromFrameId(inspector.GetFrameId(g)) for g in (pair.id_A, pair.id_B)]
        names = [scene.body_owner.get(int(b.index()), b.name()) for b in bodies]
        if not (set(names) & movers) or set(names) <= movers or names[0] == names[1]:
            continue
        if "table" in names and "robot" in names and any(int(b.index()) in welded for b in bodies):
            continue  # the robot base stands on the table
        out.append((names[0], names[1], float(pair.depth)))
    return out


def _robot_filter(scene: PlanningScene):
    from pydrake.geometry import CollisionFilterDeclaration, GeometrySet

    plant = scene.plant
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(scene.robot.model_instance)]
    robot_set = plant.CollectRegisteredGeometries(bodies)
    everything = GeometrySet(scene.scene_graph.model_inspector().GetAllGeometryIds())
    manager = scene.scene_graph.collision_filter_manager(scene.sg_context)
    return manager, manager.ApplyTransient(CollisionFilterDeclaration().ExcludeBetween(robot_set, everything))


def _settle(scene: PlanningScene) -> tuple[float, bool, float]:
    s = scene.spec.settings
    plant, ctx, sim = scene.plant, scene.plant_context, scene.simulator
    free = [b for n, b in scene.bodies.items() if not next(t for t in scene.spec.twins if t.name == n).fixed]
    sim.Initialize()
    calm, speed, t = 0, np.inf, 0.0
    while t < s.horizon - 1e-9:
        sim.AdvanceTo(min(t + s.check_interval, s.horizon))
        t = scene.context.get_time()
        speed = max((np.abs(plant.EvalBodySpatialVelocityInWorld(ctx, b).get_coeffs()).max() for b in free), default=0.0)
        calm = calm + 1 if speed < s.rest_speed else 0
        # two calm checks in a row: a bounce's apex is calm for one instant only
        if t >= s.min_settle_time and calm >= 2:
            return t, True, float(speed)
    return t, False, float(speed)


def _fallen(scene: PlanningScene, X_WO: dict[str, np.ndarray]) -> tuple[str, ...]:
    table, margin = scene.spec.table, scene.spec.settings.fell_margin
    half = np.asarray(table.size[:2]) / 2.0
    out = []
    for name, X in X_WO.items():
        off_xy = np.any(np.abs(X[:2, 3] - np.asarray(table.center_xy)) > half)
        if X[2, 3] < table.height - margin or off_xy:
            out.append(name)
    return tuple(out)


def rollout(scene: PlanningScene, X_WO_release: np.ndarray, *, q_robot: np.ndarray | None = None,
            perturbation: Perturbation | None = None, rng: np.random.Generator, camera=None) -> Outcome:
    """Simulate releasing the manipulated twin at ``X_WO_release (4, 4)``.

    ``q_robot``: arm positions (rad) at the release, or None (robot out of the way:
    home pose, not checked for penetration). ``rng`` draws the pose noise of
    ``perturbation``. ``camera``: an :class:`~drake_twin.sim.camera.OutcomeCamera`
    to render the final state. A candidate that starts in penetration is not
    simulated (``started_in_penetration``; final poses = initial poses)."""
    start = time.perf_counter()
    X_WO_release = np.asarray(X_WO_release, dtype=float)
    if X_WO_release.shape != (4, 4) or not np.all(np.isfinite(X_WO_release)):
        raise ConfigError(f"X_WO_release must be a finite 4x4 transform, got shape {X_WO_release.shape}")
    perturbation = perturbation or Perturbation()
    X_start = _reset(scene, X_WO_release, q_robot, perturbation, rng)
    scene.rollouts += 1
    penetrations = _penetrations(scene, check_robot=scene.robot is not None and q_robot is not None)
    if penetrations:
        t, at_rest, speed = 0.0, False, 0.0
    elif scene.robot is not None:
        manager, declaration = _robot_filter(scene)
        try:
            t, at_rest, speed = _settle(scene)
        finally:
            manager.RemoveDeclaration(declaration)
    else:
        t, at_rest, speed = _settle(scene)
    X_final = scene.twin_poses()
    image = camera.render(scene) if camera is not None else None
    return Outcome(X_WO=X_final, X_WO_start=X_start, settle_time=float(t), at_rest=at_rest,
                   started_in_penetration=bool(penetrations), penetrations=tuple(penetrations),
                   fallen=_fallen(scene, X_final), max_speed=speed, perturbation=perturbation,
                   wall_seconds=time.perf_counter() - start, image=image)


def evaluate_candidate(scene: PlanningScene, candidate: Candidate, *, index: int = 0,
                       perturbations: PerturbationConfig | Sequence[Perturbation] = PerturbationConfig(count=1),
                       rng: np.random.Generator, judge: Callable[[Outcome], float] | None = None,
                       camera=None) -> CandidateResult:
    """Roll out ``candidate`` once per perturbation (sampled from ``rng`` when a
    config is given). ``judge(outcome) -> bool | float in [0, 1]`` labels each
    outcome; one that started in penetration scores 0 without asking the judge."""
    if isinstance(perturbations, PerturbationConfig):
        perturbations = sample_perturbations(perturbations, rng)
    outcomes = [rollout(scene, candidate.X_WO, q_robot=candidate.q_robot, perturbation=p, rng=rng, camera=camera)
                for p in perturbations]
    if judge is None:
        return CandidateResult(index, outcomes)
    successes = [0.0 if o.started_in_penetration else float(judge(o)) for o in outcomes]
    return CandidateResult(index, outcomes, successes, float(np.mean(successes)))
