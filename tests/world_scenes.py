"""Test scenes for the world tests: primitive meshes written with trimesh, so the
world's rendering and scenario code is tested without the object library."""

from __future__ import annotations

import pathlib

import trimesh


def write_primitives(folder: pathlib.Path) -> dict[str, pathlib.Path]:
    """A 4 cm cube and a 7 x 9 cm cylinder, object frame at the bottom-face centre."""
    folder.mkdir(parents=True, exist_ok=True)
    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    cube.apply_translation((0, 0, 0.02))
    can = trimesh.creation.cylinder(radius=0.035, height=0.09, sections=48)
    can.apply_translation((0, 0, 0.045))
    paths = {"cube": folder / "cube.obj", "can": folder / "can.obj"}
    cube.export(paths["cube"])
    can.export(paths["can"])
    return paths


def primitive_scenario_yaml(folder: pathlib.Path, *, robot: bool = False, noise: bool = True) -> str:
    paths = write_primitives(folder)
    robot_line = "" if robot else "robot: null\n"
    return f"""
instruction: put the cube next to the can
{robot_line}noise: {{enabled: {str(noise).lower()}}}
objects:
  cube:
    mesh: {paths['cube']}
    rgba: [0.9, 0.8, 0.1, 1.0]
    physics: {{mass: 0.05}}
    pose_range: {{x: [0.30, 0.40], y: [-0.12, 0.0], yaw: [-3.14, 3.14]}}
  can:
    mesh: {paths['can']}
    rgba: [0.1, 0.2, 0.8, 1.0]
    physics: {{mass: 0.2}}
    pose: {{xyz: [0.35, 0.15, 0.0]}}
success: {{"on": [cube, table]}}
"""
