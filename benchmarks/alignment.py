"""The paper's Table I (two-stage vs direct RANSAC + ICP alignment) WITH ground truth.

    .venv/bin/python benchmarks/alignment.py [--quick] [--trials N] [--seed S]
        [--out benchmarks/results/alignment.md] [--bop FOLDER ...] [--failures DIR]
        [--rows 'foam box:free' 'mug:held' ...] [--texture transferred|none] [--no-grasp]
        [--second-view DEG] [--wrist-view] [--config YAML] [--compare YAML]

Rendered rows: for every object (the paper's mug, box, foam box, bottle, banana, cup
and the library's / YCB stand-ins) and two conditions — free on the table, and held
in the Kinova Gen3 Lite's gripper (the robot model rendered at an IK configuration,
its points removed with :func:`drake_twin.twin.builder.gripper_exclude_fn` as the
twin builder does) — each trial:

1. places the TRUE object (free: random yaw on the table; held: random rotation
   between the pads of a tool pose whose approach axis lies within 50 deg of
   straight down, the fingers closed until both pads touch it, :func:`held_pose`)
   and renders the base camera from a random view (azimuth +-60 deg,
   elevation 20-50 deg, 0.55-0.8 m) with the world simulator's D405-like noise; the
   mask is the object's visible pixels (the arm occludes in the held case);
2. makes the "generated" mesh (:func:`generated_mesh`: recentred, unit extent,
   remeshed, smoothed, noisy, +-3 % anisotropic scale) — Hunyuan3D's stand-in — and,
   by default (``--texture transferred``), textured as Hunyuan3D-Paint would
   (:func:`transfer_texture`: the true texture, blurred and colour-shifted, carried
   over by nearest surface points);
3. aligns it with :func:`align_two_stage` and :func:`align_direct` (default AlignConfig);
   held rows tell the two-stage method the grasp (``grasp=``: the pads at the tool pose
   and the measured opening, as the twin builder does; ``--no-grasp``: not) and, with
   ``--second-view DEG``, show it the object again after the wrist turned DEG degrees
   (:func:`wrist_turned_view`; ``align_two_stage(more_views=)``) and, with
   ``--wrist-view``, the wrist camera's image of the same instant (:func:`wrist_camera_view`):
   new conditions, the paper's rows are one view.

Paired comparison (``--compare YAML``): every trial's two-stage alignment is run again
with those AlignConfig overrides (on top of ``--config``) on the same observation and
generated mesh, the two runs' order alternating by trial; per row the candidate's
successes, the trials it gained and lost, McNemar's exact two-sided p on those discordant
pairs (:func:`mcnemar_p`: how likely so lopsided a split is if the change made no
difference) and its time over the baseline's (:func:`paired`). The table's columns stay
the baseline's.

Real rows (``--bop``): BOP-like frame folders (:mod:`drake_twin.twin.bop`), aligned
with the frame's own mesh (the true model: no generation error).

Errors (:func:`drake_twin.twin.bop.pose_errors`) of the estimated similarity (pose AND
scale) applied to the true model against the true pose, modulo the object's
symmetries (:data:`SYMMETRY`). Success: MSSD < 10 % of the model's diameter (BOP).
ADD-S and the method's inlier RMSE are reported, never criteria. So is the VSD (BOP's
visible surface discrepancy, :func:`drake_twin.twin.bop.vsd`, tau 20 mm, delta 15 mm):
the share of trials whose estimate is right as far as the camera could see (VSD < 0.3),
and how many of the two-stage method's MSSD failures are such — a mug's hidden handle
turned the wrong way: wrong where the camera could not see (VSD is a pixel share, so a small
part in view moves it little too).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import pathlib
import sys
import tempfile
import time
import zlib

import numpy as np
import trimesh

from drake_twin.geometry import invert, make_transform, rotation_from_axis_angle, rotation_from_quaternion
from drake_twin.twin.align import AlignConfig, GraspContact, MovedView, Observation, align_direct, align_two_stage
from drake_twin.twin.bop import VSD_THRESHOLD, load_bop_frame, model_points, pose_errors, symmetry_transforms, vsd
from drake_twin.twin.render import MeshRenderer

# Symmetry of each object about its bounding-box centre (drake_twin.twin.bop.SYMMETRY_KINDS):
# cups / cans without a handle spin freely about O's z (a closed can also flips);
# boxes map onto themselves by the half turns about their axes; the rest have none.
SYMMETRY = {
    "ycb_mug": "none", "ycb_banana": "none", "ycb_mustard_bottle": "none",
    "ycb_cracker_box": "box", "ycb_foam_brick": "box", "ycb_sugar_box": "box", "wooden_box": "box",
    "blue_cup": "axial", "ycb_soup_can": "axial_flip",
}
# (row name, library object, paper two-stage %, paper direct %)
FREE = [
    ("mug", "ycb_mug", 90.9, 27.3), ("box", "ycb_cracker_box", 100.0, 100.0),
    ("foam box", "ycb_foam_brick", 40.0, 20.0), ("bottle", "ycb_mustard_bottle", 100.0, 62.5),
    ("banana", "ycb_banana", None, None), ("cup", "blue_cup", None, None), ("wooden box", "wooden_box", None, None),
    ("soup can", "ycb_soup_can", None, None), ("sugar box", "ycb_sugar_box", None, None),
]
GRASPED = [
    ("mug", "ycb_mug", 88.9, 11.1), ("banana", "ycb_banana", 100.0, 100.0), ("cup", "blue_cup", 66.7, 33.3),
    ("foam box", "ycb_foam_brick", None, None), ("soup can", "ycb_soup_can", None, None),
]
NOT_AVAILABLE = "laptop (free 90.9 / 45.5) and fish (grasped 100 / 100): no such object in the library"
MSSD_FRACTION = 0.1


def generated_mesh(mesh: trimesh.Trimesh, rng: np.random.Generator) -> tuple[trimesh.Trimesh, np.ndarray, float]:
    """Degraded unit-scale copy of ``mesh``: ``(mesh_G, c_O, extent)`` with the true frame
    relation ``p_O = c_O + extent * p_G`` up to the degradation."""
    import open3d as o3d

    lo, hi = mesh.bounds
    c_O, extent = (lo + hi) / 2.0, float(np.max(hi - lo))
    # Low-poly meshes (a 12-triangle box) are subdivided first: smoothing 8 corner
    # vertices would shrink the box into a blob instead of rounding its edges.
    # The surface is welded first: a textured OBJ loads split along its UV seams (a box
    # as 6 loose faces, the foam brick as 12 pieces), and smoothing loose pieces pulls
    # their borders apart into cracks a generator's output does not have.
    welded = trimesh.Trimesh((mesh.vertices - c_O) / extent, mesh.faces, process=True)
    vertices, faces = trimesh.remesh.subdivide_to_size(welded.vertices, welded.faces, max_edge=0.05)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    target = int(min(3000, max(200, 0.4 * len(faces))))
    o3 = o3.simplify_quadric_decimation(target).filter_smooth_laplacian(1)
    v = np.asarray(o3.vertices)
    v = v + rng.normal(0.0, 0.005, v.shape)
    v = v * (1.0 + rng.uniform(-0.03, 0.03, 3))
    return trimesh.Trimesh(v, np.asarray(o3.triangles), process=True), c_O, extent


def transfer_texture(mesh_G: trimesh.Trimesh, mesh: trimesh.Trimesh, c_O: np.ndarray, extent: float,
                     rng: np.random.Generator, *, blur_px: float = 6.0, gain: float = 0.1) -> trimesh.Trimesh:
    """``mesh_G`` with a texture like Hunyuan3D-Paint's: every face of the generated mesh
    takes the UVs of the nearest points of the TRUE textured mesh (``p_O = c_O + extent
    p_G``), the image blurred by ``blur_px`` and its channels scaled by ``1 +- gain``.
    Faces whose corners land on different UV charts (a seam) get one UV, their centre's,
    so they show a flat colour instead of a smear across the atlas. ``mesh`` without a
    texture: ``mesh_G`` unchanged."""
    import cv2
    from PIL import Image
    from scipy.spatial import cKDTree

    if not isinstance(mesh.visual, trimesh.visual.TextureVisuals) or getattr(mesh.visual, "uv", None) is None:
        return mesh_G
    image = getattr(mesh.visual.material, "image", None)
    if image is None:
        return mesh_G
    points, faces = trimesh.sample.sample_surface(mesh, 60000, seed=int(rng.integers(0, 2**31 - 1)))
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[faces], points)
    uv_samples = np.einsum("ni,nij->nj", bary, mesh.visual.uv[mesh.faces[faces]])
    tree = cKDTree(points)
    corners = c_O + extent * mesh_G.vertices[mesh_G.faces]              # (F, 3, 3) in O
    _, near = tree.query(corners.reshape(-1, 3))
    uv = uv_samples[near].reshape(-1, 3, 2)
    _, near_c = tree.query(corners.mean(axis=1))
    seam = np.ptp(uv, axis=1).max(axis=1) > 0.05                          # 5 % of the atlas: another chart
    uv[seam] = uv_samples[near_c[seam]][:, None, :]
    rgb = np.asarray(image.convert("RGB"), dtype=float)
    rgb = cv2.GaussianBlur(rgb, (0, 0), blur_px) * (1.0 + rng.uniform(-gain, gain, 3))
    texture = Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8))
    vertices = mesh_G.vertices[mesh_G.faces].reshape(-1, 3)
    visual = trimesh.visual.TextureVisuals(uv=uv.reshape(-1, 2), image=texture)
    textured = trimesh.Trimesh(vertices, np.arange(len(vertices)).reshape(-1, 3), visual=visual, process=False)
    textured.merge_vertices()  # corners with the same position and UV shared again (not across seams)
    return textured


def similarity_of_true_model(X_WG: np.ndarray, scale: float, c_O: np.ndarray, extent: float) -> np.ndarray:
    """The estimate ``p_W = X_WG (scale p_G)`` of the generated mesh G as a similarity
    ``(4, 4)`` acting on the TRUE model's points ``p_O = c_O + extent p_G``."""
    A = np.eye(4)
    A[:3, :3] = X_WG[:3, :3] * (scale / extent)
    A[:3, 3] = X_WG[:3, 3] - A[:3, :3] @ c_O
    return A


def _scenario(library: str, robot: bool) -> dict:
    objects = {"target": {"library": library, "pose": {"xyz": [0.35, 0.0, 0.0]}}}
    return {"instruction": "benchmark", "robot": {} if robot else None, "objects": objects,
            "success": {"on": ["target", "table"]}}


def _view(world, rng: np.random.Generator, target: np.ndarray):
    from drake_twin.world import render_camera

    cams = world.scenario.cameras
    base = dataclasses.replace(cams.base, target=tuple(float(v) for v in target), distance=float(rng.uniform(0.55, 0.8)),
                               azimuth_deg=float(rng.uniform(-60, 60)), elevation_deg=float(rng.uniform(20, 50)))
    world.scenario = dataclasses.replace(world.scenario, cameras=dataclasses.replace(cams, base=base))
    return render_camera(world, "base", rng=rng)


def grasp_samples(true_mesh: trimesh.Trimesh) -> np.ndarray:
    """Dense, evenly spread surface samples of the true mesh (its own frame) that
    :func:`held_pose` closes the pads on; seeded, so every benchmark draws the same grasps."""
    return np.asarray(trimesh.sample.sample_surface_even(true_mesh, 20000, seed=1)[0])


def held_pose(world, points_O: np.ndarray, rng: np.random.Generator, *, attempts: int = 30):
    """Put the arm at a random reachable grasp and the object between its pads:
    ``(X_WO, exclude_fn, grasp)``. Physical grasp: the object (its dense surface samples
    ``points_O``) is centred across the pads with its near end 30 % of a pad depth past the
    pads' centre towards the palm; the fingers close symmetrically until both pads touch it
    within their footprint (``|x| <= pad width / 2``, ``|z| <= pad depth / 2`` in the pad
    frame), which also centres it between them. Draws with an object point inside a finger
    or the palm box, or an opening above 90 % of the gripper's, are redrawn. ``grasp``: what
    the robot knows (:class:`GraspContact`: pads at the tool pose, the measured opening =
    the commanded finger width, 2 mm wider than the contact so the rendered fingers do not
    cut the surface)."""
    from drake_twin.errors import PlanningError
    from drake_twin.twin.builder import TwinConfig, gripper_exclude_fn
    from drake_twin.world.kinematics import set_arm_positions, set_gripper_width, set_home, solve_ik, tool_pose

    cfg, twin_cfg = world.robot_config, TwinConfig()
    pad = cfg.pad
    X_TP = pad.X_TG()  # pad frame P in the tool frame: y closing, z approach
    palm_lo = np.array([0.0, 0.0, twin_cfg.gripper_palm_z]) - np.asarray(twin_cfg.gripper_palm_size) / 2
    palm_hi = palm_lo + np.asarray(twin_cfg.gripper_palm_size)
    for _ in range(attempts):
        down = rotation_from_axis_angle([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0], rng.uniform(0, 0.87))
        R_WP = down @ rotation_from_axis_angle([1, 0, 0], np.pi) @ rotation_from_axis_angle([0, 0, 1],
                                                                                         rng.uniform(-np.pi, np.pi))
        p_WP = [0.35 + rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.1), 0.3]
        R_PO = rotation_from_quaternion(rng.normal(size=4))
        p_P = points_O @ R_PO.T
        lo, hi = p_P.min(0), p_P.max(0)
        p_P = p_P - [(lo[0] + hi[0]) / 2, 0.0, lo[2] + 0.3 * pad.depth]
        footprint = (np.abs(p_P[:, 0]) <= pad.width / 2) & (np.abs(p_P[:, 2]) <= pad.depth / 2)
        if not footprint.any():
            continue
        y_lo, y_hi = p_P[footprint, 1].min(), p_P[footprint, 1].max()
        p_P[:, 1] -= (y_lo + y_hi) / 2  # the fingers close symmetrically: the object ends up centred
        width = float(y_hi - y_lo)
        if width > 0.9 * cfg.max_gripper_width:
            continue
        in_finger = ((np.abs(p_P[:, 0]) <= pad.width / 2) & (np.abs(p_P[:, 2]) <= pad.depth / 2)
                     & (np.abs(p_P[:, 1]) > width / 2 + 1e-4) & (np.abs(p_P[:, 1]) <= width / 2 + pad.thickness))
        in_palm = np.all((p_P >= palm_lo) & (p_P <= palm_hi), axis=1)
        if np.any(in_finger | in_palm):
            continue
        set_home(world)
        try:
            q = solve_ik(world, make_transform(R_WP, p_WP) @ np.linalg.inv(X_TP), rng=rng)
        except PlanningError:
            continue
        set_arm_positions(world, q)
        set_gripper_width(world, width + 0.002)
        X_WT = tool_pose(world)
        t = p_P[0] - R_PO @ points_O[0]  # the placement above as a translation of O in P
        X_WO = X_WT @ X_TP @ make_transform(R_PO, t)
        grasp = GraspContact.from_tool(X_WT, width + 0.002, pad)
        return X_WO, gripper_exclude_fn(X_WT, width, twin_cfg, pad=pad), grasp
    raise RuntimeError(f"no reachable grasp of a {np.ptp(points_O, axis=0)} m object in {attempts} attempts")


def wrist_turned_view(world, X_WO: np.ndarray, grasp: GraspContact, degrees: float,
                      rng: np.random.Generator) -> tuple[MovedView, np.ndarray]:
    """The held object seen again by the same camera after the arm's last joint (the
    wrist, about the tool's approach axis) turned by ``degrees`` (the other way when that
    leaves the joint's range): ``(MovedView, X_WO after)``; the motion is the tool's,
    ``X_WT' X_WT^-1``, and the robot's points are removed at the new tool pose, as the
    twin builder would after turning the wrist to look again."""
    from drake_twin.twin.builder import TwinConfig, gripper_exclude_fn
    from drake_twin.world import render_camera
    from drake_twin.world.kinematics import arm_joint_names, arm_positions, set_arm_positions, tool_pose

    X_WT = tool_pose(world)
    q, last = arm_positions(world), arm_joint_names(world)[-1]
    joint = world.plant.GetJointByName(last)
    turned = q[last] + np.radians(degrees)
    if not joint.position_lower_limits()[0] <= turned <= joint.position_upper_limits()[0]:
        turned = q[last] - np.radians(degrees)
    set_arm_positions(world, {last: turned})
    X_WT2 = tool_pose(world)
    X_moved = X_WT2 @ invert(X_WT)
    world.set_object_poses({"target": X_moved @ X_WO})
    rendered = render_camera(world, "base", rng=rng)
    exclude = gripper_exclude_fn(X_WT2, grasp.width - 0.002, TwinConfig(), pad=world.robot_config.pad)
    return MovedView(Observation(rendered.mask("target"), rendered.view), X_moved, exclude), X_moved @ X_WO


def wrist_camera_view(world, exclude, rng: np.random.Generator) -> MovedView:
    """The held object as the arm's wrist camera sees it at the same instant (the scenario's
    wrist camera, rigid on the tool frame: ~10 cm from the object, its image cut by the
    object): a second view with no motion (``X_moved`` the identity), the robot's points
    removed by the same ``exclude`` function."""
    from drake_twin.world import render_camera

    rendered = render_camera(world, "wrist", rng=rng)
    return MovedView(Observation(rendered.mask("target"), rendered.view), np.eye(4), exclude)


class VisibleSurface:
    """The VSD (:func:`drake_twin.twin.bop.vsd`) of estimates of the TRUE model in one
    camera ``view`` (its observed depth is the scene) against the model's true pose
    ``X_WO``: the truth rendered once by ``renderer`` (a MeshRenderer of the true mesh),
    each estimate when asked."""

    def __init__(self, renderer, view, X_WO: np.ndarray):
        self._renderer, self._view = renderer, view
        self._gt = self._depth(np.asarray(X_WO, dtype=float))

    def _depth(self, A: np.ndarray) -> np.ndarray:
        """The true model at the similarity ``A`` (``p = A p_O``: ``k R`` and a translation)."""
        k = float(np.linalg.norm(A[:3, 0]))
        X = A.copy()
        X[:3, :3] /= k
        return self._renderer.render_depth(invert(X) @ self._view.X_WC, self._view.intrinsics, scale=k)

    def __call__(self, A: np.ndarray) -> float:
        """VSD of the estimate ``A`` (:func:`similarity_of_true_model`) against the truth."""
        return vsd(self._depth(np.asarray(A, dtype=float)), self._gt, self._view.depth)


def _errors(result, X_WO: np.ndarray, c_O, extent, points, sym, elapsed, visible: VisibleSurface | None = None) -> dict:
    A = similarity_of_true_model(result.X_WO, result.scale, c_O, extent)
    e = pose_errors(A, X_WO, points, sym, center_O=c_O)
    return {"ok": e.mssd_ok(MSSD_FRACTION), "mssd": e.mssd / e.diameter, "add": e.add, "adds": e.adds,
            "rot": e.rotation, "trans": e.translation, "rmse": result.rmse, "time": elapsed,
            "coarse": result.timings.get("coarse", np.nan), "X_est": result.X_WO, "scale": result.scale,
            "vsd": np.nan if visible is None else visible(A)}


def align_both(mesh_G, obs, X_WO, c_O, extent, points, sym, *, seed: int, exclude=None,
               config: AlignConfig | None = None, grasp: GraspContact | None = None, more_views=(),
               visible: VisibleSurface | None = None, candidate: AlignConfig | None = None) -> dict:
    """Both methods on one observation: ``{method: row}`` (a raised error is a failed row),
    each row with its ``"trial"`` (``seed``). ``grasp`` and ``more_views`` (held objects) go
    to the two-stage method only: the direct baseline is the paper's, one view and no grasp.
    ``visible``: each row's VSD too. ``candidate``: the two-stage method again with that
    config (row ``"candidate"``), before the baseline's on odd trials, after it on even ones."""
    config = config or AlignConfig()
    runs = [("two_stage", align_two_stage, config), ("direct", align_direct, config)]
    if candidate is not None:
        runs.insert(0 if seed % 2 else 1, ("candidate", align_two_stage, candidate))
    out = {}
    for method, align, run_config in runs:
        start = time.perf_counter()
        extra = {"grasp": grasp} if align is align_two_stage and grasp is not None else {}
        if align is align_two_stage and more_views:
            extra["more_views"] = tuple(more_views)
        try:
            result = align(mesh_G, obs, run_config, rng=np.random.default_rng(seed), exclude_fn=exclude, **extra)
        except Exception as exc:  # a failure is a failed trial, recorded with its reason
            out[method] = {"ok": False, "mssd": np.inf, "add": np.inf, "adds": np.inf, "rot": np.inf,
                           "trans": np.inf, "rmse": np.nan, "time": time.perf_counter() - start,
                           "coarse": np.nan, "vsd": 1.0, "error": str(exc), "trial": seed}
            continue
        out[method] = _errors(result, X_WO, c_O, extent, points, sym, time.perf_counter() - start, visible)
        out[method]["trial"] = seed
    return {m: out[m] for m in ("two_stage", "direct", "candidate") if m in out}


def run_row(library: str, grasped: bool, trials: int, seed: int, failures: list | None = None, *,
            texture: bool = True, config: AlignConfig | None = None, grasp: bool = True,
            second_view: float | None = None, wrist_view: bool = False,
            candidate: AlignConfig | None = None) -> dict:
    """One Table I row. ``grasp``: held rows tell the two-stage method the gripper's pads
    and opening (``align_two_stage(grasp=)``); False: the pad-contact prior off.
    ``second_view`` (degrees, held rows): the two-stage method also sees the object after
    the wrist turned that far (:func:`wrist_turned_view`, its noise from its own generator,
    so the trial's other draws are the one-view row's); ``wrist_view`` (held rows): it also
    sees the wrist camera's image of the same instant (:func:`wrist_camera_view`, its noise
    from its own generator too); a further view that shows fewer than 200 of the object's
    pixels is left out (counted). ``candidate``: the paired comparison's config (rows under
    ``"candidate"``, :func:`align_both`)."""
    from drake_twin.world import build_world, load_scenario

    world = build_world(load_scenario(_scenario(library, grasped)))
    true_mesh = trimesh.load(world.objects["target"].visual_mesh, force="mesh")
    true_renderer = MeshRenderer(true_mesh)  # the VSD's renders of the true model
    V_O = np.asarray(true_mesh.vertices)
    points = model_points(true_mesh)
    c_O = (V_O.min(0) + V_O.max(0)) / 2
    sym = symmetry_transforms(SYMMETRY[library], c_O)
    dense_O = grasp_samples(true_mesh) if grasped else None
    results = {"two_stage": [], "direct": [], "skipped": 0, "unreachable": 0, "one_view": 0}
    if candidate is not None:
        results["candidate"] = []
    for trial in range(trials):
        rng = np.random.default_rng([seed, trial, zlib.crc32(library.encode()), int(grasped)])
        exclude, contact = None, None
        if grasped:
            try:
                X_WO, exclude, contact = held_pose(world, dense_O, rng)
            except RuntimeError:  # no reachable grasp for this trial's draws: not an alignment trial
                results["unreachable"] += 1
                continue
        else:
            X_WO = make_transform(rotation_from_axis_angle([0, 0, 1], rng.uniform(-np.pi, np.pi)),
                                  [0.35 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0005])
        world.set_object_poses({"target": X_WO})
        rendered = _view(world, rng, X_WO[:3, 3] + X_WO[:3, :3] @ c_O)
        mask = rendered.mask("target")
        if np.count_nonzero(mask & np.isfinite(rendered.view.depth)) < 200:
            results["skipped"] += 1
            continue
        mesh_G, c_G, extent = generated_mesh(true_mesh, rng)
        if texture:
            mesh_G = transfer_texture(mesh_G, true_mesh, c_G, extent, rng)
        more_views = []

        def add_view(moved: MovedView) -> None:  # a view that shows too little is left out, counted
            seen = moved.observation.mask & np.isfinite(moved.observation.view.depth)
            if np.count_nonzero(seen) >= 200:
                more_views.append(moved)
            else:
                results["one_view"] += 1

        if grasped and wrist_view:  # before the wrist turns for a second view
            add_view(wrist_camera_view(world, exclude, np.random.default_rng([seed, trial, zlib.crc32(library.encode()),
                                                                              1, 3])))
        if grasped and second_view:
            add_view(wrist_turned_view(world, X_WO, contact, second_view,
                                       np.random.default_rng([seed, trial, zlib.crc32(library.encode()), 1, 2]))[0])
        rows = align_both(mesh_G, Observation(mask, rendered.view), X_WO, c_G, extent, points, sym, seed=trial,
                          exclude=exclude, config=config, grasp=contact if grasp else None, more_views=more_views,
                          visible=VisibleSurface(true_renderer, rendered.view, X_WO), candidate=candidate)
        for method, row in rows.items():
            results[method].append(row)
        if failures is not None and not rows["two_stage"]["ok"] and "X_est" in rows["two_stage"]:
            failures.append((library, grasped, trial, rendered.view, mask, mesh_G, rows["two_stage"]))
    return results


def run_bop(folder: pathlib.Path, candidate: AlignConfig | None = None) -> tuple[str, dict]:
    """Both methods on one BOP-like frame folder (the frame's mesh, unit-scaled as the
    generated meshes are, so scale is estimated too); ``candidate``: as :func:`run_row`'s."""
    frame = load_bop_frame(folder)
    V_O = np.asarray(frame.mesh.vertices)
    lo, hi = V_O.min(0), V_O.max(0)
    c_O, extent = (lo + hi) / 2, float(np.max(hi - lo))
    mesh_G = trimesh.Trimesh((V_O - c_O) / extent, frame.mesh.faces, process=False)
    sym = symmetry_transforms(frame.symmetry, c_O)
    rows = align_both(mesh_G, Observation(frame.mask, frame.view), frame.X_WO, c_O, extent,
                      model_points(frame.mesh), sym, seed=0,
                      visible=VisibleSurface(MeshRenderer(frame.mesh), frame.view, frame.X_WO), candidate=candidate)
    return frame.label, {m: [r] for m, r in rows.items()} | {"skipped": 0}


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["ok"]]
    mean = lambda key, sel: float(np.mean([r[key] for r in sel])) if sel else float("nan")  # noqa: E731
    median = lambda key: float(np.median([r[key] for r in rows])) if rows else float("nan")  # noqa: E731
    seen_ok = [r for r in rows if r.get("vsd", np.nan) < VSD_THRESHOLD]  # NaN (not measured) is not ok
    return {"n": len(rows), "rate": 100.0 * len(ok) / max(len(rows), 1), "mssd": median("mssd"),
            "vsd_rate": 100.0 * len(seen_ok) / max(len(rows), 1) if any("vsd" in r for r in rows) else float("nan"),
            "fails": len(rows) - len(ok), "hidden": sum(not r["ok"] for r in seen_ok),
            "fail_vsd": sorted(r.get("vsd", np.nan) for r in rows if not r["ok"]),
            "add": median("add"), "adds": median("adds"), "rot": np.degrees(median("rot")), "trans": median("trans"),
            "rmse": mean("rmse", [r for r in rows if np.isfinite(r["rmse"])]), "time": mean("time", rows),
            "coarse": mean("coarse", [r for r in rows if np.isfinite(r["coarse"])])}


def mcnemar_p(gained: int, lost: int) -> float:
    """McNemar's exact two-sided p-value for ``gained`` and ``lost`` discordant pairs: the
    chance of a split at least as uneven if each discordant trial went either way with
    probability 1/2 (binomial, doubled, at most 1). 1.0 with no discordant pair."""
    if gained < 0 or lost < 0:
        raise ValueError(f"mcnemar_p: counts must be >= 0, got {gained}, {lost}")
    n = gained + lost
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(gained, lost) + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def paired(base: list[dict], candidate: list[dict]) -> dict:
    """The paired comparison of two runs' rows on the same trials (matched by ``"trial"``):
    successes of each, the trials the candidate gained and lost, McNemar's p and the
    candidate's total time over the baseline's."""
    by_trial = {r["trial"]: r for r in base}
    if sorted(by_trial) != sorted(r["trial"] for r in candidate):
        raise ValueError("paired: the two runs cover different trials: "
                         f"{sorted(by_trial)} against {sorted(r['trial'] for r in candidate)}")
    gained = sorted(r["trial"] for r in candidate if r["ok"] and not by_trial[r["trial"]]["ok"])
    lost = sorted(r["trial"] for r in candidate if not r["ok"] and by_trial[r["trial"]]["ok"])
    base_time = sum(r["time"] for r in base)
    return {"n": len(base), "base": sum(r["ok"] for r in base), "candidate": sum(r["ok"] for r in candidate),
            "gained": gained, "lost": lost, "p": mcnemar_p(len(gained), len(lost)),
            "time_ratio": sum(r["time"] for r in candidate) / base_time if base_time > 0 else float("nan")}


PAIRED_HEADER = ["| object | condition | trials | baseline ok | candidate ok | gained (trials) | lost (trials) | "
                 "McNemar p | time candidate / baseline |", "|---|---|---|---|---|---|---|---|---|"]


def paired_line(name: str, condition: str, c: dict) -> str:
    ids = lambda trials: f"{len(trials)} ({', '.join(map(str, trials))})" if trials else "0"  # noqa: E731
    return (f"| {name} | {condition} | {c['n']} | {c['base']} | {c['candidate']} | {ids(c['gained'])} | "
            f"{ids(c['lost'])} | {c['p']:.2f} | {_fmt(c['time_ratio'], '.2f')} |")


def _fmt(x, spec=".1f"):
    return "–" if x is None or not np.isfinite(x) else format(x, spec)


HEADER = ["| object | condition | trials | two-stage % | direct % | paper % | MSSD/diam median 2s / d | "
          "ADD / ADD-S median 2s (mm) | ADD / ADD-S median d (mm) | rot err median 2s / d (deg) | "
          "trans err median 2s / d (mm) | RMSE 2s / d (mm) | time 2s (coarse) / d (s) | "
          f"VSD < {VSD_THRESHOLD:g} % 2s / d (2s failures with it: their VSD) |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]


def table_line(name, condition, res, paper) -> str:
    a, b = summary(res["two_stage"]), summary(res["direct"])
    skipped = f" (+{res['skipped']} unseen)" if res.get("skipped") else ""
    skipped += f" (+{res['unreachable']} unreachable)" if res.get("unreachable") else ""
    skipped += f" ({res['one_view']} with one view)" if res.get("one_view") else ""
    raised = sum("error" in r for r in res["two_stage"])
    skipped += f" ({raised} raised)" if raised else ""
    return (f"| {name} | {condition} | {a['n']}{skipped} | {_fmt(a['rate'])} | {_fmt(b['rate'])} | {paper} | "
            f"{_fmt(a['mssd'], '.3f')} / {_fmt(b['mssd'], '.3f')} | {_fmt(a['add'] * 1e3)} / {_fmt(a['adds'] * 1e3)} | "
            f"{_fmt(b['add'] * 1e3)} / {_fmt(b['adds'] * 1e3)} | {_fmt(a['rot'])} / {_fmt(b['rot'])} | "
            f"{_fmt(a['trans'] * 1e3)} / {_fmt(b['trans'] * 1e3)} | {_fmt(a['rmse'] * 1e3)} / {_fmt(b['rmse'] * 1e3)} | "
            f"{_fmt(a['time'], '.2f')} ({_fmt(a['coarse'], '.2f')}) / {_fmt(b['time'], '.2f')} | "
            f"{_fmt(a['vsd_rate'])} / {_fmt(b['vsd_rate'])} ({a['hidden']} of {a['fails']}"
            f"{': ' + ', '.join(_fmt(v, '.2f') for v in a['fail_vsd'][:4]) if a['fails'] else ''}) |")


def plot(rows: list[tuple], path: pathlib.Path) -> pathlib.Path:
    """Grouped bars of MSSD success per row (two-stage, direct) with the paper's figures as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.7 * len(rows) + 2), 4.0))
    x = np.arange(len(rows))
    for k, (label, colour) in enumerate((("two-stage", "tab:blue"), ("direct", "tab:orange"))):
        ax.bar(x + (k - 0.5) * 0.38, [r[2][k] for r in rows], 0.38, label=f"{label} (MSSD < 10 % diam)", color=colour)
        paper = [(i, r[3][k]) for i, r in enumerate(rows) if r[3] is not None]
        if paper:
            ax.scatter([i + (k - 0.5) * 0.38 for i, _ in paper], [p for _, p in paper], marker="_", s=300,
                       color="black", zorder=3, label="paper" if k == 0 else None)
    ax.set_xticks(x, [f"{r[0]}\n{r[1]}" for r in rows], fontsize=7)
    ax.set_ylabel("success %")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)
    ax.set_title("Alignment (Table I) with ground truth; YCB meshes CC BY 4.0", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 trial per row, 4 rows (< ~2 min)")
    parser.add_argument("--trials", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None, help="Markdown table; the PNG goes beside it")
    parser.add_argument("--bop", type=pathlib.Path, nargs="*", default=[], help="BOP-like frame folders (real data)")
    parser.add_argument("--rendered", action=argparse.BooleanOptionalAction, default=True,
                        help="run the rendered rows (--no-rendered: only --bop)")
    parser.add_argument("--failures", type=pathlib.Path, default=None, help="folder for overlays of failed poses")
    parser.add_argument("--texture", choices=("transferred", "none"), default="transferred",
                        help="generated meshes textured from the true one (Hunyuan3D-Paint's stand-in) or bare")
    parser.add_argument("--config", default="{}", metavar="YAML",
                        help="AlignConfig overrides as inline YAML, e.g. '{quarter_turn_hypotheses: false}'")
    parser.add_argument("--grasp", action=argparse.BooleanOptionalAction, default=True,
                        help="held rows: tell the two-stage method the gripper's pads and opening (pad-contact "
                             "prior); --no-grasp: not")
    parser.add_argument("--second-view", type=float, default=None, metavar="DEG",
                        help="held rows: the two-stage method also sees the object after the wrist turned DEG "
                             "degrees (a second view; default: one view)")
    parser.add_argument("--wrist-view", action="store_true",
                        help="held rows: the two-stage method also sees the wrist camera's image of the same instant")
    parser.add_argument("--rows", nargs="*", default=None, metavar="NAME:free|held",
                        help="only these rows, e.g. 'foam box:free' 'mug:held' (default: all)")
    parser.add_argument("--compare", default=None, metavar="YAML",
                        help="paired comparison: every two-stage trial again with these AlignConfig overrides "
                             "(on top of --config), e.g. '{fine_turn_top_k: 3}'; gained / lost trials and "
                             "McNemar's p per row")
    args = parser.parse_args(argv)
    from drake_twin.config import load_config, read_yaml
    from drake_twin.errors import ConfigError

    try:
        base = read_yaml(args.config, what="--config") or {}
        config = load_config(AlignConfig, base)
        candidate = None
        if args.compare is not None:
            overrides = read_yaml(args.compare, what="--compare overrides")
            if not isinstance(overrides, dict) or not overrides:
                raise ConfigError(f"--compare: expected a non-empty mapping of AlignConfig overrides, got {overrides!r}")
            candidate = load_config(AlignConfig, {**base, **overrides})
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    trials = args.trials or (1 if args.quick else 10)
    table = [(n, lib, p2, pd, False) for n, lib, p2, pd in FREE] + [(n, lib, p2, pd, True) for n, lib, p2, pd in GRASPED]
    if args.quick:
        table = [table[0], table[1], table[5], table[len(FREE)]]
    if args.rows is not None:
        table = select_rows(table, args.rows)
    if not args.rendered:
        table = []
    from drake_twin.objects import list_objects

    available = set(list_objects())
    lines, plotted, failures = list(HEADER), [], [] if args.failures else None
    compared = list(PAIRED_HEADER)
    pooled = {"two_stage": [], "candidate": []}  # every compared row's trials, renumbered apart

    def compare_row(name: str, condition: str, res: dict) -> None:
        compared.append(paired_line(name, condition, paired(res["two_stage"], res["candidate"])))
        for method in pooled:
            pooled[method] += [dict(r, trial=(len(compared), r["trial"])) for r in res[method]]
        print(compared[-1], flush=True)
    start = time.perf_counter()
    for name, library, paper2, paperd, grasped in table:
        condition = "held (Gen3 Lite)" if grasped else "free"
        if grasped and args.second_view:
            condition += f", 2nd view wrist {args.second_view:g} deg"
        if grasped and args.wrist_view:
            condition += ", + wrist camera"
        if library not in available:
            lines.append(f"| {name} | {condition} | – | skipped: '{library}' needs ../shared/data |")
            continue
        res = run_row(library, grasped, trials, args.seed, failures, texture=args.texture == "transferred",
                      config=config, grasp=args.grasp, second_view=args.second_view, wrist_view=args.wrist_view,
                      candidate=candidate)
        paper = "–" if paper2 is None else f"{paper2} / {paperd}"
        lines.append(table_line(f"{name} ({library}, {SYMMETRY[library]})", condition, res, paper))
        plotted.append((name, condition.split()[0], (summary(res["two_stage"])["rate"], summary(res["direct"])["rate"]),
                        None if paper2 is None else (paper2, paperd)))
        print(lines[-1], flush=True)
        if candidate is not None:
            compare_row(name, condition, res)
    for folder in args.bop:
        label, res = run_bop(folder, candidate)
        lines.append(table_line(f"{label} ({folder.name})", "BOP frame", res, "–"))
        plotted.append((label, "BOP", (summary(res["two_stage"])["rate"], summary(res["direct"])["rate"]), None))
        print(lines[-1], flush=True)
        if candidate is not None:
            compare_row(f"{label} ({folder.name})", "BOP frame", res)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    text = "\n".join([
        f"Alignment benchmark (Table I with ground truth): {trials} trial(s) per rendered row, seed {args.seed}, "
        f"generated meshes {'textured' if args.texture == 'transferred' else 'untextured'}, AlignConfig {args.config}, "
        f"held rows {'with' if args.grasp else 'without'} the grasp (pads + opening), "
        f"{time.perf_counter() - start:.0f} s, load average {load:.1f} on {os.cpu_count()} cores at the end. "
        f"Success: MSSD < {MSSD_FRACTION * 100:.0f} % of the diameter (symmetry-aware); medians over all trials; "
        f"RMSE is the method's inlier RMSE (mean); VSD: BOP's visible surface discrepancy of the estimate in the "
        f"base camera (tau 20 mm, delta 15 mm), reported, never the criterion. Not run: {NOT_AVAILABLE}.", "",
        *lines, ""])
    if candidate is not None:
        total = paired(pooled["two_stage"], pooled["candidate"])
        compared.append(f"| **all rows** | | {total['n']} | {total['base']} | {total['candidate']} | "
                        f"{len(total['gained'])} | {len(total['lost'])} | {total['p']:.2f} | "
                        f"{_fmt(total['time_ratio'], '.2f')} |")
        text += "\n".join([f"Paired comparison: the two-stage method with AlignConfig {args.compare} on top of "
                           f"{args.config} (candidate) against {args.config} (baseline), the same trials; McNemar's "
                           "exact two-sided p on the gained / lost trials; time: the candidate's alignments "
                           "over the baseline's, measured side by side.", "", *compared, ""])
    if args.failures and failures:
        write_failures(failures, args.failures)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        if plotted:
            plot(plotted, args.out.with_suffix(".png"))
    else:
        print(text)
    return 0


def select_rows(table: list[tuple], wanted: list[str]) -> list[tuple]:
    """The rows of ``table`` named ``'NAME:free'`` or ``'NAME:held'`` in ``wanted``, in table order."""
    names = {f"{name}:{'held' if grasped else 'free'}" for name, *_, grasped in table}
    unknown = sorted(set(wanted) - names)
    if unknown:
        raise SystemExit(f"unknown row(s) {unknown}; valid rows: {sorted(names)}")
    return [row for row in table if f"{row[0]}:{'held' if row[4] else 'free'}" in wanted]


def write_failures(failures: list, folder: pathlib.Path) -> None:
    """One PNG per failed two-stage trial: the estimate's depth silhouette (red) over the observation."""
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    for library, grasped, trial, view, mask, mesh_G, row in failures:
        depth = MeshRenderer(mesh_G).render_depth(invert(row["X_est"]) @ view.X_WC, view.intrinsics, scale=row["scale"])
        image = np.asarray(view.color).copy()
        image[mask] = (0.5 * image[mask] + [0, 0, 127]).astype(np.uint8)
        seen = np.isfinite(depth)
        image[seen] = (0.5 * image[seen] + [127, 0, 0]).astype(np.uint8)
        name = f"{library}_{'held' if grasped else 'free'}_{trial}_mssd{row['mssd']:.2f}.png"
        cv2.imwrite(str(folder / name), image[..., ::-1])


if __name__ == "__main__":
    sys.exit(main())
