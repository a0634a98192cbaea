"""``drake-twin plan``, the headless planner's contract through drake_twin.cli.main:
the --json answer, --instruction, progress lines on stderr, and one test per
documented exit code (bad config, bad input, adapter missing, perception failure,
no feasible plan). VLM failures (exit 6) are tested in tests/test_plan_vlm.py."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from drake_twin.cli import PLAN_EXIT_CODES, build_parser, main
from drake_twin.errors import (AdapterUnavailableError, ConfigError, DrakeTwinError, EpisodeError, GroundingError,
                               InstructionParseError, ModelError, PlanFormatError, PlanningError, VLMError)
from drake_twin.geometry import pose_from_dict
from drake_twin.perception.cloud import PerceptionError
from drake_twin.twin.builder import TwinError


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    from drake_twin.world.session import start_session

    root = tmp_path_factory.mktemp("plan_cli")
    session = start_session("cube_in_box", 0, path=root / "session")
    session.observe(root / "ep0")
    short = root / "short.yaml"
    short.write_text("max_grasps: 12\ntop_k: 1\n")
    return dict(root=root, episode=root / "ep0", short=short, X_WO=session.world.object_poses())


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_grasp_plan_json_instruction_and_progress(world, capsys):
    run = world["root"] / "run_grasp"
    code, out, err = _run(capsys, "plan", world["episode"], "--phase", "grasp", "--out", run, "--json", "--seed", 0,
                          "--config", world["short"], "--instruction", "put the yellow block into the white box")
    assert code == 0, err
    answer = json.loads(out)  # stdout is exactly one JSON object
    assert answer["status"] == "ok" and answer["exit_code"] == 0 and answer["phase"] == "grasp"
    assert answer["plan"] == str(run / "plan.json") and (run / "plan.json").is_file()
    assert answer["success_probability"] is None  # a grasp plan carries the sampler's score, not a probability
    plan = json.loads((run / "plan.json").read_text())
    assert answer["target"]["object"] == "manipulated_block"  # the object named by --instruction
    np.testing.assert_array_equal(pose_from_dict(answer["target"]["X_WG"]), pose_from_dict(plan["grasp"]["X_WG"]))
    # the grasp closes on the true cube (frame O at its bottom centre): the pad centre
    # within 1.5 cm of its vertical axis (sensor noise, and pads off-centre on a face
    # still hold) and between its bottom and top (5 cm)
    p_WG, p_WO = pose_from_dict(answer["target"]["X_WG"])[:3, 3], world["X_WO"]["yellow_cube"][:3, 3]
    assert np.linalg.norm(p_WG[:2] - p_WO[:2]) < 0.015 and 0.0 < p_WG[2] - p_WO[2] < 0.05
    assert answer["timings"]["wall_s"] >= answer["timings"]["total_s"] > 0  # wall clock includes loading the config
    # --instruction reached the planner (and its cache key)
    assert json.loads((run / "taskspec.json").read_text())["instruction"] == "put the yellow block into the white box"
    assert json.loads((run / "inputs.json").read_text())["instruction"] == "put the yellow block into the white box"
    # plain progress lines on stderr, e.g. "grasps 2/12"
    lines = [ln for ln in err.splitlines() if re.fullmatch(r"grasps \d+/12", ln)]
    assert lines, err[-2000:]


def test_bad_config_and_command_line_exit_2(world, tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("judge: {kind: oracle}\n")
    code, out, err = _run(capsys, "plan", world["episode"], "--out", tmp_path / "r", "--config", bad, "--json")
    answer = json.loads(out)
    assert code == ConfigError.exit_code == 2 and answer["exit_code"] == 2 and answer["error"] == "ConfigError"
    assert "'geometric'" in answer["message"] and "Traceback" not in err  # lists the valid judge kinds
    code, _, err = _run(capsys, "plan", world["episode"], "--out", tmp_path / "r", "--instruction", "  ")
    assert code == 2 and "--instruction is empty" in err
    with pytest.raises(SystemExit) as exc:  # argparse: a usage error is exit 2 as well
        build_parser().parse_args(["plan", str(world["episode"]), "--out", "x", "--phase", "sideways"])
    assert exc.value.code == 2


def test_missing_episode_exit_3(tmp_path, capsys):
    code, out, err = _run(capsys, "plan", tmp_path / "missing", "--out", tmp_path / "r")
    assert code == EpisodeError.exit_code == 3 and "does not exist" in err and out == ""


def test_adapter_unavailable_exit_4(world, tmp_path, capsys):
    cfg = tmp_path / "anygrasp.yaml"
    cfg.write_text("perception: {grasp_source: anygrasp}\n")
    code, _, err = _run(capsys, "plan", world["episode"], "--phase", "grasp", "--out", tmp_path / "r", "--config", cfg)
    assert code == AdapterUnavailableError.exit_code == 4 and "AnyGrasp" in err and "install" in err


def test_unparseable_instruction_exit_5(world, tmp_path, capsys):
    code, out, err = _run(capsys, "plan", world["episode"], "--phase", "grasp", "--out", tmp_path / "r", "--json",
                          "--instruction", "sing me a song")
    answer = json.loads(out)
    assert code == InstructionParseError.exit_code == 5 and answer["error"] == "InstructionParseError"


def test_no_feasible_plan_exit_7(world, tmp_path, capsys):
    # place phase with an empty gripper: nothing is held near the tool frame
    code, out, err = _run(capsys, "plan", world["episode"], "--phase", "place", "--out", tmp_path / "r", "--json")
    answer = json.loads(out)
    assert code == PlanningError.exit_code == 7 and answer["status"] == "error"
    assert "is the gripper holding something" in answer["message"]


def test_exit_codes_distinct_and_documented():
    groups = {2: [ConfigError], 3: [EpisodeError, PlanFormatError, ModelError, TwinError],
              4: [AdapterUnavailableError], 5: [InstructionParseError, GroundingError, PerceptionError],
              6: [VLMError], 7: [PlanningError], 1: [DrakeTwinError]}
    for code, classes in groups.items():
        assert all(c.exit_code == code for c in classes), (code, classes)
        documented = re.search(rf"^  {code}\s+(.*)$", PLAN_EXIT_CODES, re.M)
        assert documented is not None, code
        assert all(c.__name__ in PLAN_EXIT_CODES for c in classes if c is not DrakeTwinError)
