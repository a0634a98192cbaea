"""The paper's Table I (two-stage vs direct RANSAC + ICP alignment) WITH ground truth.

    .venv/bin/python benchmarks/alignment.py [--quick] [--trials N] [--seed S]
        [--out benchmarks/results/alignment.md]

For every object (the paper's mug, box, foam box, bottle, banana, cup, with the
object library's / YCB stand-ins) and two conditions — free on the table, and held
in the air between two finger-like boxes (the gripper: the project's robot model
had not landed, so the fingers are boxes 20 x 12 x 50 mm closing on the object's
narrowest horizontal side; their points are removed with ``boxes_exclude_fn`` as the
real pipeline removes the robot's) — each trial:

1. places the TRUE object at a random pose (free: random yaw on the table; held:
   random rotation 0.15 m above it) and renders the base camera from a random view
   (azimuth +-60 deg, elevation 20-50 deg, distance 0.55-0.8 m) with the world
   simulator's D405-like sensor noise; the mask is the object's visible pixels;
2. makes the "generated" mesh: the true mesh recentred at its bounding-box centre,
   scaled to unit largest extent, subdivided to 5 % edges, decimated to 40 % of its faces (at most 3000),
   Laplacian-smoothed, with 0.5 % vertex noise and a +-3 % anisotropic scale (seeded
   per trial) — a stand-in for Hunyuan3D's generation error;
3. aligns it with :func:`align_two_stage` and :func:`align_direct` (default AlignConfig).

Success: the bbox centre within 1 cm of the truth AND the rotation error within
15 deg modulo the object's proper symmetries (cups/cans: rotation about their axis
does not count; boxes: the four 180-degree turns of a box; the cube: its 24
rotations). Also reported: mean translation / rotation error of the successes,
the method's inlier RMSE (m, the paper's RMSE), mean time per alignment.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import pathlib
import sys
import tempfile
import time
import zlib

import numpy as np
import trimesh

from drake_twin.geometry import make_transform, rotation_angle, rotation_from_axis_angle, rotation_from_quaternion
from drake_twin.twin.align import AlignConfig, Observation, align_direct, align_two_stage, boxes_exclude_fn

# (row name, library object, symmetry, paper two-stage %, paper direct %)
FREE = [
    ("mug", "ycb_mug", "none", 90.9, 27.3),
    ("box", "ycb_cracker_box", "box", 100.0, 100.0),
    ("foam box", "ycb_foam_brick", "box", 40.0, 20.0),
    ("bottle", "ycb_mustard_bottle", "none", 100.0, 62.5),
    ("banana", "ycb_banana", "none", None, None),
    ("cup", "blue_cup", "axial", None, None),
    ("wooden box", "wooden_box", "box", None, None),
    ("soup can", "ycb_soup_can", "axial_flip", None, None),
]
GRASPED = [
    ("mug", "ycb_mug", "none", 88.9, 11.1),
    ("banana", "ycb_banana", "none", 100.0, 100.0),
    ("cup", "blue_cup", "axial", 66.7, 33.3),
    ("foam box", "ycb_foam_brick", "box", None, None),
]
NOT_AVAILABLE = "laptop (free 90.9 / 45.5) and fish (grasped 100 / 100): no such object in the library"
POSITION_TOL = 0.01
ANGLE_TOL = np.radians(15.0)
FINGER = (0.02, 0.012, 0.05)


def symmetry_group(kind: str) -> list[np.ndarray]:
    """Proper rotations ``R_OO'`` that map the object's shape onto itself (discrete part)."""
    if kind in ("none", "axial"):
        return [np.eye(3)]
    flips = [np.eye(3)] + [rotation_from_axis_angle(a, np.pi) for a in np.eye(3)]
    if kind in ("box", "axial_flip"):
        return flips
    if kind == "cube":
        group = []
        for perm in itertools.permutations(range(3)):
            for signs in itertools.product((1, -1), repeat=3):
                R = np.zeros((3, 3))
                R[range(3), perm] = signs
                if np.linalg.det(R) > 0:
                    group.append(R)
        return group
    raise ValueError(f"unknown symmetry {kind!r}")


def rotation_error(R_est: np.ndarray, R_true: np.ndarray, kind: str) -> float:
    """Radians, modulo the symmetry; 'axial' kinds only compare the axis (z of O)."""
    if kind in ("axial", "axial_flip"):
        c = float(R_est[:, 2] @ R_true[:, 2])
        return float(np.arccos(np.clip(abs(c) if kind == "axial_flip" else c, -1.0, 1.0)))
    return min(rotation_angle(R_est.T @ R_true @ S) for S in symmetry_group(kind))


def generated_mesh(mesh: trimesh.Trimesh, rng: np.random.Generator) -> tuple[trimesh.Trimesh, np.ndarray, float]:
    """Degraded unit-scale copy of ``mesh``: ``(mesh_G, c_O, extent)`` with the true frame
    relation ``p_O = c_O + extent * p_G`` up to the degradation."""
    import open3d as o3d

    lo, hi = mesh.bounds
    c_O, extent = (lo + hi) / 2.0, float(np.max(hi - lo))
    # Low-poly meshes (a 12-triangle box) are subdivided first: smoothing 8 corner
    # vertices would shrink the box into a blob instead of rounding its edges.
    vertices, faces = trimesh.remesh.subdivide_to_size((mesh.vertices - c_O) / extent, mesh.faces, max_edge=0.05)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces))
    target = int(min(3000, max(200, 0.4 * len(faces))))
    o3 = o3.simplify_quadric_decimation(target).filter_smooth_laplacian(1)
    v = np.asarray(o3.vertices)
    v = v + rng.normal(0.0, 0.005, v.shape)
    v = v * (1.0 + rng.uniform(-0.03, 0.03, 3))
    return trimesh.Trimesh(v, np.asarray(o3.triangles), process=True), c_O, extent


def _mesh_file(mesh: trimesh.Trimesh, folder: pathlib.Path, name: str) -> pathlib.Path:
    path = folder / f"{name}.obj"
    path.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    return path


def _scenario(library: str, fingers: bool, folder: pathlib.Path) -> dict:
    objects = {"target": {"library": library, "pose": {"xyz": [0.35, 0.0, 0.0]}}}
    if fingers:
        box = _mesh_file(trimesh.creation.box(FINGER), folder, "finger")
        for i, y in enumerate((0.3, -0.3)):
            objects[f"finger_{i}"] = {"mesh": str(box), "rgba": [0.2, 0.2, 0.2, 1.0], "physics": {"mass": 0.05},
                                      "pose": {"xyz": [0.35, y, 0.3]}}
    return {"instruction": "benchmark", "robot": None, "objects": objects, "success": {"on": ["target", "table"]}}


def _view(world, rng: np.random.Generator, target: np.ndarray):
    from drake_twin.world import render_camera

    cams = world.scenario.cameras
    base = dataclasses.replace(cams.base, target=tuple(float(v) for v in target), distance=float(rng.uniform(0.55, 0.8)),
                               azimuth_deg=float(rng.uniform(-60, 60)), elevation_deg=float(rng.uniform(20, 50)))
    world.scenario = dataclasses.replace(world.scenario, cameras=dataclasses.replace(cams, base=base))
    return render_camera(world, "base", rng=rng)


def run_row(library: str, symmetry: str, grasped: bool, trials: int, seed: int, folder: pathlib.Path) -> dict:
    from drake_twin.world import build_world, load_scenario

    world = build_world(load_scenario(_scenario(library, grasped, folder)))
    truth = world.objects["target"]
    true_mesh = trimesh.load(truth.visual_mesh, force="mesh")
    V_O = np.asarray(true_mesh.vertices)
    results = {"two_stage": [], "direct": []}
    for trial in range(trials):
        rng = np.random.default_rng([seed, trial, zlib.crc32(library.encode()), int(grasped)])
        poses, exclude = {}, None
        if grasped:
            R = rotation_from_quaternion(rng.normal(size=4))
            X_WO = make_transform(R, [0.35, 0.0, 0.15])
            X_WO[:3, 3] -= R @ ((V_O.min(0) + V_O.max(0)) / 2)  # bbox centre at 0.15 m
            yaw = rng.uniform(-np.pi, np.pi)
            axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            p_W = V_O @ X_WO[:3, :3].T + X_WO[:3, 3]
            centre = (p_W.min(0) + p_W.max(0)) / 2
            half = 0.5 * np.ptp(p_W @ axis)
            R_WF = np.column_stack([np.cross([0, 0, 1.0], axis), axis, [0, 0, 1.0]])
            boxes = []
            for i, side in enumerate((-1.0, 1.0)):
                X_WF = make_transform(R_WF, centre + side * (half + FINGER[1] / 2 + 0.001) * axis)
                poses[f"finger_{i}"] = X_WF
                boxes.append((poses[f"finger_{i}"], FINGER))
            exclude = boxes_exclude_fn(boxes, margin=0.004)
        else:
            X_WO = make_transform(rotation_from_axis_angle([0, 0, 1], rng.uniform(-np.pi, np.pi)),
                                  [0.35 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0005])
        poses["target"] = X_WO
        world.set_object_poses(poses)
        rendered = _view(world, rng, X_WO[:3, 3] + X_WO[:3, :3] @ ((V_O.min(0) + V_O.max(0)) / 2))
        mask = rendered.mask("target")
        if np.count_nonzero(mask & np.isfinite(rendered.view.depth)) < 50:
            continue
        mesh_G, c_O, extent = generated_mesh(true_mesh, rng)
        X_WG_true = X_WO @ make_transform(None, c_O)  # generated frame: the bbox centre, O's axes
        obs = Observation(mask, rendered.view)
        for method, align in (("two_stage", align_two_stage), ("direct", align_direct)):
            start = time.perf_counter()
            try:
                result = align(mesh_G, obs, AlignConfig(), rng=np.random.default_rng(trial), exclude_fn=exclude)
            except Exception as exc:  # a failure is a failed trial, recorded with its reason
                results[method].append({"ok": False, "dp": np.inf, "da": np.inf, "rmse": np.nan,
                                        "time": time.perf_counter() - start, "error": str(exc)})
                continue
            dp = float(np.linalg.norm(result.X_WO[:3, 3] - X_WG_true[:3, 3]))
            da = rotation_error(result.X_WO[:3, :3], X_WG_true[:3, :3], symmetry)
            results[method].append({"ok": dp <= POSITION_TOL and da <= ANGLE_TOL, "dp": dp, "da": da,
                                    "rmse": result.rmse, "scale_err": result.scale / extent - 1.0,
                                    "time": time.perf_counter() - start})
    return results


def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["ok"]]
    mean = lambda key, sel: float(np.mean([r[key] for r in sel])) if sel else float("nan")  # noqa: E731
    return {"n": len(rows), "rate": 100.0 * len(ok) / max(len(rows), 1), "dp": mean("dp", ok),
            "da": np.degrees(mean("da", ok)), "rmse": mean("rmse", [r for r in rows if np.isfinite(r["rmse"])]),
            "time": mean("time", rows)}


def _fmt(x, spec=".1f"):
    return "–" if x is None or not np.isfinite(x) else format(x, spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 trial per row, 4 rows (< ~2 min)")
    parser.add_argument("--trials", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args(argv)
    trials = args.trials or (1 if args.quick else 8)
    table = [(n, lib, sym, p2, pd, False) for n, lib, sym, p2, pd in FREE] + \
            [(n, lib, sym, p2, pd, True) for n, lib, sym, p2, pd in GRASPED]
    if args.quick:
        table = [table[0], table[1], table[5], table[len(FREE)]]
    from drake_twin.objects import list_objects

    available = set(list_objects())
    lines = [f"| object | condition | trials | two-stage % | direct % | paper two-stage / direct % | "
             "two-stage err (mm / deg) | direct err (mm / deg) | RMSE two-stage / direct (mm) | time two-stage / direct (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for name, library, symmetry, paper2, paperd, grasped in table:
            if library not in available:
                lines.append(f"| {name} | {'grasped' if grasped else 'free'} | – | skipped: '{library}' needs ../shared/data |")
                continue
            res = run_row(library, symmetry, grasped, trials, args.seed, pathlib.Path(tmp))
            a, b = _summary(res["two_stage"]), _summary(res["direct"])
            paper = "–" if paper2 is None else f"{paper2} / {paperd}"
            lines.append(
                f"| {name} ({library}) | {'grasped' if grasped else 'free'} | {a['n']} | {_fmt(a['rate'])} | "
                f"{_fmt(b['rate'])} | {paper} | {_fmt(a['dp'] * 1e3)} / {_fmt(a['da'])} | "
                f"{_fmt(b['dp'] * 1e3)} / {_fmt(b['da'])} | {_fmt(a['rmse'] * 1e3)} / {_fmt(b['rmse'] * 1e3)} | "
                f"{_fmt(a['time'], '.2f')} / {_fmt(b['time'], '.2f')} |")
            print(lines[-1], flush=True)
    text = "\n".join([
        f"Alignment benchmark (Table I with ground truth): {trials} trial(s) per row, seed {args.seed}, "
        f"{time.perf_counter() - start:.0f} s. Success: bbox centre <= {POSITION_TOL * 100:.0f} cm and rotation "
        f"<= {np.degrees(ANGLE_TOL):.0f} deg modulo symmetry; errors are means over successes; "
        f"RMSE is the method's inlier RMSE. Not run: {NOT_AVAILABLE}.", "", *lines, ""])
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
