"""The project's Kinova Gen3 Lite model against the vendor description, and its loader.

Vendor checks read ``drake_twin.paths.data_dir() / "kinova_gen3_lite"`` and skip when
it is absent; the loader and self-collision checks need only the repository."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from drake_twin.errors import ConfigError, ModelError
from drake_twin.paths import data_dir
from drake_twin.sim.robot import add_robot, gripper_positions, gripper_width, load_robot_config

pydrake = pytest.importorskip("pydrake")
from pydrake.geometry import Box, Cylinder  # noqa: E402
from pydrake.math import RigidTransform  # noqa: E402
from pydrake.multibody.parsing import Parser  # noqa: E402
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402

VENDOR = data_dir() / "kinova_gen3_lite"
ROS2_URDF = VENDOR / "ros2_kortex/kortex_description/robots/gen3_lite.urdf"
ROS1_XACRO = VENDOR / "kortex_description/arms/gen3_lite/6dof/urdf/gen3_lite_macro.xacro"
needs_vendor = pytest.mark.skipif(not ROS2_URDF.is_file(), reason=f"vendor Kinova description not found at {VENDOR} (DRAKE_TWIN_DATA)")

ARM_LINK_FRAMES = ["base_link", "shoulder_link", "arm_link", "forearm_link", "lower_wrist_link", "upper_wrist_link",
                   "end_effector_link", "dummy_link", "gripper_base_link", "tool_frame"]
# The tighter of the two vendor files, as listed in SOURCE.txt (ROS1 xacro vs ROS2 urdf).
SOURCE_TXT_LIMITS = {"joint_1": 2.68, "joint_2": 2.61, "joint_3": 2.61, "joint_4": 2.59, "joint_5": 2.53, "joint_6": 2.59}


@pytest.fixture(scope="module")
def config():
    return load_robot_config("kinova_gen3_lite")


def _project_plant(config, time_step=0.0):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    robot = add_robot(plant, config)
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant, scene_graph, robot


def _vendor_plant():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add("kortex_description", str(VENDOR / "kortex_description"))
    parser.AddModels(str(ROS2_URDF))
    plant.Finalize()
    return plant


# ------------------------------------------------------------------ (1) forward kinematics
@needs_vendor
def test_forward_kinematics_matches_vendor_urdf(config):
    _, plant, _, robot = _project_plant(config)
    vendor = _vendor_plant()
    ctx, vctx = plant.CreateDefaultContext(), vendor.CreateDefaultContext()
    rng = np.random.default_rng(7)
    lo = np.array([plant.get_joint(j).position_lower_limits()[0] for j in robot.arm_joints])
    hi = np.array([plant.get_joint(j).position_upper_limits()[0] for j in robot.arm_joints])
    worst_p = worst_R = 0.0
    for _ in range(200):
        q = rng.uniform(lo, hi)
        for name, value in zip(config.arm_joints, q):
            plant.GetJointByName(name).set_angle(ctx, value)
            vendor.GetJointByName(name).set_angle(vctx, value)
        for frame in ARM_LINK_FRAMES:
            X = plant.CalcRelativeTransform(ctx, robot.base_frame, plant.GetFrameByName(frame))
            Xv = vendor.CalcRelativeTransform(vctx, vendor.GetFrameByName("base_link"), vendor.GetFrameByName(frame))
            worst_p = max(worst_p, np.linalg.norm(X.translation() - Xv.translation()))
            worst_R = max(worst_R, (X.rotation().inverse() @ Xv.rotation()).ToAngleAxis().angle())
    # Same joint origins copied digit for digit: only float round-off differs (~1e-15),
    # so 1e-6 m / 1e-6 rad is a wide margin that still catches any wrong origin digit.
    assert worst_p < 1e-6 and not math.isnan(worst_p)
    assert worst_R < 1e-6 and not math.isnan(worst_R)


def test_tool_frame_offset_from_dummy_link(config):
    _, plant, _, _ = _project_plant(config)
    ctx = plant.CreateDefaultContext()
    X = plant.CalcRelativeTransform(ctx, plant.GetFrameByName("dummy_link"), plant.GetFrameByName("tool_frame"))
    # Vendor tool_frame_joint: xyz (0, 0, 0.130), rpy (0, 0, 1.57079632679); exact up to round-off.
    np.testing.assert_allclose(X.translation(), [0, 0, 0.130], atol=1e-12)
    np.testing.assert_allclose(X.rotation().ToRollPitchYaw().vector(), [0, 0, 1.57079632679], atol=1e-12)


@needs_vendor
def test_link_inertials_equal_vendor(config):
    _, plant, _, _ = _project_plant(config)
    vendor = _vendor_plant()
    ctx, vctx = plant.CreateDefaultContext(), vendor.CreateDefaultContext()
    for link in ["base_link", "shoulder_link", "arm_link", "forearm_link", "lower_wrist_link", "upper_wrist_link",
                 "gripper_base_link"]:
        M = plant.GetBodyByName(link).CalcSpatialInertiaInBodyFrame(ctx)
        Mv = vendor.GetBodyByName(link).CalcSpatialInertiaInBodyFrame(vctx)
        # Same decimal numbers parsed by the same parser: equal to round-off (1e-12).
        assert M.get_mass() == Mv.get_mass(), link
        np.testing.assert_allclose(M.get_com(), Mv.get_com(), atol=1e-12, err_msg=link)
        np.testing.assert_allclose(M.CalcRotationalInertia().CopyToFullMatrix3(),
                                   Mv.CalcRotationalInertia().CopyToFullMatrix3(), atol=1e-12, err_msg=link)


# ------------------------------------------------------------------ (2) joint limits
def _vendor_limits(path):
    joints = {j.get("name").replace("${prefix}", ""): j for j in ET.parse(path).iter("joint") if j.get("type")}
    return {n: joints[n].find("limit").attrib for n in SOURCE_TXT_LIMITS}


@needs_vendor
def test_joint_limits_are_the_tighter_vendor_limits(config):
    _, plant, _, robot = _project_plant(config)
    ros1, ros2 = _vendor_limits(ROS1_XACRO), _vendor_limits(ROS2_URDF)
    for name in config.arm_joints:
        joint = plant.GetJointByName(name)
        lower = max(float(ros1[name]["lower"]), float(ros2[name]["lower"]))
        upper = min(float(ros1[name]["upper"]), float(ros2[name]["upper"]))
        # Exact: the model's limits are the vendor's decimal numbers, parsed the same way.
        assert joint.position_lower_limits()[0] == lower, name
        assert joint.position_upper_limits()[0] == upper, name
        assert joint.velocity_upper_limits()[0] == float(ros2[name]["velocity"]), name
        effort = [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()
                  if plant.get_joint_actuator(a).joint().name() == name]
        assert effort == [float(ros2[name]["effort"])], name


def test_joint_limits_match_source_txt_numbers(config):
    # No data folder needed: the numbers SOURCE.txt lists (tighter of ROS1 / ROS2), exact.
    _, plant, _, _ = _project_plant(config)
    for name, bound in SOURCE_TXT_LIMITS.items():
        joint = plant.GetJointByName(name)
        assert (joint.position_lower_limits()[0], joint.position_upper_limits()[0]) == (-bound, bound), name


# ------------------------------------------------------------------ (3) gripper
def test_gripper_width_round_trips(config):
    rng = np.random.default_rng(3)
    for width in rng.uniform(config.min_gripper_width, config.max_gripper_width, 50):
        q = gripper_positions(config, width)
        # Linear map and its inverse in float64: round-off only.
        assert abs(gripper_width(config, q) - width) < 1e-12
        assert abs(gripper_width(config, dict(zip(config.gripper_joints, q))) - width) < 1e-12
    # Each finger at width / 2 (parallel jaw), exactly.
    np.testing.assert_array_equal(gripper_positions(config, 0.08), [0.04, 0.04])


def test_gripper_width_out_of_range_is_a_clear_error(config):
    with pytest.raises(ModelError, match=r"outside robot 'kinova_gen3_lite' range"):
        gripper_positions(config, config.max_gripper_width + 1e-3)
    with pytest.raises(ModelError, match="outside"):
        gripper_positions(config, float("nan"))
    with pytest.raises(ModelError, match="gripper joints"):
        gripper_width(config, {"left_finger_joint": 0.01})
    # Rounding beyond the ends (1e-12 m) is clipped onto the range, not an error.
    assert gripper_width(config, gripper_positions(config, config.max_gripper_width + 1e-12)) == pytest.approx(config.max_gripper_width, abs=1e-15)


def _pad_gap(plant, scene_graph, diagram, config, width):
    """Distance between the two pad boxes' inner faces in the project's plant at ``width``."""
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    for name, value in zip(config.gripper_joints, gripper_positions(config, width)):
        plant.GetJointByName(name).set_translation(pctx, value)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    inspector = query.inspector()
    faces, centres = {}, {}
    X_WG = plant.GetFrameByName("gripper_base_link").CalcPoseInWorld(pctx)
    for gid in inspector.GetAllGeometryIds():
        name = inspector.GetName(gid)
        for side in ("left", "right"):
            if name.endswith(f"{side}_finger_pad") and inspector.GetProximityProperties(gid) is not None:
                X_GP = X_WG.inverse() @ query.GetPoseInWorld(gid)
                half = inspector.GetShape(gid).depth() / 2  # Box: width (x), depth (y), height (z)
                y = X_GP.translation()[1]
                faces[side] = y - half if side == "left" else y + half
                centres[side] = X_GP.translation()
    return faces["left"] - faces["right"], (centres["left"] + centres["right"]) / 2


def test_pad_geometry_realises_the_width(config):
    diagram, plant, scene_graph, _ = _project_plant(config)
    for width in (config.min_gripper_width, 0.05, config.max_gripper_width):
        gap, centre = _pad_gap(plant, scene_graph, diagram, config, width)
        # The pad boxes' inner faces are the width apart: SDF numbers have 9 digits (1e-10 m).
        assert abs(gap - width) < 1e-9
        # Grasp centre of the pads = tool_frame origin (dummy_link + 0.130 z), 1e-9 m likewise.
        np.testing.assert_allclose(centre, [0, 0, 0.130], atol=1e-9)


def _vendor_pad_opening(vendor, q_bottom):
    """Vendor finger-pad gap (m) along gripper_base y: distal-link vertices whose normals
    face the other finger (cos > 0.5), nearest pair of such surfaces. Mimic joints by hand."""
    import trimesh

    ctx = vendor.CreateDefaultContext()
    mimic = {"right_finger_bottom_joint": (1.0, 0.0), "left_finger_bottom_joint": (1.0, 0.0),
             "right_finger_tip_joint": (-0.676, 0.149), "left_finger_tip_joint": (-0.676, 0.149)}
    for name, (mult, off) in mimic.items():
        vendor.GetJointByName(name).set_angle(ctx, mult * q_bottom + off)
    base = vendor.GetFrameByName("gripper_base_link")
    inner = {}
    for side, inward in (("left", -1.0), ("right", 1.0)):
        mesh = trimesh.load(VENDOR / f"kortex_description/grippers/gen3_lite_2f/meshes/{side}_finger_dist_link.STL")
        X = vendor.CalcRelativeTransform(ctx, base, vendor.GetFrameByName(f"{side}_finger_dist_link")).GetAsMatrix4()
        y = (mesh.vertices @ X[:3, :3].T + X[:3, 3])[:, 1]
        facing = (mesh.vertex_normals @ X[:3, :3].T)[:, 1] * inward > 0.5
        inner[side] = y[facing].min() if side == "left" else y[facing].max()
    return inner["left"] - inner["right"]


@needs_vendor
def test_gripper_stroke_matches_vendor_pads(config):
    vendor = _vendor_plant()
    open_gap = _vendor_pad_opening(vendor, 0.0)
    closed_gap = _vendor_pad_opening(vendor, 0.85)
    # Vendor at 0.85 rad: the fingertips pass through each other (negative gap), i.e. the
    # real pads touch before the limit, so the closed stroke end is 0 m.
    assert closed_gap < 0
    # 1 mm: the pad is a curved surface sampled by mesh vertices (~0.5 mm apart) and the
    # "facing" threshold picks which ones count; 1 mm is well under any grasp margin.
    assert abs(config.max_gripper_width - open_gap) < 1e-3
    assert abs(config.min_gripper_width - max(closed_gap, 0.0)) < 1e-3
    _, plant, _, _ = _project_plant(config)
    for name in config.gripper_joints:  # joint range = the width range at width / 2 per finger
        joint = plant.GetJointByName(name)
        assert abs(joint.position_upper_limits()[0] - open_gap / 2) < 0.5e-3
        assert joint.position_lower_limits()[0] == 0.0


@needs_vendor
def test_pads_sized_like_vendor_distal_links(config):
    import trimesh

    mesh = trimesh.load(VENDOR / "kortex_description/grippers/gen3_lite_2f/meshes/right_finger_dist_link.STL")
    extents = sorted(mesh.bounding_box_oriented.primitive.extents)
    pad = sorted([config.pad.thickness, config.pad.width, config.pad.depth])
    # The pad box IS the distal link's oriented bounding box (0.5 mm: trimesh's OBB search
    # is approximate across versions).
    np.testing.assert_allclose(pad, extents, atol=0.5e-3)


# ------------------------------------------------------------------ (4) collision fit
def _inside(points_B, shape, X_BG, tol):
    p = (points_B - X_BG.translation()) @ X_BG.rotation().matrix()  # points in the shape frame
    if isinstance(shape, Box):
        return np.all(np.abs(p) <= np.array([shape.width(), shape.depth(), shape.height()]) / 2 + tol, axis=1)
    if isinstance(shape, Cylinder):
        return (np.hypot(p[:, 0], p[:, 1]) <= shape.radius() + tol) & (np.abs(p[:, 2]) <= shape.length() / 2 + tol)
    raise AssertionError(f"unexpected collision shape {type(shape).__name__}")


def _volume(shape):
    if isinstance(shape, Box):
        return shape.width() * shape.depth() * shape.height()
    return math.pi * shape.radius() ** 2 * shape.length()


@needs_vendor
@pytest.mark.parametrize("link", ["base_link", "shoulder_link", "arm_link", "forearm_link", "lower_wrist_link",
                                  "upper_wrist_link", "gripper_base_link"])
def test_collision_primitives_fit_vendor_mesh(config, link):
    import trimesh
    from scipy.spatial import ConvexHull

    folder = "grippers/gen3_lite_2f" if link.startswith("gripper") else "arms/gen3_lite/6dof"
    vertices = np.asarray(trimesh.load(VENDOR / f"kortex_description/{folder}/meshes/{link}.STL").vertices)
    diagram, plant, scene_graph, _ = _project_plant(config)
    inspector = scene_graph.model_inspector()
    body = plant.GetBodyByName(link)
    geometries = plant.GetCollisionGeometriesForBody(body)
    assert geometries, f"{link} has no collision geometry"
    inside = np.zeros(len(vertices), dtype=bool)
    volume = 0.0
    for gid in geometries:
        shape = inspector.GetShape(gid)
        inside |= _inside(vertices, shape, inspector.GetPoseInFrame(gid), tol=1e-6)
        volume += _volume(shape)
    # >= 95 % of the vendor vertices inside (the fit covers all of them; 1e-6 m slack for the
    # 9-digit numbers in the SDF). Volume <= 1.5x the mesh's convex hull: a single oriented
    # bounding box reaches 1.2-1.5x on these links, so 1.5 says "at least as tight as the
    # best single box"; the primitives overlap, so their summed volume overstates the union.
    assert inside.mean() >= 0.95, f"{link}: only {inside.mean():.3f} of the vertices inside"
    ratio = volume / ConvexHull(vertices).volume
    assert 0.5 < ratio <= 1.5, f"{link}: primitives / hull volume = {ratio:.2f}"


# ------------------------------------------------------------------ (5) bad input
def test_unknown_robot_name_lists_available():
    with pytest.raises(ConfigError, match=r"unknown robot 'ur5'. Available robots: .*'kinova_gen3_lite'"):
        load_robot_config("ur5")


def test_robot_yaml_unknown_key_names_valid_keys(tmp_path, config):
    text = config.source.read_text() + "gripper_speed: 1.0\n"
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace("model: gen3_lite_2f.sdf", f"model: {config.model}"))
    with pytest.raises(ConfigError, match=r"unknown key 'gripper_speed'. Valid keys: .*'tool_frame'"):
        load_robot_config(path)


def test_robot_yaml_with_missing_frame_is_a_model_error(tmp_path, config):
    text = config.source.read_text().replace("tool_frame: tool_frame", "tool_frame: tcp")
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace("model: gen3_lite_2f.sdf", f"model: {config.model}"))
    bad = load_robot_config(path)
    with pytest.raises(ModelError, match=r"frame 'tcp' does not exist.*'tool_frame'"):
        add_robot(MultibodyPlant(0.0), bad)


def test_robot_yaml_gripper_range_beyond_joint_limits_is_a_model_error(tmp_path, config):
    text = config.source.read_text().replace("max_gripper_width: 0.1115645522", "max_gripper_width: 0.2")
    path = tmp_path / "robot.yaml"
    path.write_text(text.replace("model: gen3_lite_2f.sdf", f"model: {config.model}"))
    with pytest.raises(ModelError, match="outside its limits"):
        add_robot(MultibodyPlant(0.0), load_robot_config(path))


# ------------------------------------------------------------------ (6) home, self-collision, rendering
def _at_home(config, diagram, plant, robot):
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    q = plant.GetPositions(pctx)
    q[robot.arm_position_indices(plant)] = config.home_arm_positions
    q[robot.gripper_position_indices(plant)] = gripper_positions(config, config.home_gripper_width)
    plant.SetPositions(pctx, q)
    return ctx


def test_home_configuration_is_free_of_self_collision(config):
    diagram, plant, scene_graph, robot = _project_plant(config)
    ctx = _at_home(config, diagram, plant, robot)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    # Adjacent links (joint parent/child) are filtered by Drake; every other pair is a candidate.
    assert len(query.inspector().GetCollisionCandidates()) > 50
    assert query.ComputePointPairPenetration() == []
    # And with a margin: no candidate pair closer than 5 mm (the primitives are slightly
    # larger than the links, so 5 mm of primitive clearance is real clearance).
    distances = [p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(0.005)]
    assert distances == [], f"closest pairs at home: {distances}"


def test_robot_renders_in_vtk(config):
    from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
                                  MakeRenderEngineVtk, RenderCameraCore, RenderEngineVtkParams)
    from pydrake.systems.sensors import CameraInfo

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    robot = add_robot(plant, config)
    plant.Finalize()
    diagram = builder.Build()
    ctx = _at_home(config, diagram, plant, robot)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    core = RenderCameraCore("vtk", CameraInfo(160, 120, math.radians(60)), ClippingRange(0.05, 5.0), RigidTransform())
    camera = DepthRenderCamera(core, DepthRange(0.1, 4.0))
    # Camera 1.2 m in front of the arm (+x), looking back at it (camera z = -world x).
    X_WC = RigidTransform(np.array([[0, 0, -1, 1.2], [1, 0, 0, 0], [0, -1, 0, 0.3], [0, 0, 0, 1.0]]))
    depth = np.asarray(query.RenderDepthImage(camera, scene_graph.world_frame_id(), X_WC).data).reshape(120, 160)
    hit = np.isfinite(depth) & (depth < 4.0)
    # The arm at home is ~0.08 m wide x 0.6 m tall at 1.2 m: a few % of the pixels at
    # least; its nearest point (the gripper, x ~ 0.45 m) is ~0.75 m from the camera.
    assert hit.mean() > 0.02
    assert 0.5 < depth[hit].min() < 1.2
    rgb = np.asarray(query.RenderColorImage(ColorRenderCamera(core), scene_graph.world_frame_id(), X_WC).data)[..., :3]
    # Dark grey / black like the real arm: diffuse 0.18 and 0.08 under VTK's default light
    # stay far below the light-blue background (~204-255); median below 100 of 255.
    assert np.median(rgb[hit].mean(axis=1)) < 100


@pytest.mark.slow
@needs_vendor
def test_committed_sdf_is_the_generator_output(config):
    """The committed model is exactly what tools/fit_kinova_collision.py writes (3-6 min)."""
    import importlib.util

    from drake_twin.paths import REPO_ROOT

    spec = importlib.util.spec_from_file_location("fit_kinova_collision", REPO_ROOT / "tools/fit_kinova_collision.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    text, _ = tool.build_sdf(VENDOR)
    # Exact text: the fit is deterministic (no random choices), so any drift is a real change.
    assert text == config.model.read_text()
