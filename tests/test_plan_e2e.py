"""plan() end to end on the cube_in_box world scenario (short mode: 24 candidates):
both phases' plans succeed when the world executes them; a rerun of the place phase
reuses the run folder (no rollouts) and yields the same plan; the trajectory check
rejects a path through an obstacle; bad inputs give clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drake_twin.cli import main
from drake_twin.config import load_config
from drake_twin.errors import ConfigError, EpisodeError
from drake_twin.plan import load_plan
from drake_twin.planning import PlanConfig, Segment, plan

SHORT = "candidates: {num_candidates: 24}\nmax_grasps: 20\n"


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.session import start_session

    root = tmp_path_factory.mktemp("loop")
    session = start_session("cube_in_box", 0, path=root / "session")
    session.observe(root / "ep0")
    config = load_config(PlanConfig, SHORT)
    grasp = plan(root / "ep0", config, out_dir=root / "run_grasp", seed=0)
    grasp_report = execute_plan(session, grasp, out=root / "ep1")
    place = plan(root / "ep1", config, out_dir=root / "run_place", seed=0)
    scene_box = {}
    place_report = execute_plan(session, place, out=root / "ep2")
    return dict(root=root, config=config, grasp=grasp, place=place, grasp_report=grasp_report,
                place_report=place_report, scene_box=scene_box)


def test_both_phases_succeed_in_the_world(loop):
    assert loop["grasp"].phase == "grasp" and loop["place"].phase == "place"  # phase: auto from the gripper width
    assert loop["grasp_report"].success, loop["grasp_report"].reason
    assert loop["place_report"].success and loop["place_report"].task_success, loop["place_report"].reason
    # the world's ground truth: the cube ended in the box (the scenario's condition)
    assert loop["place_report"].predicates["in(yellow_cube, white_box)"] is True
    p = loop["place"].success_probability
    assert p is not None and 0.5 < p <= 1.0  # chosen among simulated successes: the GP puts it above even odds


def test_run_folder_contents(loop):
    run = loop["root"] / "run_place"
    for name in ("config.yaml", "inputs.json", "taskspec.json", "candidates.json", "plan.json", "log.txt",
                 "twins/twins.json"):
        assert (run / name).is_file(), name
    inputs = json.loads((run / "inputs.json").read_text())
    assert len(inputs["files"]["color.png"]) == 64  # a SHA-256 hex digest
    twins = json.loads((run / "twins/twins.json").read_text())["data"]
    # the open box is the hollow library twin, the cube a fitted primitive (mesh_source: auto)
    sources = {tw["role"]: tw["source"] for tw in twins.values()}
    assert sources == {"target": "library", "manipulated": "fit"}
    cands = json.loads((run / "candidates.json").read_text())["data"]["candidates"]
    assert len(cands) == 24
    simulated = [c for c in cands if c["label"] is not None]
    assert all(c["reachable"] for c in simulated) and all("probability" in c for c in simulated)
    assert all(c["label"] is None for c in cands if not c["reachable"])  # unreachable ones are not rolled out


def test_the_plan_takes_the_most_robust_of_the_best_successes(loop):
    cands = json.loads((loop["root"] / "run_place/candidates.json").read_text())["data"]["candidates"]
    checked = [c for c in cands if "robust" in c]
    good = [c for c in cands if c["label"] is not None and c["label"] > 0]
    # the robust_top (8) most probable successes, or all of them when fewer
    assert len(checked) == min(8, len(good))
    top = sorted(good, key=lambda c: -c["probability"])[:len(checked)]
    assert {c["index"] for c in checked} == {c["index"] for c in top}
    for c in checked:  # 4 perturbed rollouts each, success = their mean (exact: 4 labels of 0 / 1)
        assert len(c["robust_successes"]) == 4 and c["robust"] == np.mean(c["robust_successes"])
    # the chosen one is the most robust (its trajectory was free: the loop succeeded)
    chosen = cands[loop["place"].metadata["candidate"]]
    assert chosen["robust"] == max(c["robust"] for c in checked)


def test_resume_reuses_rollouts_and_gives_the_same_plan(loop):
    run = loop["root"] / "run_place"
    again = plan(loop["root"] / "ep1", loop["config"], out_dir=run, seed=0)
    log = (run / "log.txt").read_text()
    assert "reused from the run folder (no rollouts)" in log
    # identical plan: same poses (exact JSON round trip) and trajectory
    np.testing.assert_array_equal(again.place.X_WO, loop["place"].place.X_WO)
    np.testing.assert_array_equal(again.trajectory.positions, loop["place"].trajectory.positions)


def _place_phase_checker(loop, scratch: str):
    """The place phase of the loop's run (its twins) with a fresh planning scene and checker."""
    from drake_twin.episode import load_episode
    from drake_twin.planning._phases import PlacePhase
    from drake_twin.planning.observe import Observed
    from drake_twin.planning.trajectory import SceneChecker
    from drake_twin.runtime.run_folder import RunFolder

    phase = PlacePhase(load_episode(loop["root"] / "ep1"), loop["config"], RunFolder(loop["root"] / scratch), "k")
    twins = json.loads((loop["root"] / "run_place/twins/twins.json").read_text())["data"]
    scene = phase.scene(twins, Observed(None, [], 0.0))
    return phase, scene, SceneChecker(scene)


def test_trajectory_check_rejects_a_path_through_an_obstacle(loop):
    _, _, checker = _place_phase_checker(loop, "scratch")
    q = loop["place"].trajectory.positions
    free = Segment(q[:2], label="planned")
    assert checker.check_segment(free, 0.02) is None  # the planned carry is free
    # an obstacle on the path: the (free) cube twin put 6 cm behind the pads of the
    # carry's second configuration, i.e. inside the wrist
    from drake_twin.geometry import make_transform

    X_WG = checker.set_state(q[1])
    checker.set_twin_pose(loop["place"].place.object, X_WG @ make_transform(None, [0.0, 0.0, -0.06]))
    blocked = Segment(q[:2], label="through the obstacle")
    why = checker.check_segment(blocked, 0.02)
    assert why is not None and "through the obstacle" in why and "robot" in why


def test_transfer_goes_over_an_obstacle_through_a_via_point(loop):
    from drake_twin.geometry import make_transform

    phase, scene, checker = _place_phase_checker(loop, "scratch2")
    q = loop["place"].trajectory.positions
    q0, q_pre = q[0], q[1]
    # the free cube twin as an obstacle inside the wrist (6 cm behind the pads) at the middle
    # of the straight joint-space move
    X_mid = checker.set_state(0.5 * (q0 + q_pre))
    checker.set_twin_pose(loop["place"].place.object, X_mid @ make_transform(None, [0.0, 0.0, -0.06]))
    assert checker.check_segment(Segment(np.vstack([q0, q_pre]), label="straight"), 0.02) is not None
    vias, why = phase._transfer(scene, checker, q0, q_pre, None, 0)
    assert why is None and len(vias) >= 1
    path = Segment(np.vstack([q0, *vias, q_pre]), label="via")
    assert checker.check_segment(path, 0.02) is None  # the returned route is free at the checker's resolution
    # the route passes higher than the blocked straight move: >= 5 cm above the obstacle's
    # height at its first via (the via heights are 10 / 20 cm above an end of the move)
    z_via = checker.set_state(vias[0])[2, 3]
    assert z_via > X_mid[2, 3] + 0.05


def test_cli_plan_errors(tmp_path, capsys):
    code = main(["plan", str(tmp_path / "missing"), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == EpisodeError.exit_code and "does not exist" in err and "Traceback" not in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("candidates: {num_candidate: 3}\n")
    code = main(["plan", str(tmp_path / "missing"), "--out", str(tmp_path / "run"), "--config", str(bad)])
    err = capsys.readouterr().err
    assert code == ConfigError.exit_code and "num_candidate" in err and "Valid keys" in err


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="Valid choices"):
        load_config(PlanConfig, "phase: sideways\n")
    with pytest.raises(ConfigError, match="num_candidates"):
        load_config(PlanConfig, "candidates: {num_candidates: 0}\n")
    with pytest.raises(ConfigError, match="robust_top"):
        load_config(PlanConfig, "robust_top: -1\n")
    with pytest.raises(ConfigError, match="aligned_fraction"):
        load_config(PlanConfig, "candidates: {canonical_fraction: 0.8, aligned_fraction: 0.3}\n")
