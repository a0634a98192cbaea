"""Image-space steps of the offline segmenter (:mod:`drake_twin.perception.segment`).

* :func:`estimate_image_shift`: the depth-to-colour misregistration of a capture,
  found without ground truth by sliding the depth silhouettes' outlines over the
  colour edges (chamfer distance). On the M2T2 captures depth sits 4-17 px off the
  colour, differently per capture, so a fixed calibration cannot fix it.
* :func:`grabcut_refine`: snap a mask to colour edges by GrabCut.
* :func:`flat_dark_masks`: dark flat objects (cables) with little valid depth, by colour.
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["estimate_image_shift", "shift_mask", "grabcut_refine", "flat_dark_masks", "colour_edges"]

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


def estimate_image_shift(color: np.ndarray, labels: np.ndarray, max_shift: int, *, registered_px: float = 1.0,
                         min_gain: float = 0.1) -> tuple[int, int]:
    """Pixel shift ``(dv, du)`` that moves the outlines of ``labels`` ((H, W) int,
    0 = none; the depth segments' pixels) onto the colour edges of ``color`` (H, W, 3):
    the shift within ``max_shift`` px minimising the mean (capped) distance from an
    outline pixel to the nearest colour edge. ``(0, 0)`` when the unshifted outlines
    already lie within ``registered_px`` of the edges on average (registered images:
    the edges are a few pixels wide, so any small shift scores as well), when the best
    shift lowers the distance by less than the fraction ``min_gain``, or when there is
    too little outline to tell."""
    import cv2

    if max_shift <= 0:
        return 0, 0
    outline = cv2.morphologyEx(labels.astype(np.float32), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    v, u = np.nonzero(outline)
    if len(v) < 50:
        return 0, 0
    h, w = labels.shape
    r = int(max_shift)
    v0, v1, u0, u1 = v.min(), v.max() + 1, u.min(), u.max() + 1
    edges = colour_edges(color)
    dist = np.minimum(cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, 3), _EDGE_CAP_PX)
    # pad with the cap so shifts past the image border score as 'far from edges'
    padded = np.pad(dist, r, constant_values=_EDGE_CAP_PX).astype(np.float32)
    search = padded[v0:v1 + 2 * r, u0:u1 + 2 * r]
    template = outline[v0:v1, u0:u1].astype(np.float32)
    cost = cv2.matchTemplate(search, template, cv2.TM_CCORR) / len(v)  # (2r+1, 2r+1) mean distance per shift
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    best, zero = float(cost[i, j]), float(cost[r, r])
    log.debug("estimate_image_shift: best (%d, %d) px mean edge distance %.2f, unshifted %.2f", i - r, j - r, best, zero)
    if zero < registered_px or best > (1.0 - min_gain) * zero:
        return 0, 0
    return int(i - r), int(j - r)


def shift_mask(mask: np.ndarray, dv: int, du: int) -> np.ndarray:
    """``mask`` moved ``dv`` rows down and ``du`` columns right (what leaves the image is lost)."""
    out = np.zeros_like(mask)
    h, w = mask.shape
    out[max(dv, 0):h + min(dv, 0), max(du, 0):w + min(du, 0)] = mask[max(-dv, 0):h + min(-dv, 0),
                                                                     max(-du, 0):w + min(-du, 0)]
    return out


def grabcut_refine(color: np.ndarray, mask: np.ndarray, iterations: int, margin: int) -> np.ndarray:
    """Refine ``mask`` by GrabCut in its bounding box grown by ``margin`` pixels: the
    eroded mask is sure foreground, the mask probable foreground, a ``margin`` ring
    probable background, the rest of the box sure background."""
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
    return out if out.sum() >= 0.5 * mask.sum() else mask


def flat_dark_masks(color: np.ndarray, on_table: np.ndarray, claimed: np.ndarray, *, dark_value: int,
                    min_area: float) -> list[np.ndarray]:
    """Masks of dark objects lying flat on the table (cables): depth cameras return
    little or nothing on them, so they are found by colour, as dark pixels inside the
    table's image region (``on_table`` (H, W) bool: valid depth on the table surface)
    whose depth is missing or off the table surface, away from ``claimed`` (H, W) int
    (other segments, 0 = none). ``min_area``: fraction of the image."""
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
    return [comp == c for c in range(1, count) if stats[c, cv2.CC_STAT_AREA] >= min_px]
