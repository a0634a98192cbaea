"""The grasp phase's run folder as a prior for the place phase (``plan(previous_run=...)``).

The held object's twin is re-aligned from the post-grasp view, where the gripper
occludes it; a symmetric object (the blue cup) can then come out end-to-end
flipped. With the grasp run folder the place phase instead *predicts* the twin's
pose in the gripper, ``X_GO = inv(X_WG_grasp) @ X_WO_twin`` (the grasp plan's tool
pose, the grasp-phase twin), and only refines it locally (ICP of the current,
gripper-free cloud onto the twin's surface, started at ``X_WG_now @ X_GO``): a
refinement that moves the twin more than ``max_move`` / ``max_turn`` is refused
and the prediction kept. Targets (and obstacles) don't move: their grasp-phase
twins are reused.
"""

from __future__ import annotations

import hashlib
import logging
import pathlib
from dataclasses import dataclass

import numpy as np

from drake_twin.errors import PlanningError
from drake_twin.geometry import invert, pose_from_dict, rotation_angle
from drake_twin.plan import Plan, load_plan

__all__ = ["GraspPrior", "load_grasp_prior", "predict_X_GO", "refine_held_pose", "PRIOR_SOURCE"]

log = logging.getLogger(__name__)

PRIOR_SOURCE = "grasp-phase prior"
"""The ``from`` of a twin taken from the grasp phase's run folder (else ``rebuilt``)."""


@dataclass
class GraspPrior:
    """A grasp-phase run folder: its Plan, its twins (``twins/twins.json`` data) and
    the SHA-256 of both files (part of the place phase's cache key)."""

    path: pathlib.Path
    plan: Plan
    twins: dict[str, dict]
    sha256: str


def load_grasp_prior(previous_run: str | pathlib.Path) -> GraspPrior:
    """Read a grasp-phase run folder; PlanningError naming what is missing or wrong."""
    path = pathlib.Path(previous_run).resolve()
    plan_path, twins_path = path / "plan.json", path / "twins" / "twins.json"
    missing = [str(p) for p in (plan_path, twins_path) if not p.is_file()]
    if missing:
        raise PlanningError(f"previous run {path} is not a grasp-phase run folder: missing {missing} "
                            "(it needs plan.json and twins/twins.json)")
    plan = load_plan(plan_path)
    if plan.phase != "grasp" or plan.grasp is None:
        raise PlanningError(f"previous run {path} holds a {plan.phase!r} plan; the prior must be a 'grasp' plan")
    import json

    stored = json.loads(twins_path.read_text())
    twins = stored.get("data", stored)
    for tw in twins.values():  # absolute, so the place run folder's twins.json points at them from anywhere
        tw.update({k: str(pathlib.Path(tw[k]).resolve()) for k in ("sdf", "mesh") if tw.get(k)})
    if plan.grasp.object not in twins:
        raise PlanningError(f"previous run {path}: the grasped object {plan.grasp.object!r} has no twin; "
                            f"twins: {sorted(twins)}")
    digest = hashlib.sha256(plan_path.read_bytes() + twins_path.read_bytes()).hexdigest()
    return GraspPrior(path, plan, twins, digest)


def predict_X_GO(X_WG_grasp: np.ndarray, X_WO_twin: np.ndarray) -> np.ndarray:
    """The held object's pose in the gripper if it did not slip: ``inv(X_WG) @ X_WO``."""
    return invert(np.asarray(X_WG_grasp, float)) @ np.asarray(X_WO_twin, float)


def refine_held_pose(p_O: np.ndarray, p_W_seen: np.ndarray, X_WO_pred: np.ndarray, *, voxel: float = 0.004,
                     max_move: float = 0.02, max_turn_deg: float = 20.0, min_fitness: float = 0.3,
                     rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """Refine ``X_WO_pred`` locally: point-to-plane ICP of the seen cloud ``p_W_seen``
    (gripper points already removed) onto the twin's surface points ``p_O`` placed at
    ``X_WO_pred`` (the seen side is a subset of the surface, so it is the source).
    Returns ``(X_WO, info)``: the refined pose when ICP moved the twin less than
    ``max_move`` (m) and ``max_turn_deg`` and matched ``min_fitness`` of the seen
    points, else the prediction; ``info`` says which and by how much."""
    from drake_twin.twin.align.refine import register
    from drake_twin.twin.align.types import AlignConfig

    p_W_model = p_O @ X_WO_pred[:3, :3].T + X_WO_pred[:3, 3]
    info = {"accepted": False, "moved_m": None, "turned_deg": None, "fitness": None, "seen_points": int(len(p_W_seen))}
    if len(p_W_seen) < 30:
        info["why"] = "fewer than 30 seen points off the gripper"
        return X_WO_pred, info
    (reg,) = register(p_W_seen, p_W_model, AlignConfig(), rng, voxel=voxel, use_ransac=False, include_identity=True)
    delta = invert(reg.T_W)  # the seen cloud moved by T_W onto the model = the model moved by inv(T_W)
    X_WO = delta @ X_WO_pred
    moved = float(np.linalg.norm(X_WO[:3, 3] - X_WO_pred[:3, 3]))
    turned = float(np.degrees(rotation_angle(delta[:3, :3])))
    info.update(moved_m=round(moved, 5), turned_deg=round(turned, 3), fitness=round(reg.fitness, 3))
    if reg.fitness < min_fitness:
        info["why"] = f"ICP fitness {reg.fitness:.2f} < {min_fitness}"
    elif moved >= max_move or turned >= max_turn_deg:
        info["why"] = f"ICP moved the twin {moved * 1000:.1f} mm / {turned:.1f} deg (limits {max_move * 1000:.0f} mm / {max_turn_deg:.0f} deg)"
    else:
        info["accepted"] = True
        return X_WO, info
    return X_WO_pred, info


def prior_X_WO(prior: GraspPrior) -> np.ndarray:
    """The grasp-phase twin pose of the grasped object."""
    return pose_from_dict(prior.twins[prior.plan.grasp.object]["X_WO"])
