"""Registration building blocks: bounding-box scale, FPFH + RANSAC, point-to-plane ICP.

open3d's RANSAC draws from open3d's own process-wide generator; it is seeded from the
caller's ``rng`` right before every call, which is the only handle open3d offers.

RANSAC, ICP and ICP's evaluation run on one open3d thread (:func:`_one_thread`). On
several, RANSAC's threads draw from the seeded generator in an order that changes from
call to call (the same inputs and seed: poses 1 mm apart, Table I's free foam brick),
and ICP's sums over correspondences are TBB parallel reductions whose order changes too
(poses ~1e-14 apart, which a near-tie further on can turn into another result: Table I's
held mug, trial 3, chose another start in one of four identical runs). On one thread a
seed gives one result; RANSAC took no longer, ICP 2 % of the alignment more (A/B in
one process, 4 Table I rows x 6 runs each).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from drake_twin.twin.align.types import AlignConfig

__all__ = ["Registration", "TargetCloud", "register", "evaluate", "bbox_scale_ratio", "sorted_extents", "auto_voxel"]


def _principal_extents(p: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """2–98 % percentile extents of ``p (N, 3)`` along the columns of ``axes``."""
    coords = (p - p.mean(axis=0)) @ axes
    lo, hi = np.percentile(coords, [2.0, 98.0], axis=0)
    return hi - lo


def _pca_axes(p: np.ndarray) -> np.ndarray:
    _, _, Vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    return Vt.T


def bbox_scale_ratio(p_source: np.ndarray, p_target: np.ndarray) -> float:
    """Factor by which ``p_source`` must grow for its bounding box to match ``p_target``'s:
    the ratio of the diagonals of the two clouds' boxes along the target's principal
    axes (both partial clouds of the same view, so the axes match)."""
    axes = _pca_axes(p_target)
    return float(np.linalg.norm(_principal_extents(p_target, axes)) /
                 max(np.linalg.norm(_principal_extents(p_source, axes)), 1e-9))


def sorted_extents(p: np.ndarray) -> np.ndarray:
    """Principal extents of a cloud, largest first ``(3,)``."""
    return np.sort(_principal_extents(p, _pca_axes(p)))[::-1]


def auto_voxel(p_target: np.ndarray, config: AlignConfig) -> float:
    """Registration voxel (m): configured, or the cloud's largest extent / 25 in [2 mm, 1 cm]."""
    if config.voxel_size is not None:
        return config.voxel_size
    return float(np.clip(sorted_extents(p_target)[0] / 25.0, 0.002, 0.01))


@dataclass
class Registration:
    """``T_W (4, 4)``: world-frame motion of the source; quality at the ICP threshold."""

    T_W: np.ndarray
    rmse: float
    fitness: float


@contextlib.contextmanager
def _one_thread():
    """open3d limited to one CPU thread inside the block, its former limit restored after."""
    import open3d as o3d

    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def _cloud(p: np.ndarray, voxel: float, *, normals: bool = True):
    """``p`` downsampled to ``voxel``, with normals (the ICP target's and FPFH's need them;
    point-to-plane ICP and the evaluation do not read the source's)."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(p, dtype=float)))
    pcd = pcd.voxel_down_sample(voxel)
    if normals:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    return pcd


def _fpfh(pcd, voxel: float):
    import open3d as o3d

    return o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5.0 * voxel, max_nn=100))


def _icp(source, target, init: np.ndarray, threshold: float, config: AlignConfig):
    import open3d as o3d

    reg = o3d.pipelines.registration
    with _one_thread():  # a deterministic sum (module docstring)
        result = reg.registration_icp(source, target, threshold, init, reg.TransformationEstimationPointToPlane(),
                                      reg.ICPConvergenceCriteria(max_iteration=config.icp_iterations))
    return Registration(np.asarray(result.transformation).copy(), float(result.inlier_rmse), float(result.fitness))


class TargetCloud:
    """A registration target prepared once per voxel: downsampled with normals and, when
    RANSAC asks, FPFH features. An alignment registers ~25 model-side clouds onto one
    observed cloud; preparing it each time was a third of the registrations' normals
    (the same points give the same cloud, so the results do not change)."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=float)
        self._clouds: dict[float, object] = {}
        self._features: dict[float, object] = {}

    @classmethod
    def of(cls, p_target) -> "TargetCloud":
        """``p_target`` itself when prepared already, else a new one of its points."""
        return p_target if isinstance(p_target, cls) else cls(p_target)

    def cloud(self, voxel: float):
        if voxel not in self._clouds:
            self._clouds[voxel] = _cloud(self.points, voxel)
        return self._clouds[voxel]

    def features(self, voxel: float):
        if voxel not in self._features:
            self._features[voxel] = _fpfh(self.cloud(voxel), voxel)
        return self._features[voxel]


def register(p_source: np.ndarray, p_target, config: AlignConfig, rng: np.random.Generator, *,
             voxel: float, use_ransac: bool = True, include_identity: bool = True) -> list[Registration]:
    """Candidates moving ``p_source`` onto ``p_target`` (world frame; an ``(N, 3)`` array
    or a :class:`TargetCloud` reused across calls): point-to-plane ICP started from the
    FPFH + RANSAC estimate and, with ``include_identity``, from the current pose. The
    caller picks among them."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    prepared = TargetCloud.of(p_target)
    source, target = _cloud(p_source, voxel, normals=use_ransac), prepared.cloud(voxel)  # FPFH needs them
    threshold = config.icp_threshold if config.icp_threshold is not None else 2.0 * voxel
    starts = [np.eye(4)] if include_identity else []
    if use_ransac and len(source.points) >= 10 and len(target.points) >= 10:
        o3d.utility.random.seed(int(rng.integers(0, 2**31 - 1)))
        distance = 1.5 * voxel
        features = _fpfh(source, voxel), prepared.features(voxel)
        with _one_thread():  # threads draw from the seeded generator in a varying order
            ransac = reg.registration_ransac_based_on_feature_matching(
                source, target, *features, True, distance,
                reg.TransformationEstimationPointToPoint(False), 3,
                [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
                reg.RANSACConvergenceCriteria(config.ransac_iterations, config.ransac_confidence))
        starts.append(np.asarray(ransac.transformation).copy())
    return [_icp(source, target, init, threshold, config) for init in starts]


def evaluate(p_source: np.ndarray, p_target, threshold: float, voxel: float) -> tuple[float, float]:
    """``(rmse, fitness)`` of ``p_source`` against ``p_target`` (array or :class:`TargetCloud`) as they lie."""
    import open3d as o3d

    source, target = _cloud(p_source, voxel, normals=False), TargetCloud.of(p_target).cloud(voxel)
    with _one_thread():
        result = o3d.pipelines.registration.evaluate_registration(source, target, threshold, np.eye(4))
    return float(result.inlier_rmse), float(result.fitness)
