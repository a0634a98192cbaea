"""World scenarios: the true objects, physics, table, robot, cameras, sensor noise,
instruction and ground-truth success condition of one task, loaded from YAML.

A scenario is the *truth*; the planner never sees it. Object poses are either fixed
or sampled per seed (:func:`sample_object_poses`), so one scenario file gives a
family of trials. World frame W: origin on the table top below the robot base,
+z up, +x away from the robot towards the base camera.

Example::

    instruction: put the yellow cube in the white box
    objects:
      yellow_cube: {pose_range: {x: [0.30, 0.42], y: [-0.15, 0.0], yaw: [-3.14, 3.14]}}
      white_box: {library: white_box, pose: {xyz: [0.38, 0.15, 0.0]}}
    success: {inside: [yellow_cube, white_box]}
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drake_twin.config import from_dict, read_yaml
from drake_twin.errors import ConfigError, ScenarioError, choices
from drake_twin.geometry import make_transform, pose_from_dict, rotation_from_rpy
from drake_twin.paths import REPO_ROOT

__all__ = [
    "PoseRange", "PhysicsOverride", "ObjectSpec", "TableSpec", "RobotSpec", "BaseCameraSpec",
    "WristCameraSpec", "CamerasSpec", "NoiseSpec", "SimSpec", "Scenario", "load_scenario",
    "scenarios_dir", "list_scenarios", "sample_object_poses",
]



@dataclass(frozen=True)
class PoseRange:
    """Uniform pose range: ``x``, ``y`` (m, world), ``yaw`` (rad). ``z`` (m) fixed, or
    ``None`` to rest the object on the table; ``rpy`` (rad) fixed roll/pitch (its yaw
    entry is added to the sampled yaw)."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] = (-math.pi, math.pi)
    z: float | None = None
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("x", "y", "yaw"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"pose_range.{name} must be [low, high] with low <= high, got [{lo}, {hi}]")


@dataclass(frozen=True)
class PhysicsOverride:
    """True physics that replaces the library values (kg, dimensionless friction)."""

    mass: float | None = None
    static_friction: float | None = None
    dynamic_friction: float | None = None
    hydroelastic_modulus: float | None = None

    def __post_init__(self):
        if self.mass is not None and not self.mass > 0:
            raise ValueError(f"physics.mass must be positive (kg), got {self.mass}")
        for name in ("static_friction", "dynamic_friction"):
            v = getattr(self, name)
            if v is not None and not v >= 0:
                raise ValueError(f"physics.{name} must be >= 0, got {v}")


@dataclass(frozen=True)
class ObjectSpec:
    """One object: a library name (default: the scenario key) or a ``mesh`` OBJ path
    (metres, object frame at the bottom-face centre, +z up); a fixed ``pose``
    ({xyz, rpy|wxyz}) or a ``pose_range``; true ``physics`` overrides."""

    library: str | None = None
    mesh: pathlib.Path | None = None
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    pose: dict[str, Any] | None = None
    pose_range: PoseRange | None = None
    physics: PhysicsOverride = field(default_factory=PhysicsOverride)

    def __post_init__(self):
        if self.library is not None and self.mesh is not None:
            raise ValueError("give either 'library' or 'mesh', not both")
        if (self.pose is None) == (self.pose_range is None):
            raise ValueError("give exactly one of 'pose' or 'pose_range'")
        if self.mesh is not None and self.physics.mass is None:
            raise ValueError("a 'mesh' object needs physics.mass (kg)")


@dataclass(frozen=True)
class TableSpec:
    """Box table: ``size`` (x, y, thickness) m, top surface at z = ``height`` m,
    centred at ``center_xy``; Coulomb friction."""

    size: tuple[float, float, float] = (1.0, 1.2, 0.05)
    height: float = 0.0
    center_xy: tuple[float, float] = (0.35, 0.0)
    static_friction: float = 0.6
    dynamic_friction: float = 0.5
    rgba: tuple[float, float, float, float] = (0.78, 0.76, 0.72, 1.0)  # light laminate

    def __post_init__(self):
        if min(self.size) <= 0:
            raise ValueError(f"table.size must be positive (m), got {list(self.size)}")


@dataclass(frozen=True)
class RobotSpec:
    """Robot config name (``drake_twin.sim.robot.load_robot_config``) and base pose."""

    config: str = "kinova_gen3_lite"
    base_pose: dict[str, Any] = field(default_factory=lambda: {"xyz": [0.0, 0.0, 0.0]})
    q: dict[str, float] | None = None  # initial arm joints (rad); None = the config's home


@dataclass(frozen=True)
class BaseCameraSpec:
    """The base RGB-D camera (RealSense D405-like), aimed at ``target`` from
    ``distance`` m at ``azimuth_deg`` (0 = on +x looking back at the robot) and
    ``elevation_deg`` above the horizontal."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 58.0
    target: tuple[float, float, float] = (0.30, 0.0, 0.05)
    distance: float = 0.75
    azimuth_deg: float = 0.0
    elevation_deg: float = 25.0
    near: float = 0.05
    far: float = 3.0


@dataclass(frozen=True)
class WristCameraSpec:
    """Wrist camera rigidly on the tool frame: pose ``X_GC`` ({xyz, rpy|wxyz})."""

    width: int = 640
    height: int = 480
    fov_y_deg: float = 58.0
    # Beside the wrist, 7.5 cm off the closing axis, tilted 0.3 rad towards the fingers.
    X_GC: dict[str, Any] = field(default_factory=lambda: {"xyz": [0.0, 0.075, -0.07], "rpy": [0.3, 0.0, 0.0]})
    near: float = 0.03
    far: float = 2.0


@dataclass(frozen=True)
class CamerasSpec:
    base: BaseCameraSpec = field(default_factory=BaseCameraSpec)
    wrist: WristCameraSpec | None = field(default_factory=WristCameraSpec)


@dataclass(frozen=True)
class NoiseSpec:
    """Sensor noise. Depth: Gaussian with ``sigma(z) = depth_sigma_a + depth_sigma_b z^2``
    (m); pixels next to a depth jump > ``edge_jump`` m drop out with probability
    ``edge_dropout``; ``hole_fraction`` of pixels start holes of ``hole_radius_px``;
    no return outside [``min_range``, ``max_range``] m. Colour: Gaussian, ``color_sigma``
    in 0-255 units."""

    enabled: bool = True
    depth_sigma_a: float = 0.0005
    depth_sigma_b: float = 0.002
    edge_jump: float = 0.02
    edge_dropout: float = 0.5
    hole_fraction: float = 0.0005
    hole_radius_px: int = 2
    min_range: float = 0.07
    max_range: float = 1.5
    color_sigma: float = 2.0
    grasp_position_sigma: float = 0.001  # m, execution noise on the held object's pose
    grasp_rotation_sigma: float = 0.01  # rad

    def __post_init__(self):
        if self.depth_sigma_a < 0 or self.depth_sigma_b < 0 or self.color_sigma < 0:
            raise ValueError("noise sigmas must be >= 0")
        if not 0 <= self.edge_dropout <= 1 or not 0 <= self.hole_fraction <= 1:
            raise ValueError("noise.edge_dropout and noise.hole_fraction are probabilities in [0, 1]")


@dataclass(frozen=True)
class SimSpec:
    """Contact simulation of the world: discrete step (s), settle horizon (s), speed (m/s
    or rad/s) below which everything counts as at rest."""

    time_step: float = 0.002  # 4 ms let a thin-walled 80 g box blow up; 2 ms settles in 0.25 s
    settle_horizon: float = 3.0
    rest_speed: float = 0.01


@dataclass(frozen=True)
class Scenario:
    instruction: str
    objects: dict[str, ObjectSpec]
    success: Any
    table: TableSpec = field(default_factory=TableSpec)
    robot: RobotSpec | None = field(default_factory=RobotSpec)
    cameras: CamerasSpec = field(default_factory=CamerasSpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    sim: SimSpec = field(default_factory=SimSpec)
    name: str = "scenario"
    description: str = ""
    min_separation: float = 0.01  # m between sampled footprints

    def __post_init__(self):
        if not self.instruction.strip():
            raise ValueError("instruction must not be empty")
        if not self.objects:
            raise ValueError("a scenario needs at least one object")
        from drake_twin.predicates import validate_condition

        try:
            validate_condition(self.success, set(self.objects) | {"table"})
        except ConfigError as exc:
            raise ValueError(str(exc)) from None


def scenarios_dir() -> pathlib.Path:
    return REPO_ROOT / "scenarios"


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def load_scenario(source: str | pathlib.Path | dict) -> Scenario:
    """Load a scenario from a built-in name (``scenarios/<name>.yaml``), a YAML path,
    inline YAML or a dict. Raises :class:`ScenarioError` naming the problem."""
    name = "scenario"
    base = pathlib.Path.cwd()
    if isinstance(source, dict):
        data = source
    else:
        text = str(source)
        path = pathlib.Path(text)
        if "\n" not in text and not path.suffix and (scenarios_dir() / f"{text}.yaml").is_file():
            path = scenarios_dir() / f"{text}.yaml"
        if "\n" not in text and (path.suffix in (".yaml", ".yml") or path.is_file()):
            if not path.is_file():
                raise ScenarioError(f"scenario '{text}' is neither a file nor a built-in scenario. Built-in: {choices(list_scenarios())}")
            name, base = path.stem, path.parent
        elif "\n" not in text and ":" not in text:
            raise ScenarioError(f"unknown scenario '{text}'. Built-in: {choices(list_scenarios())}")
        try:
            data = read_yaml(path if name != "scenario" else text, what="scenario")
        except ConfigError as exc:
            raise ScenarioError(str(exc)) from None
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario must be a mapping, got {type(data).__name__}")
    data = dict(data)
    data.setdefault("name", name)
    if "success" in data:
        data["success"] = _yaml_on_key(data["success"])
    try:
        scenario = from_dict(Scenario, data)
    except ConfigError as exc:
        raise ScenarioError(f"scenario '{data['name']}': {exc}") from None
    # Relative mesh paths are relative to the scenario file.
    objects = {}
    for key, spec in scenario.objects.items():
        if spec.mesh is not None and not spec.mesh.is_absolute():
            spec = _replace(spec, mesh=(base / spec.mesh).resolve())
        if spec.mesh is not None and not spec.mesh.is_file():
            raise ScenarioError(f"scenario '{scenario.name}': objects.{key}.mesh '{spec.mesh}' does not exist")
        if spec.pose is not None:
            try:
                pose_from_dict(spec.pose, where=f"objects.{key}.pose")
            except Exception as exc:
                raise ScenarioError(f"scenario '{scenario.name}': {exc}") from None
        objects[key] = spec
    return _replace(scenario, objects=objects)


def _yaml_on_key(cond: Any) -> Any:
    """YAML 1.1 reads an unquoted ``on:`` key as ``True``; give the predicate its name back."""
    if isinstance(cond, dict):
        return {("on" if k is True else k): _yaml_on_key(v) for k, v in cond.items()}
    if isinstance(cond, list):
        return [_yaml_on_key(v) for v in cond]
    return cond


def _replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)


def sample_object_poses(scenario: Scenario, vertices_O: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """True poses ``X_WO`` of every object for ``seed``: fixed poses as given, ranged
    poses sampled with ``np.random.default_rng(seed)`` in file order, rejecting any
    whose footprint circle overlaps one already placed. ``vertices_O`` gives each
    object's points (N, 3) in its frame, used for footprints and resting height."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ScenarioError(f"seed must be an integer, got {seed!r} ({type(seed).__name__})")
    rng = np.random.default_rng(int(seed))
    top = scenario.table.height
    poses: dict[str, np.ndarray] = {}
    placed: list[tuple[np.ndarray, float]] = []
    order = sorted(scenario.objects, key=lambda k: scenario.objects[k].pose is None)  # fixed first
    for key in order:
        spec = scenario.objects[key]
        pts = np.asarray(vertices_O[key], dtype=float)
        radius = float(np.max(np.linalg.norm(pts[:, :2], axis=1)))
        if spec.pose is not None:
            X = pose_from_dict(spec.pose, where=f"objects.{key}.pose")
            poses[key] = X
            placed.append((X[:2, 3], radius))
            continue
        r = spec.pose_range
        for _attempt in range(200):
            x, y = rng.uniform(*r.x), rng.uniform(*r.y)
            yaw = rng.uniform(*r.yaw)
            R = rotation_from_rpy((r.rpy[0], r.rpy[1], r.rpy[2] + yaw))
            if all(np.linalg.norm(np.array([x, y]) - c) >= radius + rc + scenario.min_separation for c, rc in placed):
                break
        else:
            raise ScenarioError(
                f"scenario '{scenario.name}': could not place '{key}' without overlap in 200 tries; "
                f"widen objects.{key}.pose_range or move the other objects"
            )
        z = r.z if r.z is not None else top - float(np.min((pts @ R.T)[:, 2])) + 0.0005
        poses[key] = make_transform(R, [x, y, z])
        placed.append((np.array([x, y]), radius))
    return {k: poses[k] for k in scenario.objects}
