"""drake_twin.viz: review scene paths, candidate colours, the plan recording, the static
page and bad input. One module-scoped run folder and review (building it takes ~2 s)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from drake_twin.cli import main
from drake_twin.geometry import make_transform
from drake_twin.plan import GripperCommand, JointTrajectory, Plan, PlaceTarget
from drake_twin.viz import (
    CandidateView,
    TwinView,
    VizError,
    build_review_scene,
    gripper_width_at,
    label_name,
    probability_color,
    record_plan,
    review,
    show_cloud,
    write_review_html,
)
from viz_fixtures import CANDIDATES, DURATION, X_WO_CUBE, animation_frames, make_episode, make_run

Meshcat = pytest.importorskip("pydrake.geometry").Meshcat

# URLs meshcat.js mentions in code paths a review never takes (VR controller profiles,
# WebXR / gamepad hints, an XML namespace): none is loaded to draw the scene.
_ALLOWED_URLS = ("http://www.w3.org/", "https://immersiveweb.dev/",
                 "https://cdn.jsdelivr.net/npm/@webxr-input-profiles/", "https://developer.mozilla.org/",
                 "https://beej.us/")


@pytest.fixture(scope="module")
def meshcat():
    return Meshcat()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("viz")
    return make_run(root / "run", make_episode(root / "episode"))


@pytest.fixture(scope="module")
def scene(run_dir, meshcat):
    return review(run_dir, meshcat=meshcat, html=run_dir / "review.html")


def test_probability_colours_red_to_green():
    # exact: the colormap is piecewise linear with these values at its ends and middle
    assert probability_color(1.0) == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    assert probability_color(0.0) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert probability_color(0.5) == pytest.approx((1.0, 1.0, 0.0), abs=1e-12)
    assert probability_color(0.25) == pytest.approx((1.0, 0.5, 0.0), abs=1e-12)
    grey = probability_color(None)
    assert grey == probability_color(float("nan")) and grey[0] == grey[1] == grey[2]


def test_label_names_for_the_meshcat_tree():
    # the planner writes fractional success labels; None = never simulated
    assert [label_name(v) for v in (1.0, 0.0, 0.4, None)] == ["success", "failure", "partial", "unreachable"]
    assert label_name("upside down!") == "upside_down"


def test_review_scene_has_every_part(scene, meshcat):
    paths = scene.paths
    assert meshcat.HasPath(paths["cloud"]) and paths["cloud"] == "/observed/cloud"
    assert paths["twin/yellow_cube"] == "/scene/yellow_cube/yellow_cube"
    for key in ("twin/yellow_cube", "twin/white_box", "robot"):
        assert meshcat.HasPath(paths[key]), key
    assert meshcat.HasPath(paths["robot"] + "/base_link")
    # every candidate is filed under its judge label; an outcome only where it was simulated
    expected = {i: f"/candidates/{label_name(label)}/{i:03d}" for i, (_, label, _) in enumerate(CANDIDATES)}
    assert scene.candidate_paths == expected
    for i, (_, _, outcome) in enumerate(CANDIDATES):
        assert meshcat.HasPath(expected[i] + "/release/geometry_0")
        assert meshcat.HasPath(expected[i] + "/release/origin")
        assert meshcat.HasPath(expected[i] + "/outcome") == outcome


def test_recording_lasts_the_trajectory(scene, run_dir):
    assert scene.recording_duration == pytest.approx(DURATION, abs=1e-12)  # copied from the plan
    fps, last = animation_frames((run_dir / "review.html").read_text())
    # key frames are integer frames at the visualizer's rate: the last one is within a frame of the end
    assert fps == pytest.approx(64.0, abs=1e-9)
    assert last / fps == pytest.approx(DURATION, abs=1.0 / fps)


def test_static_page_is_self_contained(scene, run_dir):
    html = (run_dir / "review.html").read_text()
    # meshcat.js alone is ~2.2 MB; the scene's meshes, cloud and animation add more
    assert len(html) > 2_300_000
    external = [t for t in re.findall(r"<(?:script|link|img)\b[^>]*>", html) if re.search(r"(?:src|href)\s*=", t)]
    assert external == []
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", html))
    assert [u for u in urls if not u.startswith(_ALLOWED_URLS)] == []


def test_explicit_inputs_without_a_run_folder(run_dir):
    meshcat = Meshcat()
    twins = [TwinView("cube", run_dir / "twins" / "yellow_cube.sdf", X_WO_CUBE, manipulated=True)]
    p_W = np.random.default_rng(0).uniform(-0.1, 0.1, (200, 3))
    scene = build_review_scene(meshcat, twins, robot=None, p_W=p_W,
                               candidates=[CandidateView(7, X_WO_CUBE, 0.9, "success")])
    assert meshcat.HasPath("/scene/cube/yellow_cube") and meshcat.HasPath("/observed/cloud")
    assert scene.candidate_paths == {7: "/candidates/success/007"} and scene.robot is None
    empty = Meshcat().StaticHtml()
    # the mesh and 200 points make the page grow; 1 kB is far below what they take
    assert len(scene.html()) > len(empty) + 1000


def test_gripper_ramps_to_each_command():
    traj = JointTrajectory(("j",), np.array([0.0, 2.0]), np.zeros((2, 1)))
    plan = Plan("place", "r", traj, (GripperCommand(1.0, "open", None),), place=PlaceTarget("o", np.eye(4), np.eye(4)))
    w = lambda t: gripper_width_at(plan, t, 0.02, min_width=0.0, max_width=0.08)  # noqa: E731
    # linear ramp of 0.3 s from 0.02 to 0.08 m starting at the command; float rounding only
    assert w(0.5) == pytest.approx(0.02, abs=1e-12)
    assert w(1.15) == pytest.approx(0.05, abs=1e-12)
    assert w(1.9) == pytest.approx(0.08, abs=1e-12)


def test_cli_review_writes_the_page(run_dir, tmp_path, capsys):
    out = tmp_path / "page.html"
    assert main(["review", str(run_dir), "--html", str(out), "--no-wait"]) == 0
    assert out.stat().st_size > 2_300_000  # the same page as the library writes (see above)
    assert "review page written" in capsys.readouterr().out


def test_write_review_html_default_location(run_dir):
    path = write_review_html(run_dir)
    assert path == run_dir / "review.html" and path.stat().st_size > 2_300_000


def test_review_without_the_episode_has_no_cloud(tmp_path, run_dir):
    run = make_run(tmp_path / "run", tmp_path / "gone")  # inputs.json names a missing Episode
    meshcat = Meshcat()
    scene = review(run, meshcat=meshcat)
    assert "cloud" not in scene.paths and not meshcat.HasPath("/observed/cloud")
    assert scene.recording_duration == pytest.approx(DURATION, abs=1e-12)


# -- bad input --------------------------------------------------------------------------

def test_bad_run_folders(tmp_path, capsys):
    with pytest.raises(VizError, match="does not exist"):
        review(tmp_path / "nope", meshcat=None)
    (tmp_path / "empty").mkdir()
    with pytest.raises(VizError, match="not a run folder: it has no plan.json"):
        review(tmp_path / "empty")
    assert main(["review", str(tmp_path / "empty"), "--no-wait"]) == VizError.exit_code
    assert "no plan.json" in capsys.readouterr().err


def test_bad_run_files(tmp_path):
    run = make_run(tmp_path / "run", None)
    (run / "twins" / "twins.json").unlink()
    with pytest.raises(VizError, match="twin table 'twins.json' does not exist"):
        review(run)
    run = make_run(tmp_path / "run2", None)
    (run / "candidates.json").write_text(json.dumps({"phase": "place", "candidates": [{"index": 0}]}))
    with pytest.raises(VizError, match=r"candidates\[0\] is malformed .*X_WO"):
        review(run)


def test_bad_explicit_inputs(run_dir, tmp_path):
    sdf = run_dir / "twins" / "yellow_cube.sdf"
    with pytest.raises(VizError, match="SDF file .* does not exist"):
        TwinView("x", tmp_path / "missing.sdf", np.eye(4))
    with pytest.raises(VizError, match="X_WO must be a finite 4x4"):
        TwinView("x", sdf, np.eye(3))
    with pytest.raises(VizError, match=r"probability must be in \[0, 1\]"):
        CandidateView(0, np.eye(4), 1.5)
    with pytest.raises(VizError, match=r"\(N, 3\)"):
        show_cloud(Meshcat(), np.zeros((4, 2)))
    with pytest.raises(VizError, match="candidates need a manipulated twin"):
        build_review_scene(Meshcat(), [TwinView("x", sdf, np.eye(4))], robot=None, candidates=[CandidateView(0, np.eye(4))])


def test_plan_for_other_joints_is_refused(scene):
    traj = JointTrajectory(("a", "b"), np.array([0.0, 1.0]), np.zeros((2, 2)))
    plan = Plan("place", "kinova_gen3_lite", traj, (), place=PlaceTarget("yellow_cube", np.eye(4), np.eye(4)))
    with pytest.raises(VizError, match="lacks arm joints"):
        record_plan(scene, plan)
