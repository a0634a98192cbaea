"""plan()'s candidate rollouts through the configured executor: serial and a process
pool of 2 give the same place plan for a seed (cube_in_box, short mode: 16
candidates); the geometric judge crosses a process boundary; bad executor input
gives clear errors."""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import ConfigError
from drake_twin.planning import PlanConfig, plan

SHORT = "candidates: {num_candidates: 16}\nmax_grasps: 20\n"


@pytest.fixture(scope="module")
def place_episode(tmp_path_factory):
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.session import start_session

    root = tmp_path_factory.mktemp("exec")
    session = start_session("cube_in_box", 0, path=root / "session")
    session.observe(root / "ep0")
    grasp = plan(root / "ep0", load_config(PlanConfig, SHORT), out_dir=root / "run_grasp", seed=0, review_html=False)
    report = execute_plan(session, grasp, out=root / "ep1")
    assert report.success, report.reason  # the place phase needs the cube in the gripper
    return root


def _without_timings(data):
    if isinstance(data, dict):
        return {k: _without_timings(v) for k, v in data.items() if k not in ("timings", "total_s")}
    if isinstance(data, list):
        return [_without_timings(v) for v in data]
    return data


def test_serial_and_process_plans_are_identical(place_episode):
    root = place_episode
    plans = {}
    serial_cfg = load_config(PlanConfig, SHORT + "executor: {kind: serial}\n")
    plans["serial"] = plan(root / "ep1", serial_cfg, out_dir=root / "run_place_serial", seed=0, review_html=False)
    # the process run starts from the serial run's perception and twins (the executor
    # is not part of the cache key): the library box's alignment differs between two
    # runs in the last bits (open3d), which is not the executor's doing
    shutil.copytree(root / "run_place_serial", root / "run_place_process")
    for name in ("candidates.json", "plan.json"):
        (root / "run_place_process" / name).unlink()
    pooled_cfg = load_config(PlanConfig, SHORT + "executor: {kind: process, workers: 2}\n")
    plans["process"] = plan(root / "ep1", pooled_cfg, out_dir=root / "run_place_process", seed=0, review_html=False)
    log = (root / "run_place_process" / "log.txt").read_text()
    # the copied log has the serial run's line; the second one is the pool's rollouts
    assert "twins: reused" in log and log.count("candidates: 16 sampled") == 2
    serial = json.loads((root / "run_place_serial" / "plan.json").read_text())
    pooled = json.loads((root / "run_place_process" / "plan.json").read_text())
    # exact: every candidate is rolled out from the same state with the same
    # per-index noise in one process or another (Drake is deterministic); only wall
    # times differ
    assert _without_timings(serial) == _without_timings(pooled)
    cands = {k: json.loads((root / f"run_place_{k}" / "candidates.json").read_text())["data"]["candidates"]
             for k in plans}
    assert _without_timings(cands["serial"]) == _without_timings(cands["process"])
    simulated = [c for c in cands["serial"] if c["label"] is not None]
    assert len(cands["serial"]) == 16 and len(simulated) >= 1  # the 16 candidates, some reachable and rolled out
    p = plans["serial"].success_probability
    assert p is not None and 0.5 < p <= 1.0  # chosen among simulated successes: above even odds


def test_geometric_judge_pickles_to_the_same_answers():
    from drake_twin.geometry import make_transform
    from drake_twin.planning.judges import GeometricJudge, TwinGeometry
    from drake_twin.sim.rollout import Outcome, Perturbation

    cube = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (0.0, 0.04)])
    box = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.1, 0.1) for z in (0.0, 0.08)])
    judge = GeometricJudge({"in": ["cube", "box"]}, {"cube": TwinGeometry(cube), "box": TwinGeometry(box, np.array([0, 0, 1.0]))},
                           "cube")
    copy = pickle.loads(pickle.dumps(judge))

    def outcome(p):
        X = {"cube": make_transform(p=p), "box": make_transform(p=[0.0, 0.0, 0.0])}
        return Outcome(X, X, 0.5, True, False, (), (), 0.0, Perturbation())

    inside, outside = outcome([0.0, 0.0, 0.01]), outcome([0.3, 0.0, 0.0])
    # exact: the same predicates on the same poses, before and after pickling
    assert (judge(inside), judge(outside)) == (copy(inside), copy(outside)) == (True, False)


def test_executor_config_errors():
    with pytest.raises(ConfigError, match="invalid value 'threads'.*'process', 'ray', 'serial'"):
        load_config(PlanConfig, "executor: {kind: threads}\n")
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        load_config(PlanConfig, "executor: {workers: 0}\n")


def test_executor_rejects_mismatched_indices_and_scene(tmp_path):
    from drake_twin.geometry import make_transform
    from drake_twin.runtime.executors import ExecutorConfig, make_executor
    from drake_twin.sim.rollout import Candidate
    from sim_twins import cube_on_box_spec

    spec = cube_on_box_spec(tmp_path)
    with make_executor(spec, ExecutorConfig(kind="serial")) as ex:
        with pytest.raises(ConfigError, match="indices has 2 entries for 1 candidates"):
            ex.run([Candidate(make_transform(p=[0.4, 0.0, 0.2]))], seed=0, indices=[0, 1])
        other = cube_on_box_spec(tmp_path / "other")
        with pytest.raises(ConfigError, match="not built from this spec"):
            make_executor(other, ExecutorConfig(kind="serial"), scene=ex.scene)


def test_ik_iteration_limit():
    from pydrake.multibody.plant import MultibodyPlant

    from drake_twin.sim.ik import IKConfig, solve_ik
    from drake_twin.sim.robot import add_robot, load_robot_config

    plant = MultibodyPlant(0.0)
    robot = add_robot(plant, load_robot_config("kinova_gen3_lite"))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    arm = robot.arm_position_indices(plant)
    home = plant.GetPositions(ctx).copy()
    q = home.copy()
    q[arm] += np.array([0.4, 0.3, -0.3, 0.2, 0.3, -0.4])  # a reachable target: forward kinematics of q
    plant.SetPositions(ctx, q)
    X_WG = plant.CalcRelativeTransform(ctx, plant.world_frame(), robot.tool_frame).GetAsMatrix4()
    plant.SetPositions(ctx, home)
    config = IKConfig(min_distance=0.0, restarts=0, max_iterations=100)
    result = solve_ik(plant, ctx, robot.tool_frame, X_WG, arm, config=config, rng=np.random.default_rng(0))
    assert result.success and result.position_error <= 1e-3  # the configured Euclidean tolerance (1 mm)
    with pytest.raises(ConfigError, match="max_iterations must be >= 1"):
        load_config(IKConfig, "max_iterations: 0\n")


def _diverges_left(outcome) -> float:
    """Module-level judge standing in for a diverging solve: raises for a release left of x = 0.4 m."""
    if outcome.X_WO_start["cube"][0, 3] < 0.4:
        raise RuntimeError("non-finite value on a pose input port")
    return 1.0


def test_a_diverged_rollout_does_not_stop_the_batch(tmp_path):
    from drake_twin.geometry import make_transform
    from drake_twin.runtime.executors import ExecutorConfig, make_executor
    from drake_twin.sim.rollout import Candidate
    from sim_twins import SUPPORT, cube_on_box_spec

    spec = cube_on_box_spec(tmp_path)
    cands = [Candidate(make_transform(p=[x, 0.0, SUPPORT[2] + 0.02])) for x in (0.38, 0.41)]
    with make_executor(spec, ExecutorConfig(kind="serial")) as ex:
        first, second = ex.run(cands, seed=0, judge=_diverges_left, indices=[5, 9])
    assert (first.index, second.index) == (5, 9)  # the given indices, in order
    assert first.outcomes == [] and "non-finite" in first.extra["diverged"]
    assert second.label == 1.0 and len(second.outcomes) == 1  # exact: one judged nominal rollout
