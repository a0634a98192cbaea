"""build_twin / build_twins / 'drake-twin twin' on a world-rendered Episode.

Tolerances: the base camera sees the objects from 0.75 m with depth noise
sigma = 0.5 mm + 2 mm/m^2 z^2 (about 1.6 mm); a fitted box or completed cup is
placed from thousands of such points, so its footprint centre lands within a few
millimetres (measured 1-2 mm); 6 mm leaves margin for the unseen back faces.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from drake_twin.cli import main
from drake_twin.episode import Episode, RobotState, load_episode, write_episode
from drake_twin.errors import ConfigError
from drake_twin.config import load_config
from drake_twin.geometry import invert, make_transform, rotation_from_rpy
from drake_twin.twin import (TwinConfig, build_twin, build_twins, gripper_exclude_fn,
                             load_perception_masks)
from twin_scenes import LABELS, render_scene

POSITION_TOL = 0.006  # m, see the module docstring


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    view, objects, poses = render_scene(3)
    folder = tmp_path_factory.mktemp("episode") / "episode"
    write_episode(Episode(view=view.view, instruction="put the yellow cube next to the blue cup"), folder)
    masks = tmp_path_factory.mktemp("masks")
    for name in LABELS:
        cv2.imwrite(str(masks / f"{name}.png"), view.mask(name).astype(np.uint8) * 255)
    return {"view": view, "objects": objects, "poses": poses, "episode": folder, "masks": masks}


def test_cube_twin_pose_mass_and_files(scene, tmp_path):
    view = scene["view"]
    twin = build_twin(view.view, view.mask("yellow_cube"), "yellow cube", rng=np.random.default_rng(0), out_dir=tmp_path)
    X_true = scene["poses"]["yellow_cube"]
    assert twin.source == "fit" and twin.kind == "box" and twin.alignment is None and twin.X_GO is None
    assert np.linalg.norm(twin.X_WO[:3, 3] - X_true[:3, 3]) < POSITION_TOL
    # 'yellow cube' names no material: the offline guess is solid plastic (1050 kg/m^3); the
    # true cube is wood (55 g). The fitted 45 mm box's volume is known to ~5 %, so the
    # twin is 1050 x 91 cm^3 = 96 g within 10 %: 1.7x the truth, the label's ambiguity.
    assert twin.material == "plastic"
    assert twin.mass == pytest.approx(1050.0 * 0.045 ** 3, rel=0.10)
    summary = json.loads((tmp_path / "yellow_cube.twin.json").read_text())
    assert summary["format"] == "drake_twin.twin/1" and summary["sdf"] == "yellow_cube.sdf"
    assert summary["mass"] == pytest.approx(twin.mass, rel=1e-12)  # written from the same number
    assert twin.sdf_path.is_file() and twin.mesh_path.is_file()


def test_material_override_sets_density(scene, tmp_path):
    view = scene["view"]
    config = load_config(TwinConfig, "material: wood\ncollision_max_faces: 40")
    twin = build_twin(view.view, view.mask("yellow_cube"), "yellow cube", config, rng=np.random.default_rng(0),
                      out_dir=tmp_path)
    # wood 600 kg/m^3: the true 55 g cube is 600 x 91 cm^3; same 10 % volume bound as above
    assert twin.material == "wood" and twin.mass == pytest.approx(scene["objects"]["yellow_cube"].mass, rel=0.10)


def test_grasped_twin_reports_X_GO(scene, tmp_path):
    view = scene["view"]
    X_WO = scene["poses"]["yellow_cube"]
    X_WG = make_transform(rotation_from_rpy([np.pi, 0.0, 0.4]), X_WO[:3, 3] + [0.0, 0.0, 0.08])  # above, not touching
    twin = build_twin(view.view, view.mask("yellow_cube"), "yellow cube", rng=np.random.default_rng(0),
                      out_dir=tmp_path, robot_state=RobotState(q={}, X_WG=X_WG, gripper_width=0.05))
    np.testing.assert_allclose(twin.X_GO, invert(X_WG) @ twin.X_WO, atol=1e-12)  # a composition: float error only


def test_more_views_of_a_held_object_carry_the_tools_motion(scene, tmp_path):
    """A second view of a grasped object: its motion is the tool's from the first robot
    state to the second (1e-12: a composition), the robot's points are removed at the
    second tool pose; a second view without a first robot state, or whose state has no
    tool pose, is a TwinError naming what is missing."""
    from drake_twin.twin.builder import TwinError, _moved_views, _robot_pad

    view, mask = scene["view"].view, scene["view"].mask("yellow_cube")
    X_WG = make_transform(rotation_from_rpy([np.pi, 0.0, 0.4]), [0.3, 0.0, 0.2])
    X_WG2 = make_transform(rotation_from_rpy([np.pi, 0.0, 0.4 + np.pi / 2]), [0.3, 0.0, 0.2])
    (moved,) = _moved_views([(view, mask, RobotState(q={}, X_WG=X_WG2, gripper_width=0.05))], X_WG, TwinConfig())
    np.testing.assert_allclose(moved.X_moved @ X_WG, X_WG2, atol=1e-12)
    state2 = RobotState(q={}, X_WG=X_WG2, gripper_width=0.05)
    p_W = X_WG2[:3, 3] + np.random.default_rng(0).uniform(-0.08, 0.08, (4000, 3))
    at_second = gripper_exclude_fn(X_WG2, 0.05, TwinConfig(), pad=_robot_pad(state2))(p_W)
    at_first = gripper_exclude_fn(X_WG, 0.05, TwinConfig(), pad=_robot_pad(state2))(p_W)
    assert np.array_equal(moved.exclude_fn(p_W), at_second) and at_second.sum() > 100
    assert not np.array_equal(at_second, at_first)  # the fingers turned with the wrist (a quarter turn)
    with pytest.raises(TwinError, match="need robot_state"):
        build_twin(view, mask, "yellow cube", rng=np.random.default_rng(0), out_dir=tmp_path,
                   more_views=[(view, mask, RobotState(q={}, X_WG=X_WG2, gripper_width=0.05))])
    with pytest.raises(TwinError, match=r"more_views\[0\]: its robot_state has no X_WG"):
        _moved_views([(view, mask, RobotState(q={}))], X_WG, TwinConfig())


def test_gripper_exclusion_keeps_the_held_object():
    X_WG = make_transform(rotation_from_rpy([0.0, 0.0, 0.5]), [0.3, 0.0, 0.2])
    is_robot = gripper_exclude_fn(X_WG, 0.05, TwinConfig())
    p_G = np.array([[0, 0, 0], [0, 0.01, 0.01], [0, 0.031, 0], [0, -0.031, 0], [0, 0, -0.045]])
    p_W = p_G @ X_WG[:3, :3].T + X_WG[:3, 3]
    # between the pads (|y| < 25 mm): object; inside a 12 mm finger at |y| = 31 mm, or the palm: robot
    assert is_robot(p_W).tolist() == [False, False, True, True, True]


def test_perception_folder_builds_every_object(scene, tmp_path):
    folder = tmp_path / "perception"
    (folder / "masks").mkdir(parents=True)
    for role, name in (("manipulated", "yellow_cube"), ("target0", "blue_cup")):
        cv2.imwrite(str(folder / "masks" / f"{role}_{name}.png"), scene["view"].mask(name).astype(np.uint8) * 255)
    objects = load_perception_masks(folder)
    assert [(o.role, o.name, o.label) for o in objects] == [("manipulated", "yellow_cube", "yellow cube"),
                                                             ("target0", "blue_cup", "blue cup")]
    twins = build_twins(load_episode(scene["episode"]), folder, rng=np.random.default_rng(0), out_dir=tmp_path / "out")
    for name, twin in twins.items():
        assert np.linalg.norm(twin.X_WO[:2, 3] - scene["poses"][name][:2, 3]) < POSITION_TOL, name
    listing = json.loads((tmp_path / "out" / "twins.json").read_text())
    assert [t["role"] for t in listing["twins"]] == ["manipulated", "target0"]


def test_cli_builds_one_twin(scene, tmp_path, capsys):
    rc = main(["twin", str(scene["episode"]), "--mask", str(scene["masks"] / "yellow_cube.png"),
               "--label", "yellow cube", "--out", str(tmp_path)])
    assert rc == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["name"] == "yellow_cube" and (tmp_path / "yellow_cube.sdf").is_file()
    assert np.linalg.norm(np.array(line["xyz"][:2]) - scene["poses"]["yellow_cube"][:2, 3]) < POSITION_TOL


def test_cli_bad_inputs_fail_clearly(scene, tmp_path, capsys):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((48, 64), 255, np.uint8))
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), np.zeros((480, 640), np.uint8))
    cases = [
        (["--mask", str(small), "--label", "cube"], "mask is 64x48 but the image is 640x480"),
        (["--mask", str(empty), "--label", "cube"], "mask is empty"),
        (["--mask", str(tmp_path / "nope.png"), "--label", "cube"], "does not exist"),
        (["--mask", str(small)], "--mask needs --label"),
    ]
    for extra, message in cases:
        rc = main(["twin", str(scene["episode"]), *extra, "--out", str(tmp_path / "out")])
        assert rc == 3, extra
        assert message in capsys.readouterr().err
    rc = main(["twin", str(tmp_path / "missing_episode"), "--mask", str(small), "--label", "cube", "--out", str(tmp_path)])
    assert rc == 3 and "does not exist" in capsys.readouterr().err
    bad_config = tmp_path / "twin.yaml"
    bad_config.write_text("collision_faces: 10\n")
    rc = main(["twin", str(scene["episode"]), "--mask", str(small), "--label", "cube", "--out", str(tmp_path),
               "--config", str(bad_config)])
    assert rc == 2 and "unknown key 'collision_faces'" in capsys.readouterr().err


def test_config_rejects_unknown_material():
    with pytest.raises(ConfigError, match="unknown material 'marble'. Valid choices: .*'wood'"):
        load_config(TwinConfig, "material: marble")


def test_gripper_exclusion_from_the_robot_pad_geometry():
    from drake_twin.sim.robot import load_robot_config

    pad = load_robot_config("kinova_gen3_lite").pad
    X_WT = make_transform(rotation_from_rpy([np.pi, 0.0, 0.3]), [0.4, 0.0, 0.2])
    is_robot = gripper_exclude_fn(X_WT, 0.05, TwinConfig(), pad=pad)
    X_WP = X_WT @ pad.X_TG()  # y: closing axis, origin between the pads
    finger = X_WP[:3, 3] + X_WP[:3, 1] * (0.025 + pad.thickness / 2)
    # the pads' centre (where the held object is) is kept, the middle of a finger pad is robot
    assert is_robot(np.array([X_WP[:3, 3], finger])).tolist() == [False, True]


def test_cli_on_a_perceive_folder(scene, tmp_path, capsys):
    """The folder 'drake-twin perceive' writes feeds 'drake-twin twin --perception'."""
    from drake_twin.perception.pipeline import perceive, write_perception

    episode = load_episode(scene["episode"])
    episode.instruction = "put the yellow cube in the blue cup"
    write_perception(perceive(episode, rng=np.random.default_rng(0)), tmp_path / "perception")
    rc = main(["twin", str(scene["episode"]), "--perception", str(tmp_path / "perception"), "--out", str(tmp_path / "twins")])
    assert rc == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines() if line.startswith("{")]
    truth = {"cube": "yellow_cube", "cup": "blue_cup"}  # perceive names masks by the TaskSpec nouns
    assert sorted(r["name"] for r in rows) == ["cube", "cup"]
    for row in rows:
        assert np.linalg.norm(np.array(row["xyz"][:2]) - scene["poses"][truth[row["name"]]][:2, 3]) < POSITION_TOL
    summary = json.loads((tmp_path / "twins" / "cube.twin.json").read_text())
    assert summary["label"] == "yellow cube"  # the ref's words from summary.json, not the bare noun
