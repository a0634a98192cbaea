"""Image-space steps of the offline segmenter (:mod:`drake_twin.perception.segment`).

* :func:`estimate_image_warp`: the depth-to-colour misregistration of a capture,
  found without ground truth by scaling and sliding the depth silhouettes' outlines
  over the colour edges (chamfer distance). On the M2T2 captures depth sits 4-17 px
  off the colour, differently per capture, and the offset grows towards the image's
  left edge: a scale of ~2 % between the depth and colour intrinsics plus a shift
  (:class:`ImageWarp`). :func:`estimate_image_shift` is the shift-only special case.
* :func:`grabcut_refine`: snap a mask to colour edges by GrabCut; :func:`dropped_blobs`:
  the dark blobs it took out (a black tyre, which its colour model takes for shadow).
* :func:`flat_dark_masks`: dark flat objects (cables) with little valid depth, by colour;
  :func:`absorb_into_flat` joins the dark flat depth segments that touch them (the
  parts of a coil that did return depth).
  :func:`regrow_flat` grows them again once GrabCut has drawn the other masks.
* :func:`fill_enclosed`: fill the holes a mask encloses (a bowl's inside without depth).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["ImageWarp", "estimate_image_warp", "estimate_image_shift", "shift_mask", "grabcut_refine", "dropped_blobs",
           "flat_dark_masks", "absorb_into_flat", "regrow_flat", "colour_edges", "fill_enclosed"]

log = logging.getLogger(__name__)

_EDGE_CAP_PX = 10.0  # chamfer distances are capped so outline pixels far from any edge do not dominate


def colour_edges(color: np.ndarray, percentile: float = 90.0) -> np.ndarray:
    """(H, W) bool: pixels whose Lab gradient magnitude is in the top ``100 - percentile`` %."""
    import cv2

    lab = cv2.GaussianBlur(cv2.cvtColor(np.ascontiguousarray(color[:, :, :3]), cv2.COLOR_RGB2LAB).astype(np.float32),
                           (5, 5), 0)
    g = np.zeros(lab.shape[:2], np.float32)
    for c in range(3):
        g += cv2.Sobel(lab[:, :, c], cv2.CV_32F, 1, 0) ** 2 + cv2.Sobel(lab[:, :, c], cv2.CV_32F, 0, 1) ** 2
    return g > np.percentile(g, percentile)


@dataclass(frozen=True)
class ImageWarp:
    """Depth-image pixel ``(v, u)`` -> colour-image pixel: an axis-aligned scale about
    the image centre ``(centre_v, centre_u)`` then a shift,
    ``v_c = scale_v (v - centre_v) + centre_v + dv`` (likewise ``u``); pixels."""

    scale_v: float = 1.0
    scale_u: float = 1.0
    dv: int = 0
    du: int = 0
    centre_v: float = 0.0
    centre_u: float = 0.0

    @property
    def is_identity(self) -> bool:
        return self.scale_v == 1.0 and self.scale_u == 1.0 and self.dv == 0 and self.du == 0

    def apply_pixels(self, pixels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """``pixels`` (N, 2) int (v, u) mapped and rounded, clipped into ``shape`` (H, W)."""
        p = np.asarray(pixels).reshape(-1, 2)
        v = np.rint(self.scale_v * (p[:, 0] - self.centre_v) + self.centre_v + self.dv)
        u = np.rint(self.scale_u * (p[:, 1] - self.centre_u) + self.centre_u + self.du)
        return np.column_stack([np.clip(v, 0, shape[0] - 1), np.clip(u, 0, shape[1] - 1)]).astype(np.int64)

    def apply_mask(self, mask: np.ndarray) -> np.ndarray:
        """(H, W) bool ``mask`` of depth pixels as colour pixels (what leaves the image is lost)."""
        if self.scale_v == 1.0 and self.scale_u == 1.0:
            return shift_mask(mask, self.dv, self.du)
        import cv2

        M = np.array([[self.scale_u, 0.0, (1 - self.scale_u) * self.centre_u + self.du],
                      [0.0, self.scale_v, (1 - self.scale_v) * self.centre_v + self.dv]])
        h, w = mask.shape
        return cv2.warpAffine(mask.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST) > 0


def estimate_image_warp(color: np.ndarray, labels: np.ndarray, max_shift: int, *, max_scale: float = 0.0,
                        scale_step: float = 0.005, registered_px: float = 1.0, min_gain: float = 0.1) -> ImageWarp:
    """The :class:`ImageWarp` that moves the outlines of ``labels`` ((H, W) int, 0 = none;
    the depth segments' pixels) onto the colour edges of ``color`` (H, W, 3): the scales
    within ``1 +- max_scale`` (grid of ``scale_step``, each axis on its own; searched
    coarse to fine: every second grid scale, then the grid around the best) and shift
    within ``max_shift`` px minimising the mean (capped) distance from an outline pixel
    to the nearest colour edge. The identity when the unshifted outlines already lie
    within ``registered_px`` of the edges on average (registered images: the edges are
    a few pixels wide, so any small warp scores as well), when the best warp lowers the
    distance by less than the fraction ``min_gain``, or when there is too little
    outline to tell."""
    import cv2

    h, w = labels.shape
    centre_v, centre_u = (h - 1) / 2, (w - 1) / 2
    identity = ImageWarp(centre_v=centre_v, centre_u=centre_u)
    if max_shift <= 0:
        return identity
    outline = cv2.morphologyEx(labels.astype(np.float32), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    v, u = np.nonzero(outline)
    if len(v) < 50:
        return identity
    r = int(max_shift)
    edges = colour_edges(color)
    dist = np.minimum(cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, 3), _EDGE_CAP_PX)
    # pad with the cap so shifts past the image border score as 'far from edges'
    padded = np.pad(dist, r, constant_values=_EDGE_CAP_PX).astype(np.float32)
    steps = int(np.floor(max_scale / scale_step + 1e-9)) if max_scale > 0 else 0
    scored: dict[tuple[int, int], tuple[float, ImageWarp, float]] = {}

    def score(iv: int, iu: int) -> tuple[float, ImageWarp, float]:
        """(mean edge distance, warp) of the best shift at the scales 1 + scale_step (iv, iu),
        and the distance without shift."""
        if (iv, iu) not in scored:
            scale_v, scale_u = 1.0 + scale_step * iv, 1.0 + scale_step * iu
            vv = np.rint(scale_v * (v - centre_v) + centre_v).astype(np.int64)
            uu = np.rint(scale_u * (u - centre_u) + centre_u).astype(np.int64)
            inside = (vv >= 0) & (vv < h) & (uu >= 0) & (uu < w)
            scored[(iv, iu)] = (np.inf, identity, np.inf)
            if inside.sum() >= 50:
                v0, v1, u0, u1 = vv[inside].min(), vv[inside].max() + 1, uu[inside].min(), uu[inside].max() + 1
                template = np.zeros((v1 - v0, u1 - u0), np.float32)
                template[vv[inside] - v0, uu[inside] - u0] = 1.0
                # (2r+1, 2r+1) mean distance per shift
                cost = cv2.matchTemplate(padded[v0:v1 + 2 * r, u0:u1 + 2 * r], template, cv2.TM_CCORR) / template.sum()
                i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
                warp = ImageWarp(float(scale_v), float(scale_u), int(i - r), int(j - r), centre_v, centre_u)
                scored[(iv, iu)] = (float(cost[i, j]), warp, float(cost[r, r]))
        return scored[(iv, iu)]

    # coarse to fine: every second scale of the grid, then the full grid around the best
    coarse = [(iv, iu) for iv in range(-steps, steps + 1) for iu in range(-steps, steps + 1)
              if iv % 2 == 0 and iu % 2 == 0]
    centre = min(coarse, key=lambda k: score(*k)[0])
    fine = [(iv, iu) for iv in range(centre[0] - 1, centre[0] + 2) for iu in range(centre[1] - 1, centre[1] + 2)
            if abs(iv) <= steps and abs(iu) <= steps]
    best = min((score(*k) for k in fine), key=lambda c: c[0])
    zero = score(0, 0)[2]
    log.debug("estimate_image_warp: best %s mean edge distance %.2f, identity %.2f", best[1], best[0], zero)
    if zero < registered_px or best[0] > (1.0 - min_gain) * zero:
        return identity
    return best[1]


def estimate_image_shift(color: np.ndarray, labels: np.ndarray, max_shift: int, *, registered_px: float = 1.0,
                         min_gain: float = 0.1) -> tuple[int, int]:
    """Pixel shift ``(dv, du)`` that moves the outlines of ``labels`` onto the colour
    edges of ``color``: :func:`estimate_image_warp` without scale."""
    warp = estimate_image_warp(color, labels, max_shift, registered_px=registered_px, min_gain=min_gain)
    return warp.dv, warp.du


def shift_mask(mask: np.ndarray, dv: int, du: int) -> np.ndarray:
    """``mask`` moved ``dv`` rows down and ``du`` columns right (what leaves the image is lost)."""
    out = np.zeros_like(mask)
    h, w = mask.shape
    out[max(dv, 0):h + min(dv, 0), max(du, 0):w + min(du, 0)] = mask[max(-dv, 0):h + min(-dv, 0),
                                                                     max(-du, 0):w + min(-du, 0)]
    return out


def grabcut_refine(color: np.ndarray, mask: np.ndarray, iterations: int, margin: int, *,
                   min_agreement: float = 0.0) -> np.ndarray:
    """Refine ``mask`` by GrabCut in its bounding box grown by ``margin`` pixels: the
    eroded mask is sure foreground, the mask probable foreground, a ``margin`` ring
    probable background, the rest of the box sure background. The depth mask is kept
    instead when GrabCut keeps less than half of it, or when the two overlap by an IoU
    below ``min_agreement`` (the colour model failed: an object coloured like the table
    or its neighbour)."""
    import cv2

    v, u = np.nonzero(mask)
    if len(v) < 20:
        return mask
    h, w = mask.shape
    v0, v1 = max(0, v.min() - 2 * margin), min(h, v.max() + 2 * margin + 1)
    u0, u1 = max(0, u.min() - 2 * margin), min(w, u.max() + 2 * margin + 1)
    m = mask[v0:v1, u0:u1].astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    ring = cv2.dilate(m, kernel)
    sure = cv2.erode(m, kernel)
    labels = np.full(m.shape, cv2.GC_BGD, np.uint8)
    labels[ring > 0] = cv2.GC_PR_BGD
    labels[m > 0] = cv2.GC_PR_FGD
    labels[sure > 0] = cv2.GC_FGD
    crop = np.ascontiguousarray(color[v0:v1, u0:u1, ::-1])
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)  # GrabCut's k-means initialisation: fixed, so results repeat
    cv2.grabCut(crop, labels, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    out = np.zeros_like(mask)
    out[v0:v1, u0:u1] = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    # colour that cannot tell object from table (a brown box on wood) may lose most of
    # the mask: then the depth mask is the better answer
    if out.sum() < 0.5 * mask.sum():
        return mask
    if min_agreement > 0 and (out & mask).sum() < min_agreement * (out | mask).sum():
        return mask
    return out


def dropped_blobs(color: np.ndarray, depth_mask: np.ndarray, grabcut_mask: np.ndarray, *, min_px: int,
                  dark_value: int, open_px: int = 7) -> np.ndarray:
    """(H, W) bool: the blobs GrabCut took out of ``depth_mask`` (``grabcut_mask``: what it
    kept) that cover ``min_px`` pixels or more after an ``open_px`` opening (a rim of
    misregistration is no blob) and are dark (median brightest channel below
    ``dark_value``), back to their own edge."""
    import cv2

    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px))
    dropped = (depth_mask & ~grabcut_mask).astype(np.uint8)
    count, blobs, stats, _ = cv2.connectedComponentsWithStats(cv2.morphologyEx(dropped, cv2.MORPH_OPEN, kernel))
    out = np.zeros(depth_mask.shape, dtype=bool)
    bright = np.asarray(color)[:, :, :3].max(axis=2)
    for j in range(1, count):
        if stats[j, cv2.CC_STAT_AREA] < min_px:
            continue
        blob = (cv2.dilate((blobs == j).astype(np.uint8), kernel) > 0) & (dropped > 0)
        if np.median(bright[blob]) < dark_value:
            out |= blob
    return out


def flat_dark_masks(color: np.ndarray, on_table: np.ndarray, claimed: np.ndarray, *, dark_value: int,
                    min_area: float, grow_px: int = 0) -> list[np.ndarray]:
    """Masks of dark objects lying flat on the table (cables): depth cameras return
    little or nothing on them, so they are found by colour, as dark pixels inside the
    table's image region (``on_table`` (H, W) bool: valid depth on the table surface)
    whose depth is missing or off the table surface, away from ``claimed`` (H, W) int
    (other segments, 0 = none). ``min_area``: fraction of the image. ``grow_px`` > 0:
    each mask then grows that many pixels (4-connected steps) into touching dark pixels
    without table depth, inside the table's region or not (a coil at its back edge)."""
    import cv2

    table = on_table.astype(np.uint8)
    big = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (41, 41))
    region = cv2.morphologyEx(table, cv2.MORPH_CLOSE, big) > 0
    value = cv2.cvtColor(np.ascontiguousarray(color[:, :, :3]), cv2.COLOR_RGB2HSV)[:, :, 2]
    near = cv2.dilate((claimed > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    candidate = ((value < dark_value) & region & (table == 0) & ~near).astype(np.uint8)
    candidate = cv2.morphologyEx(candidate, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    candidate = cv2.morphologyEx(candidate, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15)))
    count, comp, stats, _ = cv2.connectedComponentsWithStats(candidate, connectivity=8)
    min_px = min_area * claimed.shape[0] * claimed.shape[1]
    masks = [comp == c for c in range(1, count) if stats[c, cv2.CC_STAT_AREA] >= min_px]
    if grow_px > 0 and masks:
        masks = _grow_into(masks, (value < dark_value) & (table == 0) & ~near, grow_px)
    return masks


def _grow_into(masks: list[np.ndarray], allowed: np.ndarray, steps: int) -> list[np.ndarray]:
    """Each mask grown ``steps`` times by one 4-connected pixel into ``allowed`` (H, W) bool."""
    import cv2

    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    grown = []
    for m in masks:
        g, keep = m.astype(np.uint8), (allowed | m).astype(np.uint8)
        for _ in range(steps):
            g = cv2.dilate(g, cross) & keep
        grown.append(g > 0)
    return grown


def regrow_flat(color: np.ndarray, flat_masks: list[np.ndarray], on_table: np.ndarray, others: np.ndarray, *,
                dark_value: int, grow_px: int, gap_px: int) -> list[np.ndarray]:
    """:func:`flat_dark_masks`' growth once more, against the final masks ``others``
    ((H, W) bool, after GrabCut) instead of the depth clusters: up to ``grow_px`` steps
    into touching dark pixels (HSV value below ``dark_value``) without table depth
    (``on_table``) that lie more than ``gap_px`` from ``others``. A cable's dark pixels
    whose low points joined a neighbour's cluster, and which GrabCut then took out of
    its mask, are free again."""
    import cv2

    if not flat_masks or grow_px <= 0:
        return list(flat_masks)
    value = cv2.cvtColor(np.ascontiguousarray(color[:, :, :3]), cv2.COLOR_RGB2HSV)[:, :, 2]
    near = cv2.dilate(others.astype(np.uint8), np.ones((2 * gap_px + 1,) * 2, np.uint8)) > 0
    return _grow_into(flat_masks, (value < dark_value) & ~on_table & ~near, grow_px)


def absorb_into_flat(flat_masks: list[np.ndarray], masks: list[np.ndarray], absorbable: list[bool], *,
                     gap_px: int) -> tuple[list[np.ndarray], list[bool]]:
    """Join each ``masks[i]`` ((H, W) bool) with ``absorbable[i]`` (a dark, flat depth
    segment) to the flat-object masks it comes within ``gap_px`` pixels of (and those
    masks to each other through it). Returns the new flat masks and, per ``masks[i]``,
    whether it was absorbed."""
    import cv2

    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    groups = [m.copy() for m in flat_masks]
    absorbed = [False] * len(masks)
    for i, (m, ok) in enumerate(zip(masks, absorbable)):
        if not ok or not groups:
            continue
        grown = cv2.dilate(m.astype(np.uint8), kernel) > 0
        touching = [j for j, g in enumerate(groups) if (grown & g).any()]
        if not touching:
            continue
        joined = m | np.logical_or.reduce([groups[j] for j in touching])
        groups = [g for j, g in enumerate(groups) if j not in touching] + [joined]
        absorbed[i] = True
    return groups, absorbed


def fill_enclosed(masks: list[np.ndarray], keep_out: list[np.ndarray | None] | None = None) -> list[np.ndarray]:
    """Each mask ((H, W) bool) with the holes it encloses filled, except the pixels of
    the other masks (an object inside a box or bowl stays its own) and, per mask, those
    of ``keep_out[i]`` ((H, W) bool or None; a flat object's: the table's own depth,
    seen through a cable coil). Depth is often missing or off on the inside of a bowl
    (steep, dark, specular), which leaves a hole where the object is seen."""
    from scipy.ndimage import binary_fill_holes

    if not masks:
        return []
    count = np.sum(masks, axis=0)
    out = []
    for i, m in enumerate(masks):
        others = count - m.astype(count.dtype) > 0
        if keep_out is not None and keep_out[i] is not None:
            others |= keep_out[i]
        out.append(m | (binary_fill_holes(m) & ~others))
    return out
