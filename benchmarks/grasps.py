"""Grasp proposal on the real captures: collision-free antipodal grasps per object and
time per object, with a picture of the top grasps over the image.

    .venv/bin/python benchmarks/grasps.py [--out benchmarks/results]

6dof_graspnet_demo: the capture's own segmented object cloud is the object; the table
plane comes from the offline segmenter (camera frame = world, up unknown).
graspnet_baseline_example: every segment the offline segmenter finds in the clutter.
Writes grasps.md (the table); the pictures grasps_<capture>.png go to the cache folder.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np

from drake_twin.paths import data_dir
from drake_twin.perception import (GraspConfig, SegmenterConfig, instance_filter, load_6dof_graspnet_capture,
                                   load_graspnet_example, sample_antipodal_grasps, segment_scene, world_cloud)
from drake_twin.perception.pipeline import draw_grasps

CAPTURES_6DOF = ("blue_mug", "cheezit", "cylinder", "green_bowl", "mustard", "sugar")


def run_object(p_obj, scene, table, view, cfg, rng):
    start = time.perf_counter()
    grasps = sample_antipodal_grasps(p_obj, scene, cfg, rng=rng, up_W=table.normal_W, p_WCamera=view.X_WC[:3, 3],
                                     table=(table.normal_W, table.offset))
    kept = instance_filter(grasps, p_obj, 0.01)
    seconds = time.perf_counter() - start
    return grasps, kept, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path(__file__).parent / "results")
    parser.add_argument("--pictures", type=pathlib.Path, default=None,
                        help="folder for the pictures (default: drake_twin.paths.cache_dir()/benchmarks/grasps; "
                             "they show the real captures, which stay out of the repository)")
    args = parser.parse_args()
    from drake_twin.paths import cache_dir

    pictures = args.pictures or cache_dir() / "benchmarks" / "grasps"
    pictures.mkdir(parents=True, exist_ok=True)
    import cv2

    if not (data_dir() / "6dof_graspnet_demo").is_dir():
        raise SystemExit(f"real data not found at {data_dir()} (set DRAKE_TWIN_DATA)")
    cfg = GraspConfig()
    rows = []
    for name in CAPTURES_6DOF:
        cap = load_6dof_graspnet_capture(name)
        view = cap.episode.view
        seg = segment_scene(view, SegmenterConfig(grabcut_iterations=0, describe=False), rng=np.random.default_rng(0),
                            up_W=None)
        scene = world_cloud(view, depth_range=(0.15, 2.5), with_colors=False).p_W
        p_obj = cap.object_points_C[np.all(np.isfinite(cap.object_points_C), axis=1)]
        grasps, kept, seconds = run_object(p_obj, scene, seg.table, view, cfg, np.random.default_rng(0))
        rows.append((f"6dof/{name}", len(p_obj), len(grasps), len(kept), int(kept.observed_pair.sum()),
                     float(np.median(kept.width)) if len(kept) else float("nan"), seconds))
        picture = draw_grasps(view.color, kept, view.X_WC, view.intrinsics, cfg.gripper, top=5)
        cv2.imwrite(str(pictures / f"grasps_6dof_{name}.png"), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    cap = load_graspnet_example()
    view = cap.episode.view
    seg = segment_scene(view, SegmenterConfig(describe=False), rng=np.random.default_rng(0), up_W=None)
    scene = world_cloud(view, depth_range=(0.15, 2.5), with_colors=False).p_W
    picture = view.color
    for s in seg.segments:
        grasps, kept, seconds = run_object(s.cloud.p_W, scene, seg.table, view, cfg, np.random.default_rng(0))
        rows.append((f"graspnet/segment{s.id}", len(s.cloud), len(grasps), len(kept), int(kept.observed_pair.sum()),
                     float(np.median(kept.width)) if len(kept) else float("nan"), seconds))
        picture = draw_grasps(picture, kept, view.X_WC, view.intrinsics, cfg.gripper, top=1)
    cv2.imwrite(str(pictures / "grasps_graspnet_example.png"), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    lines = ["# Antipodal grasps on real captures", "",
             "`benchmarks/grasps.py`, default `GraspConfig` (300 samples, Gen3 Lite 85 mm gripper, mirror "
             "completion on), instance filter tau = 1 cm. Times on the 2-core development machine "
             "(sampling + collision check + filter, one object).", "",
             "| object | object points | collision-free | after d(g) <= tau | both contacts observed | median width (cm) | time (s) |",
             "|---|---|---|---|---|---|---|"]
    for name, n, free, kept, obs, width, sec in rows:
        lines.append(f"| {name} | {n} | {free} | {kept} | {obs} | {100 * width:.1f} | {sec:.2f} |")
    (args.out / "grasps.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
