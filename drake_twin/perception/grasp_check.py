"""Did the grasp hold the object? Checked on the Episode observed after closing.

Geometric (:func:`check_grasp_geometric`): the finger opening ``gripper_width`` from
robot_state.yaml lies between the gripper's fully closed width (plus
``closed_margin``; fully closed = nothing between the pads) and the object's width
(plus ``width_margin``), and at least ``min_points`` observed points lie in the region
between the pads in the tool frame G (``|x| <= pad_width/2``, ``|y| < width/2``,
``|z| <= pad_depth/2``; G as in :mod:`~drake_twin.perception.grasps`), from the base
view and the wrist view when the Episode has one.

VLM (:func:`check_grasp_vlm`): the paper's question (``drake_twin.vlm.grasp_prompt``)
about the wrist image (the base image without one), answered yes / no.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_twin.episode import Episode
from drake_twin.errors import EpisodeError
from drake_twin.perception.grasps import GripperGeometry

__all__ = ["GraspCheckConfig", "GraspCheck", "check_grasp_geometric", "check_grasp_vlm", "points_between_pads"]


@dataclass(frozen=True)
class GraspCheckConfig:
    closed_margin: float = 0.003  # m above the fully closed width that still counts as closed
    width_margin: float = 0.01  # m the opening may exceed the object's width (compliance, estimate error)
    min_points: int = 20


@dataclass(frozen=True)
class GraspCheck:
    success: bool
    reason: str
    gripper_width: float | None = None
    points_between: int = 0


def points_between_pads(X_WG: np.ndarray, width: float, p_W: np.ndarray, gripper: GripperGeometry) -> int:
    """Number of points ``p_W (N, 3)`` in the region between the pads of a gripper at
    ``X_WG`` opened to ``width`` metres."""
    from drake_twin.geometry import invert, transform_points

    p_G = transform_points(invert(np.asarray(X_WG, dtype=float)), np.asarray(p_W, dtype=float).reshape(-1, 3))
    inside = ((np.abs(p_G[:, 0]) <= gripper.pad_width / 2) & (np.abs(p_G[:, 1]) < width / 2)
              & (np.abs(p_G[:, 2]) <= gripper.pad_depth / 2))
    return int(inside.sum())


def check_grasp_geometric(episode: Episode, object_width: float, gripper: GripperGeometry | None = None,
                          config: GraspCheckConfig | None = None) -> GraspCheck:
    """Geometric grasp check on the post-grasp ``episode`` (see the module docstring).
    ``object_width``: metres across the closing axis (the grasp's contact width)."""
    from drake_twin.perception.cloud import PerceptionError, world_cloud

    g = gripper or GripperGeometry()
    cfg = config or GraspCheckConfig()
    state = episode.robot_state
    if state is None or state.gripper_width is None or state.X_WG is None:
        raise EpisodeError(f"grasp check: Episode '{episode.path}' needs robot_state.yaml with gripper_width and X_WG")
    width = float(state.gripper_width)
    if width <= g.min_width + cfg.closed_margin:
        return GraspCheck(False, f"the gripper closed fully ({100 * width:.1f} cm): nothing between the fingers", width)
    if width > object_width + cfg.width_margin:
        return GraspCheck(False, f"the fingers stopped at {100 * width:.1f} cm, wider than the object "
                                 f"({100 * object_width:.1f} cm): not closed on it", width)
    count = 0
    for view in (episode.view, episode.gripper_view):
        if view is None:
            continue
        try:
            count += points_between_pads(state.X_WG, width, world_cloud(view, with_colors=False).p_W, g)
        except PerceptionError:
            continue  # a view without valid depth sees nothing
    if count < cfg.min_points:
        return GraspCheck(False, f"only {count} observed points between the pads (need {cfg.min_points})", width, count)
    return GraspCheck(True, f"opening {100 * width:.1f} cm and {count} points between the pads", width, count)


def check_grasp_vlm(episode: Episode, object_name: str, vlm) -> GraspCheck:
    """Ask ``vlm`` (anything with ``ask(prompt, images, schema=...)``) whether
    ``object_name`` is held, on the wrist image (or the base image without one)."""
    from drake_twin.vlm import YES_NO_SCHEMA, grasp_prompt, parse_yes_no

    view = episode.gripper_view or episode.view
    answer = vlm.ask(grasp_prompt(object_name), [view.color], schema=YES_NO_SCHEMA)
    held = parse_yes_no(answer)
    which = "wrist" if episode.gripper_view is not None else "base"
    return GraspCheck(held, f"the VLM answered {'yes' if held else 'no'} on the {which} image",
                      None if episode.robot_state is None else episode.robot_state.gripper_width)
