"""The Episode folder: what a robot (or the world simulator) hands the planner.

Layout::

    EPISODE/
      color.png          RGB, (H, W, 3) uint8
      depth.png | depth.npy
                         uint16 depth units (depth.png) or float metres (depth.npy);
                         0 or NaN = no return
      camera.yaml        ROS camera_info-like intrinsics and extrinsics (below)
      instruction.txt    one sentence, UTF-8
      robot_state.yaml   optional: joint positions q, X_WG, gripper width
      gripper_camera/    optional: color.png, depth.*, camera.yaml of the wrist camera

``camera.yaml``::

    format: drake_twin.camera/1
    width: 640
    height: 480
    K: [fx, 0, cx, 0, fy, cy, 0, 0, 1]     # row-major 3x3, pixels
    distortion_model: plumb_bob            # or 'none'
    D: [k1, k2, t1, t2, k3]
    depth_file: depth.png                  # or depth.npy
    depth_scale: 0.001                     # metres per depth unit (1.0 for depth.npy in metres)
    X_WC: {xyz: [x, y, z], wxyz: [w, x, y, z]}   # camera in world; camera +z optical axis, +y down

``robot_state.yaml``::

    format: drake_twin.robot_state/1
    robot: kinova_gen3_lite
    q: {joint_1: 0.0, ...}                 # radians (metres for prismatic joints)
    gripper_width: 0.04                    # metres between the finger pads
    X_WG: {xyz: [...], wxyz: [...]}        # the robot's tool frame in world

Depth is converted to float32 metres on load.
"""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass, field

import numpy as np
import yaml

from drake_twin.errors import EpisodeError, choices
from drake_twin.geometry import CameraIntrinsics, pose_from_dict, pose_to_dict
from drake_twin.runtime.files import atomic_directory, atomic_write_text, atomic_write_yaml

__all__ = ["CameraInfo", "RobotState", "CameraView", "Episode", "load_episode", "write_episode"]

CAMERA_FORMAT = "drake_twin.camera/1"
ROBOT_STATE_FORMAT = "drake_twin.robot_state/1"
DEPTH_FILES = ("depth.png", "depth.npy")
DISTORTION_MODELS = ("none", "plumb_bob", "rational_polynomial")


@dataclass(frozen=True)
class CameraInfo:
    """Intrinsics, distortion, depth encoding and the camera pose ``X_WC``."""

    intrinsics: CameraIntrinsics
    X_WC: np.ndarray
    distortion_model: str = "none"
    D: tuple[float, ...] = ()
    depth_scale: float = 0.001
    depth_file: str = "depth.png"

    def to_dict(self) -> dict:
        return {
            "format": CAMERA_FORMAT,
            "width": self.intrinsics.width,
            "height": self.intrinsics.height,
            "K": [float(v) for v in self.intrinsics.K.reshape(-1)],
            "distortion_model": self.distortion_model,
            "D": [float(v) for v in self.D],
            "depth_file": self.depth_file,
            "depth_scale": float(self.depth_scale),
            "X_WC": pose_to_dict(self.X_WC),
        }

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "camera.yaml") -> "CameraInfo":
        if not isinstance(data, dict):
            raise EpisodeError(f"{where}: expected a mapping, got {type(data).__name__}")
        valid = {"format", "width", "height", "K", "distortion_model", "D", "depth_file", "depth_scale", "X_WC"}
        unknown = set(data) - valid
        if unknown:
            raise EpisodeError(f"{where}: unknown key {sorted(unknown)[0]!r}. Valid keys: {choices(valid)}")
        for key in ("width", "height", "K", "X_WC"):
            if key not in data:
                raise EpisodeError(f"{where}: required key {key!r} is missing")
        fmt = data.get("format", CAMERA_FORMAT)
        if fmt != CAMERA_FORMAT:
            raise EpisodeError(f"{where}: unsupported format {fmt!r}; this version reads {CAMERA_FORMAT!r}")
        try:
            width, height = int(data["width"]), int(data["height"])
            K = np.asarray(data["K"], dtype=float).reshape(3, 3)
        except (TypeError, ValueError):
            raise EpisodeError(f"{where}: width/height must be integers and K nine numbers (row-major 3x3)") from None
        if width <= 0 or height <= 0:
            raise EpisodeError(f"{where}: width and height must be positive, got {width}x{height}")
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0):
            raise EpisodeError(f"{where}: K must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0; got {K.reshape(-1).tolist()}")
        # The principal point must lie inside the image: catches K written for another resolution.
        if not (0 <= K[0, 2] <= width and 0 <= K[1, 2] <= height):
            raise EpisodeError(
                f"{where}: principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the "
                f"{width}x{height} image; K does not belong to this image size"
            )
        model = data.get("distortion_model", "none")
        if model not in DISTORTION_MODELS:
            raise EpisodeError(f"{where}: unknown distortion_model {model!r}. Valid choices: {choices(DISTORTION_MODELS)}")
        depth_file = data.get("depth_file", "depth.png")
        if depth_file not in DEPTH_FILES:
            raise EpisodeError(f"{where}: unknown depth_file {depth_file!r}. Valid choices: {choices(DEPTH_FILES)}")
        depth_scale = data.get("depth_scale", 0.001 if depth_file == "depth.png" else 1.0)
        if isinstance(depth_scale, str) or not float(depth_scale) > 0:
            raise EpisodeError(
                f"{where}: depth_scale must be a positive number of metres per depth unit "
                f"(0.001 for millimetres, 1.0 for metres), got {depth_scale!r}"
            )
        try:
            X_WC = pose_from_dict(data["X_WC"], where=f"{where}: X_WC")
        except EpisodeError:
            raise
        except Exception as exc:  # DrakeTwinError from geometry
            raise EpisodeError(str(exc)) from None
        return cls(
            intrinsics=CameraIntrinsics.from_K(K, width, height),
            X_WC=X_WC,
            distortion_model=model,
            D=tuple(float(v) for v in data.get("D", ()) or ()),
            depth_scale=float(depth_scale),
            depth_file=depth_file,
        )


@dataclass(frozen=True)
class RobotState:
    """Robot joint positions (radians / metres), tool pose ``X_WG`` and gripper opening."""

    q: dict[str, float]
    X_WG: np.ndarray | None = None
    gripper_width: float | None = None
    robot: str = "kinova_gen3_lite"

    def to_dict(self) -> dict:
        data = {"format": ROBOT_STATE_FORMAT, "robot": self.robot, "q": {k: float(v) for k, v in self.q.items()}}
        if self.gripper_width is not None:
            data["gripper_width"] = float(self.gripper_width)
        if self.X_WG is not None:
            data["X_WG"] = pose_to_dict(self.X_WG)
        return data

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "robot_state.yaml") -> "RobotState":
        valid = {"format", "robot", "q", "gripper_width", "X_WG"}
        if not isinstance(data, dict):
            raise EpisodeError(f"{where}: expected a mapping")
        unknown = set(data) - valid
        if unknown:
            raise EpisodeError(f"{where}: unknown key {sorted(unknown)[0]!r}. Valid keys: {choices(valid)}")
        if not isinstance(data.get("q"), dict):
            raise EpisodeError(f"{where}: 'q' must map joint names to positions")
        try:
            q = {str(k): float(v) for k, v in data["q"].items()}
            X_WG = pose_from_dict(data["X_WG"], where=f"{where}: X_WG") if "X_WG" in data else None
        except (TypeError, ValueError) as exc:
            raise EpisodeError(f"{where}: {exc}") from None
        except Exception as exc:
            raise EpisodeError(str(exc)) from None
        width = data.get("gripper_width")
        return cls(q=q, X_WG=X_WG, gripper_width=None if width is None else float(width), robot=str(data.get("robot", "kinova_gen3_lite")))


@dataclass
class CameraView:
    """One RGB-D image with its camera. ``depth`` is float32 metres, NaN = no return."""

    color: np.ndarray
    depth: np.ndarray
    camera: CameraInfo

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics

    @property
    def X_WC(self) -> np.ndarray:
        return self.camera.X_WC


@dataclass
class Episode:
    """Everything the planner sees of the world at one moment."""

    view: CameraView
    instruction: str
    robot_state: RobotState | None = None
    gripper_view: CameraView | None = None
    path: pathlib.Path | None = field(default=None, compare=False)

    # Short-hands for the base camera.
    @property
    def color(self) -> np.ndarray:
        return self.view.color

    @property
    def depth(self) -> np.ndarray:
        return self.view.depth

    @property
    def camera(self) -> CameraInfo:
        return self.view.camera


def _read_view(folder: pathlib.Path) -> CameraView:
    import cv2  # imported here: the episode format is usable without OpenCV for writing tests

    cam_path = folder / "camera.yaml"
    if not cam_path.is_file():
        raise EpisodeError(f"Episode '{folder}': missing camera.yaml (needs camera.yaml, color.png, depth.png or depth.npy)")
    try:
        cam_data = yaml.safe_load(cam_path.read_text())
    except yaml.YAMLError as exc:
        raise EpisodeError(f"{cam_path}: not valid YAML ({exc})") from None
    camera = CameraInfo.from_dict(cam_data, where=str(cam_path))
    w, h = camera.intrinsics.width, camera.intrinsics.height

    color_path = folder / "color.png"
    if not color_path.is_file():
        raise EpisodeError(f"Episode '{folder}': missing color.png")
    bgr = cv2.imread(str(color_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise EpisodeError(f"{color_path}: not a readable PNG image")
    color = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    depth_path = folder / camera.depth_file
    if not depth_path.is_file():
        present = [f for f in DEPTH_FILES if (folder / f).is_file()]
        raise EpisodeError(f"Episode '{folder}': camera.yaml names depth_file '{camera.depth_file}' but it is missing (present: {present or 'none'})")
    if depth_path.suffix == ".png":
        raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
            raise EpisodeError(f"{depth_path}: depth.png must be a single-channel uint16 image")
        depth = raw.astype(np.float32) * np.float32(camera.depth_scale)
        depth[raw == 0] = np.nan
    else:
        raw = np.load(depth_path, allow_pickle=False)
        if raw.ndim != 2 or not np.issubdtype(raw.dtype, np.floating):
            raise EpisodeError(f"{depth_path}: depth.npy must be a 2-D float array")
        depth = raw.astype(np.float32) * np.float32(camera.depth_scale)
        depth[~(depth > 0)] = np.nan

    for name, img in (("color.png", color), (camera.depth_file, depth)):
        if img.shape[:2] != (h, w):
            raise EpisodeError(
                f"Episode '{folder}': {name} is {img.shape[1]}x{img.shape[0]} but camera.yaml says {w}x{h}"
            )
    return CameraView(color=color, depth=depth, camera=camera)


def load_episode(path: str | pathlib.Path) -> Episode:
    """Load and validate an Episode folder. Raises :class:`EpisodeError` naming the problem."""
    folder = pathlib.Path(path)
    if not folder.is_dir():
        raise EpisodeError(f"Episode folder '{folder}' does not exist")
    view = _read_view(folder)
    instr_path = folder / "instruction.txt"
    if not instr_path.is_file():
        raise EpisodeError(f"Episode '{folder}': missing instruction.txt")
    instruction = instr_path.read_text(encoding="utf-8").strip()
    if not instruction:
        raise EpisodeError(f"{instr_path}: the instruction is empty")
    robot_state = None
    rs_path = folder / "robot_state.yaml"
    if rs_path.is_file():
        try:
            robot_state = RobotState.from_dict(yaml.safe_load(rs_path.read_text()), where=str(rs_path))
        except yaml.YAMLError as exc:
            raise EpisodeError(f"{rs_path}: not valid YAML ({exc})") from None
    gripper_view = _read_view(folder / "gripper_camera") if (folder / "gripper_camera").is_dir() else None
    return Episode(view=view, instruction=instruction, robot_state=robot_state, gripper_view=gripper_view, path=folder)


def _write_view(folder: pathlib.Path, view: CameraView) -> None:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    color = np.asarray(view.color)
    if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
        raise EpisodeError(f"color must be (H, W, 3) uint8, got {color.shape} {color.dtype}")
    cv2.imwrite(str(folder / "color.png"), cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
    depth = np.asarray(view.depth, dtype=np.float32)
    camera = view.camera
    if camera.depth_file == "depth.png":
        units = np.where(np.isfinite(depth) & (depth > 0), np.round(depth / camera.depth_scale), 0)
        cv2.imwrite(str(folder / "depth.png"), np.clip(units, 0, 65535).astype(np.uint16))
    else:
        np.save(folder / "depth.npy", (depth / np.float32(camera.depth_scale)).astype(np.float32))
    atomic_write_yaml(folder / "camera.yaml", camera.to_dict())


def write_episode(episode: Episode, path: str | pathlib.Path) -> pathlib.Path:
    """Write ``episode`` to folder ``path`` atomically (replacing an existing one)."""
    path = pathlib.Path(path)
    with atomic_directory(path) as tmp:
        _write_view(tmp, episode.view)
        atomic_write_text(tmp / "instruction.txt", episode.instruction.strip() + "\n")
        if episode.robot_state is not None:
            atomic_write_yaml(tmp / "robot_state.yaml", episode.robot_state.to_dict())
        if episode.gripper_view is not None:
            _write_view(tmp / "gripper_camera", episode.gripper_view)
    return path


def replace(episode: Episode, **changes) -> Episode:
    """A copy of ``episode`` with fields replaced (``dataclasses.replace``)."""
    return dataclasses.replace(episode, **changes)
