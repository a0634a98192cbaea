"""drake_twin.sim.ik on the Gen3 Lite model: reachable targets (forward kinematics of
random in-limit, collision-free configurations) are solved within tolerance and
joint limits; an unreachable target fails cleanly."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import ConfigError
from drake_twin.sim.ik import IKConfig, solve_ik
from drake_twin.sim.robot import add_robot, gripper_positions, load_robot_config

CONFIG = IKConfig()


@pytest.fixture(scope="module")
def arm():
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.005), builder)
    config = load_robot_config("kinova_gen3_lite")
    handles = add_robot(plant, config)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    q = plant.GetPositions(plant_context)
    arm_idx = handles.arm_position_indices(plant)
    q[arm_idx] = config.home_arm_positions
    # open: closed pads touch (distance 0), which the minimum-distance constraint forbids
    q[handles.gripper_position_indices(plant)] = gripper_positions(config, config.max_gripper_width)
    plant.SetPositions(plant_context, q)
    return plant, scene_graph, plant_context, handles, arm_idx, context


def _min_distance(scene_graph, context) -> float:
    """Smallest signed distance between the robot's collision geometries (within 5 cm)."""
    qo = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    return min((p.distance for p in qo.ComputeSignedDistancePairwiseClosestPoints(0.05)), default=np.inf)


def _tool_pose(plant, plant_context, frame) -> np.ndarray:
    return plant.CalcRelativeTransform(plant_context, plant.world_frame(), frame).GetAsMatrix4()


def test_random_reachable_targets_are_solved_within_limits(arm):
    plant, scene_graph, ctx, handles, idx, root = arm
    rng = np.random.default_rng(0)
    lo, hi = plant.GetPositionLowerLimits()[idx], plant.GetPositionUpperLimits()[idx]
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    q_home = plant.GetPositions(ctx).copy()
    targets = []
    for _ in range(2000):
        if len(targets) == 20:
            break
        q = q_home.copy()
        q[idx] = rng.uniform(lo, hi)
        plant.SetPositions(ctx, q)
        if _min_distance(scene_graph, root) > 0.02:  # margin over the 5 mm IK bound
            targets.append(_tool_pose(plant, ctx, handles.tool_frame))
    plant.SetPositions(ctx, q_home)
    solved = 0
    for X in targets:
        res = solve_ik(plant, ctx, handles.tool_frame, X, idx, config=CONFIG, rng=rng)
        np.testing.assert_array_equal(plant.GetPositions(ctx), q_home)  # exact: the context is left as found
        if res.success:
            solved += 1
            # tolerances of the constraint (1 mm, 0.01 rad) + 1e-6 solver feasibility slack
            assert res.position_error <= CONFIG.position_tolerance + 1e-6
            assert res.orientation_error <= CONFIG.orientation_tolerance + 1e-6
            # joint limits: the solver's bound constraints hold to its 1e-6 feasibility tolerance
            assert np.all(res.q_arm >= plant.GetPositionLowerLimits()[idx] - 1e-6)
            assert np.all(res.q_arm <= plant.GetPositionUpperLimits()[idx] + 1e-6)
    # all 20 within the default 8 restarts (measured: 1-8 tries, median 1)
    assert solved == 20


def test_unreachable_target_fails_cleanly(arm):
    plant, _, ctx, handles, idx, _root = arm
    X = np.eye(4)
    X[:3, 3] = [2.0, 0.0, 0.3]  # the Gen3 Lite reaches ~0.76 m
    res = solve_ik(plant, ctx, handles.tool_frame, X, idx, config=IKConfig(restarts=2), rng=np.random.default_rng(0))
    assert not res.success and res.attempts == 3  # exact: every restart was tried
    assert res.position_error > 1.0  # the best try still ends over a metre short
    assert np.all(np.isfinite(res.q))


def test_bad_target_and_config(arm):
    plant, _, ctx, handles, idx, _root = arm
    with pytest.raises(ConfigError, match="finite 4x4"):
        solve_ik(plant, ctx, handles.tool_frame, np.eye(3), idx, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="influence_distance must exceed min_distance"):
        IKConfig(min_distance=0.05, influence_distance=0.01)
