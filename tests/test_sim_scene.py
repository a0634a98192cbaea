"""drake_twin.sim.scene: the planning plant is built once from twin SDFs and reused."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import ConfigError, ModelError
from drake_twin.geometry import make_transform
from drake_twin.sim.rollout import rollout
from drake_twin.sim.scene import SceneSpec, SimSettings, TwinSpec, build_scene

from sim_twins import box_twin_sdf, cube_on_box_spec


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return cube_on_box_spec(tmp_path_factory.mktemp("twins"))


@pytest.fixture(scope="module")
def scene(spec):
    return build_scene(spec)


def test_scene_holds_every_twin_at_its_sdf_mass(scene, spec):
    assert scene.twin_names == ["cube", "support"]
    assert scene.manipulated == "cube"
    # exact: write_sdf writes masses with repr(), a lossless round trip
    assert scene.default_mass == {"cube": 0.08, "support": 0.3}
    # table top, twins' and table's collision geometry: 3 proximity geometries
    assert len(scene.default_proximity) == 3


def test_one_diagram_and_context_serve_twenty_rollouts(scene):
    diagram, context, simulator = scene.diagram, scene.context, scene.simulator
    before = scene.rollouts
    rng = np.random.default_rng(0)
    X = make_transform(p=[0.40, 0.0, 0.10])
    first = rollout(scene, X, rng=rng)
    for k in range(18):
        rollout(scene, make_transform(p=[0.2 + 0.01 * k, 0.25, 0.03]), rng=rng)
    last = rollout(scene, X, rng=rng)
    assert scene.rollouts - before == 20
    assert scene.diagram is diagram and scene.context is context and scene.simulator is simulator
    # exact: resetting the one context leaves no trace of the 18 rollouts in between
    for name in first.X_WO:
        np.testing.assert_array_equal(first.X_WO[name], last.X_WO[name])
    assert first.settle_time == last.settle_time


def test_fixed_twin_is_welded(tmp_path):
    box = box_twin_sdf(tmp_path, "box", (0.1, 0.1, 0.05))
    cube = box_twin_sdf(tmp_path, "cube", (0.04, 0.04, 0.04))
    X_box = make_transform(p=[0.3, 0.1, 0.0])
    scene = build_scene(SceneSpec(twins=(TwinSpec("cube", cube, np.eye(4), manipulated=True),
                                         TwinSpec("box", box, X_box, fixed=True)), robot=None))
    out = rollout(scene, make_transform(p=[0.3, 0.1, 0.07]), rng=np.random.default_rng(0))
    # exact: a welded body has no state to integrate
    np.testing.assert_array_equal(out.X_WO["box"], X_box)
    # the cube lands on the box top (z = 0.05); 2 mm = the rest-height tolerance of the brief
    assert out.at_rest and abs(out.X_WO["cube"][2, 3] - 0.05) < 2e-3


def test_spec_errors_name_the_problem(tmp_path, spec):
    a, b = spec.twins
    with pytest.raises(ModelError, match="exactly one twin must be flagged manipulated.*'cube', 'support'"):
        SceneSpec(twins=(TwinSpec("cube", a.sdf, a.X_WO), b))
    with pytest.raises(ModelError, match="exactly one twin"):
        SceneSpec(twins=(a, TwinSpec("support", b.sdf, b.X_WO, manipulated=True)))
    with pytest.raises(ModelError, match="unique"):
        SceneSpec(twins=(a, TwinSpec("cube", b.sdf, b.X_WO)))
    with pytest.raises(ModelError, match="does not exist"):
        SceneSpec(twins=(a, TwinSpec("support", tmp_path / "nope.sdf", b.X_WO)))
    with pytest.raises(ModelError, match="4x4"):
        TwinSpec("x", a.sdf, np.eye(3))
    with pytest.raises(ModelError, match="cannot be fixed"):
        TwinSpec("x", a.sdf, np.eye(4), manipulated=True, fixed=True)
    with pytest.raises(ModelError, match="at least one twin"):
        SceneSpec(twins=())
    bad = tmp_path / "bad.sdf"
    bad.write_text("<sdf version='1.9'><model name='m'><link name='a'/><link name='b'/></model></sdf>")
    with pytest.raises(ModelError, match="2 links, expected one"):
        build_scene(SceneSpec(twins=(a, TwinSpec("bad", bad, np.eye(4))), robot=None))


def test_sim_settings_load_strictly():
    s = load_config(SimSettings, "time_step: 0.01\nhorizon: 1.5")
    assert (s.time_step, s.horizon) == (0.01, 1.5)  # exact: parsed literals
    with pytest.raises(ConfigError, match="unknown key 'timestep'.*'time_step'"):
        load_config(SimSettings, "timestep: 0.01")
    with pytest.raises(ConfigError, match="time_step must be in"):
        load_config(SimSettings, "time_step: 0.05")
    with pytest.raises(ConfigError, match="invalid value 'rigidd'.*'compliant', 'rigid'"):
        load_config(SimSettings, "table_hydroelastic: rigidd")
