"""BOP-style pose metrics and a BOP-like single-frame folder, for evaluating alignment.

Metrics (Hodaň et al., "BOP Challenge 2020 on 6D Object Localization", ECCVW 2020):

* MSSD — maximum symmetry-aware surface distance:
  ``min_S max_v |X_est v - X_gt S v|`` over the object's symmetries ``S``;
  the success criterion (``< 10 %`` of the diameter in the alignment benchmark).
* ADD — mean distance of corresponding model points; ADD-S — mean distance to the
  *closest* true model point. ADD-S is blind to a box turned 90 degrees about its
  long axis (the surfaces overlap), so it is reported, never a criterion.
* rotation error modulo the symmetries (radians) and the translation error of the
  symmetry centre (the model's bounding-box centre, metres).
* VSD — visible surface discrepancy (:func:`vsd`, BOP 2019's visibility masks): the
  fraction of the pixels where either pose's model is visible in which the two disagree
  (only one is visible, or their depths differ by ``tau`` or more). It judges a pose by
  what the camera could see: a mug whose hidden handle is turned the wrong way has a
  large MSSD and a small VSD. Reported beside MSSD, never the criterion here. A pixel
  share: a small part in view (a handle turned towards the camera) moves it little, so a
  low VSD bounds how much of what the camera saw a failure gets wrong, not that it saw none.

Symmetries (:data:`SYMMETRY_KINDS`), about the bounding-box centre of the model in
its frame O: ``none``; ``axial`` (continuous about O's z: a cup or can without a
handle, open at one end); ``axial_flip`` (axial plus a half turn about x: a closed
can); ``box`` (half turns about x, y, z); ``cube`` (the 24 rotations of a cube).
Continuous symmetries are discretised at ``axial_steps`` (default 360: 1 degree, as
BOP's 1 %-of-diameter discretisation step for a cylinder as wide as it is tall).

Frame folder (what :func:`load_bop_frame` reads and :func:`write_bop_frame` writes)::

    rgb.png      (H, W, 3) colour, 8 bit
    depth.png    (H, W) uint16 in millimetres (camera.json depth_scale, default 0.001 m
                 per unit), 0 = no return
    mask.png     (H, W) 8 bit, nonzero = the object's visible pixels (BOP mask_visib)
    camera.json  {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "width": W, "height": H,
                  "depth_scale": 0.001, "X_WC": optional 4x4 camera in world (default I)}
    gt.json      {"R_CO": 3x3 (row-major, BOP's cam_R_m2c), "t_CO": [x, y, z],
                  "unit": "mm" (BOP's cam_t_m2c) or "m", "mesh": path (relative to the
                  folder or absolute), "mesh_unit": "m" | "cm" | "mm" (default "m"),
                  "symmetry": one of SYMMETRY_KINDS (default "none"), "label": optional}

The pose maps model points to the camera: ``p_C = R_CO p_O + t_CO``.
"""

from __future__ import annotations

import itertools
import json
import pathlib
from dataclasses import dataclass

import numpy as np
import trimesh

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.errors import DrakeTwinError, choices
from drake_twin.geometry import CameraIntrinsics, invert, make_transform, rotation_from_axis_angle
from drake_twin.runtime.files import atomic_write_bytes, atomic_write_json

__all__ = ["SYMMETRY_KINDS", "BopError", "PoseErrors", "symmetry_transforms", "model_points", "pose_errors",
           "visible_mask", "vsd", "VSD_TAU", "VSD_DELTA", "VSD_THRESHOLD", "BopFrame", "load_bop_frame",
           "write_bop_frame"]

SYMMETRY_KINDS = ("none", "axial", "axial_flip", "box", "cube")
_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


class BopError(DrakeTwinError):
    """A BOP-like frame folder or a metric's input is malformed."""

    exit_code = 3


def symmetry_transforms(kind: str, center_O=(0.0, 0.0, 0.0), *, axial_steps: int = 360) -> np.ndarray:
    """``(n, 4, 4)`` rigid transforms ``S`` of frame O that map the model onto itself
    (identity first), about ``center_O`` (m) with O's z the axis of ``axial`` kinds."""
    if kind not in SYMMETRY_KINDS:
        raise BopError(f"unknown symmetry '{kind}'. Valid: {choices(SYMMETRY_KINDS)}")
    half_turns = [np.eye(3)] + [rotation_from_axis_angle(a, np.pi) for a in np.eye(3)]
    if kind == "none":
        rotations = [np.eye(3)]
    elif kind == "box":
        rotations = half_turns
    elif kind == "cube":
        rotations = []
        for perm in itertools.permutations(range(3)):
            for signs in itertools.product((1.0, -1.0), repeat=3):
                R = np.zeros((3, 3))
                R[range(3), perm] = signs
                if np.linalg.det(R) > 0:
                    rotations.append(R)
        rotations.sort(key=lambda R: -np.trace(R))  # identity first
    else:
        spins = [rotation_from_axis_angle([0, 0, 1], a) for a in np.linspace(0, 2 * np.pi, axial_steps, endpoint=False)]
        rotations = spins + ([half_turns[1] @ R for R in spins] if kind == "axial_flip" else [])
    c = np.asarray(center_O, dtype=float).reshape(3)
    return np.stack([make_transform(R, c - R @ c) for R in rotations])


def model_points(mesh: trimesh.Trimesh, n: int = 2000, *, seed: int = 0) -> np.ndarray:
    """``(m, 3)`` points of the model for the metrics: ``n`` even surface samples plus the
    convex hull's vertices (so the maximum of MSSD sees the extremities)."""
    samples, _ = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    return np.vstack([np.asarray(samples, dtype=float), np.asarray(mesh.convex_hull.vertices, dtype=float)])


@dataclass(frozen=True)
class PoseErrors:
    """Errors of one estimate (metres, radians); ``diameter`` is the model's (m)."""

    mssd: float
    add: float
    adds: float
    rotation: float
    translation: float
    diameter: float

    def mssd_ok(self, fraction: float = 0.1) -> bool:
        """BOP's MSSD criterion: ``mssd < fraction * diameter``."""
        return bool(self.mssd < fraction * self.diameter)


def _polar_rotation(A: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(A)
    R = U @ Vt
    return R if np.linalg.det(R) > 0 else U @ np.diag([1.0, 1.0, -1.0]) @ Vt


def pose_errors(X_est: np.ndarray, X_gt: np.ndarray, points_O: np.ndarray, symmetries: np.ndarray, *,
                center_O=(0.0, 0.0, 0.0)) -> PoseErrors:
    """Errors of the estimate ``X_est`` against the truth ``X_gt`` (both ``(4, 4)`` from O
    to the same frame; ``X_est`` may carry a uniform scale ``s R``, which then counts in
    the surface distances). ``points_O (m, 3)``: :func:`model_points`; ``symmetries``:
    :func:`symmetry_transforms`; ``center_O``: the symmetry centre (m)."""
    X_est, X_gt = np.asarray(X_est, dtype=float), np.asarray(X_gt, dtype=float)
    p = np.asarray(points_O, dtype=float)
    if X_est.shape != (4, 4) or X_gt.shape != (4, 4) or p.ndim != 2 or p.shape[1] != 3 or len(p) < 4:
        raise BopError(f"pose_errors needs two (4, 4) poses and (m >= 4, 3) points, got "
                       f"{X_est.shape}, {X_gt.shape}, {p.shape}")
    if not (np.all(np.isfinite(X_est)) and np.all(np.isfinite(X_gt))):
        raise BopError("pose_errors: a pose is not finite")
    from scipy.spatial import cKDTree

    est = p @ X_est[:3, :3].T + X_est[:3, 3]
    gt = p @ X_gt[:3, :3].T + X_gt[:3, 3]
    S = np.asarray(symmetries, dtype=float).reshape(-1, 4, 4)
    p_sym = np.einsum("sij,nj->sni", S[:, :3, :3], p) + S[:, None, :3, 3]          # S v, (s, m, 3)
    gt_sym = p_sym @ X_gt[:3, :3].T + X_gt[:3, 3]
    mssd = float(np.linalg.norm(gt_sym - est[None], axis=2).max(axis=1).min())
    hull = trimesh.points.PointCloud(p).convex_hull.vertices if len(p) > 8 else p
    diameter = float(np.max(np.linalg.norm(hull[:, None] - hull[None], axis=2)))
    R_est = _polar_rotation(X_est[:3, :3])
    traces = np.einsum("ij,ik,skj->s", R_est, X_gt[:3, :3], S[:, :3, :3])           # tr(R_est^T R_gt R_S)
    rotation = float(np.arccos(np.clip((traces.max() - 1.0) / 2.0, -1.0, 1.0)))
    c = np.asarray(center_O, dtype=float).reshape(3)
    translation = float(np.linalg.norm((X_est[:3, :3] @ c + X_est[:3, 3]) - (X_gt[:3, :3] @ c + X_gt[:3, 3])))
    return PoseErrors(mssd, float(np.linalg.norm(est - gt, axis=1).mean()), float(cKDTree(gt).query(est)[0].mean()),
                      rotation, translation, diameter)


VSD_TAU, VSD_DELTA, VSD_THRESHOLD = 0.02, 0.015, 0.3  # metres, metres, fraction (BOP 2018's tau, delta; theta)


def visible_mask(depth_model: np.ndarray, depth_scene: np.ndarray, delta: float = VSD_DELTA) -> np.ndarray:
    """BOP 2019's visibility mask ``(H, W)`` bool: the pixels where the rendered model
    (``depth_model``, NaN = no model) lies in front of the scene's surface or at most
    ``delta`` behind it, or where the scene has no depth (``depth_scene`` NaN)."""
    model = np.isfinite(depth_model)
    with np.errstate(invalid="ignore"):
        return model & (~np.isfinite(depth_scene) | (depth_model - depth_scene <= delta))


def vsd(depth_est: np.ndarray, depth_gt: np.ndarray, depth_scene: np.ndarray, *, tau: float = VSD_TAU,
        delta: float = VSD_DELTA) -> float:
    """Visible surface discrepancy in [0, 1] of an estimate against the truth: the model
    rendered at each (``depth_est``, ``depth_gt``: camera-z metres, NaN = no model, one
    camera) seen in the scene ``depth_scene`` (the observed depth). With ``V_gt`` the
    truth's :func:`visible_mask` and ``V_est`` the estimate's (plus the pixels where the
    truth is visible and the estimate has a surface: an estimate is not excused by lying
    behind its own object), the fraction of ``V_gt | V_est`` that is not in both or whose
    depths differ by ``tau`` or more; 1 when neither is visible anywhere."""
    shapes = {np.shape(depth_est), np.shape(depth_gt), np.shape(depth_scene)}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise BopError(f"vsd needs three (H, W) depth images of one camera, got shapes {sorted(shapes)}")
    if not (tau > 0 and delta >= 0):
        raise BopError(f"vsd needs tau > 0 and delta >= 0 (metres), got {tau}, {delta}")
    visible_gt = visible_mask(depth_gt, depth_scene, delta)
    visible_est = visible_mask(depth_est, depth_scene, delta) | (visible_gt & np.isfinite(depth_est))
    union = visible_gt | visible_est
    if not union.any():
        return 1.0
    both = visible_gt & visible_est
    agree = np.count_nonzero(np.abs(depth_est[both] - depth_gt[both]) < tau)
    return float(1.0 - agree / np.count_nonzero(union))


@dataclass
class BopFrame:
    """One real (or rendered) frame with the ground-truth pose of one object."""

    view: CameraView
    mask: np.ndarray            # (H, W) bool, visible pixels
    X_WO: np.ndarray            # true pose of the model in the world (m)
    mesh: trimesh.Trimesh       # the model in its frame O, metres
    symmetry: str
    label: str
    path: pathlib.Path | None = None


def _read(path: pathlib.Path, what: str):
    if not path.is_file():
        raise BopError(f"BOP-like frame '{path.parent}': {what} '{path.name}' is missing "
                       "(needs rgb.png, depth.png, mask.png, camera.json, gt.json)")
    if path.suffix == ".json":
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise BopError(f"{path}: not valid JSON ({exc})") from None
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BopError(f"{path}: cannot be read as an image")
    return image


def _matrix(data, key: str, shape: tuple[int, ...], where: pathlib.Path) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=float).reshape(shape)
    except (KeyError, ValueError, TypeError):
        raise BopError(f"{where}: '{key}' must be a {shape} array of numbers") from None
    if not np.all(np.isfinite(value)):
        raise BopError(f"{where}: '{key}' is not finite")
    return value


def load_bop_frame(folder: str | pathlib.Path) -> BopFrame:
    """Read a BOP-like frame folder (format in the module docstring)."""
    folder = pathlib.Path(folder)
    camera, gt = _read(folder / "camera.json", "camera file"), _read(folder / "gt.json", "ground-truth file")
    K = _matrix(camera, "K", (3, 3), folder / "camera.json")
    color, depth_raw, mask = (_read(folder / n, w) for n, w in (("rgb.png", "colour image"),
                                                                 ("depth.png", "depth image"), ("mask.png", "mask")))
    h, w = depth_raw.shape[:2]
    if (int(camera.get("width", w)), int(camera.get("height", h))) != (w, h) or color.shape[:2] != (h, w) \
            or mask.shape[:2] != (h, w):
        raise BopError(f"{folder}: rgb {color.shape[1]}x{color.shape[0]}, depth {w}x{h}, mask "
                       f"{mask.shape[1]}x{mask.shape[0]} and camera.json size must agree")
    depth = depth_raw.astype(np.float32) * np.float32(camera.get("depth_scale", 0.001))
    depth[depth <= 0] = np.nan
    X_WC = _matrix(camera, "X_WC", (4, 4), folder / "camera.json") if "X_WC" in camera else np.eye(4)
    unit = gt.get("unit", "mm")
    mesh_unit = gt.get("mesh_unit", "m")
    symmetry = gt.get("symmetry", "none")
    for name, value, valid in (("unit", unit, ("mm", "m")), ("mesh_unit", mesh_unit, tuple(_UNITS)),
                               ("symmetry", symmetry, SYMMETRY_KINDS)):
        if value not in valid:
            raise BopError(f"{folder / 'gt.json'}: {name} '{value}' is not one of {choices(valid)}")
    X_CO = make_transform(_matrix(gt, "R_CO", (3, 3), folder / "gt.json"),
                          _matrix(gt, "t_CO", (3,), folder / "gt.json") * _UNITS[unit])
    mesh_path = pathlib.Path(gt.get("mesh", ""))
    mesh_path = mesh_path if mesh_path.is_absolute() else folder / mesh_path
    if not mesh_path.is_file():
        raise BopError(f"{folder / 'gt.json'}: mesh '{mesh_path}' does not exist")
    mesh = trimesh.load(mesh_path, force="mesh")
    mesh.apply_scale(_UNITS[mesh_unit])
    if color.ndim == 3:
        color = color[..., 2::-1]  # OpenCV reads BGR
    view = CameraView(np.ascontiguousarray(color[..., :3]).astype(np.uint8), depth,
                      CameraInfo(CameraIntrinsics.from_K(K, w, h), X_WC))
    return BopFrame(view, mask.reshape(h, w, -1)[..., 0] > 0, X_WC @ X_CO, mesh, symmetry,
                    str(gt.get("label", mesh_path.stem)), folder)


def write_bop_frame(folder: str | pathlib.Path, view: CameraView, mask: np.ndarray, X_WO: np.ndarray,
                    mesh_path: str | pathlib.Path, *, symmetry: str = "none", mesh_unit: str = "m",
                    label: str | None = None) -> pathlib.Path:
    """Write one frame in the format :func:`load_bop_frame` reads (depth to uint16 mm,
    pose in mm as BOP's)."""
    import cv2

    if symmetry not in SYMMETRY_KINDS:
        raise BopError(f"unknown symmetry '{symmetry}'. Valid: {choices(SYMMETRY_KINDS)}")
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    K = view.intrinsics
    depth = np.nan_to_num(np.asarray(view.depth, dtype=float), nan=0.0)
    png = lambda image: cv2.imencode(".png", image)[1].tobytes()  # noqa: E731
    atomic_write_bytes(folder / "rgb.png", png(np.ascontiguousarray(np.asarray(view.color)[..., ::-1])))
    atomic_write_bytes(folder / "depth.png", png(np.clip(np.rint(depth * 1000.0), 0, 65535).astype(np.uint16)))
    atomic_write_bytes(folder / "mask.png", png(np.asarray(mask, dtype=bool).astype(np.uint8) * 255))
    atomic_write_json(folder / "camera.json", {"K": K.K.tolist(), "width": K.width, "height": K.height,
                                               "depth_scale": 0.001, "X_WC": np.asarray(view.X_WC).tolist()})
    X_CO = invert(np.asarray(view.X_WC, dtype=float)) @ np.asarray(X_WO, dtype=float)
    atomic_write_json(folder / "gt.json", {"R_CO": X_CO[:3, :3].tolist(), "t_CO": (X_CO[:3, 3] * 1000.0).tolist(),
                                           "unit": "mm", "mesh": str(mesh_path), "mesh_unit": mesh_unit,
                                           "symmetry": symmetry, "label": label or pathlib.Path(mesh_path).stem})
    return folder
