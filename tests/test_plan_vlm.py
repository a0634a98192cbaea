"""plan() with the VLM outcome judge (judge.kind ``vlm`` and ``both``) against the
local fake OpenAI-compatible server (tests/fake_vlm_server.py) through
drake_twin.vlm.OpenAIChatClient, on the held-cube Episode of cube_in_box (short
mode: 8 candidates): labels follow the fake VLM's answers, each rolled-out
candidate's outcome picture is sent and saved as outcomes/<i>.png, ``both`` keeps
and logs the disagreements, and an unparseable answer is exit code 6."""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest
from PIL import Image

from drake_twin.cli import main
from drake_twin.config import load_config
from drake_twin.errors import VLMError
from drake_twin.planning import PlanConfig, plan
from fake_vlm_server import FakeVLMServer, chat

SHORT = "candidates: {num_candidates: 8}\nmax_grasps: 12\ntop_k: 1\n"
CAMERA = "camera: {width: 160, height: 120}"  # small pictures: the fake VLM does not look at them


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    """The Episode after a grasp executed in the world: the cube is in the gripper."""
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.session import start_session

    root = tmp_path_factory.mktemp("plan_vlm")
    session = start_session("cube_in_box", 0, path=root / "session")
    session.observe(root / "ep0")
    grasp = plan(root / "ep0", load_config(PlanConfig, SHORT), out_dir=root / "run_grasp", seed=0, review_html=False)
    report = execute_plan(session, grasp, out=root / "ep1")
    assert report.success, report.reason
    return root


def _config(kind: str, base_url: str) -> PlanConfig:
    return load_config(PlanConfig, SHORT + f"judge: {{kind: {kind}, {CAMERA}}}\n"
                       f"vlm: {{base_url: '{base_url}', model: fake, api_key_env: null, max_retries: 0}}\n")


def _asked(run) -> list[dict]:
    """Candidates the judge saw, in rollout (index) order: rolled out, not started in penetration."""
    rows = json.loads((run / "candidates.json").read_text())["data"]["candidates"]
    return [r for r in rows if r["label"] is not None and not r.get("diverged") and not r["started_in_penetration"]]


def _image(request) -> np.ndarray:
    url = next(c for c in request.body["messages"][0]["content"] if c["type"] == "image_url")["image_url"]["url"]
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))))


def test_vlm_judge_labels_follow_the_answers(held):
    answers = ["yes", "no"]
    with FakeVLMServer(rule=lambda k, body: chat(answers[k % 2])) as server:
        result = plan(held / "ep1", _config("vlm", server.base_url), out_dir=held / "run_vlm", seed=0,
                      review_html=False)
    run = held / "run_vlm"
    asked = _asked(run)
    assert len(asked) >= 2 and len(server.requests) == len(asked)  # one question per judged rollout
    # the labels are the VLM's answers, in order (yes, no, yes, ...): exact 0/1 values
    assert [r["label"] for r in asked] == [1.0 - (k % 2) for k in range(len(asked))]
    assert result.metadata["label"] == 1.0  # the plan is one the VLM said yes to
    prompt = server.requests[0].body["messages"][0]["content"][0]["text"]
    assert "put the yellow cube in the white box" in prompt
    for r, request in zip(asked, server.requests):
        saved = np.asarray(Image.open(run / r["outcome_image"]))
        assert r["outcome_image"] == f"outcomes/{r['index']}.png" and saved.shape == (120, 160, 3)
        np.testing.assert_array_equal(saved, _image(request))  # the picture sent is the one saved (lossless PNG)
        assert saved.std() > 5.0  # not blank: table, box and cube in view (a flat image has std 0)


def test_both_judge_keeps_and_logs_disagreements(held):
    with FakeVLMServer(rule=lambda k, body: chat("yes")) as server:
        plan(held / "ep1", _config("both", server.base_url), out_dir=held / "run_both", seed=0, review_html=False)
    run = held / "run_both"
    asked = _asked(run)
    data = json.loads((run / "candidates.json").read_text())["data"]
    # the VLM says yes to all, so the label is the geometric verdict, and every
    # geometric failure is a disagreement (exact counts)
    failures = [r for r in asked if r["label"] == 0.0]
    assert len(server.requests) == len(asked) and len(data["disagreements"]) == len(failures)
    assert all(d["geometric"] is False and d["vlm"] is True for d in data["disagreements"])
    log = (run / "log.txt").read_text()
    assert log.count("judges disagree") == len(failures)
    assert f"judges: {len(failures)} disagreement(s)" in log


def test_unparseable_vlm_answer_is_exit_6(held, tmp_path, capsys):
    with FakeVLMServer(rule=lambda k, body: chat("perhaps")) as server:
        cfg = tmp_path / "vlm.yaml"
        cfg.write_text(SHORT + f"judge: {{kind: vlm, {CAMERA}}}\n"
                       f"vlm: {{base_url: '{server.base_url}', model: fake, api_key_env: null, max_retries: 0}}\n")
        code = main(["plan", str(held / "ep1"), "--out", str(tmp_path / "run"), "--config", str(cfg), "--json"])
    answer = json.loads(capsys.readouterr().out)
    assert code == VLMError.exit_code == 6 and answer["error"] == "VLMError" and "perhaps" in answer["message"]
    assert len(server.requests) == 1  # the first unparseable answer stops the planner
