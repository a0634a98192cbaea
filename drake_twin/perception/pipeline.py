"""``perceive``: Episode + instruction → TaskSpec, grounded segments, clouds and
filtered grasps for the manipulated object; and the folder ``drake-twin perceive``
writes.

Steps: parse the instruction (rules), segment the base view (table plane +
clusters), ground every ref (:mod:`~drake_twin.perception.grounding`), propose grasps
on the manipulated object's cloud checked against the scene (antipodal sampler, or
AnyGrasp when configured), keep the top ``top_k`` and those with d(g) <= ``tau``
(the paper's instance filter), then those ``reachable_fn(X_WG)`` accepts when one
is given (the planner passes an IK check).

Output folder (written atomically)::

    taskspec.json   summary.json   summary.txt   grasps.json   grasps.png
    masks/<role>_<name>.png  (manipulated_banana.png, target0_basket.png)
    clouds/<role>_<name>.npy (N, 3) float32 world-frame points
"""

from __future__ import annotations

import logging
import pathlib
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from drake_twin.episode import Episode
from drake_twin.errors import AdapterUnavailableError, PlanningError
from drake_twin.perception.grasps import GraspConfig, GraspSet, gripper_boxes, instance_filter
from drake_twin.perception.grounding import Grounding, GroundingConfig
from drake_twin.perception.segment import SceneSegmentation, SegmenterConfig
from drake_twin.perception.taskspec import TaskSpec

__all__ = ["load_perceive_input", "AnyGraspConfig", "AnyGraspSource", "PerceptionConfig", "Perception", "perceive", "write_perception",
           "draw_grasps"]

log = logging.getLogger(__name__)

ReachableFn = Callable[[np.ndarray], bool]


@dataclass(frozen=True)
class AnyGraspConfig:
    """AnyGrasp SDK (graspnet/anygrasp_sdk): ``sdk_path`` holds the built ``gsnet``
    module, ``license_path`` the licence folder, ``checkpoint_path`` the weights."""

    sdk_path: pathlib.Path | None = None
    license_path: pathlib.Path | None = None
    checkpoint_path: pathlib.Path | None = None
    max_gripper_width: float = 0.085


_ANYGRASP_HINT = ("install the AnyGrasp SDK (https://github.com/graspnet/anygrasp_sdk: build its 'gsnet' module for "
                  "this Python), request a licence (its README: license_registration) and set "
                  "perception.anygrasp.sdk_path to the folder with gsnet*.so, license_path to the licence folder "
                  "and checkpoint_path to the .tar weights")


class AnyGraspSource:
    """Grasps from the AnyGrasp SDK. Raises :class:`AdapterUnavailableError` at
    construction when the SDK, licence or weights are missing."""

    def __init__(self, config: AnyGraspConfig):
        import importlib
        import sys

        for name in ("sdk_path", "license_path", "checkpoint_path"):
            path = getattr(config, name)
            if path is None or not pathlib.Path(path).exists():
                raise AdapterUnavailableError(f"AnyGrasp: {name} {'is not set' if path is None else f'{str(path)!r} does not exist'}; {_ANYGRASP_HINT}")
        sys.path.insert(0, str(config.sdk_path))
        try:
            gsnet = importlib.import_module("gsnet")
        except ImportError as exc:
            raise AdapterUnavailableError(f"AnyGrasp: cannot import 'gsnet' from {config.sdk_path} ({exc}); {_ANYGRASP_HINT}") from None
        finally:
            sys.path.remove(str(config.sdk_path))
        from types import SimpleNamespace

        cfgs = SimpleNamespace(checkpoint_path=str(config.checkpoint_path), max_gripper_width=config.max_gripper_width,
                               gripper_height=0.03, top_down_grasp=False, debug=False)
        self._net = gsnet.AnyGrasp(cfgs)
        self._net.load_net()
        self.config = config

    def propose(self, p_C: np.ndarray, rgb: np.ndarray, X_WC: np.ndarray) -> GraspSet:
        """Grasps on camera-frame points ``p_C (N, 3)`` with colours; returned in world.
        AnyGrasp's frame has x = approach, y = closing: our G (z approach, y closing)
        is ``R_AG = [-z_A, y_A, x_A]``."""
        lims = [*np.r_[p_C.min(axis=0), p_C.max(axis=0)][[0, 3, 1, 4, 2, 5]]]
        gg, _ = self._net.get_grasp(p_C.astype(np.float32), (rgb / 255.0).astype(np.float32), lims=lims)
        if gg is None or len(gg) == 0:
            return GraspSet.empty()
        R_CA = np.asarray(gg.rotation_matrices)
        R_AG = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
        X = np.tile(np.eye(4), (len(R_CA), 1, 1))
        X[:, :3, :3] = X_WC[:3, :3] @ R_CA @ R_AG
        X[:, :3, 3] = np.asarray(gg.translations) @ X_WC[:3, :3].T + X_WC[:3, 3]
        width = np.asarray(gg.widths, dtype=float)
        contacts = X[:, None, :3, 3] + np.stack([-1, 1])[None, :, None] * (width[:, None] / 2 * X[:, :3, 1])[:, None]
        return GraspSet(X, width, np.asarray(gg.scores, dtype=float), contacts, np.ones(len(X), bool)).ranked()


@dataclass(frozen=True)
class PerceptionConfig:
    segmenter: SegmenterConfig = field(default_factory=SegmenterConfig)
    grounding: GroundingConfig = field(default_factory=GroundingConfig)
    grasps: GraspConfig = field(default_factory=GraspConfig)
    grasp_source: Literal["antipodal", "anygrasp"] = "antipodal"
    anygrasp: AnyGraspConfig = field(default_factory=AnyGraspConfig)
    tau: float = 0.01  # m, instance filter: grasp centre within tau of the object cloud
    top_k: int = 1000
    picture_grasps: int = 5


@dataclass
class Perception:
    spec: TaskSpec
    segmentation: SceneSegmentation
    grounding: Grounding
    grasps: GraspSet  # ranked, filtered (and reachable when a reachable_fn was given)
    counts: dict[str, int]
    seconds: dict[str, float]
    episode: Episode


def perceive(episode: Episode, instruction: str | None = None, config: PerceptionConfig | None = None, *,
             rng: np.random.Generator, reachable_fn: ReachableFn | None = None,
             up_W: np.ndarray | None = (0.0, 0.0, 1.0), robot_mask_fn=None) -> Perception:
    """Perceive ``episode`` for ``instruction`` (default: the Episode's). ``up_W``: world
    up, ``None`` when the world is the camera frame (captures without extrinsics).
    Raises InstructionParseError, GroundingError, PerceptionError, PlanningError (no grasp)."""
    from drake_twin.perception.grounding import ground_taskspec
    from drake_twin.perception.parser import parse_instruction
    from drake_twin.perception.segment import segment_scene

    cfg = config or PerceptionConfig()
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    spec = parse_instruction(instruction if instruction is not None else episode.instruction)
    segmentation = segment_scene(episode.view, cfg.segmenter, rng=rng, robot_mask_fn=robot_mask_fn, up_W=up_W)
    seconds["segment"] = time.perf_counter() - t
    t = time.perf_counter()
    grounding = ground_taskspec(spec, segmentation.segments, X_WC=episode.camera.X_WC, config=cfg.grounding)
    seconds["ground"] = time.perf_counter() - t
    t = time.perf_counter()
    obj = grounding.manipulated.segment
    table = (segmentation.table.normal_W, segmentation.table.offset)
    if cfg.grasp_source == "anygrasp":
        from drake_twin.geometry import invert, transform_points
        from drake_twin.perception.cloud import world_cloud

        scene = world_cloud(episode.view, depth_range=cfg.segmenter.depth_range)
        source = AnyGraspSource(cfg.anygrasp)
        proposed = source.propose(transform_points(invert(episode.camera.X_WC), scene.p_W), scene.rgb, episode.camera.X_WC)
    else:
        from drake_twin.perception.cloud import world_cloud
        from drake_twin.perception.grasps import sample_antipodal_grasps

        scene = world_cloud(episode.view, depth_range=cfg.segmenter.depth_range, with_colors=False)
        proposed = sample_antipodal_grasps(obj.cloud.p_W, scene.p_W, cfg.grasps, rng=rng, up_W=table[0],
                                           p_WCamera=episode.camera.X_WC[:3, 3], centre_W=obj.descriptors.centre_W,
                                           table=table)
    filtered = instance_filter(proposed, obj.cloud.p_W, cfg.tau, top_k=cfg.top_k)
    counts = {"proposed": len(proposed), "filtered": len(filtered)}
    if reachable_fn is not None:
        ok = np.array([bool(reachable_fn(X)) for X in filtered.X_WG], dtype=bool)
        filtered = filtered.select(ok)
        counts["reachable"] = len(filtered)
    seconds["grasps"] = time.perf_counter() - t
    if len(filtered) == 0:
        stage = next(k for k in counts if counts[k] == 0)
        raise PlanningError(f"no grasp for '{spec.manipulated.describe()}' (segment {obj.id}): counts {counts}; "
                            f"the '{stage}' stage left none")
    log.info("perceive: %s; grasps %s in %.2f s", [o.key for o in grounding.objects], counts, sum(seconds.values()))
    return Perception(spec, segmentation, grounding, filtered, counts, seconds, episode)


REAL_SOURCES = ("m2t2", "6dof", "graspnet")


def load_perceive_input(source: str):
    """``(episode, up_W, robot_mask_fn)`` for an Episode folder or a real capture named
    ``m2t2:<scene>``, ``6dof:<name>`` or ``graspnet:example`` (``drake_twin.paths.data_dir()``).
    Captures without extrinsics have the camera as world: ``up_W`` is then None."""
    from drake_twin.episode import load_episode
    from drake_twin.errors import EpisodeError, choices

    kind, sep, name = str(source).partition(":")
    if not sep or pathlib.Path(source).exists():
        return load_episode(source), (0.0, 0.0, 1.0), None
    from drake_twin.perception import real_data

    if kind == "m2t2":
        capture = real_data.load_m2t2_scene(name)
        return capture.episode, (0.0, 0.0, 1.0), real_data.m2t2_robot_mask_fn(capture.episode.robot_state.X_WG)
    if kind == "6dof":
        return real_data.load_6dof_graspnet_capture(name).episode, None, None
    if kind == "graspnet":
        return real_data.load_graspnet_example().episode, None, None
    raise EpisodeError(f"unknown real capture kind {kind!r} in {source!r}. Valid choices: {choices(REAL_SOURCES)} "
                       "(or an Episode folder)")


def draw_grasps(image: np.ndarray, grasps: GraspSet, X_WC: np.ndarray, intrinsics, gripper, *, top: int = 5) -> np.ndarray:
    """RGB image with the gripper boxes of the ``top`` grasps projected (best in green,
    then yellow to red). Returns a new (H, W, 3) uint8 array."""
    import cv2

    from drake_twin.geometry import invert, transform_points

    out = np.ascontiguousarray(np.asarray(image, dtype=np.uint8).copy())
    K = np.array([[intrinsics.fx, 0, intrinsics.cx], [0, intrinsics.fy, intrinsics.cy], [0, 0, 1.0]])
    X_CW = invert(X_WC)
    n = min(top, len(grasps))
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)
    for rank in reversed(range(n)):
        X = grasps.X_WG[rank]
        boxes = gripper_boxes(np.minimum(grasps.width[rank:rank + 1] + 2 * gripper.open_clearance, gripper.max_width), gripper)[0]
        colour = (0, 255, 0) if rank == 0 else (255, int(220 * (1 - rank / max(n, 2))), 0)
        for box in boxes:
            c_G = box[corners, [0, 1, 2]]
            p_C = transform_points(X_CW @ X, c_G)
            if np.any(p_C[:, 2] <= 1e-3):
                continue
            uv = (p_C @ K.T)[:, :2] / p_C[:, 2:3]
            for a, b in edges:
                cv2.line(out, tuple(int(v) for v in uv[a]), tuple(int(v) for v in uv[b]), colour, 1, cv2.LINE_AA)
        p = (K @ transform_points(X_CW, X[None, :3, 3])[0])
        cv2.circle(out, (int(p[0] / p[2]), int(p[1] / p[2])), 3, colour, -1)
    return out


def write_perception(perception: Perception, out: str | pathlib.Path, config: PerceptionConfig | None = None) -> pathlib.Path:
    """Write the perceive folder (module docstring) atomically; returns its path."""
    import cv2

    from drake_twin.geometry import pose_to_dict
    from drake_twin.runtime.files import atomic_directory, atomic_write_json, atomic_write_text

    cfg = config or PerceptionConfig()
    out = pathlib.Path(out)
    ep, g = perception.episode, perception.grounding
    objects = []
    for o in g.objects:
        d = o.segment.descriptors
        objects.append({"key": o.key, "role": o.role, "ref": o.ref.describe(), "segment": o.segment.id,
                        "score": o.score, "colour": d.colour, "shape": d.shape,
                        "extents": [float(v) for v in d.extents], "centre_W": [float(v) for v in d.centre_W],
                        "points": len(o.segment.cloud)})
    grasps = perception.grasps
    grasp_rows = [{"rank": i, "score": float(grasps.score[i]), "width": float(grasps.width[i]),
                   "X_WG": pose_to_dict(grasps.X_WG[i]), "observed_pair": bool(grasps.observed_pair[i]),
                   "components": {k: float(v[i]) for k, v in grasps.components.items()}} for i in range(len(grasps))]
    summary = {"episode": str(ep.path) if ep.path else None, "instruction": perception.spec.instruction,
               "objects": objects, "grasp_counts": perception.counts, "seconds": perception.seconds,
               "ignored_words": list(g.ignored_words), "tau": cfg.tau, "top_k": cfg.top_k,
               "tool_frame": "G: origin between the pads, +z approach, +y closing axis"}
    with atomic_directory(out) as tmp:
        atomic_write_json(tmp / "taskspec.json", perception.spec.to_dict())
        atomic_write_json(tmp / "summary.json", summary)
        atomic_write_json(tmp / "grasps.json", {"format": "drake_twin.grasps", "version": 1,
                                                "object": g.manipulated.key, "grasps": grasp_rows})
        (tmp / "masks").mkdir()
        (tmp / "clouds").mkdir()
        for o in g.objects:
            cv2.imwrite(str(tmp / "masks" / f"{o.key}.png"), o.segment.mask.astype(np.uint8) * 255)
            np.save(tmp / "clouds" / f"{o.key}.npy", o.segment.cloud.p_W.astype(np.float32))
        picture = draw_grasps(ep.color, grasps, ep.camera.X_WC, ep.camera.intrinsics, cfg.grasps.gripper,
                              top=cfg.picture_grasps)
        for o in g.objects:
            contours, _ = cv2.findContours(o.segment.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(picture, contours, -1, (255, 0, 255) if o.role == "manipulated" else (0, 200, 255), 1)
        cv2.imwrite(str(tmp / "grasps.png"), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
        lines = [perception.spec.describe(), ""]
        lines += [f"{o['key']}: segment {o['segment']} ({o['colour']} {o['shape']}), score {o['score']:.2f}" for o in objects]
        lines += ["", f"grasps: {perception.counts}", *(f"  #{r['rank']}: score {r['score']:.3f}, width "
                                                        f"{100 * r['width']:.1f} cm" for r in grasp_rows[:5])]
        atomic_write_text(tmp / "summary.txt", "\n".join(lines) + "\n")
    return out
