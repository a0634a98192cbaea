"""Task map, judges (geometric, fake VLM, VLM over HTTP, both), candidate sampling and
the run folder's cache: pure numpy / loopback, no Drake scene."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import ConfigError, DrakeTwinError, VLMError
from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.planning import (BothJudge, CandidateConfig, GeometricJudge, TwinGeometry, VLMJudge,
                                 interaction_region, sample_place_candidates, success_condition)
from drake_twin.planning.regions import TargetGeometry
from drake_twin.runtime.run_folder import RunFolder, hash_folder, stage_key
from drake_twin.sim.rollout import Outcome, Perturbation


@pytest.mark.parametrize("relation, orientation, targets, expected", [
    ("in", "any", ["box"], {"in": ["cube", "box"]}),
    ("on", "any", ["box"], {"on": ["cube", "box"]}),
    ("stack_on", "any", ["box"], {"stacked": ["cube", "box"]}),
    ("bridge", "any", ["a", "b"], {"bridge": ["cube", "a", "b"]}),
    ("in_gap", "any", ["a", "b"], {"in_gap": ["cube", "a", "b"]}),
    ("on", "upright", ["box"], {"all": [{"on": ["cube", "box"]}, {"upright": ["cube"]}]}),
    ("on", "upside_down", ["box"], {"all": [{"on": ["cube", "box"]}, {"upside_down": ["cube"]}]}),
])
def test_taskmap_table(relation, orientation, targets, expected):
    # exact structural equality: the map is a table, no tolerance involved
    assert success_condition(relation, orientation, "cube", targets) == expected


def test_taskmap_errors_name_choices():
    with pytest.raises(ConfigError, match="Valid choices"):
        success_condition("under", "any", "cube", ["box"])
    with pytest.raises(ConfigError, match="needs 2 target"):
        success_condition("bridge", "any", "cube", ["box"])
    with pytest.raises(ConfigError, match="cannot also be a target"):
        success_condition("on", "any", "cube", ["cube"])


def _box_points(size, z0=0.0):
    sx, sy, sz = size
    g = np.stack(np.meshgrid([-sx / 2, sx / 2], [-sy / 2, sy / 2], [z0, z0 + sz], indexing="ij"), -1).reshape(-1, 3)
    return g


def _outcome(X_WO, **kw):
    defaults = dict(X_WO_start=X_WO, settle_time=0.5, at_rest=True, started_in_penetration=False, penetrations=(),
                    fallen=(), max_speed=0.0, perturbation=Perturbation())
    defaults.update(kw)
    return Outcome(X_WO=X_WO, **defaults)


GEOMETRY = {"cube": TwinGeometry(_box_points((0.04, 0.04, 0.04))),
            "box": TwinGeometry(_box_points((0.15, 0.12, 0.07)), np.array([0.0, 0.0, 1.0]))}
BOX = make_transform(None, [0.4, 0.1, 0.0])


def test_geometric_judge_in_and_out():
    judge = GeometricJudge({"in": ["cube", "box"]}, GEOMETRY, "cube")
    inside = _outcome({"cube": make_transform(None, [0.41, 0.1, 0.005]), "box": BOX})
    beside = _outcome({"cube": make_transform(None, [0.25, 0.1, 0.0]), "box": BOX})
    assert judge(inside) is True
    assert judge(beside) is False
    # a box tipped onto its side (opening horizontal) holds nothing
    tipped = _outcome({"cube": make_transform(None, [0.41, 0.1, 0.005]),
                       "box": make_transform(rotation_from_axis_angle([1, 0, 0], np.pi / 2), [0.4, 0.1, 0.06])})
    assert judge(tipped) is False
    ok, details = judge.details(_outcome(inside.X_WO, started_in_penetration=True))
    assert not ok and details["reason"] == "started in penetration"
    assert judge(_outcome(inside.X_WO, fallen=("cube",))) is False


def test_geometric_judge_rejects_unknown_names():
    with pytest.raises(ConfigError, match="unknown object"):
        GeometricJudge({"in": ["cube", "basket"]}, GEOMETRY, "cube")


class FakeVLM:
    def __init__(self, answers):
        self.answers, self.calls = list(answers), []

    def ask(self, prompt, images=(), *, schema=None):
        self.calls.append((prompt, len(images), schema))
        return self.answers.pop(0)


def test_vlm_judge_with_fake_vlm_and_both():
    image = np.zeros((8, 8, 3), np.uint8)
    out = _outcome({"cube": make_transform(None, [0.41, 0.1, 0.005]), "box": BOX}, image=image)
    vlm = FakeVLM(["yes", '{"answer": "no"}', "no"])
    judge = VLMJudge(vlm, "put the cube in the box")
    assert judge(out) is True
    assert judge(out) is False
    assert "put the cube in the box" in vlm.calls[0][0] and vlm.calls[0][1] == 1  # one image, the instruction
    both = BothJudge(GeometricJudge({"in": ["cube", "box"]}, GEOMETRY, "cube"), judge)
    assert both(out) is False  # geometry says yes, the VLM no: agreement required
    assert len(both.disagreements) == 1 and both.disagreements[0]["geometric"] is True
    with pytest.raises(DrakeTwinError, match="outcome image"):
        VLMJudge(FakeVLM(["yes"]), "x")(_outcome(out.X_WO))
    with pytest.raises(VLMError):
        VLMJudge(FakeVLM(["maybe"]), "x")(out)


def test_vlm_judge_over_http():
    from fake_vlm_server import FakeVLMServer, chat

    from drake_twin.vlm import OpenAIChatClient, VLMConfig

    out = _outcome({"cube": make_transform(None, [0.41, 0.1, 0.005]), "box": BOX}, image=np.zeros((8, 8, 3), np.uint8))
    with FakeVLMServer([chat('{"answer": "yes"}'), chat("no")]) as server:
        client = OpenAIChatClient(VLMConfig(base_url=server.base_url, model="fake", api_key_env=None, max_retries=0))
        judge = VLMJudge(client, "put the cube in the box")
        assert judge(out) is True and judge(out) is False
        assert len(server.requests) == 2


def test_candidates_inside_region_and_tool_pose():
    box_W = _box_points((0.15, 0.12, 0.07)) + [0.4, 0.1, 0.0]
    region = interaction_region("on", [TargetGeometry(box_W)])
    cube_O = _box_points((0.04, 0.04, 0.04))
    X_GO = make_transform(rotation_from_axis_angle([1, 0, 0], np.pi), [0.0, 0.0, 0.03])
    c = sample_place_candidates(region, cube_O, X_GO, CandidateConfig(num_candidates=64, clearance=0.01),
                                np.random.default_rng(0))
    # the default shares: half canonical (32), a quarter region-aligned (16), the rest uniform
    assert len(c) == 64 and sum(r == "uniform" for r in c.rotation) == 16
    assert sum(r.endswith("|aligned") for r in c.rotation) == 16
    for X_WO, X_WG in zip(c.X_WO, c.X_WG):
        p = cube_O @ X_WO[:3, :3].T + X_WO[:3, 3]
        centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
        # the object's box centre is over the top face (region footprint; 1e-9 m: float round-off)
        assert region.contains(np.r_[centre[:2], region.centroid[2]][None], tol=1e-9)[0]
        # the lowest point sits 'clearance' above the top (0.07 m): 1e-9 m round-off
        assert abs(p[:, 2].min() - 0.08) < 1e-9
        np.testing.assert_allclose(X_WG @ X_GO, X_WO, atol=1e-12)  # X_WG = X_WO inv(X_GO), exact up to round-off
    # the same seed gives the same candidates (exact)
    c2 = sample_place_candidates(region, cube_O, X_GO, CandidateConfig(num_candidates=64, clearance=0.01),
                                 np.random.default_rng(0))
    np.testing.assert_array_equal(c.X_WO, c2.X_WO)


def test_region_aligned_rotations_lay_a_long_box_across_a_bridge():
    from drake_twin.planning.candidates import region_aligned_rotations

    # two supports 0.2 m apart along a line at 30 degrees: the bridge region's x axis
    d = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    sup = _box_points((0.08, 0.12, 0.08))
    region = interaction_region("bridge", [TargetGeometry(sup + [0.3, 0.0, 0.0]),
                                           TargetGeometry(sup + [0.3, 0.0, 0.0] + 0.2 * d)])
    R, labels = region_aligned_rotations(region.R_WRegion)
    assert R.shape == (24, 3, 3) and len(set(labels)) == 6
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", R, R), np.tile(np.eye(3), (24, 1, 1)), atol=1e-12)  # rotations
    # lying flat with its long x axis along the support line: some rotations do it
    # exactly (1e-9: round-off), which a 45-degree yaw grid would miss by 15 degrees
    along = np.abs(R[:, :, 0] @ d)
    assert np.max(along) > 1 - 1e-9
    # x horizontal in 4 faces (upright, upside down, +-y down), along the line at 2 of the 4 turns each
    assert sum(abs(a - 1) < 1e-9 for a in along) == 8


def test_an_asked_orientation_is_sampled_with_its_axis_up():
    box_W = _box_points((0.2, 0.15, 0.1)) + [0.4, 0.1, 0.0]
    region = interaction_region("on", [TargetGeometry(box_W)])
    cup_O = _box_points((0.07, 0.07, 0.09))
    a_O = np.array([0.0, 0.0, 1.0])  # the cup's opening axis
    X_GO = make_transform(rotation_from_axis_angle([0, 1, 0], np.pi / 2), [0.0, 0.0, 0.03])
    for up, sign in ((a_O, 1.0), (-a_O, -1.0)):  # upright, upside down
        c = sample_place_candidates(region, cup_O, X_GO, CandidateConfig(num_candidates=40), np.random.default_rng(1),
                                    up_axis_O=up)
        oriented = [i for i, r in enumerate(c.rotation) if r == "oriented"]
        assert len(oriented) == 30  # oriented_fraction 0.75 of 40
        # every oriented candidate has the opening along world +-z exactly (1e-9: round-off)
        z = np.array([c.X_WO[i][:3, :3] @ a_O for i in oriented])
        np.testing.assert_allclose(z, np.tile([0.0, 0.0, sign], (30, 1)), atol=1e-9)
        # and yaws spread: at least 8 distinct ones among the 30 (4 region-aligned + random)
        yaws = {round(float(np.arctan2(c.X_WO[i][1, 0], c.X_WO[i][0, 0])), 6) for i in oriented}
        assert len(yaws) >= 8


def test_run_folder_cache(tmp_path):
    run = RunFolder(tmp_path / "run")
    key = stage_key({"a": 1}, [1, 2])
    assert key == stage_key({"a": 1}, [1, 2]) and key != stage_key({"a": 2}, [1, 2])
    assert run.cached("stage.json", key) is None
    run.store("stage.json", key, {"x": [1.5]})
    assert run.cached("stage.json", key) == {"x": [1.5]}
    assert run.cached("stage.json", stage_key("other")) is None
    (tmp_path / "ep").mkdir()
    (tmp_path / "ep" / "f.txt").write_text("abc")
    # sha256("abc"), the standard test vector
    assert hash_folder(tmp_path / "ep") == {"f.txt": "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"}
