"""The grasp phase's run folder as the place phase's prior (``plan(previous_run=...)``):
the predicted X_GO is exactly inv(X_WG_grasp) @ X_WO_twin, the targets are the grasp
phase's twins, and on the cube_in_box world the held twin lands near the world's true
X_GO (``world_session``'s held pose after the grasp execution). Bad priors are clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import PlanningError
from drake_twin.geometry import invert, pose_from_dict
from drake_twin.planning import PlanConfig, load_grasp_prior, plan, predict_X_GO
from drake_twin.twin.bop import symmetry_transforms  # the cube's 24 proper rotations

SHORT = "candidates: {num_candidates: 24}\nmax_grasps: 20\ntop_k: 1\n"


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.session import start_session

    root = tmp_path_factory.mktemp("prior")
    session = start_session("cube_in_box", 0, path=root / "session")
    session.observe(root / "ep0")
    config = load_config(PlanConfig, SHORT)
    grasp = plan(root / "ep0", config, out_dir=root / "run_grasp", seed=0, review_html=False)
    report = execute_plan(session, grasp, out=root / "ep1")
    assert report.success, report.reason
    place = plan(root / "ep1", config, out_dir=root / "run_place", seed=0, review_html=False,
                 previous_run=root / "run_grasp")
    return dict(root=root, grasp=grasp, place=place, held=session.held, config=config)


def test_predicted_X_GO_is_inverse_grasp_times_twin():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    X_WG, X_WO = np.eye(4), np.eye(4)
    X_WG[:3, :3], X_WG[:3, 3] = Rotation.random(random_state=1).as_matrix(), rng.normal(size=3)
    X_WO[:3, :3], X_WO[:3, 3] = Rotation.random(random_state=2).as_matrix(), rng.normal(size=3)
    # pure linear algebra on unit-scale poses: round-off is ~1e-15
    np.testing.assert_allclose(predict_X_GO(X_WG, X_WO), np.linalg.inv(X_WG) @ X_WO, atol=1e-12)


def test_place_phase_uses_the_grasp_prior(loop):
    root = loop["root"]
    twins = json.loads((root / "run_place" / "twins" / "twins.json").read_text())["data"]
    grasp_twins = json.loads((root / "run_grasp" / "twins" / "twins.json").read_text())["data"]
    assert {k: tw["from"] for k, tw in twins.items()} == {k: "grasp-phase prior" for k in grasp_twins}
    for name, tw in twins.items():
        if tw["role"] == "target":  # reused as-is: the same pose (exact copy of the stored dict)
            np.testing.assert_allclose(pose_from_dict(tw["X_WO"]), pose_from_dict(grasp_twins[name]["X_WO"]), atol=1e-12)
    held = loop["grasp"].grasp.object
    # the stored prediction is the formula applied to the grasp plan and grasp-phase twin (float round-off)
    expected = invert(loop["grasp"].grasp.X_WG) @ pose_from_dict(grasp_twins[held]["X_WO"])
    np.testing.assert_allclose(pose_from_dict(twins[held]["X_GO_predicted"]), expected, atol=1e-9)
    info = twins[held]["refinement"]
    assert isinstance(info["accepted"], bool)
    if info["accepted"]:  # an accepted refinement is local by construction (< 2 cm, < 20 deg)
        assert info["moved_m"] < 0.02 and info["turned_deg"] < 20.0


def test_held_twin_near_the_true_X_GO(loop):
    name, X_GO_true = loop["held"]
    twins = json.loads((loop["root"] / "run_place" / "twins" / "twins.json").read_text())["data"]
    X_GO = pose_from_dict(twins[loop["grasp"].grasp.object]["X_GO"])
    # 5 mm / 5 deg: a quarter of the 5 cm cube's half-width and well inside the box's clearance;
    # the fitted box's axes are only defined up to the cube's 24 symmetries
    assert np.linalg.norm(X_GO[:3, 3] - X_GO_true[:3, 3]) < 0.005
    turn = min(_angle_deg(X_GO[:3, :3].T @ X_GO_true[:3, :3] @ S) for S in symmetry_transforms("cube")[:, :3, :3])
    assert turn < 5.0, turn


def test_place_plan_with_prior_has_a_candidate(loop):
    # the plan is a place plan with a GP probability in (0, 1] (a simulated success was ranked)
    assert loop["place"].phase == "place"
    assert 0.0 < loop["place"].success_probability <= 1.0


def test_prior_changes_the_cache_key(loop, tmp_path):
    import shutil

    root = loop["root"]
    prior_copy = tmp_path / "grasp_copy"
    shutil.copytree(root / "run_grasp", prior_copy)
    data = json.loads((prior_copy / "twins" / "twins.json").read_text())
    data["data"][loop["grasp"].grasp.object]["mass"] += 0.001  # a changed prior
    (prior_copy / "twins" / "twins.json").write_text(json.dumps(data))
    # sha256 of plan.json + twins.json: equal files give equal keys, a changed one a different key
    assert load_grasp_prior(prior_copy).sha256 != load_grasp_prior(root / "run_grasp").sha256
    inputs = json.loads((root / "run_place" / "inputs.json").read_text())
    assert inputs["previous_run"]["sha256"] == load_grasp_prior(root / "run_grasp").sha256


def test_bad_prior_is_a_clear_error(loop, tmp_path):
    with pytest.raises(PlanningError, match="not a grasp-phase run folder.*plan.json"):
        load_grasp_prior(tmp_path)
    with pytest.raises(PlanningError, match="'place' plan; the prior must be a 'grasp' plan"):
        load_grasp_prior(loop["root"] / "run_place")


def test_a_flipped_prior_target_is_rebuilt(loop, tmp_path):
    import shutil

    from drake_twin.geometry import pose_to_dict

    root = loop["root"]
    prior = tmp_path / "grasp_flipped"
    shutil.copytree(root / "run_grasp", prior)
    data = json.loads((prior / "twins" / "twins.json").read_text())
    name = next(k for k, tw in data["data"].items() if tw["role"] == "target")
    X = pose_from_dict(data["data"][name]["X_WO"])
    X[:3, :3] = X[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # the box turned upside down: the aligner's tie
    data["data"][name]["X_WO"] = pose_to_dict(X)
    (prior / "twins" / "twins.json").write_text(json.dumps(data))
    plan(root / "ep1", loop["config"], out_dir=tmp_path / "place", seed=0, review_html=False, previous_run=prior)
    twins = json.loads((tmp_path / "place" / "twins" / "twins.json").read_text())["data"]
    assert twins[name]["from"] == "rebuilt"
    up = pose_from_dict(twins[name]["X_WO"])[:3, :3] @ np.asarray(twins[name]["opening_axis_O"])
    assert up[2] > 0.9  # the rebuilt box opens upwards (within ~25 deg of +z; it rests on the table)
