"""Loaders that turn the real captures in ``drake_twin.paths.data_dir()`` into
in-memory :class:`~drake_twin.episode.Episode` objects (nothing is written).

* ``m2t2_real_world/<scene>`` (scenes 00, 01, 03): 1280x720, ``depth.npy`` float32
  metres (0 = invalid), ``meta_data.json`` with the intrinsics and
  ``camera_pose`` = ``X_WC`` in the Franka's base frame (our world: table top at
  z ~ 0). ``seg.png`` instance labels (0 background, 2 table, 3 robot, 101.. objects,
  255 'target'). Ground truth here follows the data README: the toy plane's four
  part-instances (scenes 00, 01) are merged into one object, the object held in the
  gripper (``object_label``, scenes 01, 03) is kept apart from the table objects, and
  labels no pixel carries are dropped.
* ``graspnet_baseline_example``: depth.png uint16 millimetres, intrinsics from
  ``meta.mat``, no extrinsics (world = camera frame, ``camera_pose_known=False``).
* ``6dof_graspnet_demo/<name>``: depth_m.npy metres (NaN = missing), ``K.txt``, no
  extrinsics, plus the segmented object cloud in the camera frame.
"""

from __future__ import annotations

import json
import pathlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from drake_twin.episode import CameraInfo, CameraView, Episode, RobotState
from drake_twin.errors import EpisodeError, choices
from drake_twin.geometry import CameraIntrinsics, invert, transform_points
from drake_twin.paths import data_dir

__all__ = [
    "RealCapture",
    "M2T2_SCENES",
    "load_m2t2_scene",
    "load_graspnet_example",
    "load_6dof_graspnet_capture",
    "m2t2_robot_mask_fn",
    "match_masks_iou",
]

M2T2_SCENES = ("00", "01", "03")
# Scenes 00 and 01 label the toy plane as four part-instances (data README).
_M2T2_MERGED = {"00": {"toy_plane": (106, 110, 111, 112)}, "01": {"toy_plane": (108, 110, 111, 112)}}


@dataclass
class RealCapture:
    """One real capture as an Episode plus whatever ground truth the source has.

    instance_masks : name -> (H, W) bool, objects resting on the table
    held_masks : name -> (H, W) bool, objects in the gripper (not table objects)
    workspace_W : (6,) [xmin, ymin, zmin, xmax, ymax, zmax] metres, world, or None
    workspace_mask : (H, W) bool image-space workspace, or None
    object_points_C : (N, 3) camera-frame cloud of the single object, or None
    """

    name: str
    episode: Episode
    camera_pose_known: bool
    instance_masks: dict[str, np.ndarray] = field(default_factory=dict)
    held_masks: dict[str, np.ndarray] = field(default_factory=dict)
    workspace_W: np.ndarray | None = None
    workspace_mask: np.ndarray | None = None
    object_points_C: np.ndarray | None = None


def _folder(sub: str, root: pathlib.Path | None) -> pathlib.Path:
    folder = (root or data_dir()) / sub
    if not folder.is_dir():
        raise EpisodeError(f"real-data folder '{folder}' does not exist (set DRAKE_TWIN_DATA to the shared data folder)")
    return folder


def _read_rgb(path: pathlib.Path) -> np.ndarray:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise EpisodeError(f"{path}: not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _view(color: np.ndarray, depth_m: np.ndarray, K: np.ndarray, X_WC: np.ndarray) -> CameraView:
    h, w = depth_m.shape
    depth = depth_m.astype(np.float32)
    depth[~(np.isfinite(depth) & (depth > 0))] = np.nan  # Episode convention: NaN = no return
    camera = CameraInfo(intrinsics=CameraIntrinsics.from_K(K, w, h), X_WC=np.asarray(X_WC, dtype=float),
                        depth_scale=1.0, depth_file="depth.npy")
    return CameraView(color=color, depth=depth, camera=camera)


def load_m2t2_scene(scene: str, *, root: pathlib.Path | None = None, instruction: str = "") -> RealCapture:
    """M2T2 real scene ``scene`` (one of :data:`M2T2_SCENES`) as a :class:`RealCapture`.
    The robot state has ``X_WG`` = the recorded ``ee_pose`` and no joint positions."""
    import cv2

    if scene not in M2T2_SCENES:
        raise EpisodeError(f"unknown M2T2 scene {scene!r}. Valid choices: {choices(M2T2_SCENES)}")
    folder = _folder(f"m2t2_real_world/{scene}", root)
    meta = json.loads((folder / "meta_data.json").read_text())
    view = _view(_read_rgb(folder / "rgb.png"), np.load(folder / "depth.npy"),
                 np.asarray(meta["intrinsics"], dtype=float), np.asarray(meta["camera_pose"], dtype=float))
    seg = cv2.imread(str(folder / "seg.png"), cv2.IMREAD_UNCHANGED)
    present = set(np.unique(seg).tolist())
    names = {int(v): k for k, v in meta["label_map"].items()}
    held_label = meta.get("object_label")
    merged = _M2T2_MERGED.get(scene, {})
    in_group = {lab for labs in merged.values() for lab in labs}
    instances: dict[str, np.ndarray] = {name: np.isin(seg, labs) for name, labs in merged.items()}
    held: dict[str, np.ndarray] = {}
    for lab in sorted(present):
        if lab < 101 or lab == 255 or lab in in_group:
            continue  # background, table, robot, 'target', merged parts
        name = names.get(lab, f"obj_{lab - 100}")
        (held if name == held_label else instances)[name] = seg == lab
    robot_state = RobotState(q={}, X_WG=np.asarray(meta["ee_pose"], dtype=float), robot="franka_panda")
    episode = Episode(view=view, instruction=instruction, robot_state=robot_state, path=folder)
    return RealCapture(name=f"m2t2/{scene}", episode=episode, camera_pose_known=True, instance_masks=instances,
                       held_masks=held, workspace_W=np.asarray(meta["scene_bounds"], dtype=float))


def m2t2_robot_mask_fn(X_WG: np.ndarray | None, *, base_radius: float = 0.2, base_height: float = 1.2,
                       gripper_radius: float = 0.07, gripper_length: float = 0.16) -> Callable[[np.ndarray], np.ndarray]:
    """A coarse Franka stand-in for M2T2 (no joint angles are recorded): a vertical
    cylinder about the base at the world origin, and a capsule from the hand frame
    ``X_WG`` along its +z (the fingers). Returns ``p_W (N, 3) -> (N,) bool`` 'is robot'.
    Arm links in between are not modelled; they hang above the table and the
    segmenter drops clusters that do not rest on it."""

    def is_robot(p_W: np.ndarray) -> np.ndarray:
        p = np.asarray(p_W, dtype=float).reshape(-1, 3)
        robot = (np.hypot(p[:, 0], p[:, 1]) < base_radius) & (p[:, 2] < base_height)
        if X_WG is not None:
            p_G = transform_points(invert(X_WG), p)
            t = np.clip(p_G[:, 2], 0.0, gripper_length)
            dist = np.linalg.norm(p_G - np.column_stack([np.zeros_like(t), np.zeros_like(t), t]), axis=1)
            robot |= dist < gripper_radius
        return robot

    return is_robot


def load_graspnet_example(*, root: pathlib.Path | None = None, instruction: str = "") -> RealCapture:
    """The GraspNet-1Billion example frame; world = camera frame (no extrinsics).
    Intrinsics from ``meta.mat`` (the SOURCE.txt notes other published values are wrong)."""
    import cv2
    from scipy.io import loadmat

    folder = _folder("graspnet_baseline_example", root)
    meta = loadmat(str(folder / "meta.mat"))
    raw = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED)
    depth_m = raw.astype(np.float32) / float(np.asarray(meta["factor_depth"]).reshape(-1)[0])
    view = _view(_read_rgb(folder / "color.png"), depth_m, np.asarray(meta["intrinsic_matrix"], dtype=float), np.eye(4))
    workspace = cv2.imread(str(folder / "workspace_mask.png"), cv2.IMREAD_UNCHANGED)
    episode = Episode(view=view, instruction=instruction, path=folder)
    return RealCapture(name="graspnet/example", episode=episode, camera_pose_known=False,
                       workspace_mask=None if workspace is None else workspace.astype(bool))


def load_6dof_graspnet_capture(name: str, *, root: pathlib.Path | None = None, instruction: str = "") -> RealCapture:
    """A 6-DOF GraspNet demo capture (``blue_mug``, ``cheezit`` ...); world = camera frame."""
    base = _folder("6dof_graspnet_demo", root)
    valid = sorted(p.name for p in base.iterdir() if (p / "depth_m.npy").is_file())
    if name not in valid:
        raise EpisodeError(f"unknown 6dof_graspnet capture {name!r}. Valid choices: {choices(valid)}")
    folder = base / name
    view = _view(_read_rgb(folder / "rgb.png"), np.load(folder / "depth_m.npy"), np.loadtxt(folder / "K.txt"), np.eye(4))
    episode = Episode(view=view, instruction=instruction, path=folder)
    return RealCapture(name=f"6dof_graspnet/{name}", episode=episode, camera_pose_known=False,
                       object_points_C=np.load(folder / "smoothed_object_pc.npy"))


def match_masks_iou(gt_masks: dict[str, np.ndarray], predicted: list[np.ndarray]) -> dict[str, float]:
    """IoU of each ground-truth mask with the predicted mask it is matched to by a
    one-to-one Hungarian assignment maximising total IoU (0 when unmatched)."""
    from scipy.optimize import linear_sum_assignment

    names = list(gt_masks)
    if not names:
        return {}
    iou = np.zeros((len(names), len(predicted)))
    for i, name in enumerate(names):
        g = gt_masks[name]
        g_area = g.sum()
        for j, p in enumerate(predicted):
            if p.shape != g.shape:
                raise EpisodeError(f"predicted mask {j} has shape {p.shape}, ground truth {name!r} {g.shape}")
            inter = np.logical_and(g, p).sum()
            iou[i, j] = inter / max(g_area + p.sum() - inter, 1)
    result = {name: 0.0 for name in names}
    if predicted:
        rows, cols = linear_sum_assignment(-iou)
        for i, j in zip(rows, cols):
            result[names[i]] = float(iou[i, j])
    return result
