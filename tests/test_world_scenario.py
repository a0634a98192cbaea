"""Scenario loading and seeded pose sampling, and the clear errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from drake_twin.cli import main
from drake_twin.errors import ScenarioError
from drake_twin.world.scenario import load_scenario, sample_object_poses

from world_scenes import primitive_scenario_yaml


def _vertices(scenario):
    import trimesh

    return {k: np.asarray(trimesh.load(s.mesh, force="mesh").vertices) for k, s in scenario.objects.items()}


def test_sampling_is_seeded_in_range_and_separated(tmp_path):
    scenario = load_scenario(primitive_scenario_yaml(tmp_path))
    verts = _vertices(scenario)
    a = sample_object_poses(scenario, verts, 5)
    b = sample_object_poses(scenario, verts, 5)
    c = sample_object_poses(scenario, verts, 6)
    assert all(np.array_equal(a[k], b[k]) for k in a)  # same seed, same poses (bit-exact)
    assert not np.allclose(a["cube"], c["cube"])
    for seed in range(20):
        X = sample_object_poses(scenario, verts, seed)["cube"]
        assert 0.30 <= X[0, 3] <= 0.40 and -0.12 <= X[1, 3] <= 0.0
        # Resting on the table: lowest vertex 0.5 mm above the top (the sampler's clearance).
        z_min = (verts["cube"] @ X[:3, :3].T + X[:3, 3])[:, 2].min()
        assert abs(z_min - 0.0005) < 1e-9
        # Footprint circles (cube 28 mm, can 35 mm radius) plus 1 cm never overlap.
        assert np.linalg.norm(X[:2, 3] - [0.35, 0.15]) >= 0.0283 + 0.035 + 0.01 - 1e-4


def _with(tmp_path, edit):
    data = yaml.safe_load(primitive_scenario_yaml(tmp_path))
    edit(data)
    return data


def test_unknown_key_is_named(tmp_path):
    data = _with(tmp_path, lambda d: d["objects"]["cube"].update(colour="red"))
    with pytest.raises(ScenarioError, match=r"unknown key 'colour'.*Valid keys"):
        load_scenario(data)


def test_bad_pose_range_is_named(tmp_path):
    data = _with(tmp_path, lambda d: d["objects"]["cube"]["pose_range"].update(x=[0.5, 0.3]))
    with pytest.raises(ScenarioError, match=r"pose_range.x must be \[low, high\]"):
        load_scenario(data)


def test_unknown_object_in_success_lists_objects(tmp_path):
    data = _with(tmp_path, lambda d: d.update(success={"in": ["cube", "basket"]}))
    with pytest.raises(ScenarioError, match=r"unknown object 'basket'.*'can', 'cube', 'table'"):
        load_scenario(data)


def test_unknown_library_object_lists_library(tmp_path):
    from drake_twin.world.truth import resolve_objects

    data = _with(tmp_path, lambda d: d["objects"].update(plate={"pose": {"xyz": [0.3, 0.0, 0.0]}}))
    with pytest.raises(ScenarioError, match=r"object 'plate': unknown object 'plate'. Valid objects: .*'banana'"):
        resolve_objects(load_scenario(data))


def test_bad_seed_type(tmp_path):
    scenario = load_scenario(primitive_scenario_yaml(tmp_path))
    with pytest.raises(ScenarioError, match="seed must be an integer"):
        sample_object_poses(scenario, _vertices(scenario), "3")


def test_overcrowded_range_fails_clearly(tmp_path):
    data = _with(tmp_path, lambda d: d["objects"]["cube"].update(pose_range={"x": [0.35, 0.35], "y": [0.15, 0.15]}))
    scenario = load_scenario(data)
    with pytest.raises(ScenarioError, match="could not place 'cube' without overlap"):
        sample_object_poses(scenario, _vertices(scenario), 0)


def test_cli_bad_scenario_exits_nonzero_without_traceback(tmp_path, capsys):
    code = main(["world", "render", "no_such_scenario", "--out", str(tmp_path / "ep")])
    err = capsys.readouterr().err
    assert code == ScenarioError.exit_code
    assert "unknown scenario 'no_such_scenario'" in err and "Traceback" not in err
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_with(tmp_path, lambda d: d.update(lighting="dim"))))
    code = main(["world", "render", str(bad), "--out", str(tmp_path / "ep")])
    err = capsys.readouterr().err
    assert code == ScenarioError.exit_code and "unknown key 'lighting'" in err and "Traceback" not in err


def test_cli_execute_missing_session_and_bad_plan(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    plan.write_text("{not json")
    code = main(["world", "execute", str(tmp_path / "nowhere"), str(plan)])
    err = capsys.readouterr().err
    assert code != 0 and "not valid JSON" in err and "Traceback" not in err


def test_cli_execute_without_session_names_the_fix(tmp_path, capsys):
    import numpy as np

    from drake_twin.plan import GraspTarget, JointTrajectory, Plan, save_plan

    plan = Plan(phase="grasp", robot="kinova_gen3_lite", trajectory=JointTrajectory(("j1",), np.array([0.0]), np.zeros((1, 1))),
                gripper=(), grasp=GraspTarget("cube", np.eye(4), 0.04))
    save_plan(plan, tmp_path / "plan.json")
    code = main(["world", "execute", str(tmp_path / "nowhere"), str(tmp_path / "plan.json")])
    err = capsys.readouterr().err
    assert code == ScenarioError.exit_code
    assert "has no session.yaml" in err and "world render" in err and "Traceback" not in err
