"""The world's command line: 'world render' writes a loadable Episode and a session,
'world execute' continues it from the saved state, 'demo' writes Episode + scene HTML."""

from __future__ import annotations

import math

import numpy as np

from drake_twin.cli import main
from drake_twin.episode import load_episode
from drake_twin.plan import save_plan
from drake_twin.world.session import load_session

from test_world_execute import grasp_plan


def test_render_then_execute_grasp(tmp_path, capsys):
    code = main(["world", "render", "cube_in_box", "--seed", "4", "--out", str(tmp_path / "episode_0")])
    assert code == 0, capsys.readouterr().err
    episode = load_episode(tmp_path / "episode_0")
    assert episode.color.shape == (480, 640, 3) and episode.depth.shape == (480, 640)
    K = episode.camera.intrinsics
    f = 240 / math.tan(math.radians(58.0) / 2)  # D405-like: 58° vertical FOV at 640x480
    assert abs(K.fx - f) < 1e-6 and abs(K.cx - 319.5) < 1e-9 and abs(K.cy - 239.5) < 1e-9
    assert episode.gripper_view is not None and episode.robot_state is not None
    assert episode.instruction == "put the yellow cube in the white box"
    session_dir = tmp_path / "world_session"
    session = load_session(session_dir)
    save_plan(grasp_plan(session, "yellow_cube"), tmp_path / "grasp.json")
    code = main(["world", "execute", str(session_dir), str(tmp_path / "grasp.json"), "--out", str(tmp_path / "episode_1")])
    assert code == 0, capsys.readouterr().err
    after = load_session(session_dir)
    assert after.phase == "holding" and after.held[0] == "yellow_cube"
    # The held cube moved with the tool: lifted 15 cm minus nothing (kinematic), > 10 cm up.
    assert after.world.object_poses()["yellow_cube"][2, 3] > 0.10
    assert load_episode(tmp_path / "episode_1").robot_state.gripper_width < 0.05


def test_demo_writes_episode_and_html(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path / "demo"), "--observe-only"])
    assert code == 0, capsys.readouterr().err
    episode = load_episode(tmp_path / "demo" / "episode")
    # The scene is visible: most pixels have depth (table fills the lower image).
    assert np.isfinite(episode.depth).mean() > 0.5
    html = (tmp_path / "demo" / "scene.html").read_text()
    # StaticHtml inlines meshcat.js (~2 MB) and the scene's commands.
    assert len(html) > 1_000_000 and "handle_command_bytearray" in html
