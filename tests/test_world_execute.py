"""Plan execution in the world: hand-written correct plans solve three tasks through
both phases with the Kinova Gen3 Lite, wrong plans fail with a reason."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.episode import load_episode
from drake_twin.errors import ScenarioError
from drake_twin.geometry import invert, make_transform, rotation_from_rpy
from drake_twin.plan import GraspTarget, GripperCommand, JointTrajectory, Plan, PlaceTarget
from drake_twin.world import kinematics as kin
from drake_twin.world.execute import execute_plan
from drake_twin.world.session import load_session, start_session

from drake_twin.errors import PlanningError


def _lift(X: np.ndarray, dz: float) -> np.ndarray:
    Y = X.copy()
    Y[2, 3] += dz
    return Y


def _path(world, X_list, dt: float = 0.5):
    """IK through tool poses from the current arm configuration (each seeded by the last)."""
    names = kin.arm_joint_names(world)
    q = [np.array([kin.arm_positions(world)[n] for n in names])]
    for X in X_list:
        q.append(kin.solve_ik(world, X, q[-1]))
    return names, np.arange(len(q)) * dt, np.array(q)


def _descent(X_top, X_bottom, steps: int = 4):
    return [_lift(X_bottom, (X_top[2, 3] - X_bottom[2, 3]) * (1 - k / steps)) for k in range(steps + 1)]


def _top_down(world, u_W: np.ndarray) -> np.ndarray:
    """R_WG of a top-down grasp closing along the horizontal world direction ``u_W``."""
    pad = world.robot_config.pad
    c, a = np.asarray(pad.closing_axis_in_tool, float), np.asarray(pad.approach_axis_in_tool, float)
    M_G = np.column_stack([c, a, np.cross(c, a)])
    down = np.array([0.0, 0.0, -1.0])
    M_W = np.column_stack([u_W, down, np.cross(u_W, down)])
    return M_W @ M_G.T


def grasp_plan(session, name: str, *, offset=(0.0, 0.0)) -> Plan:
    """Top-down grasp at mid-height, closing across the object's narrower horizontal side."""
    world = session.world
    X_WO = world.object_poses()[name]
    verts = world.objects[name].vertices_O
    height = float(np.ptp(verts[:, 2]))
    narrow = 0 if np.ptp(verts[:, 0]) <= np.ptp(verts[:, 1]) else 1
    p = X_WO[:3, 3] + [offset[0], offset[1], height / 2]
    for sign in (1.0, -1.0):  # a parallel jaw grasp is the same turned by pi: try both
        X_WG = make_transform(_top_down(world, sign * X_WO[:3, narrow]), p)
        try:
            poses = _descent(_lift(X_WG, 0.12), X_WG) + [_lift(X_WG, 0.15)]
            names, times, q = _path(world, poses)
            break
        except PlanningError:
            continue
    else:
        raise PlanningError(f"no reachable top-down grasp of {name}")
    t_close = times[-2] + 0.1
    times[-1] += 0.3  # time for the close before lifting
    return Plan(phase="grasp", robot="kinova_gen3_lite", trajectory=JointTrajectory(names, times, q),
                gripper=(GripperCommand(t_close, "close", 0.045),), grasp=GraspTarget(name, X_WG, 0.045))


def place_plan(session, X_WO_target: np.ndarray, *, symmetry: int = 4) -> Plan:
    """Release the held object at ``X_WO_target`` (or that pose turned about the vertical
    by a multiple of 2 pi / ``symmetry``, for symmetric objects, whichever is reachable)."""
    world = session.world
    name, X_GO = session.held  # a hand-written plan may use the true X_GO (the planner estimates it)
    for k in range(symmetry):
        X_WO = X_WO_target @ make_transform(rotation_from_rpy([0.0, 0.0, 2 * np.pi * k / symmetry]))
        X_WG = X_WO @ invert(X_GO)
        try:
            names, times, q = _path(world, _descent(_lift(X_WG, 0.12), X_WG) + [_lift(X_WG, 0.12)])
            break
        except PlanningError:
            continue
    else:
        raise PlanningError(f"no reachable release pose for {name}")
    t_open = times[-2] + 0.1
    times[-1] += 0.3
    return Plan(phase="place", robot="kinova_gen3_lite", trajectory=JointTrajectory(names, times, q),
                gripper=(GripperCommand(t_open, "open", kin.gripper_width(world) + 0.01),),
                place=PlaceTarget(name, X_WO, X_WG))


def _upright_at(xyz, yaw: float = 0.0):
    return make_transform(rotation_from_rpy([0.0, 0.0, yaw]), xyz)


def test_cube_in_box_two_phases_succeed(tmp_path):
    session = start_session("cube_in_box", 1, path=tmp_path / "world_session")
    session.observe(tmp_path / "episode_0")
    report = execute_plan(session, grasp_plan(session, "yellow_cube"), out=tmp_path / "episode_1")
    assert report.success and report.held == "yellow_cube", report.reason
    episode = load_episode(tmp_path / "episode_1")
    # The second Episode shows the held object: X_WG matches the tool within float precision.
    assert np.allclose(episode.robot_state.X_WG, kin.tool_pose(session.world), atol=1e-6)
    # 45 mm cube: the fingers close on it (quantised by rotation noise, < 2 mm).
    assert abs(episode.robot_state.gripper_width - 0.045) < 0.002
    session.save()
    session = load_session(tmp_path / "world_session")  # the CLI's path: state through the file
    X_WB = session.world.object_poses()["white_box"]
    target = X_WB @ _upright_at([0.0, 0.0, 0.03])  # 3 cm above the box floor, centred
    report = execute_plan(session, place_plan(session, target))
    assert report.success and report.task_success, report.reason
    assert report.predicates == {"in(yellow_cube, white_box)": True}
    # Settled: the cube's bottom (object frame origin) rests on the 4 mm floor, within 5 mm.
    X_final = report.X_WO["yellow_cube"]
    assert abs((invert(X_WB) @ X_final)[2, 3] - 0.004) < 0.005
    assert report.outcome_image is not None and report.outcome_image.is_file()


def test_stack_green_on_yellow_succeeds_and_wrong_place_fails(tmp_path):
    session = start_session("stack_green_on_yellow", 2)
    report = execute_plan(session, grasp_plan(session, "green_cube"))
    assert report.success, report.reason
    X_WY = session.world.object_poses()["yellow_cube"]
    good = X_WY @ _upright_at([0.0, 0.0, 0.045 + 0.01])  # 1 cm above the yellow cube's top face
    report = execute_plan(session, place_plan(session, good))
    assert report.task_success, report.reason
    # A wrong plan: the same grasp, placed on the table 12 cm beside the yellow cube.
    session = start_session("stack_green_on_yellow", 2)
    assert execute_plan(session, grasp_plan(session, "green_cube")).success
    wrong = make_transform(np.eye(3), X_WY[:3, 3] + [0.0, -0.12, 0.01])
    report = execute_plan(session, place_plan(session, wrong))
    assert not report.task_success and "task condition fails" in report.reason


def test_grasp_beside_the_object_fails_with_reason():
    session = start_session("cube_in_box", 1)
    # 12 cm beside the cube, away from the box: the fingers close on air.
    report = execute_plan(session, grasp_plan(session, "yellow_cube", offset=(0.0, -0.12)))
    assert not report.success
    assert "gripper closed on nothing" in report.reason and "'yellow_cube'" in report.reason, report.reason
    assert session.held is None


def test_place_before_grasp_is_refused():
    session = start_session("cube_in_box", 1)
    plan = grasp_plan(session, "yellow_cube")
    bad = Plan(phase="place", robot=plan.robot, trajectory=plan.trajectory, gripper=(),
               place=PlaceTarget("yellow_cube", np.eye(4), np.eye(4)))
    with pytest.raises(ScenarioError, match="execute a grasp plan first"):
        execute_plan(session, bad)


def test_plan_for_unknown_joints_or_robot_is_refused():
    from drake_twin.errors import PlanFormatError

    session = start_session("cube_in_box", 1)
    plan = grasp_plan(session, "yellow_cube")
    renamed = Plan(phase="grasp", robot=plan.robot,
                   trajectory=JointTrajectory(tuple(f"x_{n}" for n in plan.trajectory.joint_names),
                                              plan.trajectory.times, plan.trajectory.positions),
                   gripper=plan.gripper, grasp=plan.grasp)
    with pytest.raises(PlanFormatError, match=r"unknown joint 'x_.*'. Arm joints:"):
        execute_plan(session, renamed)
    other = Plan(phase="grasp", robot="panda", trajectory=plan.trajectory, gripper=plan.gripper, grasp=plan.grasp)
    with pytest.raises(PlanFormatError, match="plan is for robot 'panda'"):
        execute_plan(session, other)


def test_cutlery_bridge_succeeds():
    session = start_session("cutlery_bridge", 0)
    assert execute_plan(session, grasp_plan(session, "cutlery_box")).success
    P = session.world.object_poses()
    mid = (P["support_box_a"][:3, 3] + P["support_box_b"][:3, 3]) / 2
    # Long axis across the supports (they are apart along y), 1 cm above their 80 mm tops.
    target = _upright_at([mid[0], mid[1], 0.09], yaw=np.pi / 2)
    report = execute_plan(session, place_plan(session, target, symmetry=2))
    assert report.task_success, report.reason
    # Resting on the supports: the box bottom within 5 mm of their tops (settling, compliance).
    assert abs(report.X_WO["cutlery_box"][2, 3] - 0.08) < 0.005
