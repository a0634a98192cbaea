"""Grasp proposal on an object's world cloud: antipodal sampler, gripper-box collision
check against the scene cloud, scoring, and the paper's instance filter.

**Tool frame G** (the pose ``X_WG`` of every grasp; the same convention as the
world's gripper, ``drake_twin.world`` ``RobotSpec``): origin at the grasp centre
``x(g)``, midway between the two pads and at the middle of the pads' depth; **+z is
the approach direction** (palm → object: the gripper moves along +z to reach the
grasp); **+y is the closing axis** (the fingers move along ±y); ``+x = y × z``.
The pads span ``|x| <= pad_width / 2``, ``|z| <= pad_depth / 2``; the palm lies
behind them at ``z < -pad_depth / 2``.

Sampler (:func:`sample_antipodal_grasps`): normals by PCA over ``normal_neighbours``
points, turned towards the camera. Each sampled point i pairs with points j at
``min_width..max_width`` whose normal opposes it and lies, like the line i→j, within
``friction_angle_deg`` (the contact line inside both friction cones). With
``mirror_completion`` the partners may also come from the object cloud mirrored
through its vertical axis (a single view never sees the back; such grasps are
flagged ``observed_pair=False`` and score lower). The closing axis is the pair's
direction; approaches are tried at ``approach_angles_deg`` about it from the most
top-down one, and at ``depth_offsets`` (grasp centre moved back along -z).

Score (weights in :class:`GraspConfig`): antipodality, approach vs vertical,
clearance (scene points near the fingers) and centring on the object.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from drake_twin.errors import PlanningError
from drake_twin.perception.cloud import PerceptionError

__all__ = ["GripperGeometry", "GraspConfig", "GraspSet", "estimate_normals", "gripper_boxes",
           "points_in_gripper", "boxes_below_plane", "sample_antipodal_grasps", "instance_filter", "grasp_distances",
           "box_side_points"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GripperGeometry:
    """Two-finger gripper as boxes, metres. Defaults: Kinova Gen3 Lite 2F (85 mm stroke).
    ``open_clearance``: the fingers open this much wider than the object on each side."""

    min_width: float = 0.0
    max_width: float = 0.085
    pad_width: float = 0.025  # along G's x
    pad_depth: float = 0.035  # along G's z
    finger_thickness: float = 0.012  # along G's y
    palm_depth: float = 0.04
    palm_width: float = 0.05  # along G's x
    open_clearance: float = 0.003

    def __post_init__(self):
        if not 0 <= self.min_width < self.max_width:
            raise ValueError(f"need 0 <= min_width < max_width, got {self.min_width}, {self.max_width}")
        for name in ("pad_width", "pad_depth", "finger_thickness", "palm_depth", "palm_width"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive metres, got {getattr(self, name)}")

    @classmethod
    def from_robot_config(cls, robot_config) -> "GripperGeometry":
        """Take what a ``drake_twin.sim.robot.RobotConfig`` provides (duck-typed:
        ``min_gripper_width``, ``max_gripper_width``, ``pad_width``, ``pad_depth``,
        ``finger_thickness``); the rest keep their defaults."""
        names = {"min_gripper_width": "min_width", "max_gripper_width": "max_width", "pad_width": "pad_width",
                 "pad_depth": "pad_depth", "finger_thickness": "finger_thickness"}
        values = {ours: float(getattr(robot_config, theirs)) for theirs, ours in names.items()
                  if getattr(robot_config, theirs, None) is not None}
        pad = getattr(robot_config, "pad", None)  # drake_twin.sim.robot.PadGeometry
        if pad is not None:
            values.update(pad_width=float(pad.width), pad_depth=float(pad.depth), finger_thickness=float(pad.thickness))
        return cls(**values)


@dataclass(frozen=True)
class GraspConfig:
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    num_samples: int = 300
    pairs_per_sample: int = 2
    friction_angle_deg: float = 20.0
    normal_neighbours: int = 16
    voxel_size: float = 0.003
    mirror_completion: bool = True
    box_completion: bool = True  # no pair on the seen surface: try the footprint rectangle's sides
    approach_angles_deg: tuple[float, ...] = (0.0, -30.0, 30.0, -60.0, 60.0)
    max_approach_from_vertical_deg: float = 95.0
    # Grasp centre moved back along -z by these metres. 0.02 (within the Kinova pads'
    # 44 mm depth / 2, models/kinova_gen3_lite/robot.yaml; 2.5 mm past this default
    # geometry's conservative 35 mm pads, which measured too few grasps) is for objects about as
    # wide as the pads are deep: a cylinder lying on its side (the blue cup, r ~ 34 mm)
    # held across its diameter from above has its top r - pad_depth / 2 ~ 17 mm above the
    # pads' middle, inside the palm box, unless the centre moves up towards the top; such a
    # centre is also the only one within the instance filter's tau of the (top) surface.
    depth_offsets: tuple[float, ...] = (0.0, 0.01, 0.02)
    max_collision_points: int = 2  # noise tolerance: this many scene points may lie in the boxes
    clearance_margin: float = 0.01
    scene_radius: float = 0.15  # scene points farther than this from the object are not checked
    scene_voxel: float = 0.004
    table_clearance: float = 0.003
    weight_antipodal: float = 0.35
    weight_vertical: float = 0.3
    weight_clearance: float = 0.15
    weight_centring: float = 0.2

    def __post_init__(self):
        if self.num_samples < 1 or self.pairs_per_sample < 1 or self.normal_neighbours < 3:
            raise ValueError("num_samples, pairs_per_sample must be >= 1 and normal_neighbours >= 3")
        if not 0 < self.friction_angle_deg < 90:
            raise ValueError(f"friction_angle_deg must be in (0, 90), got {self.friction_angle_deg}")
        if not self.approach_angles_deg or not self.depth_offsets:
            raise ValueError("approach_angles_deg and depth_offsets need at least one value")


@dataclass
class GraspSet:
    """M grasps. X_WG (M, 4, 4) tool poses (see module docstring); width (M,) metres
    between the contacts; score (M,) in [0, 1]; contacts_W (M, 2, 3), the first on G's -y
    side; observed_pair (M,) bool (both contacts seen); components: name -> (M,) score terms."""

    X_WG: np.ndarray
    width: np.ndarray
    score: np.ndarray
    contacts_W: np.ndarray
    observed_pair: np.ndarray
    components: dict[str, np.ndarray] = field(default_factory=dict)
    normals_W: np.ndarray | None = None  # (M, 2, 3) outward surface normals at the contacts

    def __len__(self) -> int:
        return len(self.score)

    @property
    def centres_W(self) -> np.ndarray:
        """x(g) (M, 3): the grasp centres between the pads."""
        return self.X_WG[:, :3, 3]

    def select(self, index) -> "GraspSet":
        return GraspSet(self.X_WG[index], self.width[index], self.score[index], self.contacts_W[index],
                        self.observed_pair[index], {k: v[index] for k, v in self.components.items()},
                        None if self.normals_W is None else self.normals_W[index])

    def ranked(self) -> "GraspSet":
        return self.select(np.argsort(-self.score, kind="stable"))

    @classmethod
    def empty(cls) -> "GraspSet":
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)), np.zeros(0, bool))


def estimate_normals(p: np.ndarray, k: int, p_view: np.ndarray | None) -> np.ndarray:
    """Unit normals (N, 3) of ``p (N, 3)`` by PCA over ``k`` neighbours, turned towards
    ``p_view`` (a viewpoint) or, without one, away from the cloud's centroid."""
    from scipy.spatial import cKDTree

    k = min(k, len(p))
    _, idx = cKDTree(p).query(p, k=k)
    nb = p[idx] - p[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    normals = np.linalg.eigh(cov)[1][:, :, 0]
    ref = (np.asarray(p_view, dtype=float) - p) if p_view is not None else (p - p.mean(axis=0))
    normals[np.einsum("ij,ij->i", normals, ref) < 0] *= -1
    return normals


def gripper_boxes(width_open: np.ndarray, g: GripperGeometry) -> np.ndarray:
    """Box (lo, hi) corners in G for each grasp: (M, 3 boxes [left finger, right finger,
    palm], 2, 3). The fingers' inner faces are at y = ±width_open / 2."""
    w = np.asarray(width_open, dtype=float).reshape(-1)
    m = len(w)
    hx, hz, t = g.pad_width / 2, g.pad_depth / 2, g.finger_thickness
    boxes = np.zeros((m, 3, 2, 3))
    boxes[:, 0, 0] = np.column_stack([np.full(m, -hx), w / 2, np.full(m, -hz)])
    boxes[:, 0, 1] = np.column_stack([np.full(m, hx), w / 2 + t, np.full(m, hz)])
    boxes[:, 1, 0] = np.column_stack([np.full(m, -hx), -w / 2 - t, np.full(m, -hz)])
    boxes[:, 1, 1] = np.column_stack([np.full(m, hx), -w / 2, np.full(m, hz)])
    boxes[:, 2, 0] = np.column_stack([np.full(m, -g.palm_width / 2), -w / 2 - t, np.full(m, -hz - g.palm_depth)])
    boxes[:, 2, 1] = np.column_stack([np.full(m, g.palm_width / 2), w / 2 + t, np.full(m, -hz)])
    return boxes


def points_in_gripper(X_WG: np.ndarray, width_open: np.ndarray, p_W: np.ndarray, g: GripperGeometry, *,
                      margin: float = 0.0, chunk: int = 64) -> np.ndarray:
    """Number of points ``p_W (N, 3)`` inside each grasp's gripper boxes, grown by
    ``margin`` metres: (M,) int. ``X_WG (M, 4, 4)``, ``width_open (M,)``."""
    X_WG = np.asarray(X_WG, dtype=float).reshape(-1, 4, 4)
    boxes = gripper_boxes(width_open, g)
    boxes[:, :, 0] -= margin
    boxes[:, :, 1] += margin
    counts = np.zeros(len(X_WG), dtype=np.int64)
    p_W = np.asarray(p_W, dtype=float).reshape(-1, 3)
    if len(p_W) == 0 or len(X_WG) == 0:
        return counts
    reach = np.linalg.norm(np.abs(boxes).max(axis=(1, 2)), axis=1)  # (M,) bounding radius in G
    t_all = X_WG[:, :3, 3]
    order = np.lexsort(np.floor(t_all / 0.02).T)  # spatially coherent chunks: few points each
    for s in range(0, len(order), chunk):
        sel = order[s:s + chunk]
        R, t = X_WG[sel, :3, :3], t_all[sel]
        lo, hi = (t - reach[sel, None]).min(axis=0), (t + reach[sel, None]).max(axis=0)
        p = p_W[np.all((p_W >= lo) & (p_W <= hi), axis=1)]
        if len(p) == 0:
            continue
        p_G = np.einsum("mji,mnj->mni", R, p[None, :, :] - t[:, None, :])  # R^T (p - t)
        b = boxes[sel]
        inside = np.zeros(p_G.shape[:2], dtype=bool)
        for k in range(3):
            inside |= np.all((p_G >= b[:, k, None, 0]) & (p_G <= b[:, k, None, 1]), axis=2)
        counts[sel] = inside.sum(axis=1)
    return counts


def boxes_below_plane(X_WG: np.ndarray, width_open: np.ndarray, g: GripperGeometry, normal_W: np.ndarray,
                      offset: float, clearance: float = 0.0) -> np.ndarray:
    """(M,) bool: some corner of a gripper box lies less than ``clearance`` metres above
    the plane ``normal_W . p + offset = 0`` (the table): the gripper would hit it."""
    boxes = gripper_boxes(width_open, g)  # (M, 3, 2, 3)
    corners = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)
    c_G = boxes[:, :, corners, [0, 1, 2]]  # (M, 3, 8, 3)
    c_W = np.einsum("mij,mbkj->mbki", X_WG[:, :3, :3], c_G) + X_WG[:, None, None, :3, 3]
    height = c_W @ np.asarray(normal_W, dtype=float) + offset
    return (height < clearance).reshape(len(X_WG), -1).any(axis=1)


def _frames(axis: np.ndarray, up: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotations R_WG (P, A, 3, 3): y = closing ``axis`` (P, 3), z = approach rotated by
    ``angles`` (A,) about y from the most top-down direction (-up projected)."""
    down = -up / np.linalg.norm(up)
    u = down - (axis @ down)[:, None] * axis
    degenerate = np.linalg.norm(u, axis=1) < 1e-6  # closing axis vertical: any horizontal approach
    fallback = np.cross(axis, np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    u = np.where(degenerate[:, None], fallback, u)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    c, s = np.cos(angles)[None, :, None], np.sin(angles)[None, :, None]
    z = c * u[:, None] + s * v[:, None]
    y = np.broadcast_to(axis[:, None], z.shape)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _antipodal_pairs(p_obj, n_obj, partners, partner_n, observed, first, g, cos_mu: float, per_sample: int):
    """``(i, j, quality)`` arrays: for each first contact ``p_obj[i]`` the best
    ``per_sample`` partners ``partners[j]`` within the gripper's width whose normals
    both lie inside the friction cone of the line between them (unseen partners x 0.7)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(partners)
    pairs_i, pairs_j, pair_q = [], [], []
    for i, nbrs in zip(first, tree.query_ball_point(p_obj[first], g.max_width)):
        j = np.asarray(nbrs, dtype=int)
        d = partners[j] - p_obj[i]
        dist = np.linalg.norm(d, axis=1)
        ok = (dist >= max(g.min_width, 1e-4)) & (dist <= g.max_width - 2 * g.open_clearance + 1e-9)
        j, d, dist = j[ok], d[ok], dist[ok]
        a = d / dist[:, None]
        c_i = -(a @ n_obj[i])  # the inward normal at i points along the line i -> j
        c_j = np.einsum("ij,ij->i", a, partner_n[j])  # j's outward normal along +line
        good = (c_i >= cos_mu) & (c_j >= cos_mu)
        if not good.any():
            continue
        quality = np.minimum(c_i, c_j)[good] * np.where(observed[j[good]], 1.0, 0.7)
        best = np.argsort(-quality)[:per_sample]
        pairs_i += [i] * len(best)
        pairs_j += list(j[good][best])
        pair_q += list(quality[best])
    return np.asarray(pairs_i, dtype=int), np.asarray(pairs_j, dtype=int), np.asarray(pair_q, dtype=float)


def box_side_points(p_W: np.ndarray, up_W: np.ndarray, *, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(M, 3)`` and outward unit normals ``(M, 3)`` on the four vertical faces of
    the minimum-area rectangle around the cloud's footprint (seen along ``up_W``),
    between its lowest and highest points (``spacing`` m apart, 5 mm in from the ends)."""
    import cv2

    up = np.asarray(up_W, dtype=float) / np.linalg.norm(up_W)
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    uv = np.column_stack([p_W @ e1, p_W @ e2]).astype(np.float32)
    corners = cv2.boxPoints(cv2.minAreaRect(uv)).astype(float)
    h = p_W @ up
    heights = np.arange(h.min() + 0.005, h.max() - 0.005 + 1e-9, spacing)
    if len(heights) == 0:
        heights = np.array([0.5 * (h.min() + h.max())])
    centre = corners.mean(axis=0)
    pts, normals = [], []
    for a, b in zip(corners, np.roll(corners, -1, axis=0)):
        edge = b - a
        length = float(np.linalg.norm(edge))
        if length < 1e-6:
            continue
        t = np.arange(0.005, length - 0.005 + 1e-9, spacing) / length
        n = np.array([edge[1], -edge[0]]) / length
        if n @ (0.5 * (a + b) - centre) < 0:
            n = -n
        q = a + np.outer(t, edge)
        for z in heights:
            pts.append(np.outer(q[:, 0], e1) + np.outer(q[:, 1], e2) + z * up)
            normals.append(np.tile(n[0] * e1 + n[1] * e2, (len(q), 1)))
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.vstack(pts), np.vstack(normals)


def sample_antipodal_grasps(p_obj_W: np.ndarray, p_scene_W: np.ndarray, config: GraspConfig | None = None, *,
                            rng: np.random.Generator, up_W=(0.0, 0.0, 1.0), p_WCamera: np.ndarray | None = None,
                            centre_W: np.ndarray | None = None,
                            table: tuple[np.ndarray, float] | None = None) -> GraspSet:
    """Collision-free antipodal grasps on the object cloud ``p_obj_W (N, 3)``, checked
    against ``p_scene_W (S, 3)`` (the whole observed scene, table included), ranked by
    score. ``centre_W``: the object's centre for mirroring and centring (default: the
    middle of its horizontal bounding box). ``table``: ``(normal_W, offset)`` of the
    table plane; when given, the table is checked analytically (no box corner below
    ``table_clearance``) and scene points within ``table_clearance`` of it are dropped
    (they are the table). Returns a possibly empty :class:`GraspSet`."""
    from scipy.spatial import cKDTree

    from drake_twin.perception.cloud import Cloud, voxel_downsample

    cfg = config or GraspConfig()
    g = cfg.gripper
    p_obj = np.asarray(p_obj_W, dtype=float).reshape(-1, 3)
    if len(p_obj) < cfg.normal_neighbours:
        raise PerceptionError(f"grasp sampling needs at least {cfg.normal_neighbours} object points, got {len(p_obj)}")
    up = np.asarray(up_W, dtype=float) / np.linalg.norm(up_W)
    p_obj = voxel_downsample(Cloud(p_obj, None, np.zeros((len(p_obj), 2), int)), cfg.voxel_size).p_W
    n_obj = estimate_normals(p_obj, cfg.normal_neighbours, p_WCamera)
    h = p_obj @ up
    if centre_W is None:
        flat = p_obj - np.outer(h, up)
        centre = 0.5 * (flat.min(axis=0) + flat.max(axis=0)) + up * 0.5 * (h.min() + h.max())
    else:
        centre = np.asarray(centre_W, dtype=float)
    partners, partner_n, observed = p_obj, n_obj, np.ones(len(p_obj), bool)
    if cfg.mirror_completion:
        c_flat = centre - (centre @ up) * up
        p_mir = 2 * c_flat - p_obj + 2 * np.outer(h, up)  # point reflection in the horizontal plane
        n_mir = -n_obj + 2 * np.outer(n_obj @ up, up)
        partners = np.vstack([p_obj, p_mir])
        partner_n = np.vstack([n_obj, n_mir])
        observed = np.r_[observed, np.zeros(len(p_mir), bool)]
    cos_mu = np.cos(np.radians(cfg.friction_angle_deg))
    side = 1.0 - np.abs(n_obj @ up)
    first = rng.choice(len(p_obj), size=min(cfg.num_samples, len(p_obj)), replace=False,
                       p=(side + 0.05) / (side + 0.05).sum())
    pi, pj, quality = _antipodal_pairs(p_obj, n_obj, partners, partner_n, observed, first, g, cos_mu, cfg.pairs_per_sample)
    if not len(pi) and cfg.box_completion:
        # an object seen end-on shows no side that faces another across the gripper: the
        # vertical faces of its footprint's minimum-area rectangle stand in for the hidden ones
        p_box, n_box = box_side_points(p_obj, up, spacing=2 * cfg.voxel_size)
        k = len(p_obj)
        p_obj, n_obj = np.vstack([p_obj, p_box]), np.vstack([n_obj, n_box])
        partners, partner_n = np.vstack([partners, p_box]), np.vstack([partner_n, n_box])
        observed = np.r_[observed, np.zeros(len(p_box), bool)]
        first = k + rng.choice(len(p_box), size=min(cfg.num_samples, len(p_box)), replace=False)
        pi, pj, quality = _antipodal_pairs(p_obj, n_obj, partners, partner_n, observed, first, g, cos_mu,
                                           cfg.pairs_per_sample)
        log.info("antipodal sampler: no pair on the seen surface; %d pairs on the footprint box's sides", len(pi))
    if not len(pi):
        log.info("antipodal sampler: no antipodal pair among %d samples", len(first))
        return GraspSet.empty()
    c1, c2 = p_obj[pi], partners[pj]
    axis = (c2 - c1) / np.linalg.norm(c2 - c1, axis=1, keepdims=True)
    R = _frames(axis, up, np.radians(np.asarray(cfg.approach_angles_deg)))  # (P, A, 3, 3)
    P, A = R.shape[:2]
    offsets = np.asarray(cfg.depth_offsets, dtype=float)
    mid = 0.5 * (c1 + c2)
    R_all = np.repeat(R[:, :, None], len(offsets), axis=2).reshape(-1, 3, 3)
    z_all = R_all[:, :, 2]
    idx = np.repeat(np.arange(P), A * len(offsets))
    X = np.tile(np.eye(4), (len(R_all), 1, 1))
    X[:, :3, :3] = R_all
    X[:, :3, 3] = mid[idx] - np.tile(offsets, P * A)[:, None] * z_all
    vertical = z_all @ -up  # cos of the approach from straight down
    keep = vertical >= np.cos(np.radians(cfg.max_approach_from_vertical_deg))
    X, idx, vertical = X[keep], idx[keep], vertical[keep]
    width = np.linalg.norm(c2 - c1, axis=1)[idx]
    width_open = np.minimum(width + 2 * g.open_clearance, g.max_width)
    scene = np.asarray(p_scene_W, dtype=float).reshape(-1, 3)
    near = np.linalg.norm(scene - centre, axis=1) < cfg.scene_radius + np.linalg.norm(p_obj - centre, axis=1).max()
    scene = scene[near]
    if table is not None:
        scene = scene[scene @ np.asarray(table[0], dtype=float) + table[1] > cfg.table_clearance]
    if len(scene):
        scene = voxel_downsample(Cloud(scene, None, np.zeros((len(scene), 2), int)), cfg.scene_voxel).p_W
    obstacles = np.vstack([scene, partners[~observed]]) if cfg.mirror_completion else scene
    hits = points_in_gripper(X, width_open, obstacles, g)
    free = hits <= cfg.max_collision_points
    if table is not None:
        free &= ~boxes_below_plane(X, width_open, g, table[0], table[1], cfg.table_clearance)
    X, idx, vertical, width, width_open = X[free], idx[free], vertical[free], width[free], width_open[free]
    if len(X) == 0:
        log.info("antipodal sampler: all %d candidates collide with the scene", len(hits))
        return GraspSet.empty()
    near_hits = points_in_gripper(X, width_open, scene, g, margin=cfg.clearance_margin)
    clearance = np.exp(-near_hits / 10.0)
    extent = max(float(np.linalg.norm(p_obj - centre, axis=1).max()), 1e-3)
    centring = np.clip(1.0 - np.linalg.norm(X[:, :3, 3] - centre, axis=1) / extent, 0.0, 1.0)
    antipodal = np.clip((quality[idx] - cos_mu) / (1.0 - cos_mu), 0.0, 1.0)
    vert = np.clip(vertical, 0.0, 1.0)
    score = (cfg.weight_antipodal * antipodal + cfg.weight_vertical * vert + cfg.weight_clearance * clearance
             + cfg.weight_centring * centring) / (cfg.weight_antipodal + cfg.weight_vertical
                                                 + cfg.weight_clearance + cfg.weight_centring)
    grasps = GraspSet(X, width, score, np.stack([c1[idx], c2[idx]], axis=1), observed[pj][idx],
                      {"antipodal": antipodal, "vertical": vert, "clearance": clearance, "centring": centring},
                      np.stack([n_obj[pi][idx], partner_n[pj][idx]], axis=1))
    log.info("antipodal sampler: %d pairs, %d candidates, %d collision-free", P, len(hits), len(grasps))
    return grasps.ranked()


def grasp_distances(grasps: GraspSet, p_obj_W: np.ndarray) -> np.ndarray:
    """d(g) = min over p in P_obj of ||x(g) - p|| (M,), metres (KD-tree)."""
    from scipy.spatial import cKDTree

    p = np.asarray(p_obj_W, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        raise PerceptionError("instance filter: the object cloud is empty")
    if len(grasps) == 0:
        return np.zeros(0)
    return cKDTree(p).query(grasps.centres_W, k=1)[0]


def instance_filter(grasps: GraspSet, p_obj_W: np.ndarray, tau: float, *, top_k: int = 1000) -> GraspSet:
    """The paper's filter: the ``top_k`` grasps by score, then those with
    d(g) <= ``tau`` metres (grasp centre near the manipulated object's cloud), ranked."""
    if not tau >= 0 or top_k < 1:
        raise PlanningError(f"instance filter needs tau >= 0 m and top_k >= 1, got tau={tau}, top_k={top_k}")
    top = grasps.ranked().select(slice(0, top_k))
    return top.select(grasp_distances(top, p_obj_W) <= tau)
