"""perceive end to end on a world-rendered Episode, its output folder, the
reachability hook, the grasp-result check (geometric and VLM), AnyGrasp's
missing-SDK error, and bad inputs through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drake_twin.cli import main
from drake_twin.episode import Episode, RobotState, load_episode
from drake_twin.errors import AdapterUnavailableError, InstructionParseError, PlanningError
from drake_twin.perception.grasp_check import check_grasp_geometric, check_grasp_vlm
from drake_twin.perception.pipeline import AnyGraspConfig, AnyGraspSource, perceive

from test_grounding import render_world_episode


@pytest.fixture(scope="module")
def stack_episode(tmp_path_factory):
    folder, labels, names = render_world_episode("stack_green_on_yellow", tmp_path_factory.mktemp("world"))
    return folder, labels, names


def test_perceive_cli_writes_taskspec_masks_clouds_grasps(stack_episode, tmp_path):
    import cv2

    folder, labels, names = stack_episode
    out = tmp_path / "perceive"
    assert main(["perceive", str(folder), "--out", str(out)]) == 0
    spec = json.loads((out / "taskspec.json").read_text())
    assert spec["manipulated"]["colour"] == "green" and spec["relation"] == "stack_on"
    mask = cv2.imread(str(out / "masks" / "manipulated_cube.png"), cv2.IMREAD_GRAYSCALE) > 0
    green = [k for k, n in names.items() if n == "green_cube"][0]
    # the written mask lies on the true green cube (>= 80 %: border pixels may be table)
    assert np.logical_and(mask, labels == green).sum() / mask.sum() >= 0.8
    assert (out / "masks" / "target0_cube.png").is_file()
    cloud = np.load(out / "clouds" / "manipulated_cube.npy")
    grasps = json.loads((out / "grasps.json").read_text())["grasps"]
    assert len(grasps) > 10  # a 5 cm cube alone on the table has many free grasps
    scores = [g["score"] for g in grasps]
    assert scores == sorted(scores, reverse=True)
    centres = np.array([g["X_WG"]["xyz"] for g in grasps])
    d = np.linalg.norm(centres[:, None] - cloud[None], axis=2).min(axis=1)
    # the instance filter's tau = 1 cm, plus float32 rounding of the saved cloud (1e-6 m)
    assert d.max() <= 0.01 + 1e-5
    assert all(0 < g["width"] <= 0.085 for g in grasps)
    picture = cv2.imread(str(out / "grasps.png"))
    assert picture is not None and picture.shape[:2] == labels.shape


def test_reachability_hook_keeps_only_reachable(stack_episode):
    episode = load_episode(stack_episode[0])
    calls = []

    def reachable(X_WG):
        calls.append(X_WG)
        return X_WG[1, 3] > -0.08  # a fake IK: only grasps with y > -8 cm are reachable

    p = perceive(episode, config=None, rng=np.random.default_rng(0), reachable_fn=reachable)
    assert len(calls) == p.counts["filtered"]  # asked once per filtered grasp
    assert p.counts["reachable"] == len(p.grasps) and np.all(p.grasps.X_WG[:, 1, 3] > -0.08)
    with pytest.raises(PlanningError, match="'reachable' stage left none"):
        perceive(episode, rng=np.random.default_rng(0), reachable_fn=lambda X: False)


def test_bad_inputs_give_clear_errors(stack_episode, tmp_path, capsys):
    episode = load_episode(stack_episode[0])
    with pytest.raises(InstructionParseError):
        perceive(episode, "dance with the cube", rng=np.random.default_rng(0))
    code = main(["perceive", str(stack_episode[0]), "put the purple banana in the basket", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 5 and "no segment matches 'the purple banana'" in err and "segment 0" in err
    assert main(["perceive", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 3
    assert "does not exist" in capsys.readouterr().err
    assert main(["perceive", "kinect:3", "--out", str(tmp_path / "o")]) == 3
    assert "Valid choices: '6dof', 'graspnet', 'm2t2'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing written on failure


def _holding_episode(width, *, with_points=True):
    """A synthetic post-grasp view: camera 0.5 m above, looking down at a gripper whose
    tool frame is at (0, 0, 0.1) approaching downwards; a 4 cm wide object between the pads."""
    from drake_twin.episode import CameraInfo, CameraView
    from drake_twin.geometry import CameraIntrinsics, make_transform

    K = CameraIntrinsics(width=128, height=96, fx=240.0, fy=240.0, cx=64.0, cy=48.0)
    X_WC = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 0.5])  # looking straight down
    depth = np.full((96, 128), 0.5, dtype=np.float32)  # the table at z = 0
    if with_points:
        depth[33:63, 49:79] = 0.4  # the object top at z = 0.1, 5 cm across (1.7 mm pixels)
    view = CameraView(np.zeros((96, 128, 3), np.uint8), depth, CameraInfo(intrinsics=K, X_WC=X_WC))
    X_WG = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 0.1])
    return Episode(view=view, instruction="x", robot_state=RobotState(q={}, X_WG=X_WG, gripper_width=width))


def test_geometric_grasp_check():
    held = check_grasp_geometric(_holding_episode(0.04), object_width=0.04)
    # pads 2.5 x 4 cm over 1.7 mm pixels: ~15 x 24 = 360 points (20 % slack for pixel edges)
    assert held.success and abs(held.points_between - 360) < 0.2 * 360
    closed = check_grasp_geometric(_holding_episode(0.001), object_width=0.04)
    assert not closed.success and "closed fully" in closed.reason
    wide = check_grasp_geometric(_holding_episode(0.07), object_width=0.04)
    assert not wide.success and "wider than the object" in wide.reason
    empty = check_grasp_geometric(_holding_episode(0.04, with_points=False), object_width=0.04)
    assert not empty.success and empty.points_between == 0


class FakeVLM:
    def __init__(self, answer):
        self.answer, self.prompts = answer, []

    def ask(self, prompt, images=(), *, schema=None):
        self.prompts.append((prompt, len(images), schema["title"]))
        return self.answer


def test_vlm_grasp_check():
    episode = _holding_episode(0.04)
    vlm = FakeVLM('{"answer": "yes"}')
    assert check_grasp_vlm(episode, "green cube", vlm).success
    assert "green cube" in vlm.prompts[0][0] and vlm.prompts[0][1:] == (1, "yes_no")
    assert not check_grasp_vlm(episode, "green cube", FakeVLM("No.")).success
    from drake_twin.errors import VLMError

    with pytest.raises(VLMError):
        check_grasp_vlm(episode, "green cube", FakeVLM("maybe"))


def test_anygrasp_unavailable_names_what_is_missing(tmp_path):
    with pytest.raises(AdapterUnavailableError, match="sdk_path is not set.*anygrasp_sdk"):
        AnyGraspSource(AnyGraspConfig())
    cfg = AnyGraspConfig(sdk_path=tmp_path, license_path=tmp_path / "license", checkpoint_path=tmp_path)
    with pytest.raises(AdapterUnavailableError, match="license_path .* does not exist"):
        AnyGraspSource(cfg)
    (tmp_path / "license").mkdir()
    with pytest.raises(AdapterUnavailableError, match="cannot import 'gsnet'"):
        AnyGraspSource(cfg)


def test_perceive_cli_keeps_the_robot_out_of_the_segments(tmp_path):
    # with the robot in view its black base is a 'box' on the table: 'the two boxes' of the
    # bridge task was ambiguous between it and a support until the CLI masked the robot as plan() does
    from drake_twin.world.session import start_session

    session = start_session("cutlery_bridge", 0, path=tmp_path / "session")
    session.observe(tmp_path / "episode")
    assert load_episode(tmp_path / "episode").robot_state is not None
    out = tmp_path / "perceive"
    assert main(["perceive", str(tmp_path / "episode"), "--out", str(out)]) == 0
    spec = json.loads((out / "taskspec.json").read_text())
    assert spec["relation"] == "bridge" and len(spec["targets"]) == 2
    # both supports grounded off the robot base (at the world origin; the supports stand 0.4-0.5 m out)
    for name in ("target0_box", "target1_box"):
        cloud = np.load(out / "clouds" / f"{name}.npy")
        assert np.linalg.norm(cloud.mean(axis=0)[:2]) > 0.3
    assert main(["perceive", str(tmp_path / "episode"), "--out", str(tmp_path / "o2"), "--robot", "nope"]) == 2
