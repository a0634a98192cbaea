"""Plotting glue for the analysis notebooks (``notebooks/``): pictures and small
summaries computed from the library's results, so a notebook holds no logic.

Only numpy at import; matplotlib is imported inside the functions that draw
(``pip install matplotlib``, the ``notebooks`` extra).

* images: :func:`mask_overlay` (segmentation masks over a colour image),
  :func:`project_to_image` (world points into a camera view), :func:`mesh_points_W` /
  :func:`twin_points_W` (a posed mesh's surface in world), :func:`show_mesh`;
* alignment: :func:`hypothesis_gallery` (the best coarse render-and-compare
  hypotheses, rendered in the coarse stage's crop camera) and :func:`show_gallery`;
* ranking: :func:`calibration_bins` (reliability diagram of predicted probabilities
  against fractional judge labels);
* benchmarks: :func:`markdown_tables` / :func:`read_markdown_tables` (the tables of
  ``benchmarks/results/*.md``), :func:`table_column`.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
from dataclasses import dataclass, field

import numpy as np

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import invert, project_points, transform_points

__all__ = [
    "PlotError", "mask_overlay", "project_to_image", "mesh_points_W", "twin_points_W", "show_mesh",
    "HypothesisGallery", "hypothesis_gallery", "show_gallery",
    "CalibrationBins", "calibration_bins",
    "MarkdownTable", "markdown_tables", "read_markdown_tables", "table_column",
]


class PlotError(DrakeTwinError):
    """Inputs of a plotting helper are inconsistent (shapes, empty data, unknown column)."""


def mask_overlay(color: np.ndarray, masks, *, alpha: float = 0.6, seed: int = 1) -> np.ndarray:
    """``color (H, W, 3) uint8`` with each of ``masks`` (``(H, W)`` bool each) tinted in
    its own colour (drawn from ``np.random.default_rng(seed)``); returns a new image."""
    color = np.asarray(color)
    if color.ndim != 3 or color.shape[2] < 3:
        raise PlotError(f"color must be an (H, W, 3) image, got shape {color.shape}")
    out = color[..., :3].astype(float)
    rng = np.random.default_rng(seed)
    for i, mask in enumerate(masks):
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != out.shape[:2]:
            raise PlotError(f"mask {i} has shape {mask.shape}, the image {out.shape[:2]}")
        tint = rng.integers(40, 256, 3).astype(float)
        out[mask] = (1.0 - alpha) * out[mask] + alpha * tint
    return out.astype(np.uint8)


def project_to_image(view, p_W: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(M, 2)`` (u, v) of the world points ``p_W (N, 3)`` in front of
    ``view``'s camera and inside its image (points behind or outside are dropped)."""
    p_C = transform_points(invert(view.X_WC), np.asarray(p_W, dtype=float).reshape(-1, 3))
    p_C = p_C[p_C[:, 2] > 1e-6]
    uv = project_points(p_C, view.intrinsics)
    K = view.intrinsics
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < K.width) & (uv[:, 1] >= 0) & (uv[:, 1] < K.height)
    return uv[inside]


def mesh_points_W(mesh, X_WO: np.ndarray, *, scale: float = 1.0, count: int = 3000,
                  rng: np.random.Generator) -> np.ndarray:
    """``(count, 3)`` points sampled uniformly on ``mesh`` (a trimesh in its frame O),
    in world: ``p_W = X_WO @ (scale * p_O)`` (the alignment convention)."""
    mesh_faces = np.asarray(mesh.faces)
    if len(mesh_faces) == 0:
        raise PlotError("the mesh has no faces to sample")
    area = np.asarray(mesh.area_faces, dtype=float)
    faces = rng.choice(len(mesh_faces), size=count, p=area / area.sum())
    tri = np.asarray(mesh.triangles)[faces]
    a, b = rng.random((2, count, 1))
    flip = (a + b) > 1.0
    a, b = np.where(flip, 1.0 - a, a), np.where(flip, 1.0 - b, b)
    p_O = tri[:, 0] + a * (tri[:, 1] - tri[:, 0]) + b * (tri[:, 2] - tri[:, 0])
    return transform_points(np.asarray(X_WO, dtype=float), scale * p_O)


def twin_points_W(twin, count: int = 3000, *, rng: np.random.Generator) -> np.ndarray:
    """``(count, 3)`` points on a built twin's visual mesh (scaled, in O) at its ``X_WO``."""
    import trimesh

    return mesh_points_W(trimesh.load(twin.mesh_path, force="mesh"), twin.X_WO, count=count, rng=rng)


def show_mesh(ax, mesh, *, color: str = "tab:orange", title: str = "") -> None:
    """Draw ``mesh`` (trimesh, metres) on a matplotlib 3-D axis ``ax`` with equal axes (cm ticks)."""
    v = np.asarray(mesh.vertices, dtype=float) * 100.0
    ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=np.asarray(mesh.faces), color=color, alpha=0.8,
                    linewidth=0.1, edgecolor="k")
    lo, hi = v.min(axis=0), v.max(axis=0)
    half = float((hi - lo).max()) / 2.0
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), (lo + hi) / 2.0):
        setter(c - half, c + half)
    ax.set_xlabel("x (cm)"), ax.set_ylabel("y (cm)"), ax.set_zlabel("z (cm)")
    if title:
        ax.set_title(title)


@dataclass
class HypothesisGallery:
    """The coarse stage's view of one alignment: the observed depth in its crop camera
    (``observed``, ``(h, w)`` metres, NaN outside the object), the best distinct
    hypotheses' rendered depths (``renders``), their scores (best first), poses
    ``X_WO`` and scales, and the score of every grid rotation (``grid_scores``)."""

    observed: np.ndarray
    renders: list[np.ndarray]
    scores: list[float]
    X_WO: list[np.ndarray]
    scales: list[float]
    grid_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))


def hypothesis_gallery(mesh, observation, config=None, *, rng: np.random.Generator, count: int = 8,
                       exclude_fn=None) -> HypothesisGallery:
    """Run the coarse render-and-compare search of :func:`drake_twin.twin.align.align_two_stage`
    (same crop camera, rotations and scoring; ``config`` an AlignConfig) on ``mesh`` and
    ``observation`` and render its ``count`` best hypotheses that are at least
    ``config.hypothesis_separation`` apart. ``rng`` draws the mesh samples of the initial
    scale (:func:`drake_twin.twin.align.initial_scale`), as in the alignment itself."""
    from drake_twin.twin.align import (AlignConfig, as_exclude_fn, coarse_search, initial_scale, make_crop,
                                      super_fibonacci_rotations)
    from drake_twin.twin.align.types import check_mesh
    from drake_twin.twin.render import MeshRenderer

    if count < 1:
        raise PlotError(f"count must be >= 1 hypotheses, got {count}")
    config = dataclasses.replace(config or AlignConfig(), refine_hypotheses=count)
    mesh = check_mesh(mesh)
    exclude_fn = as_exclude_fn(exclude_fn)
    obs = observation.validated()
    p_WP = obs.p_WP
    if exclude_fn is not None:
        p_WP = p_WP[~np.asarray(exclude_fn(p_WP), dtype=bool)]
    lo, hi = np.asarray(mesh.bounds, dtype=float)
    center_O, radius_O = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo) / 2.0)
    scale0 = initial_scale(mesh, p_WP, rng)
    renderer = MeshRenderer(mesh)
    crop = make_crop(obs, p_WP, config.render_size, config.crop_margin, exclude_fn)
    coarse = coarse_search(renderer, super_fibonacci_rotations(config.num_rotations), crop, scale0, center_O,
                           radius_O, config)
    renders = []
    for X_WO, s, _ in coarse.candidates:
        X_VO = invert(crop.X_WV) @ X_WO
        z = float(X_VO[2, 3])
        renders.append(renderer.render_depth(invert(X_VO), crop.intrinsics, scale=s,
                                             near=max(1e-3, z - 3.0 * s * radius_O), far=z + 3.0 * s * radius_O))
    observed = np.where(crop.mask, crop.depth, np.nan)
    return HypothesisGallery(observed, renders, [c[2] for c in coarse.candidates], [c[0] for c in coarse.candidates],
                             [c[1] for c in coarse.candidates], np.asarray(coarse.scores))


def show_gallery(gallery: HypothesisGallery, *, columns: int = 4, title: str = ""):
    """A matplotlib figure: the observed crop depth, then each hypothesis' rendered depth
    with the observed silhouette outlined and its score. Returns the figure."""
    import matplotlib.pyplot as plt

    panels = 1 + len(gallery.renders)
    rows = int(np.ceil(panels / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(3 * columns, 2.4 * rows), squeeze=False)
    finite = gallery.observed[np.isfinite(gallery.observed)]
    vmin, vmax = (float(finite.min()) - 0.02, float(finite.max()) + 0.02) if finite.size else (None, None)
    silhouette = np.isfinite(gallery.observed).astype(float)
    for k, ax in enumerate(axes.ravel()):
        ax.axis("off")
        if k == 0:
            ax.imshow(gallery.observed, cmap="viridis", vmin=vmin, vmax=vmax)
            ax.set_title("observed depth")
        elif k < panels:
            ax.imshow(gallery.renders[k - 1], cmap="viridis", vmin=vmin, vmax=vmax)
            ax.contour(silhouette, levels=[0.5], colors="r", linewidths=0.8)
            ax.set_title(f"#{k}: score {gallery.scores[k - 1]:.3f}")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


@dataclass
class CalibrationBins:
    """Reliability diagram: per probability bin its mean predicted probability, the mean
    judge label of its samples (labels in [0, 1]) and how many samples it holds; empty
    bins are left out. ``brier``: mean squared difference of probability and label."""

    predicted: np.ndarray
    observed: np.ndarray
    counts: np.ndarray
    brier: float


def calibration_bins(probabilities, labels, *, bins: int = 5) -> CalibrationBins:
    """Bin ``probabilities (N,)`` into ``bins`` equal-width bins over [0, 1] and compare
    with the fractional ``labels (N,)`` (the planner's rollout success in [0, 1])."""
    p = np.asarray(probabilities, dtype=float).reshape(-1)
    y = np.asarray(labels, dtype=float).reshape(-1)
    if p.shape != y.shape or p.size == 0:
        raise PlotError(f"need as many probabilities as labels (at least one), got {p.size} and {y.size}")
    if not (np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= 1)) and np.all((y >= 0) & (y <= 1))):
        raise PlotError("probabilities and labels must be finite and in [0, 1]")
    if bins < 1:
        raise PlotError(f"bins must be >= 1, got {bins}")
    which = np.minimum((p * bins).astype(int), bins - 1)
    predicted, observed, counts = [], [], []
    for b in range(bins):
        sel = which == b
        if sel.any():
            predicted.append(p[sel].mean()), observed.append(y[sel].mean()), counts.append(int(sel.sum()))
    return CalibrationBins(np.asarray(predicted), np.asarray(observed), np.asarray(counts),
                           float(np.mean((p - y) ** 2)))


@dataclass
class MarkdownTable:
    """One pipe table of a Markdown file: its header cells and rows (cells as text,
    ``**bold**`` marks removed), and the paragraph line just above it (its caption)."""

    header: list[str]
    rows: list[list[str]]
    caption: str = ""


_SEPARATOR = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")


def _cells(line: str) -> list[str]:
    return [c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]


def markdown_tables(text: str) -> list[MarkdownTable]:
    """Every pipe table in Markdown ``text``, in order."""
    lines = text.splitlines()
    tables, i, caption = [], 0, ""
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("|") and i + 1 < len(lines) and _SEPARATOR.match(lines[i + 1].strip()):
            table = MarkdownTable(_cells(line), [], caption)
            i += 2
            while i < len(lines) and lines[i].strip().startswith("|"):
                table.rows.append(_cells(lines[i]))
                i += 1
            tables.append(table)
            continue
        if line:
            caption = line
        i += 1
    return tables


def read_markdown_tables(path: str | pathlib.Path) -> list[MarkdownTable]:
    """The tables of the Markdown file ``path`` (:class:`PlotError` when it is missing)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise PlotError(f"result file '{path}' does not exist: run its benchmark first")
    return markdown_tables(path.read_text())


def table_column(table: MarkdownTable, name: str, *, numeric: bool = True) -> list:
    """Column ``name`` of ``table`` (the first header cell that starts with it); with
    ``numeric`` each cell's first number as a float (NaN where there is none)."""
    matches = [k for k, h in enumerate(table.header) if h.lower().startswith(name.lower())]
    if not matches:
        raise PlotError(f"no column {name!r}. Valid choices: {table.header}")
    k = matches[0]
    cells = [row[k] if k < len(row) else "" for row in table.rows]
    if not numeric:
        return cells
    out = []
    for cell in cells:
        m = re.search(r"-?\d+(?:\.\d+)?", cell)
        out.append(float(m.group()) if m else float("nan"))
    return out
