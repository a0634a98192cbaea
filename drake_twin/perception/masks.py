"""Object masks after clustering (steps 4, 6 and 7 of :mod:`drake_twin.perception.segment`).

:func:`finish_masks` turns the table objects' depth clusters into image masks: each
cluster's pixels, moved by the capture's depth-to-colour warp; dark flat objects found
by colour (:func:`.refine.flat_dark_masks`), which absorb the low dark depth segments
they touch (:func:`.refine.absorb_into_flat`); each mask closed, snapped to colour edges
by GrabCut where the two agree (:func:`.refine.grabcut_refine`), keeping the dark blobs
GrabCut drops (:func:`.refine.dropped_blobs`); what GrabCut drops that stands behind the
rest becomes an object of its own (:func:`.behind.parts_behind`); flat objects regrow
(:func:`.refine.regrow_flat`) and every mask takes the holes it encloses
(:func:`.refine.fill_enclosed`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from drake_twin.episode import CameraView
from drake_twin.perception.behind import parts_behind
from drake_twin.perception.cloud import Cloud, pixels_to_mask
from drake_twin.perception.descriptors import ObjectDescriptors, describe_object
from drake_twin.perception.refine import (ImageWarp, absorb_into_flat, dropped_blobs, fill_enclosed, flat_dark_masks,
                                          grabcut_refine, regrow_flat)
from drake_twin.perception.table import TablePlane

if TYPE_CHECKING:
    from drake_twin.perception.segment import SegmenterConfig

__all__ = ["Segment", "finish_masks"]


@dataclass
class Segment:
    """One object on the table: image mask (H, W) bool, world cloud, descriptors."""

    id: int
    mask: np.ndarray
    cloud: Cloud
    descriptors: ObjectDescriptors | None = None


def finish_masks(view: CameraView, cloud: Cloud, height: np.ndarray, table: TablePlane, segments: list[Segment],
                 warp: ImageWarp, config: SegmenterConfig,
                 robot_mask_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> list[Segment]:
    """Masks (and descriptors) of the table objects ``segments`` (their clouds set, masks
    empty) in ``view``, followed by the objects found behind them and the flat ones; see
    the module docstring. ``cloud`` is the view's world cloud, ``height`` (N,) its points'
    heights above ``table``; ``warp`` maps depth pixels into the colour image.
    Returns the segments, numbered in order."""
    import cv2

    shape = (view.intrinsics.height, view.intrinsics.width)
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (max(config.closing_px, 1),) * 2)
    raw = [warp.apply_mask(pixels_to_mask(s.cloud.pixels, shape)) for s in segments]
    claimed = np.zeros(shape, dtype=np.int32)
    for i, m in enumerate(raw):
        claimed[m] = i + 1
    flat_masks = []
    if config.flat_dark_value > 0:
        on_table = pixels_to_mask(cloud.pixels[np.abs(height) < config.flat_table_band], shape)
        flat_masks = flat_dark_masks(view.color, on_table, claimed, dark_value=config.flat_dark_value,
                                     min_area=config.flat_min_area, grow_px=config.flat_grow_px)
        if config.flat_max_height > 0 and flat_masks:
            value = cv2.cvtColor(np.ascontiguousarray(view.color[:, :, :3]), cv2.COLOR_RGB2HSV)[:, :, 2]
            flat_dark = [bool(np.percentile(table.height(s.cloud.p_W), 90) < config.flat_max_height
                              and np.median(value[m]) < config.flat_dark_value) for s, m in zip(segments, raw)]
            # flat masks keep 4 px off other segments (flat_dark_masks), so bridge that and the closing
            flat_masks, absorbed = absorb_into_flat(flat_masks, raw, flat_dark, gap_px=config.closing_px + 8)
            flat_masks = [cv2.morphologyEx(f.astype(np.uint8), cv2.MORPH_CLOSE, close) > 0 for f in flat_masks]
            segments = [s for s, a in zip(segments, absorbed) if not a]
            raw = [m for m, a in zip(raw, absorbed) if not a]
            claimed = np.zeros(shape, dtype=np.int32)
            for i, m in enumerate(raw):
                claimed[m] = i + 1
            for i, segment in enumerate(segments):
                segment.id = i
    behind: list[tuple[int, Cloud, np.ndarray]] = []  # (segment it was found in, points, mask) of objects behind it
    for i, (segment, m) in enumerate(zip(segments, raw)):
        if config.closing_px > 1:
            m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, close).astype(bool)
            m &= (claimed == 0) | (claimed == i + 1)
        if config.grabcut_iterations > 0:
            depth_mask = m
            m = grabcut_refine(view.color, m, config.grabcut_iterations, config.grabcut_margin_px,
                               min_agreement=config.grabcut_min_agreement)
            m &= (claimed == 0) | (claimed == i + 1)
            grabbed = m
            if config.grabcut_keep_dark_px > 0 and config.flat_dark_value > 0:  # GrabCut takes a black tyre for its shadow
                back = dropped_blobs(view.color, depth_mask, grabbed, min_px=config.grabcut_keep_dark_px,
                                     dark_value=config.flat_dark_value)
                m = m | back  # a part of the depth mask, which keeps off the other segments
            if config.behind_gap > 0 and config.support_gap is not None:
                pieces = parts_behind(segment.cloud, depth_mask, grabbed, warp.apply_pixels(segment.cloud.pixels, shape),
                                      table.height(segment.cloud.p_W), view, table.normal_W, config)
                for piece in pieces:
                    mask_behind = cv2.morphologyEx(warp.apply_mask(pixels_to_mask(segment.cloud.pixels[piece], shape)).astype(
                        np.uint8), cv2.MORPH_CLOSE, close) > 0
                    behind.append((i, segment.cloud.select(piece), mask_behind))
                    m = m & ~mask_behind
                if pieces:
                    segment.cloud = segment.cloud.select(~np.any(pieces, axis=0))
        segment.mask = m
        if config.describe:
            segment.descriptors = describe_object(segment.cloud, table.normal_W, table.offset, view.color, m)
    taken = np.zeros(shape, dtype=bool)
    for segment in segments:
        taken |= segment.mask
    for i, piece, m in behind:  # its own points' pixels, closed, where no other segment is
        m &= ~taken & ((claimed == 0) | (claimed == i + 1))
        segment = Segment(id=len(segments), mask=m, cloud=piece)
        if config.describe:
            segment.descriptors = describe_object(piece, table.normal_W, table.offset, view.color, m)
        segments.append(segment)
        taken |= m
    table_seen = warp.apply_mask(pixels_to_mask(cloud.pixels[np.abs(height) < config.flat_table_band], shape))
    if flat_masks and config.flat_regrow_gap_px >= 0:  # on the table's depth pixels, unwarped, like flat_dark_masks
        flat_masks = regrow_flat(view.color, flat_masks, on_table, taken, dark_value=config.flat_dark_value,
                                 grow_px=config.flat_grow_px, gap_px=config.flat_regrow_gap_px)
    if config.fill_holes:  # descriptors keep the unfilled masks: their colour is the seen object's
        # a flat object's holes that show the table's own depth are the table (inside a cable coil)
        filled = fill_enclosed([s.mask for s in segments] + flat_masks,
                               keep_out=[None] * len(segments) + [table_seen] * len(flat_masks))
        for segment, m in zip(segments, filled):
            segment.mask = m
        flat_masks = filled[len(segments):]
    for m in flat_masks:
        flat = cloud.select(m[cloud.pixels[:, 0], cloud.pixels[:, 1]])
        if robot_mask_fn is not None and len(flat) and np.mean(robot_mask_fn(flat.p_W)) > 0.5:
            continue  # a dark, low part of the robot (its base), not a flat object
        segment = Segment(id=len(segments), mask=m, cloud=flat)
        if config.describe and len(segment.cloud) >= 5:
            segment.descriptors = describe_object(segment.cloud, table.normal_W, table.offset, view.color, m)
        segments.append(segment)
    return segments
