"""Offline segmenter on the real M2T2 scenes: per-object mask IoU against seg.png.

    .venv/bin/python benchmarks/segmentation.py [--config seg.yaml] [--out benchmarks/results/segmentation.md]
        [--overlays /tmp/seg_overlays] [--scenes 00 03] [--world 0 4 7]

One SegmenterConfig for every scene (defaults unless --config). The only per-scene
input is what the capture itself records: its workspace bounds (meta scene_bounds)
and the robot's hand pose (the coarse Franka stand-in of m2t2_robot_mask_fn).
Ground truth follows the data README (real_data.load_m2t2_scene): the toy plane's
parts are one object, held objects are not table objects. Each ground-truth object
is matched one-to-one to a predicted segment (Hungarian on IoU; unmatched = 0).
Also runs graspnet_baseline_example (no ground truth; camera pose unknown) and
writes mask overlays for a look.

``--world SEEDS`` instead scores the simulated world: every built-in scenario (robot
removed, as the segmenter sees the table alone) rendered at each seed, against the
renderer's labels (objects of more than 50 px, the table left out).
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


def run(config: SegmenterConfig, overlays: pathlib.Path | None, scenes: tuple[str, ...] = M2T2_SCENES) -> tuple[str, float]:
    rows, all_ious = [], []
    for scene in scenes:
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
    if overlays and scenes == M2T2_SCENES:
        capture = load_graspnet_example()
        result = segment_scene(capture.episode.view, config, rng=np.random.default_rng(0), up_W=None)
        labels = [f"{s.id}:{s.descriptors.colour} {s.descriptors.shape}" for s in result.segments]
        overlay(capture.episode.color, [s.mask for s in result.segments], labels, overlays / "graspnet_example.png")
    return table, mean


def run_world(config: SegmenterConfig, seeds: list[int]) -> str:
    """Per-object IoU on the world scenarios at ``seeds``: one line per scenario and seed."""
    import tempfile

    import cv2
    import yaml

    from drake_twin.episode import load_episode
    from drake_twin.world.scenario import list_scenarios, load_scenario
    from drake_twin.world.session import start_session

    lines = []
    for seed in seeds:
        ious_all: list[float] = []
        for name in list_scenarios():
            scenario = dataclasses.replace(load_scenario(name), robot=None)
            with tempfile.TemporaryDirectory() as tmp:
                folder = pathlib.Path(tmp)
                start_session(scenario, seed, path=folder / "ws").observe(folder / "ep")
                episode = load_episode(folder / "ep")
                labels = cv2.imread(str(folder / "ws/gt/ep/base/labels.png"), cv2.IMREAD_UNCHANGED)
                names = yaml.safe_load((folder / "ws/gt/ep/base/labels.yaml").read_text())["labels"]
            gt = {names[int(i)]: labels == i for i in np.unique(labels)
                  if names.get(int(i)) not in (None, "table") and (labels == i).sum() > 50}
            result = segment_scene(episode.view, config, rng=np.random.default_rng(0))
            ious = match_masks_iou(gt, [s.mask for s in result.segments])
            ious_all += list(ious.values())
            lines.append(f"| {seed} | {name} | {len(gt)} | {len(result.segments)} | {np.mean(list(ious.values())):.3f} "
                         f"| {min(ious.values()):.3f} |")
        lines.append(f"| {seed} | **mean over {len(ious_all)} objects** | | | **{np.mean(ious_all):.4f}** "
                     f"| {min(ious_all):.3f} |")
    return "\n".join(["| seed | scenario | objects | segments | mean IoU | lowest IoU |", "|---|---|---|---|---|---|", *lines])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="SegmenterConfig YAML (default: the defaults)")
    parser.add_argument("--out", type=pathlib.Path, help="write the Markdown table here")
    parser.add_argument("--overlays", type=pathlib.Path, help="folder for PNG mask overlays")
    parser.add_argument("--scenes", nargs="+", default=list(M2T2_SCENES), choices=M2T2_SCENES,
                        help="M2T2 scenes to score (default: all)")
    parser.add_argument("--world", nargs="+", type=int, metavar="SEED",
                        help="score the simulated world scenarios at these seeds instead")
    args = parser.parse_args(argv)
    if args.world:
        table = run_world(load_config(SegmenterConfig, args.config), args.world)
        sys.stdout.write(table + "\n")
        if args.out:
            args.out.write_text(table + "\n")
        return 0
    if not (data_dir() / "m2t2_real_world").is_dir():
        sys.stderr.write(f"no M2T2 data under {data_dir()} (set DRAKE_TWIN_DATA)\n")
        return 2
    if args.overlays:
        args.overlays.mkdir(parents=True, exist_ok=True)
    table, _ = run(load_config(SegmenterConfig, args.config), args.overlays, tuple(args.scenes))
    sys.stdout.write(table + "\n")
    if args.out:
        args.out.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
