"""A synthesised run folder in the planner's format (drake_twin.planning._phases):
twins/twins.json and candidates.json in the RunFolder.store envelope, plan.json via
drake_twin.plan, twin SDFs from the object library, and an Episode whose base view
sees a flat, two-coloured table (for the observed cloud)."""

from __future__ import annotations

import base64
import pathlib
import re
import struct

import numpy as np

from drake_twin.episode import CameraInfo, CameraView, Episode, write_episode
from drake_twin.geometry import CameraIntrinsics, look_at, make_transform, pose_to_dict
from drake_twin.objects import get_object
from drake_twin.objects.library import library_object_sdf
from drake_twin.plan import GripperCommand, JointTrajectory, Plan, PlaceTarget, save_plan
from drake_twin.runtime.files import atomic_write_json, atomic_write_yaml
from drake_twin.sim.robot import load_robot_config

X_WO_CUBE = make_transform(None, [0.40, -0.10, 0.0225])
X_WO_BOX = make_transform(None, [0.50, 0.10, 0.0])
PLACE_X_WO = make_transform(None, [0.50, 0.10, 0.05])
TABLE_RGB = (40, 60, 200)  # the observed table's colour, blue (no twin or candidate is blue)
# (probability, label, outcome?) per candidate: labels as the planner writes them
CANDIDATES = [(0.0, 0.0, True), (1.0, 1.0, True), (0.5, 0.5, True), (None, None, False)]
DURATION = 2.0  # s of the plan's trajectory


def make_episode(folder: pathlib.Path) -> pathlib.Path:
    """A 64x48 view straight down from 0.8 m at a flat table (depth 0.8 m everywhere)."""
    K = CameraIntrinsics.from_fov_y(64, 48, np.radians(50))
    X_WC = look_at([0.45, 0.0, 0.8], [0.45, 0.0, 0.0], up_W=(1.0, 0.0, 0.0))
    color = np.zeros((48, 64, 3), np.uint8)
    color[:] = TABLE_RGB
    depth = np.full((48, 64), 0.8, np.float32)
    view = CameraView(color, depth, CameraInfo(K, X_WC, depth_scale=0.001, depth_file="depth.png"))
    return write_episode(Episode(view, "put the yellow cube into the white box"), folder)


def make_run(folder: pathlib.Path, episode: pathlib.Path | None) -> pathlib.Path:
    twins_dir = folder / "twins"
    cube = library_object_sdf(get_object("yellow_cube"), twins_dir)
    box = library_object_sdf(get_object("white_box"), twins_dir)
    atomic_write_json(twins_dir / "twins.json", {"key": "k", "data": {
        "yellow_cube": {"role": "manipulated", "label": "yellow cube", "sdf": str(cube), "X_WO": pose_to_dict(X_WO_CUBE),
                        "X_GO": pose_to_dict(np.eye(4)), "source": "library"},
        "white_box": {"role": "target", "label": "white box", "sdf": box.name, "X_WO": pose_to_dict(X_WO_BOX),
                      "X_GO": None, "source": "library"},
    }})
    rows = []
    for i, (p, label, outcome) in enumerate(CANDIDATES):
        row = {"index": i, "X_WO": pose_to_dict(PLACE_X_WO @ make_transform(None, [0.0, -0.08 - 0.07 * i, 0.05])),
               "X_WG": pose_to_dict(np.eye(4)), "rotation": "uniform", "reachable": label is not None, "label": label}
        if outcome:
            row["X_WO_final"] = pose_to_dict(make_transform(None, [0.5 + 0.03 * i, 0.1, 0.0225]))
        if p is not None:
            row["probability"] = p
        rows.append(row)
    atomic_write_json(folder / "candidates.json", {"key": "k", "data": {"phase": "place", "candidates": rows}})
    cfg = load_robot_config("kinova_gen3_lite")
    q0 = cfg.home_arm_positions
    traj = JointTrajectory(tuple(cfg.arm_joints), np.array([0.0, 1.0, DURATION]), np.vstack([q0, q0 + 0.3, q0]))
    save_plan(Plan("place", cfg.name, traj, (GripperCommand(1.0, "open", cfg.max_gripper_width),),
                   place=PlaceTarget("yellow_cube", PLACE_X_WO, np.eye(4)), success_probability=1.0),
              folder / "plan.json")
    atomic_write_yaml(folder / "config.yaml", {"robot": cfg.name, "random_seed": 0})
    atomic_write_json(folder / "inputs.json", {"episode": None if episode is None else str(episode), "seed": 0})
    return folder


def animation_frames(html: str) -> tuple[float, int]:
    """(fps, last key frame) of the animation in a Meshcat static page: the page holds its
    commands as base64 msgpack; an animation clip has ``fps`` (float64) and keys
    ``{time: <frame int>}``."""
    fps, last = None, -1
    for blob in re.findall(r"data:application/octet-[a-z]+;base64,([A-Za-z0-9+/=]+)", html):
        data = base64.b64decode(blob)
        for m in re.finditer(rb"\xa3fps\xcb(.{8})", data, re.S):
            fps = struct.unpack(">d", m.group(1))[0]
        for m in re.finditer(rb"\xa4time(?:([\x00-\x7f])|\xcc(.)|\xcd(..)|\xce(....))", data, re.S):
            raw = next(g for g in m.groups() if g is not None)
            last = max(last, int.from_bytes(raw, "big"))
    return fps, last
