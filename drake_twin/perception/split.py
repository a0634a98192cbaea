"""Splitting a 3-D cluster of touching objects (a step of :mod:`drake_twin.perception.segment`).

The top-down footprint of objects standing side by side has bulges joined by
narrow necks; a watershed of its distance transform cuts there. Shape alone also
cuts single objects with a waisted footprint (the open box of the world's
``cube_in_box``), so pieces whose mean chroma are alike are joined again: touching
objects that matter (a yellow cup between red boxes) differ in colour.
"""

from __future__ import annotations

import numpy as np

__all__ = ["split_touching"]

_MIN_SPLIT_POINTS = 50  # smaller clusters are never split
_MIN_HUE_CHROMA = 15.0  # below this chroma (CIELAB, 0-255 scale) a hue angle is too noisy to compare


def _alike(ab_1: np.ndarray, ab_2: np.ndarray, min_delta: float, max_hue_delta_deg: float) -> bool:
    """Two mean chromas (CIELAB a, b on OpenCV's 0-255 scale, neutral at 128) look like one object's: closer than
    ``min_delta``, or both clearly coloured (chroma >= ``_MIN_HUE_CHROMA``) with hue
    angles within ``max_hue_delta_deg`` -- the lit and the shaded side of one coloured
    object differ in chroma magnitude, not in hue."""
    if np.linalg.norm(ab_1 - ab_2) < min_delta:
        return True
    ab_1, ab_2 = np.asarray(ab_1, float) - 128.0, np.asarray(ab_2, float) - 128.0
    c_1, c_2 = np.linalg.norm(ab_1), np.linalg.norm(ab_2)
    if max_hue_delta_deg <= 0 or min(c_1, c_2) < _MIN_HUE_CHROMA:
        return False
    cos = float(np.dot(ab_1, ab_2) / (c_1 * c_2))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) < max_hue_delta_deg


def split_touching(p_W: np.ndarray, labels: np.ndarray, R_WT: np.ndarray, *, cell: float, min_dynamic: float,
                   lab: np.ndarray | None = None, min_colour_delta: float = 0.0,
                   max_hue_delta_deg: float = 0.0) -> np.ndarray:
    """Labels (N,) after splitting clusters of ``p_W (N, 3)`` (``labels`` (N,) int,
    -1 = none) whose footprint in the table frame ``R_WT`` (3, 3) has several maxima
    of at least ``min_dynamic`` metres of inscribed radius above their saddle
    (footprint grid of ``cell`` metres). With ``lab`` ((N, 3) CIELAB colour of each
    point) and ``min_colour_delta`` > 0, pieces whose mean chroma (a, b) are closer
    than ``min_colour_delta`` stay one cluster (lightness is left out: the walls of one
    box differ in shading, not in chroma), and so do clearly coloured pieces whose hue
    angles differ by less than ``max_hue_delta_deg`` (the lit top and the shaded end of
    one red box: chroma 67 and 57, hue 36 and 35 degrees)."""
    import cv2
    from scipy.ndimage import binary_fill_holes
    from skimage.measure import label as cc_label
    from skimage.morphology import h_maxima
    from skimage.segmentation import watershed

    out = labels.copy()
    next_label = labels.max(initial=-1) + 1
    for k in range(labels.max(initial=-1) + 1):
        members = np.flatnonzero(labels == k)
        if len(members) < _MIN_SPLIT_POINTS:
            continue
        xy = p_W[members] @ R_WT[:, :2]
        ij = np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64) + 2
        occ = np.zeros(tuple(ij.max(axis=0) + 3), np.uint8)
        occ[ij[:, 0], ij[:, 1]] = 1
        occ = cv2.morphologyEx(occ, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
        occ = binary_fill_holes(occ).astype(np.uint8)
        dt = cv2.distanceTransform(occ, cv2.DIST_L2, 5) * cell
        peaks = cc_label(h_maxima(dt, min_dynamic) > 0)
        if peaks.max() < 2:
            continue
        piece = watershed(-dt, peaks, mask=occ > 0)[ij[:, 0], ij[:, 1]]
        group = np.arange(peaks.max() + 1)  # piece -> group (union of alike-coloured pieces)
        if lab is not None and min_colour_delta > 0:
            present = [b for b in range(1, peaks.max() + 1) if np.any(piece == b)]
            means = {b: lab[members[piece == b], 1:].mean(axis=0) for b in present}  # chroma (a, b): shading moves L
            for i, a in enumerate(present):
                for b in present[i + 1:]:
                    if _alike(means[a], means[b], min_colour_delta, max_hue_delta_deg):
                        group[group == group[b]] = group[a]
        first = group[piece].min() if len(piece) else 0
        for g in np.unique(group[piece]):
            if g != first:
                out[members[group[piece] == g]] = next_label
                next_label += 1
    return out
