"""Offline default segmenter: table plane + Euclidean clusters of what rests on it.

Steps of :func:`segment_scene`:

1. World cloud of the view inside ``depth_range`` (and ``workspace_W`` when given).
2. Table plane by RANSAC on a voxel-downsampled copy (:mod:`.table`); hypotheses tilted more than
   ``plane_max_tilt_deg`` from ``up_W`` are rejected before scoring, so walls and
   box sides never win; the winner is refined by least squares on its inliers.
   With ``up_W=None`` (camera pose unknown) any plane is accepted and its normal
   is turned towards the camera.
3. Points between ``min_height`` and ``max_height`` above the plane, minus those
   ``robot_mask_fn`` calls robot, are kept. Those above ``core_height`` (clear of the
   table's depth noise) are clustered: ``cluster_voxel`` voxel means closer than
   ``cluster_distance`` are linked (connected components of that graph); lower
   points join the nearest core cluster within ``attach_distance``.
4. Clusters of at least ``min_cluster_voxels`` whose lowest points come within
   ``support_gap`` of the table are table objects (held objects and arm links float
   and are dropped). Each becomes a :class:`Segment` (:func:`.masks.finish_masks`): its points' pixels form the
   mask, closed morphologically with a ``closing_px`` kernel, then (``grabcut_iterations``
   > 0) snapped to colour edges by GrabCut, kept only where it overlaps the depth
   mask by an IoU of ``grabcut_min_agreement`` or more; what GrabCut takes out becomes an
   object of its own where its points stand ``behind_gap`` behind the rest with their
   foot hidden (:func:`.behind.parts_behind`: a bottle's top above the box in front of
   it, in the box's cluster); dark blobs of ``grabcut_keep_dark_px`` or more that it
   takes out stay in the mask (:func:`.refine.dropped_blobs`: GrabCut's colour model
   cannot tell a toy plane's black wheels from their shadow on the table).
   Before that (``align_max_shift_px`` > 0) all masks move by the capture's depth-to-colour warp (a shift, and with
   ``align_max_scale`` > 0 a scale per axis), estimated from the colour edges
   (:func:`.refine.estimate_image_warp`): the M2T2 captures are misregistered by
   4-17 px, differently per capture, and by a ~2 % scale.
5. (``colour_split_delta`` > 0) clusters are cut where regions of different colour
   meet at a crease (a cup in front of a box; :func:`.split.split_by_colour`); pieces
   that do not stand on the table themselves (a toy plane's wings) stay joined.
   Last (``join_alike_delta`` > 0), touching clusters of alike colour are joined
   (:func:`.split.join_alike_touching`: a bowl whose rim and far wall meet only
   through its low floor).
   Then (``split_min_dynamic`` > 0) clusters whose top-down footprint has bulges joined
   by narrow necks (objects touching side by side) are cut by a watershed of the
   footprint's distance transform (:mod:`.split`); pieces whose mean chroma differ by
   less than ``split_min_colour_delta`` stay one object (the world's open box).
6. (``flat_dark_value`` > 0) dark objects lying flat with little valid depth
   (cables) are found by colour: dark pixels in the table's image region whose
   depth is missing or off the table surface, away from the other segments; dark
   depth segments lower than ``flat_max_height`` that touch one join it (a coil's
   parts that do return depth). Each grows up to ``flat_grow_px`` into touching dark
   pixels without table depth, past the table's region (a coil at the table's back edge),
   and (``flat_regrow_gap_px`` >= 0) once more after GrabCut, up to that far from the
   final masks (:func:`.refine.regrow_flat`: a coil's strands whose low points joined
   the bottle beside it).
7. (``fill_holes``) every mask takes the holes it encloses, except other segments'
   pixels (a bowl's inside without depth; a cube inside a box stays its own) and, for
   flat objects, pixels with table depth (the table inside a cable coil).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from drake_twin.episode import CameraView
from drake_twin.perception.cloud import PerceptionError, pixels_to_mask, world_cloud
from drake_twin.perception.descriptors import table_frame
from drake_twin.perception.masks import Segment, finish_masks
from drake_twin.perception.refine import ImageWarp, estimate_image_warp
from drake_twin.perception.split import join_alike_touching, split_by_colour, split_touching
from drake_twin.perception.table import TablePlane, cluster_points, cluster_with_attachment, fit_table_plane

# TablePlane, fit_table_plane, cluster_points (.table) and Segment (.masks) are re-exported: their old home
__all__ = ["SegmenterConfig", "TablePlane", "Segment", "SceneSegmentation", "fit_table_plane",
           "cluster_points", "segment_scene"]

log = logging.getLogger(__name__)

RobotMaskFn = Callable[[np.ndarray], np.ndarray]


@dataclass
class SegmenterConfig:
    """Thresholds of the offline segmenter (metres unless named otherwise)."""

    depth_range: tuple[float, float] = (0.15, 2.5)
    workspace_W: tuple[float, float, float, float, float, float] | None = None  # xmin ymin zmin xmax ymax zmax
    plane_sample_points: int = 30000
    plane_distance: float = 0.01
    plane_iterations: int = 600
    plane_max_tilt_deg: float = 20.0
    min_height: float = 0.008
    core_height: float = 0.02
    attach_distance: float = 0.015
    max_height: float = 0.6
    cluster_voxel: float = 0.005
    cluster_distance: float = 0.012
    min_cluster_voxels: int = 60
    support_gap: float | None = 0.03  # None: keep clusters that float (e.g. a camera straight above)
    split_cell: float = 0.004  # top-down occupancy grid of a cluster, for splitting touching objects
    split_min_dynamic: float = 0.024  # > 0: split where a footprint peak has this much inscribed radius above its saddle
    split_max_hue_delta_deg: float = 8.0  # > 0: also keep clearly coloured pieces whose hue angles are this close together
    split_min_colour_delta: float = 5.0  # > 0: keep pieces whose mean chroma (CIELAB a, b; 0-255 scale) are closer than this together
    colour_split_delta: float = 12.0  # > 0: cut clusters into regions differing this much in chroma that meet at a crease
    colour_split_crease: float = 0.25  # radians between neighbour normals: a region boundary smoother than this is one surface
    colour_split_voxel: float = 0.006
    colour_split_normal_radius: float = 0.015
    colour_split_min_voxels: int = 20  # smaller pieces rejoin their neighbour
    join_alike_delta: float = 12.0  # > 0: touching clusters whose chromaticity differ less than this are one object
    colour_split_min_support: float = 0.03  # pieces with fewer of their points within support_gap of the table are parts
    flat_dark_value: int = 50  # 0: off; else dark (HSV value below this) flat objects with little depth, e.g. cables
    flat_table_band: float = 0.004  # valid depth this close to the table is table, not a flat object
    flat_min_area: float = 5e-4  # fraction of the image a flat object must cover
    flat_grow_px: int = 25  # > 0: flat objects grow this far (px) into touching dark pixels off the table's depth region
    flat_max_height: float = 0.04  # > 0: dark depth segments lower than this (metres) that touch a flat object join it
    flat_regrow_gap_px: int = 2  # >= 0: after GrabCut, flat objects grow again (flat_grow_px) up to this far from the masks; < 0: off
    closing_px: int = 5
    align_max_shift_px: int = 24  # > 0: shift the depth masks onto the colour edges (estimate_image_warp), up to this far
    align_max_scale: float = 0.04  # > 0: also scale them about the image centre by up to this fraction per axis
    align_scale_step: float = 0.005  # grid step of that scale search
    grabcut_iterations: int = 3  # > 0: snap each mask to colour edges (depth and colour may be misregistered)
    grabcut_margin_px: int = 15
    grabcut_min_agreement: float = 0.8  # > 0: keep the depth mask where GrabCut's IoU with it is below this
    behind_gap: float = 0.01  # > 0: a part GrabCut drops that stands this far behind the rest, foot hidden, is an object
    behind_min_rise: float = 0.03  # ... and rises this much (metres): flat parts are lids and wings
    behind_min_px: int = 200  # ... and covers this many pixels after a 7 px opening
    grabcut_keep_dark_px: int = 200  # > 0: dark blobs this big (px, after a 7 px opening) GrabCut drops stay (tyres)
    fill_holes: bool = True  # fill the holes a mask encloses, except other segments' pixels (a bowl's inside without depth)
    describe: bool = True

    def __post_init__(self) -> None:
        for name in ("plane_distance", "attach_distance", "cluster_distance", "cluster_voxel", "max_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 <= self.min_height <= self.core_height < self.max_height:
            raise ValueError(f"need 0 <= min_height <= core_height < max_height, got "
                             f"{self.min_height}, {self.core_height}, {self.max_height}")
        if not (0 <= self.flat_dark_value <= 255 and self.split_min_dynamic >= 0 and self.split_cell > 0):
            raise ValueError(f"need 0 <= flat_dark_value <= 255, split_min_dynamic >= 0, split_cell > 0; got "
                             f"{self.flat_dark_value}, {self.split_min_dynamic}, {self.split_cell}")
        if self.split_min_colour_delta < 0:
            raise ValueError(f"split_min_colour_delta must be >= 0 (0: shape alone), got {self.split_min_colour_delta}")
        if self.align_max_shift_px < 0:
            raise ValueError(f"align_max_shift_px must be >= 0 (0: off), got {self.align_max_shift_px}")
        if self.colour_split_delta < 0 or self.join_alike_delta < 0:
            raise ValueError(f"colour_split_delta and join_alike_delta must be >= 0 (0: off), got "
                             f"{self.colour_split_delta}, {self.join_alike_delta}")
        if not (0 < self.colour_split_crease < np.pi and self.colour_split_voxel > 0 and self.colour_split_normal_radius > 0
                and 0 <= self.colour_split_min_support < 1 and self.colour_split_min_voxels >= 1):
            raise ValueError("need 0 < colour_split_crease < pi radians, colour_split_voxel > 0, colour_split_normal_radius > 0, "
                             "0 <= colour_split_min_support < 1, colour_split_min_voxels >= 1; got "
                             f"{self.colour_split_crease}, {self.colour_split_voxel}, {self.colour_split_normal_radius}, "
                             f"{self.colour_split_min_support}, {self.colour_split_min_voxels}")
        if not (0 <= self.align_max_scale < 0.5 and self.align_scale_step > 0):
            raise ValueError(f"need 0 <= align_max_scale < 0.5 (0: shift only) and align_scale_step > 0, got "
                             f"{self.align_max_scale}, {self.align_scale_step}")
        if self.behind_gap < 0 or self.behind_min_rise < 0 or self.behind_min_px < 1:
            raise ValueError(f"need behind_gap >= 0 (0: off), behind_min_rise >= 0, behind_min_px >= 1; got "
                             f"{self.behind_gap}, {self.behind_min_rise}, {self.behind_min_px}")
        if self.flat_grow_px < 0 or self.grabcut_keep_dark_px < 0:
            raise ValueError(f"flat_grow_px and grabcut_keep_dark_px must be >= 0 (0: off), got {self.flat_grow_px}, "
                             f"{self.grabcut_keep_dark_px}")
        if self.plane_iterations < 1 or self.plane_sample_points < 3 or self.min_cluster_voxels < 1 or self.closing_px < 0:
            raise ValueError("plane_iterations and min_cluster_voxels must be >= 1, closing_px >= 0")


@dataclass
class SceneSegmentation:
    table: TablePlane
    segments: list[Segment] = field(default_factory=list)
    seconds: float = 0.0


_MIN_SUPPORT_POINTS = 5  # points within support_gap of the table that make a cluster 'resting on it'


def segment_scene(view: CameraView, config: SegmenterConfig | None = None, *, rng: np.random.Generator,
                  robot_mask_fn: RobotMaskFn | None = None, up_W: np.ndarray | None = (0.0, 0.0, 1.0)) -> SceneSegmentation:
    """Segment the objects resting on the table in ``view`` (see the module docstring).

    robot_mask_fn : ``p_W (N, 3) -> (N,) bool`` true where a point belongs to the robot
    up_W : world 'up' when ``X_WC`` is known; ``None`` when the world is the camera frame
    """
    config = config or SegmenterConfig()
    start = time.perf_counter()
    cloud = world_cloud(view, depth_range=config.depth_range)
    if config.workspace_W is not None:
        lo, hi = np.asarray(config.workspace_W[:3]), np.asarray(config.workspace_W[3:])
        inside = np.all((cloud.p_W >= lo) & (cloud.p_W <= hi), axis=1)
        if not inside.any():
            raise PerceptionError(f"no valid point lies inside workspace_W {config.workspace_W}")
        cloud = cloud.select(inside)
    # A uniform sample of pixels (not voxels): the table is the plane seen by the most
    # pixels; voxels would favour far surfaces, which cover more area per pixel.
    sample = rng.choice(len(cloud), size=min(len(cloud), config.plane_sample_points), replace=False)
    table = fit_table_plane(cloud.p_W[sample], distance=config.plane_distance, iterations=config.plane_iterations, rng=rng,
                            up_W=up_W, max_tilt_deg=config.plane_max_tilt_deg, p_WCamera=view.X_WC[:3, 3])
    height = table.height(cloud.p_W)
    keep = (height > config.min_height) & (height < config.max_height)
    if robot_mask_fn is not None and keep.any():
        is_robot = np.asarray(robot_mask_fn(cloud.p_W[keep]), dtype=bool)
        if is_robot.shape != (int(keep.sum()),):
            raise PerceptionError(f"robot_mask_fn must return one bool per point, got shape {is_robot.shape}")
        keep[np.flatnonzero(keep)[is_robot]] = False
    above, above_height = cloud.select(keep), height[keep]
    labels = cluster_with_attachment(above.p_W, above_height, config)
    import cv2

    shape = (view.intrinsics.height, view.intrinsics.width)
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (max(config.closing_px, 1),) * 2)
    warp = ImageWarp(centre_v=(shape[0] - 1) / 2, centre_u=(shape[1] - 1) / 2)
    if config.align_max_shift_px > 0 and labels.max(initial=-1) >= 0:
        outlines = np.zeros(shape, dtype=np.int32)
        for k in range(labels.max() + 1):
            m = pixels_to_mask(above.pixels[labels == k], shape).astype(np.uint8)
            outlines[cv2.morphologyEx(m, cv2.MORPH_CLOSE, close) > 0] = k + 1
        warp = estimate_image_warp(view.color, outlines, config.align_max_shift_px, max_scale=config.align_max_scale,
                                   scale_step=config.align_scale_step)
    if config.split_min_dynamic > 0 or config.colour_split_delta > 0 or config.join_alike_delta > 0:
        v, u = warp.apply_pixels(above.pixels, shape).T
        lab = cv2.cvtColor(np.ascontiguousarray(view.color[:, :, :3]), cv2.COLOR_RGB2LAB)[v, u].astype(float)
    if config.colour_split_delta > 0:  # first: the footprint of objects in front of each other has no neck
        rgb = view.color[v, u, :3]
        labels = split_by_colour(above.p_W, labels, rgb, above_height, view.X_WC[:3, 3], voxel=config.colour_split_voxel,
                                 link=config.cluster_distance, normal_radius=config.colour_split_normal_radius,
                                 min_colour_delta=config.colour_split_delta, max_crease=config.colour_split_crease,
                                 min_piece_voxels=config.colour_split_min_voxels, support_gap=config.support_gap,
                                 min_support=config.colour_split_min_support, dark_value=config.flat_dark_value)
    if config.split_min_dynamic > 0:
        labels = split_touching(above.p_W, labels, table_frame(table.normal_W), cell=config.split_cell,
                                min_dynamic=config.split_min_dynamic, lab=lab,
                                min_colour_delta=config.split_min_colour_delta,
                                max_hue_delta_deg=config.split_max_hue_delta_deg)
    if config.join_alike_delta > 0:
        labels = join_alike_touching(above.p_W, labels, view.color[v, u, :3], link=config.cluster_distance,
                                     max_colour_delta=config.join_alike_delta)
    segments: list[Segment] = []
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(labels.max(initial=-1) + 2))
    for k in range(len(bounds) - 1):
        members = order[bounds[k]:bounds[k + 1]]
        if (config.support_gap is not None
                and np.count_nonzero(above_height[members] < config.support_gap) < _MIN_SUPPORT_POINTS):
            continue  # floats above the table: held object or robot link
        segments.append(Segment(id=len(segments), mask=np.zeros(0, bool), cloud=above.select(members)))
    segments = finish_masks(view, cloud, height, table, segments, warp, config, robot_mask_fn)
    seconds = time.perf_counter() - start
    log.info("segment_scene: %d segments from %d above-table points, depth->colour scale (%.3f, %.3f) shift (%d, %d) px, "
             "in %.2f s", len(segments), len(above), warp.scale_v, warp.scale_u, warp.dv, warp.du, seconds)
    return SceneSegmentation(table=table, segments=segments, seconds=seconds)
