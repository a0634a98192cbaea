"""A Meshcat review scene built from explicit inputs (numpy arrays + SDF paths).

What it shows, under these Meshcat paths:

- ``/observed/cloud``: the observed point cloud, world frame, with its colours;
- ``/scene/...``: the twins at their estimated poses and the robot, drawn by a
  ``MeshcatVisualizer`` of a kinematic MultibodyPlant (the manipulated twin is a free
  body so a recording can carry it; the others are welded);
- ``/candidates/<label>/<i>/release``: candidate ``i``'s release pose, a copy of the
  manipulated twin's visual geometry at low opacity coloured by its GP probability
  (:func:`probability_color`, red → yellow → green) and a small sphere at its origin;
  ``<label>`` is the judge's verdict (``success``, ``partial``, ``failure``,
  ``unreachable``), so the Meshcat tree toggles a whole class at once;
- ``/candidates/<label>/<i>/outcome``: the simulated outcome pose, hidden by default.

Meshcat is passed in (never global). Example (a notebook, no run folder)::

    meshcat = Meshcat()
    scene = build_review_scene(meshcat, [TwinView("cube", cube_sdf, X_WO, manipulated=True)],
                               p_W=cloud.p_W, rgb=cloud.rgb,
                               candidates=[CandidateView(0, X_WO_release, 0.8, "success")])
    record_plan(scene, plan)          # drake_twin.viz.recording
    scene.write_html("review.html")
"""

from __future__ import annotations

import logging
import os
import pathlib
import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from drake_twin.errors import DrakeTwinError, ModelError
from drake_twin.runtime.files import atomic_write_text

log = logging.getLogger(__name__)

__all__ = ["TwinView", "CandidateView", "ReviewScene", "probability_color", "label_name", "show_cloud",
           "build_review_scene", "set_robot", "VizError", "SCENE_PREFIX", "CLOUD_PATH", "CANDIDATES_PATH"]

SCENE_PREFIX = "/scene"
CLOUD_PATH = "/observed/cloud"
CANDIDATES_PATH = "/candidates"
_GHOST_ALPHA = 0.5  # candidate copies are see-through so overlapping ones stay readable
_UNKNOWN_RGB = (0.55, 0.55, 0.55)  # no GP probability (unreachable: never simulated)


class VizError(DrakeTwinError):
    """Bad input to a review scene (malformed arrays, missing twin, bad run folder)."""

    exit_code = 3


@dataclass(frozen=True)
class TwinView:
    """A twin to draw: its SDF (one model, one link = frame O) and ``X_WO (4, 4)``."""

    name: str
    sdf: pathlib.Path
    X_WO: np.ndarray
    manipulated: bool = False

    def __post_init__(self):
        object.__setattr__(self, "sdf", pathlib.Path(self.sdf))
        object.__setattr__(self, "X_WO", _pose(self.X_WO, f"twin {self.name!r}: X_WO"))
        if not self.sdf.is_file():
            raise VizError(f"twin {self.name!r}: SDF file '{self.sdf}' does not exist")


@dataclass(frozen=True)
class CandidateView:
    """One placement candidate: release pose ``X_WO (4, 4)`` of the manipulated twin,
    GP ``probability`` in [0, 1] (None: not ranked), judge ``label`` (a name, or the
    planner's fractional success in [0, 1], or None = not simulated / unreachable) and
    the simulated outcome pose ``X_WO_outcome`` (None when not simulated)."""

    index: int
    X_WO: np.ndarray
    probability: float | None = None
    label: str | float | None = None
    X_WO_outcome: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "X_WO", _pose(self.X_WO, f"candidate {self.index}: X_WO"))
        if self.X_WO_outcome is not None:
            object.__setattr__(self, "X_WO_outcome", _pose(self.X_WO_outcome, f"candidate {self.index}: X_WO_outcome"))
        p = self.probability
        if p is not None and not (np.isfinite(p) and 0.0 <= p <= 1.0):
            raise VizError(f"candidate {self.index}: probability must be in [0, 1] or None, got {p}")


@dataclass
class ReviewScene:
    """A built review scene. ``paths``: the Meshcat paths drawn (``cloud``, ``scene``,
    ``robot``, ``twin/<name>``, ``candidates``); ``candidate_paths``: index → ``/candidates/<label>/<i>``;
    ``recording_duration``: seconds of the published plan animation (None: none)."""

    meshcat: object
    diagram: object
    plant: object
    context: object
    plant_context: object
    visualizer: object
    robot: object | None  # RobotHandles
    robot_config: object | None
    twin_bodies: dict[str, object]
    manipulated: str | None
    paths: dict[str, str] = field(default_factory=dict)
    candidate_paths: dict[int, str] = field(default_factory=dict)
    recording_duration: float | None = None

    def publish(self) -> None:
        """Send the plant's current configuration to Meshcat."""
        self.diagram.ForcedPublish(self.context)

    def html(self) -> str:
        """The self-contained static page (meshcat.js inlined; works offline)."""
        return self.meshcat.StaticHtml()

    def write_html(self, path: str | pathlib.Path) -> pathlib.Path:
        path = atomic_write_text(path, self.html())
        os.chmod(path, 0o644)  # atomic writes create 0600 temp files; the page is meant to be shared
        return path


def _pose(X, where: str) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        raise VizError(f"{where} must be a finite 4x4 transform, got shape {X.shape}")
    return X


def probability_color(p: float | None) -> tuple[float, float, float]:
    """RGB in [0, 1] for a success probability: 0 red, 0.5 yellow, 1 green; None or NaN grey."""
    if p is None or not np.isfinite(p):
        return _UNKNOWN_RGB
    p = float(np.clip(p, 0.0, 1.0))
    return (min(1.0, 2.0 * (1.0 - p)), min(1.0, 2.0 * p), 0.0)


def label_name(label: str | float | None) -> str:
    """A Meshcat-safe label: the planner's fractional labels become ``success`` (1),
    ``failure`` (0) or ``partial``; None is ``unreachable``; names keep ``[A-Za-z0-9_-]``."""
    if label is None:
        return "unreachable"
    if isinstance(label, (int, float, np.floating)) and not isinstance(label, bool):
        return "success" if label >= 1.0 else "failure" if label <= 0.0 else "partial"
    name = re.sub(r"[^A-Za-z0-9_-]+", "_", str(label)).strip("_")
    return name or "unlabelled"


def show_cloud(meshcat, p_W: np.ndarray, rgb: np.ndarray | None = None, *, path: str = CLOUD_PATH,
               point_size: float = 0.004) -> str:
    """Draw ``p_W (N, 3)`` metres (world) with colours ``rgb (N, 3)`` uint8 (or grey)."""
    from pydrake.geometry import Rgba
    from pydrake.perception import BaseField, Fields, PointCloud

    p_W = np.asarray(p_W, dtype=float)
    if p_W.ndim != 2 or p_W.shape[1] != 3 or len(p_W) == 0:
        raise VizError(f"point cloud must be a non-empty (N, 3) array of metres, got shape {p_W.shape}")
    if rgb is not None and np.asarray(rgb).shape != p_W.shape:
        raise VizError(f"cloud colours must be (N, 3) like the points {p_W.shape}, got {np.asarray(rgb).shape}")
    keep = np.all(np.isfinite(p_W), axis=1)
    fields = BaseField.kXYZs | (BaseField.kRGBs if rgb is not None else 0)
    cloud = PointCloud(int(keep.sum()), Fields(fields))
    cloud.mutable_xyzs()[:] = p_W[keep].T.astype(np.float32)
    if rgb is not None:
        cloud.mutable_rgbs()[:] = np.asarray(rgb)[keep].T.astype(np.uint8)
    meshcat.SetObject(path, cloud, point_size, Rgba(0.6, 0.6, 0.6, 1.0))
    return path


def _add_plant(builder, twins: Sequence[TwinView], robot_config, X_WB):
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robot = None
    if robot_config is not None:
        from drake_twin.sim.robot import add_robot

        robot = add_robot(plant, robot_config, np.eye(4) if X_WB is None else _pose(X_WB, "robot X_WB"))
    bodies = {}
    for twin in twins:
        parser = Parser(plant, twin.name)
        try:
            instances = parser.AddModels(str(twin.sdf))
        except RuntimeError as exc:
            raise ModelError(f"twin {twin.name!r}: Drake cannot parse '{twin.sdf}': {exc}") from None
        links = [plant.get_body(b) for i in instances for b in plant.GetBodyIndices(i)]
        if len(links) != 1:
            raise ModelError(f"twin {twin.name!r}: '{twin.sdf}' has {len(links)} links, expected one")
        bodies[twin.name] = links[0]
        if not twin.manipulated:
            plant.WeldFrames(plant.world_frame(), links[0].body_frame(), RigidTransform(twin.X_WO))
    plant.Finalize()
    return plant, scene_graph, robot, bodies


def build_review_scene(meshcat, twins: Sequence[TwinView], *, robot: str | object | None = "kinova_gen3_lite",
                       X_WB: np.ndarray | None = None, q_arm: np.ndarray | None = None,
                       gripper_width: float | None = None, p_W: np.ndarray | None = None,
                       rgb: np.ndarray | None = None, candidates: Sequence[CandidateView] = (),
                       camera_target: np.ndarray | None = None) -> ReviewScene:
    """Draw the twins, the robot (a name or :class:`~drake_twin.sim.robot.RobotConfig`;
    None for none) at ``q_arm (n_arm,)`` rad (home by default) with the gripper at
    ``gripper_width`` m, the cloud ``p_W``/``rgb`` and the candidates into ``meshcat``.
    ``X_WB (4, 4)``: robot base in world (identity by default)."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import DiagramBuilder

    if meshcat is None:
        raise VizError("build_review_scene needs a pydrake.geometry.Meshcat to draw into (got None)")
    twins = list(twins)
    names = [t.name for t in twins]
    if len(set(names)) != len(names):
        raise VizError(f"twin names must be unique, got {names}")
    manipulated = [t.name for t in twins if t.manipulated]
    if len(manipulated) > 1:
        raise VizError(f"at most one twin can be manipulated, got {manipulated}")
    if candidates and not manipulated:
        raise VizError(f"candidates need a manipulated twin to draw; twins: {names}")
    robot_config = robot
    if isinstance(robot, str):
        from drake_twin.sim.robot import load_robot_config

        robot_config = load_robot_config(robot)

    builder = DiagramBuilder()
    plant, scene_graph, handles, bodies = _add_plant(builder, twins, robot_config, X_WB)
    params = MeshcatVisualizerParams()
    params.prefix = SCENE_PREFIX
    params.role = Role.kIllustration
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    scene = ReviewScene(meshcat, diagram, plant, context, plant_context, visualizer, handles, robot_config,
                        bodies, manipulated[0] if manipulated else None, paths={"scene": SCENE_PREFIX})
    for name, b in bodies.items():
        scene.paths[f"twin/{name}"] = f"{SCENE_PREFIX}/{plant.GetModelInstanceName(b.model_instance()).replace('::', '/')}"
    if handles is not None:
        scene.paths["robot"] = f"{SCENE_PREFIX}/{plant.GetModelInstanceName(handles.model_instance).replace('::', '/')}"
    for t in twins:
        if t.manipulated:
            plant.SetFreeBodyPose(plant_context, bodies[t.name], RigidTransform(t.X_WO))
    if handles is not None:
        set_robot(scene, robot_config.home_arm_positions if q_arm is None else q_arm,
                  robot_config.home_gripper_width if gripper_width is None else gripper_width)
    diagram.ForcedPublish(context)
    if p_W is not None:
        scene.paths["cloud"] = show_cloud(meshcat, p_W, rgb)
    if candidates:
        _show_candidates(scene, scene_graph, candidates)
        scene.paths["candidates"] = CANDIDATES_PATH
    target = (np.asarray(camera_target, dtype=float) if camera_target is not None
              else np.mean([t.X_WO[:3, 3] for t in twins], axis=0) if twins else np.zeros(3))
    meshcat.SetCameraPose(target + np.array([0.8, -0.6, 0.55]), target)
    return scene


def set_robot(scene: ReviewScene, q_arm: np.ndarray, gripper_width: float | None = None) -> None:
    """Set the arm to ``q_arm (n_arm,)`` rad (config order) and the gripper to ``gripper_width`` m."""
    from drake_twin.sim.robot import gripper_positions

    plant, ctx, handles, cfg = scene.plant, scene.plant_context, scene.robot, scene.robot_config
    q_arm = np.asarray(q_arm, dtype=float).reshape(-1)
    if q_arm.shape != (len(cfg.arm_joints),):
        raise VizError(f"robot '{cfg.name}' has {len(cfg.arm_joints)} arm joints {list(cfg.arm_joints)}, got {q_arm.shape[0]} values")
    q = plant.GetPositions(ctx)
    q[handles.arm_position_indices(plant)] = q_arm
    if gripper_width is not None:
        q[handles.gripper_position_indices(plant)] = gripper_positions(cfg, gripper_width)
    plant.SetPositions(ctx, q)


def _light_shape(shape):
    """A mesh's convex hull as a TriangleSurfaceMesh (every Meshcat copy of a Mesh resends
    the whole file: 48 candidates of a real twin made a 45 MB page); primitives as they are."""
    from pydrake.geometry import Mesh, SurfaceTriangle, TriangleSurfaceMesh

    if not isinstance(shape, Mesh) or not shape.source().is_path():
        return shape
    import trimesh

    hull = trimesh.load(str(shape.source().path()), force="mesh").convex_hull
    vertices = np.asarray(hull.vertices, dtype=float) * np.asarray(shape.scale3())
    return TriangleSurfaceMesh([SurfaceTriangle(*map(int, f)) for f in hull.faces], vertices)


def _show_candidates(scene: ReviewScene, scene_graph, candidates: Sequence[CandidateView]) -> None:
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform

    inspector = scene_graph.model_inspector()
    body = scene.twin_bodies[scene.manipulated]
    geometries = [(_light_shape(inspector.GetShape(g)), inspector.GetPoseInFrame(g))
                  for g in scene.plant.GetVisualGeometriesForBody(body)
                  if inspector.GetIllustrationProperties(g) is not None]
    meshcat = scene.meshcat
    meshcat.Delete(CANDIDATES_PATH)
    for c in candidates:
        base = f"{CANDIDATES_PATH}/{label_name(c.label)}/{c.index:03d}"
        r, g, b = probability_color(c.probability)
        for part, X, alpha in (("release", c.X_WO, _GHOST_ALPHA), ("outcome", c.X_WO_outcome, 0.6)):
            if X is None:
                continue
            path = f"{base}/{part}"
            for k, (shape, X_BG) in enumerate(geometries):
                meshcat.SetObject(f"{path}/geometry_{k}", shape, Rgba(r, g, b, alpha))
                meshcat.SetTransform(f"{path}/geometry_{k}", X_BG)
            meshcat.SetObject(f"{path}/origin", Sphere(0.006), Rgba(r, g, b, 1.0))
            meshcat.SetTransform(path, RigidTransform(X))
        if c.X_WO_outcome is not None:
            meshcat.SetProperty(f"{base}/outcome", "visible", False)
        scene.candidate_paths[c.index] = base
    log.debug("drew %d candidates under %s", len(candidates), CANDIDATES_PATH)

