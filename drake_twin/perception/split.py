"""Splitting a 3-D cluster of touching objects (a step of :mod:`drake_twin.perception.segment`).

The top-down footprint of objects standing side by side has bulges joined by
narrow necks; a watershed of its distance transform cuts there. Shape alone also
cuts single objects with a waisted footprint (the open box of the world's
``cube_in_box``), so pieces whose mean chroma are alike are joined again: touching
objects that matter (a yellow cup between red boxes) differ in colour.

Objects standing one in front of the other (a cup before a box, a bottle behind a
box) have no neck in their footprint; :func:`split_by_colour` cuts a cluster into
regions of alike chroma and joins those whose common boundary is smooth (surface
normals agree) or whose colours are alike: what stays cut differs in colour *and*
meets at a crease, as where a nearer object's silhouette meets the surface behind
it. Print on one face (smooth) and the walls of one box (one chroma) stay whole.
"""

from __future__ import annotations

import numpy as np

__all__ = ["split_touching", "split_by_colour", "join_alike_touching", "chromaticity"]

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


def _voxel_normals(p: np.ndarray, radius: float, p_WCamera: np.ndarray) -> np.ndarray:
    """(M, 3) unit normals of the points ``p`` (M, 3) by PCA over neighbours within
    ``radius``, turned towards the camera at ``p_WCamera``."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(radius, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(len(p))])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(len(p))])
    count = np.bincount(i, minlength=len(p)).astype(float)
    mean = np.zeros((len(p), 3))
    np.add.at(mean, i, p[j])
    mean /= count[:, None]
    d = p[j] - mean[i]
    cov = np.zeros((len(p), 3, 3))
    np.add.at(cov, i, d[:, :, None] * d[:, None, :])
    n = np.linalg.eigh(cov)[1][:, :, 0]  # eigenvector of the smallest eigenvalue
    flip = np.einsum("ij,ij->i", n, p_WCamera - p) < 0
    n[flip] *= -1
    return n


def _components(m: int, pairs: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return connected_components(graph, directed=False)[1]


def _union(region: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``region`` (M,) with the regions ``a[i]`` and ``b[i]`` joined (compact labels)."""
    r = region.max() + 1
    return _components(r, np.column_stack([a, b]))[region]


def _merge_regions(region: np.ndarray, pairs: np.ndarray, chroma: np.ndarray, crease: np.ndarray, dark: np.ndarray, *,
                   min_colour_delta: float, max_crease: float, min_voxels: int) -> np.ndarray:
    """Merging of adjacent voxel regions (``region`` (M,) int), in rounds until nothing
    changes; each round does the first of: regions smaller than ``min_voxels``, or
    mostly ``dark`` (M,) bool (no reliable colour: tyres, shadows), join the neighbour
    they share most pairs with; regions whose boundary is smooth (the median
    ``crease`` of the neighbour pairs in ``pairs`` along it at most ``max_crease``) join,
    so a face's print joins its face before alike colour can join it to a touching
    object; the two regions whose mean chroma differ least, if by less than
    ``min_colour_delta``, join.
    Returns (M,) int."""
    region = np.unique(region, return_inverse=True)[1]
    while True:
        r = region.max() + 1
        size = np.bincount(region, minlength=r)
        lone = (size < min_voxels) | (np.bincount(region, weights=dark, minlength=r) > 0.5 * size)
        ra, rb = region[pairs[:, 0]], region[pairs[:, 1]]
        across = ra != rb
        if not across.any():
            return region
        key = np.minimum(ra, rb)[across] * r + np.maximum(ra, rb)[across]
        uniq, inverse, count = np.unique(key, return_inverse=True, return_counts=True)
        smooth = np.bincount(inverse, weights=crease[across] <= max_crease) / count
        a, b = uniq // r, uniq % r
        small_a, small_b = lone[a], lone[b] & ~lone[a]
        if small_a.any() or small_b.any():
            src = np.concatenate([a[small_a], b[small_b]])
            dst = np.concatenate([b[small_a], a[small_b]])
            weight = np.concatenate([count[small_a], count[small_b]])
            order = np.lexsort((-weight, src))  # per small region, its longest boundary first
            first = np.ones(len(order), bool)
            first[1:] = src[order][1:] != src[order][:-1]
            region = _union(region, src[order][first], dst[order][first])
            continue
        join = smooth >= 0.5  # the median crease along the boundary is within max_crease
        if not join.any():  # alike colour: one pair at a time, closest first, so no chain A~B~C joins A and C
            mean = np.zeros((r, 2))
            np.add.at(mean, region, chroma)
            mean /= size[:, None]
            colour = np.linalg.norm(mean[a] - mean[b], axis=1)
            best = int(np.argmin(colour))
            if colour[best] >= min_colour_delta:
                return region
            join = np.arange(len(a)) == best
        region = _union(region, a[join], b[join])


def _join_unsupported(piece: np.ndarray, pairs: np.ndarray, supported: np.ndarray) -> np.ndarray:
    """``piece`` (M,) with every piece whose ``supported`` is false joined to the
    neighbour it shares most ``pairs`` with (repeatedly; an isolated one stays)."""
    piece = piece.copy()
    supported = supported.copy()
    while True:
        floating = [g for g in np.unique(piece) if not supported[g]]
        changed = False
        for g in floating:
            ga, gb = piece[pairs[:, 0]] == g, piece[pairs[:, 1]] == g
            touching = pairs[ga != gb]
            if len(touching) == 0:
                continue
            other = np.where(piece[touching[:, 0]] == g, piece[touching[:, 1]], piece[touching[:, 0]])
            target = int(np.bincount(other).argmax())
            piece[piece == g] = target
            changed = True
            break
        if not changed:
            return piece


_DARK_SUM = 60.0  # r + g + b floor of the chromaticity: dark pixels have no reliable hue
_MIN_SUPPORT_POINTS = 5  # points within support_gap that make a piece stand on the table


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """(N, 2) shading-invariant colour of ``rgb`` (N, 3) uint8: ``255 (r, g) / (r + g + b)``
    (a face in shadow keeps its value; dark pixels, below a sum of 60, are pulled to 0)."""
    c = np.asarray(rgb, dtype=float).reshape(-1, 3)
    return 255.0 * c[:, :2] / np.maximum(c.sum(axis=1, keepdims=True), _DARK_SUM)


def split_by_colour(p_W: np.ndarray, labels: np.ndarray, rgb: np.ndarray, height: np.ndarray, p_WCamera: np.ndarray,
                    *, voxel: float, link: float, normal_radius: float, min_colour_delta: float, max_crease: float,
                    min_piece_voxels: int, support_gap: float | None, min_support: float = 0.0,
                    dark_value: int = 0, seed_colour_delta: float = 6.0) -> np.ndarray:
    """Labels (N,) after cutting each cluster of ``p_W (N, 3)`` (``labels`` (N,) int,
    -1 = none; ``rgb`` (N, 3) uint8 colour and ``height`` (N,) metres above the table
    per point) into pieces that differ in colour and meet at a crease. The cluster is
    reduced to ``voxel`` means (neighbours: closer than ``link``); neighbours whose
    :func:`chromaticity` differ by less than ``seed_colour_delta`` form the seed
    regions; adjacent regions then merge while
    their boundary is smooth (median angle between the neighbours' normals at most
    ``max_crease`` radians; normals by PCA within ``normal_radius``, towards the camera
    at ``p_WCamera`` (3,)) or their mean chromaticity differ by less than
    ``min_colour_delta``; dark regions (brightest channel below ``dark_value``) have no
    colour to tell and join their neighbour. Pieces smaller than ``min_piece_voxels``,
    and (``support_gap`` not None) pieces with fewer than the fraction ``min_support``
    (and 5) of their points within ``support_gap`` of the table (a toy plane's wings, a
    bottle's cap: parts, not objects standing there) rejoin the neighbour they share
    most pairs with."""
    from scipy.spatial import cKDTree

    out = labels.copy()
    next_label = labels.max(initial=-1) + 1
    camera = np.asarray(p_WCamera, dtype=float).reshape(3)
    for k in range(labels.max(initial=-1) + 1):
        members = np.flatnonzero(labels == k)
        if len(members) < _MIN_SPLIT_POINTS:
            continue
        keys = np.floor(p_W[members] / voxel).astype(np.int64)
        _, vox, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        vox = vox.reshape(-1)
        m = len(counts)
        if m < 2 * min_piece_voxels:
            continue
        p = np.zeros((m, 3))
        np.add.at(p, vox, p_W[members])
        p /= counts[:, None]
        chroma = np.zeros((m, 2))
        np.add.at(chroma, vox, chromaticity(rgb[members]))
        chroma /= counts[:, None]
        low = np.bincount(vox, weights=height[members] < (np.inf if support_gap is None else support_gap), minlength=m)
        dark = np.bincount(vox, weights=rgb[members].max(axis=1) < dark_value, minlength=m) > 0.5 * counts
        n = _voxel_normals(p, normal_radius, camera)
        pairs = cKDTree(p).query_pairs(link, output_type="ndarray")
        if len(pairs) == 0:
            continue
        a, b = pairs[:, 0], pairs[:, 1]
        crease = np.arccos(np.clip(np.einsum("ij,ij->i", n[a], n[b]), -1.0, 1.0))
        seeds = _components(m, pairs[np.linalg.norm(chroma[a] - chroma[b], axis=1) < seed_colour_delta])
        piece = _merge_regions(seeds, pairs, chroma, crease, dark, min_colour_delta=min_colour_delta,
                               max_crease=max_crease, min_voxels=min_piece_voxels)
        low_points = np.bincount(piece, weights=low)
        all_points = np.bincount(piece, weights=counts)
        piece = _join_unsupported(piece, pairs, low_points >= np.maximum(_MIN_SUPPORT_POINTS, min_support * all_points))
        size = np.bincount(piece)
        largest = int(np.argmax(size))
        piece[size[piece] < min_piece_voxels] = largest  # isolated specks (no neighbour to join)
        for g in range(len(size)):
            if g != largest and size[g] >= min_piece_voxels:
                out[members[piece[vox] == g]] = next_label
                next_label += 1
    return out


def join_alike_touching(p_W: np.ndarray, labels: np.ndarray, rgb: np.ndarray, *, link: float,
                        max_colour_delta: float) -> np.ndarray:
    """Labels (N,) with clusters of ``p_W (N, 3)`` joined when some of their points are
    closer than ``link`` and their mean :func:`chromaticity` (of ``rgb`` (N, 3)) differ by
    less than ``max_colour_delta`` (one object whose core broke in two, e.g. a bowl's
    rim and far wall joined only through its floor), closest colours first."""
    from scipy.spatial import cKDTree

    out = labels.copy()
    count = labels.max(initial=-1) + 1
    if count < 2:
        return out
    valid = np.flatnonzero(labels >= 0)
    pairs = cKDTree(p_W[valid]).query_pairs(link, output_type="ndarray")
    la, lb = labels[valid[pairs[:, 0]]], labels[valid[pairs[:, 1]]]
    touching = {(int(min(a, b)), int(max(a, b))) for a, b in zip(la, lb) if a != b}
    chroma = chromaticity(rgb[valid])
    group = np.arange(count)
    while touching:
        size = np.bincount(group[labels[valid]], minlength=count).astype(float)
        mean = np.zeros((count, 2))
        np.add.at(mean, group[labels[valid]], chroma)
        mean /= np.maximum(size, 1)[:, None]
        a, b = min(touching, key=lambda t: np.linalg.norm(mean[t[0]] - mean[t[1]]))
        if np.linalg.norm(mean[a] - mean[b]) >= max_colour_delta:
            break
        group[group == b] = a
        touching = {(min(a if x == b else x, a if y == b else y), max(a if x == b else x, a if y == b else y))
                    for x, y in touching} - {(a, a)}
        touching = {t for t in touching if t[0] != t[1]}
    out[valid] = group[labels[valid]]
    return out
