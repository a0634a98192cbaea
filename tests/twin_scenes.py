"""A world-rendered tabletop for the twin tests: the scenarios' yellow cube and blue
cup (object library) on the table, seen by the base camera with sensor noise. The
world simulator is used here only, in tests, to make the Episode and its truth."""

from __future__ import annotations

import numpy as np

SCENE = {
    "instruction": "put the yellow cube next to the blue cup",
    "robot": None,
    "objects": {
        "yellow_cube": {"pose_range": {"x": [0.30, 0.36], "y": [-0.12, -0.06], "yaw": [-3.0, 3.0]}},
        "blue_cup": {"pose_range": {"x": [0.30, 0.36], "y": [0.06, 0.12], "yaw": [-3.0, 3.0]}},
    },
    "success": {"on": ["yellow_cube", "table"]},
}
LABELS = {"yellow_cube": "yellow cube", "blue_cup": "blue cup"}


def render_scene(seed: int = 3):
    """``(rendered_view, true_objects, true_poses)`` of the scene for ``seed``."""
    from drake_twin.world import load_scenario, render_camera, start_session

    session = start_session(load_scenario(SCENE), seed)
    view = render_camera(session.world, "base", rng=np.random.default_rng([seed, 0]))
    return view, session.world.objects, session.world.object_poses()
