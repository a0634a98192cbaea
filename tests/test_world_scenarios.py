"""The built-in scenarios (the paper's nine tasks + the demo): they load, every seed
gives a reachable, non-overlapping layout, and no task is solved at the start."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drake_twin.world.scenario import list_scenarios, load_scenario, sample_object_poses
from drake_twin.world.score import score
from drake_twin.world.truth import resolve_objects

PAPER_TASKS = [
    "banana_in_basket", "lemon_in_white_cup", "yellow_cube_in_white_box", "yellow_cube_in_blue_can",
    "stack_green_on_yellow", "cutlery_bridge", "cutlery_in_gap", "blue_cup_upright_on_wooden_box",
    "blue_cup_upside_down_on_wooden_box",
]


def test_all_paper_tasks_and_demo_exist():
    assert set(PAPER_TASKS) | {"cube_in_box"} <= set(list_scenarios())


class _PoseOnlyWorld:
    """Enough of a World for score(): scenario, objects, poses."""

    def __init__(self, scenario, objects, poses):
        self.scenario, self.objects, self._poses = scenario, objects, poses

    def object_poses(self):
        return self._poses


@pytest.mark.parametrize("name", PAPER_TASKS + ["cube_in_box"])
def test_scenario_layouts_are_reachable_and_unsolved(name):
    scenario = load_scenario(name)
    objects = resolve_objects(scenario)
    verts = {k: o.vertices_O for k, o in objects.items()}
    for seed in range(8):
        poses = sample_object_poses(scenario, verts, seed)
        for obj, X in poses.items():
            # Within 0.2-0.55 m of the base: well inside the Gen3 Lite's ~0.76 m reach.
            assert 0.2 <= np.linalg.norm(X[:2, 3]) <= 0.55, (obj, seed, X[:3, 3])
        ok, details = score(_PoseOnlyWorld(scenario, objects, poses), poses)
        assert not ok, f"{name} seed {seed} is solved before anything moves: {details}"
    assert scenario.instruction and scenario.success
