"""Offline segmenter on the real M2T2 scenes: per-object mask IoU against seg.png.

    .venv/bin/python benchmarks/segmentation.py [--config seg.yaml] [--out benchmarks/results/segmentation.md]
        [--overlays /tmp/seg_overlays]

One SegmenterConfig for every scene (defaults unless --config). The only per-scene
input is what the capture itself records: its workspace bounds (meta scene_bounds)
and the robot's hand pose (the coarse Franka stand-in of m2t2_robot_mask_fn).
Ground truth follows the data README (real_data.load_m2t2_scene): the toy plane's
parts are one object, held objects are not table objects. Each ground-truth object
is matched one-to-one to a predicted segment (Hungarian on IoU; unmatched = 0).
Also runs graspnet_baseline_example (no ground truth; camera pose unknown) and
writes mask overlays for a look.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

from drake_twin.config import load_config
from drake_twin.paths import data_dir
from drake_twin.perception import (M2T2_SCENES, SegmenterConfig, load_graspnet_example, load_m2t2_scene,
                                   m2t2_robot_mask_fn, match_masks_iou, segment_scene)


def overlay(color: np.ndarray, masks: list[np.ndarray], labels: list[str], path: pathlib.Path) -> None:
    import cv2

    rng = np.random.default_rng(1)
    out = color.astype(float)
    for m in masks:
        out[m] = 0.4 * out[m] + 0.6 * rng.integers(40, 255, 3)
    out = np.ascontiguousarray(out.astype(np.uint8)[:, :, ::-1])
    for m, text in zip(masks, labels):
        v, u = np.nonzero(m)
        cv2.putText(out, text, (int(u.mean()) - 20, int(v.mean())), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2)
    cv2.imwrite(str(path), out)


def run(config: SegmenterConfig, overlays: pathlib.Path | None) -> tuple[str, float]:
    rows, all_ious = [], []
    for scene in M2T2_SCENES:
        capture = load_m2t2_scene(scene)
        cfg = dataclasses.replace(config, workspace_W=tuple(float(v) for v in capture.workspace_W))
        start = time.perf_counter()
        result = segment_scene(capture.episode.view, cfg, rng=np.random.default_rng(0),
                               robot_mask_fn=m2t2_robot_mask_fn(capture.episode.robot_state.X_WG))
        seconds = time.perf_counter() - start
        ious = match_masks_iou(capture.instance_masks, [s.mask for s in result.segments])
        all_ious += list(ious.values())
        for name, iou in ious.items():
            rows.append(f"| {scene} | {name} | {iou:.3f} |")
        rows.append(f"| {scene} | **mean** ({len(ious)} objects, {len(result.segments)} segments, {seconds:.2f} s) "
                    f"| **{np.mean(list(ious.values())):.3f}** |")
        if overlays:
            labels = [f"{s.id}:{s.descriptors.colour} {s.descriptors.shape}" if s.descriptors else str(s.id)
                      for s in result.segments]
            overlay(capture.episode.color, [s.mask for s in result.segments], labels, overlays / f"m2t2_{scene}.png")
    mean = float(np.mean(all_ious))
    table = "\n".join(["| scene | object | IoU |", "|---|---|---|", *rows,
                       f"| all | **mean over {len(all_ious)} table objects** | **{mean:.3f}** |"])
    if overlays:
        capture = load_graspnet_example()
        result = segment_scene(capture.episode.view, config, rng=np.random.default_rng(0), up_W=None)
        labels = [f"{s.id}:{s.descriptors.colour} {s.descriptors.shape}" for s in result.segments]
        overlay(capture.episode.color, [s.mask for s in result.segments], labels, overlays / "graspnet_example.png")
    return table, mean


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="SegmenterConfig YAML (default: the defaults)")
    parser.add_argument("--out", type=pathlib.Path, help="write the Markdown table here")
    parser.add_argument("--overlays", type=pathlib.Path, help="folder for PNG mask overlays")
    args = parser.parse_args(argv)
    if not (data_dir() / "m2t2_real_world").is_dir():
        sys.stderr.write(f"no M2T2 data under {data_dir()} (set DRAKE_TWIN_DATA)\n")
        return 2
    if args.overlays:
        args.overlays.mkdir(parents=True, exist_ok=True)
    table, _ = run(load_config(SegmenterConfig, args.config), args.overlays)
    sys.stdout.write(table + "\n")
    if args.out:
        args.out.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
