"""Per-object descriptors for grounding: colour name, size, shape class.

Colour: each pixel's HSV is named from a fixed palette (:data:`COLOUR_NAMES`);
achromatic names first (``black`` V < 0.2; ``white`` S < 0.2 and V > 0.75; ``grey``
S < 0.2 otherwise), ``brown`` for dark orange-red hues (H 0-45 deg, V < 0.6,
S >= 0.3), ``pink`` for light, weakly saturated reds and magentas (300-345 deg, or
red with S < 0.5 and V > 0.7), then hue bins: red < 15 or >= 345, orange < 40,
yellow < 70, green < 165, blue < 260, purple < 300, pink < 345.

Size: a box aligned with the table (z along its normal, x/y the minimum-area
rectangle of the points' footprint), and the top's height above the table.

Shape (heuristics on the cloud in that table frame; ``features`` keeps the numbers):

* ``container``: the footprint's interior (its erosion by a fifth of the smaller
  side) is low or unseen, median cell top below 0.6 of the object's top: a rim
  and walls around a hollow (bowl, open box, cup seen from above).
* ``elongated``: footprint aspect (length over mean thickness = footprint area /
  length, so a curved banana counts as long) >= 2.5, unless it is a flat-topped rectangle
  (hull fill >= 0.88 and flat-top fraction >= 0.75), which stays a ``box``.
* ``sphere``: domed top (fewer than half the footprint cells within 10 % of the
  top), height between 0.6 and 1.4 of the footprint width, rectangle sides' ratio < 1.6
  (the unseen back of a sphere shortens one side).
* ``box`` when the footprint's convex hull fills >= 0.88 of its minimum-area
  rectangle (a circle fills pi/4 = 0.785), else ``cylinder``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from drake_twin.perception.cloud import Cloud, PerceptionError

__all__ = ["COLOUR_NAMES", "SHAPE_CLASSES", "ObjectDescriptors", "colour_names", "name_colour",
           "table_frame", "describe_object"]

COLOUR_NAMES = ("red", "orange", "yellow", "green", "blue", "purple", "pink", "brown", "white", "grey", "black")
SHAPE_CLASSES = ("box", "cylinder", "sphere", "elongated", "container")
ShapeClass = Literal["box", "cylinder", "sphere", "elongated", "container"]


@dataclass
class ObjectDescriptors:
    """colour: dominant palette name; colour_histogram: name -> fraction of pixels.
    centre_W (3,), R_WB (3, 3): the table-aligned box (z = table normal);
    extents (3,): its sizes along B's x >= y, and z = height (metres): the top's height
    above the table, the object being taken to rest on it (its bottom is rarely seen)"""

    colour: str
    colour_histogram: dict[str, float]
    centre_W: np.ndarray
    R_WB: np.ndarray
    extents: np.ndarray
    height: float
    shape: ShapeClass
    features: dict[str, float] = field(default_factory=dict)


def colour_names(rgb: np.ndarray) -> np.ndarray:
    """Palette index (into :data:`COLOUR_NAMES`) of each ``rgb (N, 3)`` uint8 colour."""
    import cv2

    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3).astype(float)
    h, s, v = hsv[:, 0] * (360.0 / 256.0), hsv[:, 1] / 255.0, hsv[:, 2] / 255.0
    idx = {name: i for i, name in enumerate(COLOUR_NAMES)}
    bins = np.select(
        [(h < 15) | (h >= 345), h < 40, h < 70, h < 165, h < 260, h < 300],
        [idx["red"], idx["orange"], idx["yellow"], idx["green"], idx["blue"], idx["purple"]],
        default=idx["pink"],
    )
    pinkish = ((h >= 300) & (h < 345)) | (((h < 15) | (h >= 345)) & (s < 0.5) & (v > 0.7))
    out = np.where(pinkish, idx["pink"], bins)
    out = np.where((h < 45) & (v < 0.6) & (s >= 0.3), idx["brown"], out)
    out = np.where(s < 0.2, np.where(v > 0.75, idx["white"], idx["grey"]), out)
    return np.where(v < 0.2, idx["black"], out)


def name_colour(rgb: np.ndarray) -> tuple[str, dict[str, float]]:
    """Dominant palette name and the histogram (fractions summing to 1) of ``rgb (N, 3)``."""
    rgb = np.asarray(rgb).reshape(-1, 3)
    if len(rgb) == 0:
        raise PerceptionError("name_colour: no pixels to name")
    counts = np.bincount(colour_names(rgb), minlength=len(COLOUR_NAMES)) / len(rgb)
    hist = {name: float(c) for name, c in zip(COLOUR_NAMES, counts)}
    return COLOUR_NAMES[int(np.argmax(counts))], hist


def table_frame(normal_W: np.ndarray) -> np.ndarray:
    """A rotation ``R_WT`` whose z is the table normal (x, y arbitrary but fixed)."""
    z = np.asarray(normal_W, dtype=float) / np.linalg.norm(normal_W)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[0]) > 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _shape(xy: np.ndarray, h: np.ndarray, top: float, extents: np.ndarray) -> tuple[ShapeClass, dict[str, float]]:
    import cv2
    from scipy import ndimage

    length, width = float(extents[0]), float(max(extents[1], 1e-6))
    hull = cv2.convexHull(xy.astype(np.float32))
    fill = float(cv2.contourArea(hull) / max(length * width, 1e-12))
    cell = max(0.003, width / 12.0)
    ij = np.floor((xy - xy.min(axis=0)) / cell).astype(int)
    grid = np.full(ij.max(axis=0) + 1, -np.inf)
    np.maximum.at(grid, (ij[:, 0], ij[:, 1]), h)
    occupied = np.isfinite(grid)
    footprint = ndimage.binary_fill_holes(ndimage.binary_closing(occupied, iterations=1) | occupied)
    shrink = max(1, int(round(0.2 * width / cell)))
    interior = ndimage.binary_erosion(footprint, iterations=shrink)
    tops = np.where(occupied, grid, 0.0)  # an unseen interior cell counts as hollow
    hollow = float(np.median(tops[interior]) / top) if interior.any() else 1.0
    flat = float(np.mean(tops[footprint] >= 0.9 * top))
    # elongation from the footprint's area: a curved banana's thickness is area / length
    aspect = length / max(float(footprint.sum()) * cell * cell / length, 1e-6)
    features = {"fill": fill, "hollow_ratio": hollow, "flat_top": flat, "aspect": aspect,
                "rect_aspect": length / width, "height_over_width": top / width}
    if top >= 0.02 and hollow < 0.6:
        return "container", features
    if aspect >= 2.5 and not (fill >= 0.88 and flat >= 0.75):
        return "elongated", features
    if flat < 0.5 and length / width < 1.6 and 0.6 <= top / width <= 1.4:
        return "sphere", features
    return ("box" if fill >= 0.88 else "cylinder"), features


def describe_object(cloud: Cloud, normal_W: np.ndarray, offset: float, color: np.ndarray | None = None,
                    mask: np.ndarray | None = None) -> ObjectDescriptors:
    """Descriptors of one object's world ``cloud`` resting on the plane
    ``normal_W . p + offset = 0``. Colour comes from ``color[mask]`` (the image
    pixels) when both are given, else from ``cloud.rgb``."""
    import cv2

    if len(cloud) < 5:
        raise PerceptionError(f"describe_object: need at least 5 points, got {len(cloud)}")
    if color is not None and mask is not None:
        if mask.shape != color.shape[:2]:
            raise PerceptionError(f"describe_object: mask {mask.shape} does not match the image {color.shape[:2]}")
        pixels = color[mask]
    elif cloud.rgb is not None:
        pixels = cloud.rgb
    else:
        raise PerceptionError("describe_object: no colours (cloud has no rgb and no image + mask given)")
    colour, hist = name_colour(pixels)
    R_WT = table_frame(normal_W)
    p_T = cloud.p_W @ R_WT  # rows: points in the table frame, z = height + const
    h = np.asarray(cloud.p_W @ (np.asarray(normal_W) / np.linalg.norm(normal_W)) + offset)
    (cx, cy), (w0, w1), angle = cv2.minAreaRect(p_T[:, :2].astype(np.float32))
    if w1 > w0:
        w0, w1, angle = w1, w0, angle + 90.0
    a = np.radians(angle)
    R_TB = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    top = float(np.percentile(h, 99))
    bottom = float(max(0.0, np.percentile(h, 1)))
    extents = np.array([w0, w1, top])  # resting on the table: its height is the top's
    xy_B = (p_T[:, :2] - [cx, cy]) @ R_TB[:2, :2]
    shape, features = _shape(xy_B, h, max(top, 1e-6), extents)
    z_mid = np.asarray(normal_W) / np.linalg.norm(normal_W) * (0.5 * (top + bottom) - offset)
    centre_W = R_WT[:, :2] @ np.array([cx, cy]) + z_mid
    return ObjectDescriptors(colour=colour, colour_histogram=hist, centre_W=centre_W, R_WB=R_WT @ R_TB,
                             extents=extents, height=top, shape=shape, features=features)
