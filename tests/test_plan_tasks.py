"""Three of the paper's Table II tasks planned and executed in the world at a fixed
seed, short mode (24 placement candidates, 12 grasps): every stage of the two-phase
loop passes and the world's ground-truth relation holds. One runs through
``drake-twin demo`` (report, review pages, summary); the others through
:func:`drake_twin.world.trial.run_trial`. Plus the planner's clear errors for a
target out of reach, an empty interaction region and no reachable rotation.

Seed 0 throughout. yellow_cube_in_white_box has a green distractor cube next to the
yellow one: it succeeds only because the planner models segments no task object was
grounded to as welded obstacles (``PlanConfig.obstacles``); without them the gripper
brushes the green cube. cutlery_bridge checks the two-support relation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from drake_twin.cli import main
from drake_twin.config import load_config
from drake_twin.errors import PlanningError
from drake_twin.planning import PlanConfig

SHORT = "candidates: {num_candidates: 24}\nmax_grasps: 12\ntop_k: 1\n"


def _world_predicates(out) -> dict:
    """The world's ground truth after the place execution (world_session/report_1.yaml)."""
    return yaml.safe_load((out / "world_session" / "report_1.yaml").read_text())["predicates"]


@pytest.mark.parametrize("task, seed, relation", [
    ("stack_green_on_yellow", 0, "stacked(green_cube, yellow_cube)"),
    ("yellow_cube_in_white_box", 0, "in(yellow_cube, white_box)"),
    ("cutlery_bridge", 0, "bridge(cutlery_box, support_box_a, support_box_b)"),
    # the held cup's twin comes from the grasp-phase prior; re-aligned from the occluded view it came out flipped
    ("blue_cup_upright_on_wooden_box", 0, ("on(blue_cup, wooden_box)", "upright(blue_cup)")),
])
def test_task_succeeds_in_the_world(task, seed, relation, tmp_path):
    from drake_twin.world.trial import run_trial

    trial = run_trial(task, seed, tmp_path, load_config(PlanConfig, SHORT))
    assert trial.success, (trial.failed_stage, trial.reason)
    # every stage passed, twin_ok included (twins within 1 cm Chamfer of the true objects)
    assert all(trial.stages.values()), trial.stages
    relations = relation if isinstance(relation, tuple) else (relation,)
    assert _world_predicates(tmp_path) == {r: True for r in relations}
    if task == "yellow_cube_in_white_box":  # the distractor went into both planning scenes as an obstacle
        for phase in ("plan_grasp", "plan_place"):
            twins = json.loads((tmp_path / phase / "twins" / "twins.json").read_text())["data"]
            assert [k for k, tw in twins.items() if tw["role"] == "obstacle"] == [
                k for k in twins if k.startswith("obstacle") and k.endswith("_green")] != []
    assert trial.predicted is not None and 0.0 < trial.predicted <= 1.0  # a GP probability of a simulated success


def test_demo_task_blue_can(tmp_path, capsys):
    cfg = tmp_path / "short.yaml"
    cfg.write_text(SHORT)
    out = tmp_path / "demo"
    code = main(["demo", "--task", "yellow_cube_in_blue_can", "--seed", "0", "--out", str(out), "--config", str(cfg)])
    report = capsys.readouterr().out
    assert code == 0, report
    assert "task yellow_cube_in_blue_can (seed 0): SUCCESS" in report and "executed ok" in report
    assert _world_predicates(out) == {"in(yellow_cube, blue_can)": True}
    for page in ("plan_grasp/review.html", "plan_place/review.html"):
        assert (out / page).stat().st_size > 10_000 and str(out / page) in report  # a real Meshcat page, listed
    summary = yaml.safe_load((out / "summary.yaml").read_text())
    assert summary["success"] is True and summary["scenario"] == "yellow_cube_in_blue_can"


def test_demo_unknown_task_lists_the_valid_ones(tmp_path, capsys):
    code = main(["demo", "--task", "cube_in_the_moon", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 3 and "unknown scenario 'cube_in_the_moon'" in err and "'stack_green_on_yellow'" in err


# ---------------------------------------------------------------- bad input


def _region(centroid, extent=(0.05, 0.05, 0.01)):
    from drake_twin.planning.regions import InteractionRegion

    return InteractionRegion(np.asarray(centroid, float), np.asarray(extent, float), np.eye(3), "on")


def test_target_out_of_reach_is_a_clear_planning_error(tmp_path):
    """A region 1.5 m from the robot base (the Gen3 Lite reaches ~0.76 m): no
    candidate is reachable, and choose() says so."""
    from drake_twin.geometry import make_transform
    from drake_twin.planning import CandidateConfig, check_reachability, sample_place_candidates
    from drake_twin.planning._phases import PlacePhase
    from drake_twin.sim.ik import IKConfig, solve_ik
    from drake_twin.sim.robot import add_robot, load_robot_config
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    robot = add_robot(plant, load_robot_config("kinova_gen3_lite"))  # base at the world origin
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    cube = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (0.0, 0.04)])
    X_GO = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.02])
    c = sample_place_candidates(_region([1.5, 0.0, 0.0]), cube, X_GO, CandidateConfig(num_candidates=6),
                                np.random.default_rng(0))
    arm = robot.arm_position_indices(plant)
    check_reachability(c, lambda X: (lambda r: (r.success, r.q_arm))(
        solve_ik(plant, ctx, robot.tool_frame, X, arm, config=IKConfig(restarts=1, min_distance=0.0), rng=np.random.default_rng(1))))
    assert not c.reachable.any()
    rows = [{"index": i, "label": None, "reachable": False} for i in range(len(c))]
    phase = PlacePhase.__new__(PlacePhase)  # choose() needs only its config and robot
    phase.config, phase.robot_config = PlanConfig(), None
    with pytest.raises(PlanningError, match="none of the 6 placement candidates is reachable by the arm"):
        PlacePhase.choose(phase, None, {"candidates": rows}, {}, "cube", X_GO, {})


def test_no_successful_candidate_and_empty_region_errors():
    from drake_twin.planning._phases import PlacePhase
    from drake_twin.planning.regions import sample_translations

    phase = PlacePhase.__new__(PlacePhase)
    phase.config, phase.robot_config = PlanConfig(), None
    rows = [{"index": i, "label": 0.0, "reachable": True} for i in range(3)]
    with pytest.raises(PlanningError, match=r"no placement candidate succeeded in simulation \(3 reachable"):
        PlacePhase.choose(phase, None, {"candidates": rows}, {}, "cube", np.eye(4), {"in": ["cube", "box"]})
    # an interaction region whose footprint admits no point: nothing to sample
    import dataclasses

    empty = dataclasses.replace(_region([0.4, 0.0, 0.0]), footprint=np.array([[0.0, 0.0, 1.0]]))  # 0x + 0y + 1 <= 0: never
    with pytest.raises(PlanningError, match="footprint is empty or degenerate"):
        sample_translations(empty, 4, np.random.default_rng(0), object_half_height=0.0, clearance=0.01)
    # two in-gap targets that touch: no gap to place into
    from drake_twin.planning.regions import TargetGeometry, interaction_region

    box = np.array([[x, y, z] for x in (0.0, 0.1) for y in (0.0, 0.1) for z in (0.0, 0.1)])
    with pytest.raises(PlanningError, match="touch or overlap"):
        interaction_region("in_gap", [TargetGeometry(box, None, "a"), TargetGeometry(box + [0.08, 0, 0], None, "b")])


def test_ungrounded_segments_become_welded_obstacles():
    from types import SimpleNamespace

    from drake_twin.planning.observe import _obstacles

    mask = np.zeros((4, 4), np.uint8)
    segments = [SimpleNamespace(id=i, mask=mask, descriptors=SimpleNamespace(colour=c))
                for i, c in enumerate(("yellow", "white", "green"))]
    obstacles = _obstacles(segments, {0, 1})  # the cube and the box are the task's
    assert [(o.key, o.role, o.label) for o in obstacles] == [("obstacle2_green", "obstacle", "green object")]
    assert obstacles[0].mask.dtype == bool
