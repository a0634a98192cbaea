"""benchmarks/report.py (the Table II report) on synthetic trial results, the
stage logic of drake_twin.world.trial, and (slow) one quick benchmark run."""

from __future__ import annotations

import importlib.util
import json
import pathlib
import sys

import numpy as np
import pytest

from drake_twin.world.trial import STAGES, TrialResult, _place_stages

_ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load(name: str, file: str):
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _ROOT / "benchmarks" / file)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


report = _load("drake_twin_bench_report", "report.py")


def _trial(task: str, seed: int, fail_at: str | None, *, twin_ok: bool = True, chamfer: float = 0.002) -> dict:
    """A TrialResult dict that passes every stage before ``fail_at`` (None: success)."""
    stages, reached = {}, True
    for s in STAGES:
        if not reached:
            stages[s] = None
        elif s == fail_at:
            stages[s], reached = False, False
        else:
            stages[s] = twin_ok if s == "twin_ok" else True
    gap = {"place": [{"twin": "manipulated_x", "role": "manipulated", "true_object": "x", "source": "fit",
                      "chamfer": chamfer, "centroid_error": 0.003, "extent_error": 0.004, "mass_twin": 0.1,
                      "mass_true": 0.2, "mu_twin": 0.5, "mu_true": 0.6}]}
    return TrialResult(task, seed, fail_at is None, stages, fail_at, "" if fail_at is None else f"{fail_at} failed",
                       {"grasp_plan_s": 10.0 + seed, "place_plan_s": 60.0}, gap, 0.9, None).to_dict()


def _synthetic() -> list[dict]:
    # banana: 3 of 4 succeed (75 %); lemon: 1 of 2 (grasp not planned once, the held twin off);
    # stack: 0 of 2 (one judged no success in simulation, one crashed)
    return [_trial("banana_in_basket", 0, None), _trial("banana_in_basket", 1, None),
            _trial("banana_in_basket", 2, None), _trial("banana_in_basket", 3, "executed", twin_ok=False, chamfer=0.02),
            _trial("lemon_in_white_cup", 0, "grasp_planned"), _trial("lemon_in_white_cup", 1, None),
            _trial("stack_green_on_yellow", 0, "sim_success"), _crashed("stack_green_on_yellow", 1)]


def _crashed(task: str, seed: int) -> dict:
    """A trial whose worker crashed (benchmarks/_trial_worker.py): no stage reached."""
    return TrialResult(task, seed, False, {s: None for s in STAGES}, "error", "RuntimeError: boom",
                       {"trial_s": 1.0}).to_dict()


def test_success_table_counts_and_paper_figures():
    rows = {r["task"]: r for r in report.success_table(_synthetic())}
    # exact counts: integers and rates rounded to 0.1 %
    assert (rows["banana_in_basket"]["successes"], rows["banana_in_basket"]["trials"]) == (3, 4)
    assert rows["banana_in_basket"]["rate"] == pytest.approx(75.0, abs=0.05)
    assert rows["lemon_in_white_cup"]["rate"] == pytest.approx(50.0, abs=0.05)
    assert rows["stack_green_on_yellow"]["rate"] == pytest.approx(0.0, abs=0.05)
    assert rows["banana_in_basket"]["paper"] == pytest.approx(83.3, abs=1e-9)  # Table II, quoted
    assert not any(r["goal_met"] for r in rows.values())
    assert list(rows) == ["banana_in_basket", "lemon_in_white_cup", "stack_green_on_yellow"]  # paper order


def test_stage_counts_follow_the_trials():
    counts = report.stage_counts(_synthetic())
    # 7 trials perceive (the crashed one reaches no stage); 1 lemon trial stops at grasp_planned, so 6 reach grasp_executed
    assert counts["perceived"] == {"reached": 7, "passed": 7, "failed": 0}
    assert counts["grasp_planned"] == {"reached": 7, "passed": 6, "failed": 1}
    assert counts["grasp_executed"]["reached"] == 6
    assert counts["twin_ok"] == {"reached": 6, "passed": 5, "failed": 1}  # diagnostic: the banana trial goes on
    assert counts["sim_success"] == {"reached": 6, "passed": 5, "failed": 1}
    assert counts["executed"] == {"reached": 5, "passed": 4, "failed": 1}


def test_failure_matrix_has_one_count_per_failed_trial():
    tasks, columns, m = report.failure_matrix(_synthetic())
    assert int(m[:, :-1].sum()) == 4  # 4 failed trials, one stage each  # 3 failed trials, one stage each
    assert m[tasks.index("banana_in_basket"), columns.index("executed")] == 1
    assert m[tasks.index("banana_in_basket"), -1] == 1  # its twin was off
    assert m[tasks.index("lemon_in_white_cup"), columns.index("grasp_planned")] == 1
    assert m[tasks.index("stack_green_on_yellow"), columns.index("sim_success")] == 1
    assert m[tasks.index("stack_green_on_yellow"), columns.index("error")] == 1


def test_build_report_writes_every_file_with_the_numbers(tmp_path):
    summary = report.build_report(_synthetic(), tmp_path)
    for name in ("table.md", "table.json", "stages.md", "flow.png", "failures.md", "failures.png", "gap.md",
                 "timings.md", "trials.md"):
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 100, name
    for png in ("flow.png", "failures.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((tmp_path / "table.json").read_text())
    assert data["total"] == {"trials": 8, "successes": 4, "rate": pytest.approx(50.0, abs=0.05)}  # 4/8, 0.1 % rounding
    assert summary["failure_matrix"]["counts"] == data["failure_matrix"]["counts"]
    table = (tmp_path / "table.md").read_text()
    assert "| banana_in_basket | 4 | 3 | 75 | 83.3 | no |" in table
    gap = [g for g in data["gap"] if g["task"] == "banana_in_basket"][0]
    # median Chamfer of 2, 2, 2, 20 mm = 2 mm; float mm conversion, 1e-9
    assert gap["chamfer_mm"] == pytest.approx(2.0, abs=1e-9)
    assert gap["mass_true"] == pytest.approx(0.2, abs=1e-12)
    timings = (tmp_path / "timings.md").read_text()
    assert "| grasp_plan_s | 11.5 |" in timings  # median of 10, 11, 12, 13 s


def test_report_of_no_trials_is_an_empty_table(tmp_path):
    summary = report.build_report([], tmp_path)
    assert summary["total"] == {"trials": 0, "successes": 0, "rate": None}
    assert summary["table"] == []


def test_place_stages_from_candidates_json(tmp_path):
    rows = [{"reachable": False, "label": None}, {"reachable": True, "label": 0.0}]
    (tmp_path / "candidates.json").write_text(json.dumps({"key": "k", "data": {"candidates": rows}}))
    assert _place_stages(tmp_path) == {"reachable": True, "sim_success": False}
    rows[1]["label"] = 1.0
    (tmp_path / "candidates.json").write_text(json.dumps({"key": "k", "data": {"candidates": rows}}))
    assert _place_stages(tmp_path) == {"reachable": True, "sim_success": True}
    (tmp_path / "candidates.json").unlink()
    assert _place_stages(tmp_path) == {"reachable": None, "sim_success": None}


def test_trial_result_round_trips():
    t = _trial("cutlery_bridge", 5, "trajectory")
    assert TrialResult.from_dict(json.loads(json.dumps(t))).to_dict() == t


def test_unknown_task_is_a_clear_error(capsys):
    tasks = _load("drake_twin_bench_tasks", "tasks.py")
    with pytest.raises(SystemExit) as exc:
        tasks.main(["--tasks", "banana_in_bowl", "--out", "unused"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown task 'banana_in_bowl'" in err and "banana_in_basket" in err


@pytest.mark.slow
def test_quick_benchmark_of_one_task(tmp_path):
    tasks = _load("drake_twin_bench_tasks", "tasks.py")
    assert tasks.main(["--quick", "--tasks", "cube_in_box", "--workers", "1", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "table.json").read_text())
    assert data["total"]["trials"] == 1
    trial = json.loads((tmp_path / "trials" / "cube_in_box_0" / "trial.json").read_text())
    # the world's gt/ and the twins were both read: a positive, finite Chamfer for every grasp-phase twin
    assert trial["gap"]["grasp"] and all(np.isfinite(g["chamfer"]) and g["chamfer"] > 0 for g in trial["gap"]["grasp"])
