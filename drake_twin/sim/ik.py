"""Inverse kinematics for a tool frame: position + orientation + minimum distance,
warm-started, with a few random restarts, joint limits respected.

Works on any MultibodyPlant (connected to a SceneGraph when ``min_distance`` is
used); only the given arm joints move, every other position (gripper, free
bodies) is held at its value in ``plant_context``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import SnoptSolver, SolverOptions, Solve

from drake_twin.errors import ConfigError

__all__ = ["IKConfig", "IKResult", "solve_ik"]


@dataclass(frozen=True)
class IKConfig:
    """Tolerances in metres / radians: the tool frame ends within ``position_tolerance``
    (Euclidean) and ``orientation_tolerance`` (angle) of the target. ``min_distance``: the smallest allowed
    distance between collision geometries (0 disables the collision constraint);
    ``influence_distance`` must exceed it."""

    position_tolerance: float = 1e-3
    orientation_tolerance: float = 0.01
    min_distance: float = 0.005
    influence_distance: float = 0.05
    restarts: int = 8  # 20/20 random reachable Gen3 Lite targets needed up to 8 tries (tests/test_ik.py)
    # SNOPT major iterations per attempt (None: SNOPT's default). 100 kept every reachable
    # place candidate of cube_in_box and stack_green_on_yellow (52 + 52 of 256) and cut
    # the IK time by 15-30 %: an unreachable target otherwise iterates long before failing
    max_iterations: int | None = None

    def __post_init__(self):
        if self.position_tolerance <= 0 or self.orientation_tolerance <= 0:
            raise ValueError("IK tolerances must be positive")
        if self.min_distance > 0 and self.influence_distance <= self.min_distance:
            raise ValueError("influence_distance must exceed min_distance")
        if self.restarts < 0:
            raise ValueError("restarts must be >= 0")
        if self.max_iterations is not None and self.max_iterations < 1:
            raise ValueError("max_iterations must be >= 1 (or None for the solver's default)")


@dataclass(frozen=True)
class IKResult:
    success: bool
    q: np.ndarray  # full plant positions
    q_arm: np.ndarray
    attempts: int
    position_error: float
    orientation_error: float


def solve_ik(
    plant,
    plant_context,
    tool_frame,
    X_WG_target: np.ndarray,
    arm_q_indices: np.ndarray,
    *,
    config: IKConfig = IKConfig(),
    q_seed: np.ndarray | None = None,
    rng: np.random.Generator,
    X_GT: np.ndarray | None = None,
) -> IKResult:
    """Solve for arm positions putting ``tool_frame`` (or a frame ``X_GT`` fixed in
    it) at ``X_WG_target``. ``arm_q_indices`` index the plant's position vector."""
    X_WG_target = np.asarray(X_WG_target, dtype=float)
    if X_WG_target.shape != (4, 4) or not np.all(np.isfinite(X_WG_target)):
        raise ConfigError("IK target must be a finite 4x4 transform")
    arm = np.asarray(arm_q_indices, dtype=int)
    q_now = plant.GetPositions(plant_context).copy()
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    seed = q_now.copy() if q_seed is None else np.asarray(q_seed, dtype=float).copy()
    X_target = RigidTransform(X_WG_target)
    X_GT_rt = RigidTransform() if X_GT is None else RigidTransform(np.asarray(X_GT, dtype=float))

    options = SolverOptions()
    if config.max_iterations is not None:
        options.SetOption(SnoptSolver().solver_id(), "Major iterations limit", int(config.max_iterations))
    best: IKResult | None = None
    for attempt in range(config.restarts + 1):
        ik = InverseKinematics(plant, plant_context, with_joint_limits=True)
        q_var = ik.q()
        prog = ik.get_mutable_prog()
        # a box of half-width tol / sqrt(3) bounds the Euclidean error by tol; the costs
        # pull the solution to the centre instead of leaving it on the boundary
        half = config.position_tolerance / np.sqrt(3.0)
        ik.AddPositionConstraint(
            tool_frame, X_GT_rt.translation(), plant.world_frame(),
            X_target.translation() - half, X_target.translation() + half,
        )
        ik.AddOrientationConstraint(
            tool_frame, X_GT_rt.rotation(), plant.world_frame(), X_target.rotation(), config.orientation_tolerance
        )
        ik.AddPositionCost(tool_frame, X_GT_rt.translation(), plant.world_frame(), X_target.translation(),
                           np.eye(3) * 1e3)
        ik.AddOrientationCost(tool_frame, X_GT_rt.rotation(), plant.world_frame(), X_target.rotation(), 1.0)
        if config.min_distance > 0:
            ik.AddMinimumDistanceLowerBoundConstraint(config.min_distance, config.influence_distance)
        fixed = np.setdiff1d(np.arange(plant.num_positions()), arm)
        if len(fixed):
            prog.AddBoundingBoxConstraint(q_now[fixed], q_now[fixed], q_var[fixed])
        start = seed.copy()
        if attempt > 0:
            lo = np.where(np.isfinite(lower[arm]), lower[arm], -np.pi)
            hi = np.where(np.isfinite(upper[arm]), upper[arm], np.pi)
            start[arm] = rng.uniform(lo, hi)
        start[fixed] = q_now[fixed]
        prog.AddQuadraticErrorCost(np.eye(len(arm)) * 1e-3, seed[arm], q_var[arm])
        result = Solve(prog, start, options)
        q = result.GetSolution(q_var)
        pos_err, rot_err = _tool_error(plant, plant_context, tool_frame, q, X_target, X_GT_rt)
        plant.SetPositions(plant_context, q_now)
        candidate = IKResult(bool(result.is_success()), q, q[arm], attempt + 1, pos_err, rot_err)
        if candidate.success:
            return candidate
        if best is None or pos_err + rot_err < best.position_error + best.orientation_error:
            best = candidate
    return IKResult(False, best.q, best.q_arm, config.restarts + 1, best.position_error, best.orientation_error)


def _tool_error(plant, plant_context, tool_frame, q, X_target: RigidTransform, X_GT: RigidTransform):
    plant.SetPositions(plant_context, q)
    X_WT = plant.CalcRelativeTransform(plant_context, plant.world_frame(), tool_frame).multiply(X_GT)
    pos = float(np.linalg.norm(X_WT.translation() - X_target.translation()))
    R_err: RotationMatrix = X_WT.rotation().inverse().multiply(X_target.rotation())
    ang = float(np.arccos(np.clip((np.trace(R_err.matrix()) - 1) / 2, -1, 1)))
    return pos, ang
