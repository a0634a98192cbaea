"""The grasp samplers' frame G and the robot's tool frame T agree: a grasp pose
X_WG sent to the robot as X_WT = X_WG @ inv(X_TG) closes the fingers along G's y
and approaches along G's z."""

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from drake_twin.perception.grasps import GripperGeometry
from drake_twin.sim.robot import add_robot, gripper_positions, load_robot_config


def test_fingers_close_along_grasp_y_and_approach_along_grasp_z():
    config = load_robot_config()
    plant = MultibodyPlant(0.0)
    robot = add_robot(plant, config)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    X_TG = config.pad.X_TG()
    for _ in range(5):
        q = plant.GetPositions(context)
        arm = robot.arm_position_indices(plant)
        q[arm] = rng.uniform(-1.0, 1.0, len(arm))
        plant.SetPositions(context, q)
        X_WT = plant.CalcRelativeTransform(context, plant.world_frame(), plant.GetFrameByName(config.tool_frame)).GetAsMatrix4()
        X_WG = X_WT @ X_TG
        # Finger bodies at two openings: their motion is along the closing axis G.y.
        p = []
        for width in (0.02, 0.08):
            qg = plant.GetPositions(context)
            qg[robot.gripper_position_indices(plant)] = gripper_positions(config, width)
            plant.SetPositions(context, qg)
            left = plant.GetBodyByName("left_finger_link").EvalPoseInWorld(context).translation()
            right = plant.GetBodyByName("right_finger_link").EvalPoseInWorld(context).translation()
            p.append(left - right)
        opening = p[1] - p[0]  # the fingers separate by 6 cm along the closing axis
        assert np.allclose(np.abs(X_WG[:3, :3].T @ opening), [0, 0.06, 0], atol=1e-9)  # prismatic joints: exact
        # The gripper base lies behind the pads: -z of G (approach is +z, palm to object).
        p_G_base = np.linalg.inv(X_WG) @ np.append(plant.GetBodyByName("gripper_base_link").EvalPoseInWorld(context).translation(), 1)
        assert p_G_base[2] < -0.02


def test_sampler_geometry_follows_the_robot_config():
    config = load_robot_config()
    g = GripperGeometry.from_robot_config(config)
    assert (g.max_width, g.pad_depth, g.pad_width, g.finger_thickness) == (
        config.max_gripper_width, config.pad.depth, config.pad.width, config.pad.thickness)
