"""drake_twin.sim.rollout: releases settle at the right height; penetrating starts
are rejected; perturbations of friction, mass and pose act through the context.

The contact settings (compliant twins on a compliant table, SAP relaxation time
50 ms, h = 5 ms) are justified by the settling tests here; the measurements that
ruled out the alternatives (rigid table, point contact) are in SimSettings' docstring
and benchmarks/rollouts.py."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import ConfigError
from drake_twin.geometry import make_transform, rotation_angle, rotation_from_axis_angle
from drake_twin.sim.rollout import (Candidate, Perturbation, PerturbationConfig, evaluate_candidate, rollout,
                                    sample_perturbations)
from drake_twin.sim.scene import RobotSpec, SceneSpec, TwinSpec, build_scene

from sim_twins import CUBE, SUPPORT, box_twin_sdf, cube_on_box_spec


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return build_scene(cube_on_box_spec(tmp_path_factory.mktemp("twins")))


@pytest.mark.parametrize("xy, top", [((0.40, 0.0), SUPPORT[2]), ((0.20, 0.25), 0.0)], ids=["on_box", "on_table"])
def test_cube_dropped_2cm_settles_at_the_right_height(scene, xy, top):
    out = rollout(scene, make_transform(p=[*xy, top + 0.02]), rng=np.random.default_rng(0))
    assert not out.started_in_penetration and not out.fell_off_table
    # at rest = every twin below 1e-2 m/s and rad/s, well inside the 2 s horizon
    assert out.at_rest and out.max_speed < 1e-2 and out.settle_time < 1.0
    # 2 mm: the compliant contact sinks < 1 mm under a 80 g cube (measured 0.8 mm)
    assert abs(out.X_WO["cube"][2, 3] - top) < 2e-3
    np.testing.assert_allclose(out.X_WO["cube"][:2, 3], xy, atol=2e-3)  # a straight drop stays put
    assert rotation_angle(out.X_WO["cube"][:3, :3]) < 0.02  # and flat (rad)


def test_tumbling_drops_all_come_to_rest(scene):
    rng = np.random.default_rng(3)
    rests = []
    for k in range(4):
        R = rotation_from_axis_angle(rng.standard_normal(3), rng.uniform(0.3, 1.2))
        out = rollout(scene, make_transform(R, [0.2 + 0.05 * k, 0.25, 0.06]), rng=rng)
        rests.append(out.at_rest)
    assert all(rests)  # exact: every drop must end at rest before the horizon (12/12 measured)


def test_penetrating_start_is_rejected_without_simulating(scene):
    X = make_transform(p=[0.40, 0.0, SUPPORT[2] - 0.01])  # 10 mm into the support
    out = rollout(scene, X, rng=np.random.default_rng(0))
    assert out.started_in_penetration and out.settle_time == 0.0
    ((a, b, depth),) = out.penetrations
    assert {a, b} == {"cube", "support"}
    assert depth == pytest.approx(0.01, abs=1e-3)  # point-pair depth of two boxes, 1 mm of mesh rounding
    np.testing.assert_array_equal(out.X_WO["cube"], X)  # exact: nothing moved
    # 1 mm overlap is inside the 2 mm tolerance (perceived poses touch)
    touching = rollout(scene, make_transform(p=[0.40, 0.0, SUPPORT[2] - 0.001]), rng=np.random.default_rng(0))
    assert not touching.started_in_penetration


def test_release_beyond_the_edge_falls_off(scene):
    out = rollout(scene, make_transform(p=[0.35, 0.62, 0.03]), rng=np.random.default_rng(0))  # table edge y = 0.6
    assert out.fell_off_table and out.fallen == ("cube",)
    assert out.X_WO["cube"][2, 3] < -0.02  # below the table top by more than the 2 cm margin


def test_friction_scale_acts_per_context(tmp_path):
    """A cube on a welded 25° ramp: mu = 0.6 > tan 25° = 0.47 holds, 0.5 x 0.6 = 0.3 slides."""
    ramp = box_twin_sdf(tmp_path, "ramp", (0.3, 0.3, 0.02), mass=1.0)
    cube = box_twin_sdf(tmp_path, "cube", CUBE, mass=0.08)
    X_ramp = make_transform(rotation_from_axis_angle([1, 0, 0], np.radians(25)), [0.4, 0.0, 0.1])
    scene = build_scene(SceneSpec(twins=(TwinSpec("cube", cube, np.eye(4), manipulated=True),
                                         TwinSpec("ramp", ramp, X_ramp, fixed=True)), robot=None))
    X_on = X_ramp @ make_transform(p=[0.0, 0.0, 0.021])
    rng = np.random.default_rng(0)
    held = rollout(scene, X_on, rng=rng)
    slid = rollout(scene, X_on, rng=rng, perturbation=Perturbation(friction_scale=0.5))
    again = rollout(scene, X_on, rng=rng)
    # held: within 2 cm of the release (sticking, small settling creep); slid: off the 15 cm half-ramp
    assert np.linalg.norm(held.X_WO["cube"][:3, 3] - X_on[:3, 3]) < 0.02
    assert np.linalg.norm(slid.X_WO["cube"][:3, 3] - X_on[:3, 3]) > 0.15
    # exact: the scale is restored in the context, the nominal rollout repeats bit for bit
    np.testing.assert_array_equal(held.X_WO["cube"], again.X_WO["cube"])


def test_mass_scale_sets_context_masses(scene):
    rollout(scene, make_transform(p=[0.2, 0.25, 0.02]), rng=np.random.default_rng(0),
            perturbation=Perturbation(mass_scale=1.5))
    for name, body in scene.bodies.items():
        # exact up to one rounding of the product
        assert body.get_mass(scene.plant_context) == pytest.approx(1.5 * scene.default_mass[name], rel=1e-15)
    rollout(scene, make_transform(p=[0.2, 0.25, 0.02]), rng=np.random.default_rng(0))
    assert scene.bodies["cube"].get_mass(scene.plant_context) == scene.default_mass["cube"]  # exact: restored


def test_pose_noise_moves_the_release_and_slides_the_targets(scene):
    X = make_transform(p=[0.40, 0.0, SUPPORT[2] + 0.03])
    p = Perturbation(pose_noise=(0.004, 0.03))
    a = rollout(scene, X, rng=np.random.default_rng(5), perturbation=p)
    b = rollout(scene, X, rng=np.random.default_rng(5), perturbation=p)
    np.testing.assert_array_equal(a.X_WO_start["cube"], b.X_WO_start["cube"])  # exact: same rng, same noise
    d = a.X_WO_start["cube"][:3, 3] - X[:3, 3]
    assert 0 < np.linalg.norm(d) < 5 * 0.004 * np.sqrt(3)  # a 3-D Gaussian with sigma 4 mm: under 5 sigma
    support = a.X_WO_start["support"]
    assert support[2, 3] == 0.0  # exact: targets only slide and turn on the table (planar noise)
    assert 0 < np.linalg.norm(support[:2, 3] - [0.40, 0.0]) < 5 * 0.004 * np.sqrt(2)


def test_candidate_label_is_the_judged_success_fraction(scene):
    on_box = lambda o: float(o.X_WO["cube"][2, 3] > SUPPORT[2] - 0.01)  # noqa: E731
    cfg = PerturbationConfig(count=3, position_sigma=0.002, rotation_sigma=0.02)
    result = evaluate_candidate(scene, Candidate(make_transform(p=[0.40, 0.0, SUPPORT[2] + 0.02])),
                                perturbations=cfg, rng=np.random.default_rng(0), judge=on_box)
    assert result.successes == [1.0, 1.0, 1.0] and result.label == 1.0  # a centred drop holds under small noise
    calls = []
    bad = evaluate_candidate(scene, Candidate(make_transform(p=[0.40, 0.0, 0.05])), rng=np.random.default_rng(0),
                             judge=lambda o: calls.append(o) or 1.0)
    assert bad.label == 0.0 and calls == []  # exact: penetrating starts score 0, the judge is not asked
    assert evaluate_candidate(scene, Candidate(np.eye(4) @ make_transform(p=[0.2, 0.2, 0.02])),
                              rng=np.random.default_rng(0)).label is None


def test_sample_perturbations_ranges():
    cfg = PerturbationConfig(count=50, friction_range=(0.5, 0.9), mass_range=(1.1, 1.2))
    ps = sample_perturbations(cfg, np.random.default_rng(0))
    assert len(ps) == 50 and ps[0] == Perturbation()  # exact: the first is nominal
    assert all(0.5 <= p.friction_scale <= 0.9 and 1.1 <= p.mass_scale <= 1.2 for p in ps[1:])
    with pytest.raises(ConfigError, match="friction_scale and mass_scale must be positive"):
        Perturbation(friction_scale=0.0)
    with pytest.raises(ValueError, match="friction_range must satisfy"):
        PerturbationConfig(friction_range=(1.0, 0.5))


def test_bad_release_pose(scene):
    with pytest.raises(ConfigError, match="finite 4x4"):
        rollout(scene, np.full((4, 4), np.nan), rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def robot_scene(tmp_path_factory):
    folder = tmp_path_factory.mktemp("robot")
    spec = cube_on_box_spec(folder, robot=RobotSpec())
    block = box_twin_sdf(folder, "block", (0.1, 0.1, 0.1), mass=1.0)
    # a welded block where the tool is at the home configuration (0.44, 0.19, 0.45)
    twins = (*spec.twins, TwinSpec("block", block, make_transform(p=[0.44, 0.19, 0.40]), fixed=True))
    return build_scene(SceneSpec(twins=twins, table=spec.table, robot=spec.robot, settings=spec.settings))


def test_arm_in_penetration_rejects_but_an_absent_arm_does_not(robot_scene):
    home = robot_scene.robot_config.home_arm_positions
    X = make_transform(p=[0.2, 0.25, 0.02])
    placed = rollout(robot_scene, X, q_robot=home, rng=np.random.default_rng(0))
    assert placed.started_in_penetration
    assert all("robot" in (a, b) and "block" in (a, b) for a, b, _ in placed.penetrations)
    away = rollout(robot_scene, X, rng=np.random.default_rng(0))
    # the robot out of the way is not checked; the cube drops 2 cm onto the table and rests (2 mm as above)
    assert not away.started_in_penetration and away.at_rest and abs(away.X_WO["cube"][2, 3]) < 2e-3
    with pytest.raises(ConfigError, match="q_robot has 3 values, the arm has 6 joints"):
        rollout(robot_scene, X, q_robot=np.zeros(3), rng=np.random.default_rng(0))
