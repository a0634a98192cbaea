"""A Meshcat static HTML page of the world's current state (true geometry), with the
base camera drawn as a small box. Works offline (meshcat.js is inlined)."""

from __future__ import annotations

import pathlib

import numpy as np

from drake_twin.runtime.files import atomic_write_text
from drake_twin.world.builder import World, base_camera_pose

__all__ = ["write_scene_html"]


def write_scene_html(world: World, path: str | pathlib.Path, *, meshcat=None) -> pathlib.Path:
    """Write the scene (illustration geometry at its current poses) to ``path``.
    ``meshcat``: an existing ``pydrake.geometry.Meshcat`` to draw into (else a new one)."""
    from pydrake.geometry import Meshcat, Rgba, Role
    from pydrake.math import RigidTransform

    meshcat = meshcat if meshcat is not None else Meshcat()
    meshcat.Delete("/drake/world")
    query = world.query_object()
    inspector = query.inspector()
    from pydrake.geometry import Box, GeometrySet

    everything = GeometrySet(inspector.GetAllGeometryIds())
    for gid in inspector.GetGeometryIds(everything, Role.kIllustration):
        props = inspector.GetIllustrationProperties(gid)
        color = props.GetPropertyOrDefault("phong", "diffuse", Rgba(0.7, 0.7, 0.7, 1.0))
        name = inspector.GetName(gid).replace("::", "/")
        path_g = f"/drake/world/{name}_{gid.get_value()}"
        meshcat.SetObject(path_g, inspector.GetShape(gid), color)
        meshcat.SetTransform(path_g, query.GetPoseInWorld(gid))
    # The base camera as a small dark box at its pose.
    X_WC = base_camera_pose(world.scenario)
    meshcat.SetObject("/drake/world/base_camera", Box(0.09, 0.03, 0.025), Rgba(0.1, 0.1, 0.1, 1.0))
    meshcat.SetTransform("/drake/world/base_camera", RigidTransform(np.asarray(X_WC)))
    target = np.asarray(world.scenario.cameras.base.target, dtype=float)
    meshcat.SetCameraPose(target + [0.9, -0.7, 0.6], target)
    path = pathlib.Path(path)
    atomic_write_text(path, meshcat.StaticHtml())
    return path

