"""Choosing the pose among refined hypotheses.

Three pieces, used by :func:`~drake_twin.twin.align.pipeline.align_two_stage`:

* :func:`box_turn_seeds` — extra refinement starts: the best coarse hypothesis turned
  180 degrees about each axis of the mesh's bounding box and (``quarter``) +-90
  degrees about each. These are the poses a near-symmetric object (a box, a brick, a
  bottle seen from the side) is most often confused with; the coarse grid may hold
  none of them near enough for ICP to find.
* :func:`color_agreement` — for textured meshes, the correlation of the rendered and
  observed grey levels where both see the object, computed within groups of pixels whose
  surface faces the same way (z-scores per group): the lights shade such a group alike up
  to a gain, so the renderer's lights need not match the camera's. Geometry alone cannot
  tell a brick turned 90 degrees about its near-square long axis, or a bottle turned 180
  degrees about its axis, from the truth; the print can.
* :func:`view_score` — a visibility-aware comparison of a hypothesis' re-rendered depth
  with the observation (higher is better): silhouette IoU, minus the truncated depth
  residual where both see the object, minus the *free-space violation* — the fraction
  of rendered pixels where the model would lie in front of a surface the camera saw
  (``d_r < d_o - tau``): the camera saw through that space, so nothing can be there.
  Rendered pixels behind a nearer observed surface (the gripper, another object) are
  occluded, not wrong: they are left out of the IoU's union.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from drake_twin.geometry import invert, make_transform, rotation_from_axis_angle, transform_points
from drake_twin.twin.align.types import AlignConfig, AlignmentError

__all__ = ["box_turn_seeds", "view_score", "color_agreement", "turned", "TextureSampler", "albedo_image",
           "chroma_agreement", "texture_agreement"]


def turned(X_WO: np.ndarray, scale: float, center_O: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``X_WO`` turned by ``angle`` (rad) about ``axis`` of frame O through the box centre
    ``center_O`` (unit-mesh coordinates; ``p_W = X_WO @ (scale p_O)``): the box centre
    stays where it is in the world."""
    R = rotation_from_axis_angle(axis, angle)
    center_O = np.asarray(center_O, dtype=float)
    return X_WO @ make_transform(R, scale * (center_O - R @ center_O))


def box_turn_seeds(X_WO: np.ndarray, scale: float, center_O: np.ndarray, *, quarter: bool = True,
                   steps: int = 4, axes=(0, 1, 2)) -> list[np.ndarray]:
    """Poses ``(4, 4)``: ``X_WO`` turned 180 deg about each of O's axes, then (``quarter``)
    by the other multiples of ``360 / steps`` deg about each (``steps`` 4: +90 and -90, 9
    seeds; 6: +-60 and +-120, 15 seeds); 3 seeds without ``quarter``. ``axes``: the indices
    of O's axes turned about (the pipeline leaves out a near-symmetry axis, whose turns
    :mod:`~drake_twin.twin.align.spin` searches finer)."""
    if not isinstance(steps, (int, np.integer)) or steps < 2:
        raise AlignmentError(f"box_turn_seeds: steps must be an integer >= 2 (turns of 360/steps deg), got {steps!r}")
    if any(a not in (0, 1, 2) for a in axes):
        raise AlignmentError(f"box_turn_seeds: axes must be indices 0, 1, 2 of O's axes, got {list(axes)}")
    angles = [np.pi]
    if quarter:
        turns = [2.0 * np.pi * k / steps for k in range(1, steps)]
        angles += [a if a <= np.pi else a - 2.0 * np.pi for a in turns if not np.isclose(a, np.pi)]
    return [turned(X_WO, scale, center_O, np.eye(3)[a], angle) for angle in angles for a in axes]


def view_score(depth_r: np.ndarray, crop, config: AlignConfig) -> float:
    """Visibility-aware score of a rendered depth ``(h, w)`` (NaN = no model) against the
    observed crop (:class:`~drake_twin.twin.align.coarse.CropView`); higher is better,
    ``-inf`` when the model and the object cover no common pixel.

    ``w_s IoU - w_d residual / tau - w_v violation`` with ``tau = depth_truncation``,
    the residual the mean ``min(|d_r - d_o|, tau)`` over pixels both see, and
    ``violation`` the fraction of rendered pixels with ``d_r < d_o - tau`` anywhere in
    the crop (object or not). Weights: ``silhouette_weight``, ``depth_weight``,
    ``free_space_weight``.
    """
    valid = ~crop.ignore
    rendered = np.isfinite(depth_r) & valid
    observed = crop.mask & valid
    seen = np.isfinite(crop.depth)
    tau = config.depth_truncation
    with np.errstate(invalid="ignore"):
        occluded = rendered & ~observed & seen & (crop.depth < depth_r - tau)
        violating = rendered & seen & (depth_r < crop.depth - tau)
    both = rendered & observed
    union = np.count_nonzero((rendered & ~occluded) | observed)
    if union == 0 or not both.any():
        return -np.inf
    iou = np.count_nonzero(both) / union
    overlap = both & seen
    residual = float(np.minimum(np.abs(depth_r[overlap] - crop.depth[overlap]), tau).mean()) / tau if overlap.any() else 1.0
    violation = np.count_nonzero(violating) / max(np.count_nonzero(rendered), 1)
    return config.silhouette_weight * iou - config.depth_weight * residual - config.free_space_weight * violation


def _window(select: np.ndarray, margin: int) -> tuple[slice, slice]:
    """The rows and columns of the bounding box of ``select (h, w)`` grown by ``margin``
    pixels (clipped to the image): image operations whose reach is ``margin`` pixels give
    the same values on ``select`` inside it as on the whole image, at a fraction of the cost
    (an object fills a few percent of a 320x240 crop)."""
    rows, cols = np.flatnonzero(select.any(axis=1)), np.flatnonzero(select.any(axis=0))
    if len(rows) == 0:
        return slice(0, 0), slice(0, 0)
    return (slice(max(rows[0] - margin, 0), rows[-1] + margin + 1),
            slice(max(cols[0] - margin, 0), cols[-1] + margin + 1))


def _normal_groups(depth_r: np.ndarray, crop, select: np.ndarray, bins: float) -> np.ndarray:
    """Integer label ``(N,)`` of the rendered surface normal's direction at the pixels
    ``select``: the V-frame normal (from the rendered depth's image gradients) rounded
    on a grid of ``1 / bins``, so one label spans about ``60 / bins`` degrees."""
    window = _window(select, 1)  # the gradients reach one pixel
    depth = depth_r[window]
    p = crop.rays[window] * np.where(np.isfinite(depth), depth, np.nan)[..., None]
    du, dv = np.gradient(p, axis=1), np.gradient(p, axis=0)
    n = np.cross(du, dv)[select[window]]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    q = np.rint(np.nan_to_num(n) * bins).astype(np.int64) + 8
    return (q[:, 0] * 17 + q[:, 1]) * 17 + q[:, 2]


def _group_interiors(groups: np.ndarray, select: np.ndarray) -> np.ndarray:
    """``(N,)`` bool over the pixels ``select``: True where all 8 neighbours of the pixel are
    selected and carry its normal-group label ``groups (N,)``. A group's border mixes in
    what lies beyond it: the background at the silhouette, another face's light at a crease,
    and where a generated mesh's smoothed hole wall tilts into a face's group, that face's
    shading (on the foam brick it made the quarter turn's print correlate better than the
    truth's)."""
    window = _window(select, 1)
    inside = select[window]
    image = np.full(inside.shape, -1.0, dtype=np.float32)  # labels < 2**24: exact in float32
    image[inside] = groups
    kernel = np.ones((3, 3), np.uint8)
    low = cv2.erode(image, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=-1.0)[inside]
    high = cv2.dilate(image, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=-1.0)[inside]
    return (low == groups) & (high == groups)


def color_agreement(color_r: np.ndarray, depth_r: np.ndarray, crop, *, bins: float = 2.0, min_std: float = 1.0,
                    min_pixels: int = 50, interiors: bool = True) -> float:
    """Correlation ``[-1, 1]`` of the rendered grey levels (from ``color_r (h, w, 3)``) and
    the observed crop's on the object's pixels both see, *within* groups of pixels whose
    rendered surface faces the same way, pooled over the groups: ``sum_g n_g cov_g /
    sum_g n_g s_g s'_g`` (``n_g`` pixels, ``cov_g`` the covariance of the two images' grey
    levels in group g, ``s_g``, ``s'_g`` their standard deviations). Inside such a group the
    lights shade the surface alike (up to a gain), so what is compared is the print (text,
    a label, holes), not the renderer's lights against the camera's. Pooled, a group counts
    by the print's contrast in both images: a plain face (its spread at the ``min_std`` floor
    of grey levels, quantisation and sensor noise) adds little either way, where the former
    mean of per-group z-score products gave its noise a print's weight. With ``interiors``
    only the pixels inside their group count (:func:`_group_interiors`). 0 where fewer than
    ``min_pixels`` are shared. (On the 213 recorded Table I trials with a right refined start,
    pooled over interiors at half the hue's weight the selection picked one in 208, the former
    mean at full weight in 205: alignment.md, session 6. Blurring both images first, or a
    floor of 4-8 grey levels, selected the right pose less often in earlier measurements.)"""
    both = np.isfinite(depth_r) & crop.mask & ~crop.ignore
    if np.count_nonzero(both) < min_pixels:
        return 0.0
    groups = _normal_groups(depth_r, crop, both, bins)
    groups -= groups.min()  # small non-negative integers: counted by bincount, no sort
    keep = np.ones(len(groups), dtype=bool)
    if interiors:
        keep = _group_interiors(groups, both)
    count = np.bincount(groups[keep], minlength=groups.max() + 1)
    keep &= count[groups] >= 10  # a handful of pixels has no meaningful mean
    if np.count_nonzero(keep) < min_pixels:
        return 0.0
    # the pixels first, then float (converting the whole image first: 1.77 against 1.38 ms for the two
    # lines at 320x240 with a 6400-pixel object)
    a = np.asarray(color_r)[both][keep].astype(float).mean(axis=1)
    b = np.asarray(crop.color)[both][keep].astype(float).mean(axis=1)
    label = groups[keep]
    members = np.bincount(label, minlength=len(count)).astype(float)
    n = np.maximum(members, 1.0)  # 1: a group left out, never indexed
    spread = []
    for x in (a, b):  # deviations from each group's mean: the group's shading gain is not compared
        x -= (np.bincount(label, x, minlength=len(count)) / n)[label]
        spread.append(np.maximum(np.sqrt(np.bincount(label, x * x, minlength=len(count)) / n), min_std))
    return float(np.sum(a * b) / np.sum(members * spread[0] * spread[1]))  # sum_g n_g cov_g / sum_g n_g s_g s'_g


class TextureSampler:
    """The texture colour (albedo, no lighting) of a textured mesh's surface.

    The rendered colour of a dark object is quantised to a few grey levels (the foam
    brick renders at red ~15 of 255), so its print barely shows; the texture itself has
    the full 8 bits. Two lookups:

    * :meth:`at_faces`, exact: the texel at the UV of a point given by its triangle and
      barycentric coordinates (what a ray-cast :class:`~drake_twin.twin.render.SurfaceImage`
      holds per pixel), nearest texel as ``trimesh.visual.color.uv_to_color``;
    * calling the sampler with points: the colour of the nearest point of a barycentric
      lattice on every face, about ``spacing`` x the mesh's largest extent apart (a face
      split into at most ``max_subdivision`` steps per side: a 12-triangle box gets 64,
      ~2000 points a face), for depth images without triangles (VTK's). Built on the
      first such call (~0.07 s for a 3000-face mesh at spacing 0.02; 0.02 and 0.01
      selected alike on the recorded trials, 75 of 76).
    """

    def __init__(self, mesh: trimesh.Trimesh, *, spacing: float = 0.02, max_subdivision: int = 64):
        visual = getattr(mesh, "visual", None)
        image = getattr(getattr(visual, "material", None), "image", None)
        if getattr(visual, "uv", None) is None or image is None:
            raise AlignmentError("TextureSampler: the mesh has no texture (TextureVisuals with UVs and an image)")
        if not 0 < spacing <= 1 or max_subdivision < 1:
            raise AlignmentError(f"TextureSampler: spacing must be in (0, 1] of the extent and max_subdivision >= 1, "
                                 f"got {spacing}, {max_subdivision}")
        self._mesh, self._image = mesh, image
        self._spacing, self._max_subdivision = spacing, max_subdivision
        self._face_uv = np.asarray(visual.uv, dtype=float)[np.asarray(mesh.faces)]  # (F, 3, 2)
        # the texels (h, w, 3) as 8 bits, one row per texel: a lookup gathers ~6000 scattered texels
        # per image, from 12 MB instead of float32's 50 MB for a 2048x2048 texture (0.05 against
        # 0.33 ms per 6000, this 2-core machine)
        texels = np.asarray(image.convert("RGB"), dtype=np.uint8)
        self._texture_shape = texels.shape[:2]
        self._texels = texels.reshape(-1, 3)
        self._tree = self._rgb = None

    def _lattice(self) -> None:
        """The barycentric lattice of every face and its texture colours (on first use)."""
        triangles = np.asarray(self._mesh.triangles, dtype=float)
        extent = float(np.ptp(self._mesh.vertices, axis=0).max())
        edge = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
        levels = np.clip(np.ceil(edge / (self._spacing * extent)), 1, self._max_subdivision).astype(int)
        points, uvs = [], []
        for k in np.unique(levels):
            i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1))
            keep = i + j <= k
            bary = np.column_stack([i[keep], j[keep], k - i[keep] - j[keep]]) / k  # (M, 3)
            faces = levels == k
            points.append(np.einsum("mi,fij->fmj", bary, triangles[faces]).reshape(-1, 3))
            uvs.append(np.einsum("mi,fij->fmj", bary, self._face_uv[faces]).reshape(-1, 2))
        self._tree = cKDTree(np.concatenate(points))
        self._rgb = trimesh.visual.color.uv_to_color(np.concatenate(uvs), self._image)[:, :3].astype(np.float32)

    PARALLEL_QUERIES = 8192  # queries from which the KD-tree search runs on every core

    def __len__(self) -> int:
        """Points of the lattice (built by this call if not yet)."""
        if self._tree is None:
            self._lattice()
        return len(self._rgb)

    def __call__(self, p_O: np.ndarray) -> np.ndarray:
        """Texture RGB ``(N, 3)`` float (0-255) at points ``p_O (N, 3)`` of the unit mesh's frame."""
        if self._tree is None:
            self._lattice()
        # on every core for a full-resolution image only: the queries are independent, the
        # result the same, but starting the threads costs ~2 ms (this 2-core machine, A/B:
        # 14 k points 14.2 ms on one thread, 13.2 on both; a coarse crop's 3.5 k 4.7 vs 7.0)
        p_O = np.asarray(p_O, dtype=float).reshape(-1, 3)
        _, nearest = self._tree.query(p_O, workers=-1 if len(p_O) >= self.PARALLEL_QUERIES else 1)
        return self._rgb[nearest]

    def at_faces(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Texture RGB ``(N, 3)`` float (0-255) of the points ``face (N,)`` (triangle index)
        and ``bary (N, 2)`` (barycentric ``(b1, b2)``: ``(1 - b1 - b2) v0 + b1 v1 + b2 v2``).
        The full-resolution texel: the texture at a pixel's footprint (a Gaussian pyramid
        level) selected the same on Table I's mug rows (alignment.md, session 9)."""
        face = np.asarray(face, dtype=np.int64).ravel()
        if len(face) and (face.min() < 0 or face.max() >= len(self._face_uv)):
            raise AlignmentError(f"TextureSampler.at_faces: face indices must be in [0, {len(self._face_uv)}), "
                                 f"got {face.min()}..{face.max()}")
        b = np.asarray(bary, dtype=float).reshape(-1, 2)
        tri = np.take(self._face_uv, face, axis=0)  # (N, 3, 2)
        uv = (1.0 - b[:, :1] - b[:, 1:]) * tri[:, 0] + b[:, :1] * tri[:, 1] + b[:, 1:] * tri[:, 2]
        h, w = self._texture_shape
        x = np.round((uv[:, 0] * (w - 1)) % w).astype(np.int64) % w  # the texel uv_to_color reads
        y = np.round(((1.0 - uv[:, 1]) * (h - 1)) % h).astype(np.int64) % h
        return np.take(self._texels, y * w + x, axis=0).astype(np.float32)


def albedo_image(sampler: TextureSampler, depth_r: np.ndarray, crop, X_WO: np.ndarray, scale: float,
                 surface=None) -> np.ndarray:
    """The texture colour ``(h, w, 3)`` float of the surface a rendered depth ``(h, w)``
    shows (the mesh at ``(X_WO, scale)`` in ``crop``'s camera), NaN where it shows none:
    the rendered colour without the renderer's lights or 8-bit shading. With the render's
    ``surface`` (a :class:`~drake_twin.twin.render.SurfaceImage` of the same image) the
    exact texel of each pixel's triangle point; without, the nearest lattice point's
    colour of the back-projected pixel."""
    seen = np.isfinite(depth_r)
    out = np.full(depth_r.shape + (3,), np.nan, dtype=np.float32)
    if not seen.any():
        return out
    if surface is not None:
        # the render's own depth: its seen pixels' hits without the full-size face / bary images
        face, bary = surface.seen() if depth_r is surface.depth else (surface.face[seen], surface.bary[seen])
        out[seen] = sampler.at_faces(face, bary)
    else:
        p_W = transform_points(crop.X_WV, crop.points_V(depth_r, seen))
        out[seen] = sampler(transform_points(invert(X_WO), p_W) / scale)
    return out


def _masked_blur(image: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur ``(h, w, c)`` of ``image`` over the pixels ``mask`` only (normalised
    convolution: the background does not bleed into the object's border)."""
    if sigma <= 0:
        return image
    weight = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma)
    blurred = cv2.GaussianBlur(np.where(mask[..., None], image, 0).astype(np.float32), (0, 0), sigma)
    return blurred / np.maximum(weight, 1e-6)[..., None]


def chroma_agreement(albedo: np.ndarray, depth_r: np.ndarray, crop, *, sigma: float = 1.0, erode: int = 1,
                     min_pixels: int = 50) -> float:
    """Correlation ``[-1, 1]`` of the rg-chromaticity (``R / (R + G + B)``, ``G / (...)``)
    of the texture ``albedo (h, w, 3)`` (:func:`albedo_image`) and of the observed crop,
    over the object's pixels both see, eroded by ``erode`` pixels (the silhouette's border
    mixes in the background), both images blurred by ``sigma`` pixels within those pixels
    first (sensor noise); the mean of the two channels' Pearson correlations.

    Chromaticity does not change with the shading (a dim face has the hue of a lit one),
    so no grouping by surface direction is needed, and it sees what grey levels miss: a
    mustard bottle's blue back label and its red front one are alike in grey, unlike in
    hue (benchmarks/results/alignment.md: it picked the right refined start in 49 of the
    50 recorded trials where one was among them, the grey-level
    :func:`color_agreement` of the rendered colour in 47). 0 where fewer than
    ``min_pixels`` are shared."""
    both = np.isfinite(depth_r) & crop.mask & ~crop.ignore
    if np.count_nonzero(both) < min_pixels:
        return 0.0
    window = _window(both, int(np.ceil(4.0 * sigma)) + erode + 1)  # the blur's kernel reaches 4 sigma
    both = both[window]
    inner = both
    if erode:
        inner = cv2.erode(both.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=erode).astype(bool)
    if np.count_nonzero(inner) < min_pixels:
        return 0.0
    values = []
    for image in (np.nan_to_num(np.asarray(albedo, dtype=np.float32)[window]),
                  np.asarray(crop.color)[window].astype(np.float32)):
        image = _masked_blur(image, both, sigma)[inner]
        chroma = image[:, :2] / np.maximum(image.sum(axis=1, keepdims=True), 1.0)
        values.append(chroma - chroma.mean(axis=0))
    a, b = values
    den = np.sqrt((a * a).sum(axis=0) * (b * b).sum(axis=0))
    return float(np.mean((a * b).sum(axis=0) / np.maximum(den, 1e-12)))


def texture_agreement(sampler: TextureSampler, depth_r: np.ndarray, crop, X_WO: np.ndarray, scale: float, *,
                      print_weight: float = 0.5, surface=None) -> float:
    """How well the texture of the surface a hypothesis shows matches the observed colour,
    ``[-1 - w, 1 + w]``: :func:`chroma_agreement` (hue) plus ``print_weight`` times
    :func:`color_agreement` (the grey-level print within groups of alike-facing pixels) of
    its :func:`albedo_image`. The hue tells the mustard bottle's front label from its back
    one, the grey print the foam brick's holes. On the 213 recorded Table I trials with a
    right refined start (alignment.md, session 6) the selection picked one in 208 with the
    pooled print at weight 0.5, 204 at weight 1; the former per-group mean 205 at 1.
    ``surface``: the render's :class:`~drake_twin.twin.render.SurfaceImage`, for the exact
    texels (:func:`albedo_image`)."""
    albedo = albedo_image(sampler, depth_r, crop, X_WO, scale, surface)
    return chroma_agreement(albedo, depth_r, crop) + print_weight * color_agreement(albedo, depth_r, crop)
