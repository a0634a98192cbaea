"""From an Episode to the task objects the planner builds twins of (uses perception).

Grasp phase: :func:`drake_twin.perception.perceive` (parse, segment, ground, grasps).
Place phase: the held object hangs in the gripper, above the table, where the
table-top segmenter does not look; the targets are segmented and grounded as usual
(with the gripper masked out), and the held object's mask comes from
:func:`drake_twin.perception.held.observe_held_object` (depth points near the tool
frame that are not the gripper): planning parses no images itself.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from drake_twin.errors import GroundingError, PlanningError

__all__ = ["TaskObject", "Observed", "observe_grasp_phase", "observe_place_phase", "label_of"]

log = logging.getLogger(__name__)


@dataclass
class TaskObject:
    """``key``: file-safe name (``manipulated_cube``); ``role``: manipulated / target;
    ``label``: the words a mesh source sees; ``mask (H, W)`` bool; ``support_height``
    (m): the plane its twin's fit rests it on, when not the table (a held object)."""

    key: str
    role: str
    label: str
    mask: np.ndarray
    words: tuple[str, ...] = ()
    support_height: float | None = None


@dataclass
class Observed:
    spec: object  # TaskSpec
    objects: list[TaskObject]
    table_height: float
    grasps: dict | None = None  # X_WG (M, 4, 4), width (M,), score (M,) in perception's G (+y closing)


def label_of(ref) -> tuple[str, tuple[str, ...]]:
    words = tuple(w for w in (ref.colour, *ref.attributes, ref.name) if w)
    return " ".join(words), words


def _obstacles(segments, used: set[int]) -> list[TaskObject]:
    """The segments no task object was grounded to, as ``obstacle`` objects: the
    planning scene holds them (welded, fitted twins) so trajectories avoid them."""
    out = []
    for s in segments:
        if s.id in used:
            continue
        colour = s.descriptors.colour if s.descriptors is not None else "unknown"
        out.append(TaskObject(f"obstacle{s.id}_{colour}", "obstacle", f"{colour} object", s.mask.astype(bool),
                              (colour, "object")))
    return out


def observe_grasp_phase(episode, perception_config, rng, *, robot_mask_fn=None, obstacles: bool = True) -> Observed:
    """``robot_mask_fn(p_W) -> bool``: the robot's points, kept out of the segments
    (:func:`drake_twin.perception.held.robot_mask_fn`); ``obstacles``: the other
    segments become ``obstacle`` objects."""
    from drake_twin.perception.pipeline import perceive

    p = perceive(episode, config=perception_config, rng=rng, robot_mask_fn=robot_mask_fn)
    objects = []
    for o in p.grounding.objects:
        label, words = label_of(o.ref)
        objects.append(TaskObject(o.key, o.role, label, o.segment.mask.astype(bool), words))
    if obstacles:
        objects += _obstacles(p.segmentation.segments, {o.segment.id for o in p.grounding.objects})
    g = p.grasps
    grasps = {"X_WG": np.asarray(g.X_WG), "width": np.asarray(g.width), "score": np.asarray(g.score)}
    return Observed(p.spec, objects, float(-p.segmentation.table.offset), grasps)


def observe_place_phase(episode, perception_config, rng, *, held_radius: float = 0.12, robot_mask_fn=None,
                        obstacles: bool = True) -> Observed:
    """``robot_mask_fn``, ``obstacles``: as for :func:`observe_grasp_phase` (default mask:
    the wrist alone)."""
    from scipy.optimize import linear_sum_assignment

    from drake_twin.perception.grounding import score_refs
    from drake_twin.perception.held import wrist_capsule_fn
    from drake_twin.perception.parser import parse_instruction
    from drake_twin.perception.segment import segment_scene

    state = episode.robot_state
    if state is None or state.X_WG is None:
        raise PlanningError("the place phase needs robot_state.yaml with X_WG (the held object is found near the tool)")
    spec = parse_instruction(episode.instruction)
    X_WG = np.asarray(state.X_WG, dtype=float)
    seg = segment_scene(episode.view, perception_config.segmenter, rng=rng,
                        robot_mask_fn=robot_mask_fn or wrist_capsule_fn(X_WG))
    scores = score_refs(list(spec.targets), seg.segments, X_WC=episode.camera.X_WC, config=perception_config.grounding)
    if np.any(scores.max(axis=1) <= 0):
        bad = [spec.targets[i].describe() for i in np.flatnonzero(scores.max(axis=1) <= 0)]
        raise GroundingError(f"no segment matches target(s) {bad} in the place-phase view "
                             f"({len(seg.segments)} segments)")
    rows, cols = linear_sum_assignment(-np.log(np.maximum(scores, 1e-300)))
    objects = []
    for r, c in zip(rows, cols):
        label, words = label_of(spec.targets[r])
        key = f"target{r}_{'_'.join(words[-1:])}"
        objects.append(TaskObject(key, "target", label, seg.segments[c].mask.astype(bool), words))
    if obstacles:
        objects += _obstacles(seg.segments, {seg.segments[c].id for c in cols})

    # the held object (image work: drake_twin.perception.held)
    from drake_twin.perception.cloud import PerceptionError
    from drake_twin.perception.held import held_support_height, observe_held_object
    from drake_twin.twin.builder import TwinConfig, gripper_exclude_fn

    try:
        on_table = np.zeros(episode.depth.shape, bool)
        for s in seg.segments:
            on_table |= s.mask
        mask = observe_held_object(episode.view, X_WG, table_height=float(-seg.table.offset), held_radius=held_radius,
                                   exclude_fn=gripper_exclude_fn(X_WG, state.gripper_width, TwinConfig()),
                                   exclude_mask=on_table)
    except PerceptionError as exc:
        raise PlanningError(str(exc)) from None
    label, words = label_of(spec.manipulated)
    objects.insert(0, TaskObject(f"manipulated_{words[-1]}", "manipulated", label, mask, words,
                                 support_height=held_support_height(episode.view, mask)))
    return Observed(spec, objects, float(-seg.table.offset), None)
