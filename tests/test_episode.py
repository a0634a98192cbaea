"""The Episode folder format: round trip and validation errors."""

import numpy as np
import pytest
import yaml

from drake_twin.episode import CameraInfo, CameraView, Episode, RobotState, load_episode, write_episode
from drake_twin.errors import EpisodeError
from drake_twin.geometry import CameraIntrinsics, look_at


def make_episode(depth_file="depth.png", scale=0.001, with_robot=True):
    rng = np.random.default_rng(0)
    K = CameraIntrinsics.from_fov_y(64, 48, np.deg2rad(58))
    cam = CameraInfo(intrinsics=K, X_WC=look_at([0.8, 0.0, 0.5], [0.3, 0.0, 0.0]), depth_file=depth_file, depth_scale=scale)
    depth = rng.uniform(0.3, 1.2, (48, 64)).astype(np.float32)
    depth[5, 7] = np.nan
    color = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    rs = RobotState(q={"joint_1": 0.1, "joint_2": -0.4}, X_WG=look_at([0.3, 0, 0.4], [0.3, 0, 0], up_W=(1, 0, 0)), gripper_width=0.05) if with_robot else None
    return Episode(view=CameraView(color, depth, cam), instruction="put the cube in the box", robot_state=rs)


@pytest.mark.parametrize("depth_file, scale, tol", [("depth.png", 0.001, 0.0005), ("depth.npy", 1.0, 1e-7)])
def test_round_trip(tmp_path, depth_file, scale, tol):
    # depth.png stores whole millimetres: rounding error is at most half a unit (0.5 mm)
    ep = make_episode(depth_file, scale)
    write_episode(ep, tmp_path / "ep")
    back = load_episode(tmp_path / "ep")
    assert np.array_equal(back.color, ep.color)
    ok = np.isfinite(ep.depth)
    assert np.isnan(back.depth[5, 7]) and back.depth.dtype == np.float32
    assert np.max(np.abs(back.depth[ok] - ep.depth[ok])) <= tol
    assert np.allclose(back.camera.X_WC, ep.camera.X_WC, atol=1e-9)
    assert np.allclose(back.camera.intrinsics.K, ep.camera.intrinsics.K)
    assert back.instruction == ep.instruction
    assert back.robot_state.q == ep.robot_state.q and back.robot_state.gripper_width == 0.05


def _edit_camera(folder, **changes):
    path = folder / "camera.yaml"
    data = yaml.safe_load(path.read_text())
    data.update(changes)
    path.write_text(yaml.safe_dump(data))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: (d / "color.png").unlink(), "missing color.png"),
        (lambda d: (d / "instruction.txt").unlink(), "missing instruction.txt"),
        (lambda d: (d / "camera.yaml").unlink(), "missing camera.yaml"),
        (lambda d: (d / "depth.png").unlink(), "names depth_file 'depth.png' but it is missing"),
        (lambda d: _edit_camera(d, width=128, K=[50, 0, 63.5, 0, 50, 23.5, 0, 0, 1]), "color.png is 64x48 but camera.yaml says 128x48"),
        (lambda d: _edit_camera(d, K=[50, 0, 300, 0, 50, 200, 0, 0, 1]), "lies outside the 64x48 image"),
        (lambda d: _edit_camera(d, depth_scale="mm"), "depth_scale must be a positive number"),
        (lambda d: _edit_camera(d, depth_file="depth.exr"), "unknown depth_file 'depth.exr'. Valid choices: 'depth.npy', 'depth.png'"),
        (lambda d: _edit_camera(d, distortion_model="fisheye9"), "unknown distortion_model 'fisheye9'"),
        (lambda d: _edit_camera(d, focal=3), "unknown key 'focal'"),
        (lambda d: _edit_camera(d, X_WC={"xyz": [0, 0]}), "X_WC"),
        (lambda d: (d / "instruction.txt").write_text("  \n"), "the instruction is empty"),
    ],
)
def test_bad_episodes_give_clear_errors(tmp_path, edit, message):
    write_episode(make_episode(), tmp_path / "ep")
    edit(tmp_path / "ep")
    with pytest.raises(EpisodeError) as err:
        load_episode(tmp_path / "ep")
    assert message in str(err.value)


def test_missing_folder(tmp_path):
    with pytest.raises(EpisodeError, match="does not exist"):
        load_episode(tmp_path / "nothing")


def test_failed_write_leaves_previous_episode_intact(tmp_path):
    write_episode(make_episode(), tmp_path / "ep")
    bad = make_episode()
    bad.view.color = bad.view.color.astype(np.float32)  # invalid: must be uint8
    with pytest.raises(EpisodeError):
        write_episode(bad, tmp_path / "ep")
    assert load_episode(tmp_path / "ep").instruction == "put the cube in the box"
    assert [p.name for p in tmp_path.iterdir()] == ["ep"]  # no temp folders left behind
