"""The Plan format: versioned JSON round trip and validation."""

import json

import numpy as np
import pytest

from drake_twin.errors import PlanFormatError
from drake_twin.geometry import look_at, make_transform
from drake_twin.plan import Alternative, GraspTarget, GripperCommand, JointTrajectory, Plan, PlaceTarget, load_plan, save_plan

JOINTS = tuple(f"joint_{i}" for i in range(1, 7))


def make_plan(phase="grasp"):
    traj = JointTrajectory(JOINTS, np.array([0.0, 1.0, 2.5]), np.linspace(0, 1, 18).reshape(3, 6))
    X_WG = look_at([0.4, 0.0, 0.3], [0.4, 0.0, 0.0], up_W=(1, 0, 0))
    kwargs = dict(grasp=GraspTarget("yellow_cube", X_WG, 0.04, X_GO=make_transform(p=[0, 0, 0.01])))
    if phase == "place":
        kwargs = dict(place=PlaceTarget("yellow_cube", make_transform(p=[0.3, 0.2, 0.75]), X_WG))
    return Plan(
        phase=phase, robot="kinova_gen3_lite", trajectory=traj,
        gripper=(GripperCommand(0.0, "open", 0.08), GripperCommand(1.0, "close", 0.04)),
        success_probability=0.83, alternatives=(Alternative(X_WG, 0.5),), metadata={"seed": 3}, **kwargs,
    )


@pytest.mark.parametrize("phase", ["grasp", "place"])
def test_round_trip(tmp_path, phase):
    plan = make_plan(phase)
    save_plan(plan, tmp_path / "plan.json")
    back = load_plan(tmp_path / "plan.json")
    assert back.phase == phase and back.success_probability == 0.83
    assert np.allclose(back.trajectory.positions, plan.trajectory.positions)
    target = back.grasp.X_WG if phase == "grasp" else back.place.X_WO
    ref = plan.grasp.X_WG if phase == "grasp" else plan.place.X_WO
    assert np.allclose(target, ref, atol=1e-9)  # quaternion round trip in double precision
    assert back.gripper == plan.gripper and back.metadata == {"seed": 3}


def test_trajectory_interpolates_linearly():
    traj = make_plan().trajectory
    assert np.allclose(traj.value(0.5), 0.5 * (traj.positions[0] + traj.positions[1]))
    assert np.allclose(traj.value(99.0), traj.positions[-1])  # clamped at the end


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(version=7), "unsupported plan version 7"),
        (lambda d: d.update(format="other"), "'format' must be 'drake_twin.plan'"),
        (lambda d: d.update(phase="throw"), "plan phase 'throw' is invalid. Valid choices: 'grasp', 'place'"),
        (lambda d: d.update(extra=1), "unknown key 'extra'"),
        (lambda d: d["trajectory"].update(times=[0, 2, 1]), "strictly increasing"),
        (lambda d: d["trajectory"].update(positions=[[0] * 5] * 3), "must be 3 rows of 6 joint values"),
        (lambda d: d["gripper"].append({"time": 9.0, "action": "close"}), "lies outside the trajectory"),
        (lambda d: d["gripper"].append({"time": 1.0, "action": "squeeze"}), "gripper action 'squeeze' is invalid"),
        (lambda d: d.update(success_probability=1.5), "must be in [0, 1]"),
        (lambda d: d.pop("grasp"), "a grasp plan needs a 'grasp' target"),
        (lambda d: d["grasp"].pop("width"), "malformed field"),
    ],
)
def test_bad_plans_name_the_problem(tmp_path, edit, message):
    data = make_plan().to_dict()
    edit(data)
    (tmp_path / "plan.json").write_text(json.dumps(data))
    with pytest.raises(PlanFormatError) as err:
        load_plan(tmp_path / "plan.json")
    assert message in str(err.value)


def test_not_json(tmp_path):
    (tmp_path / "plan.json").write_text("{")
    with pytest.raises(PlanFormatError, match="not valid JSON"):
        load_plan(tmp_path / "plan.json")
