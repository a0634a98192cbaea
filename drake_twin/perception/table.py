"""Table plane and the clusters above it (steps 2-3 of :mod:`drake_twin.perception.segment`).

:func:`fit_table_plane` is a RANSAC plane whose hypotheses may be restricted to a tilt
from ``up_W``, refined by least squares on its inliers; :func:`cluster_points` links
voxel means closer than a distance (connected components); :func:`cluster_with_attachment`
clusters the points clear of the table's depth noise and lets the lower ones join the
nearest cluster (an object's bottom rim).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from drake_twin.perception.cloud import PerceptionError

if TYPE_CHECKING:
    from drake_twin.perception.segment import SegmenterConfig

__all__ = ["TablePlane", "fit_table_plane", "cluster_points", "cluster_with_attachment"]


@dataclass(frozen=True)
class TablePlane:
    """Plane ``normal_W . p_W + offset = 0``; ``normal_W`` points to the side objects are on."""

    normal_W: np.ndarray
    offset: float
    inlier_fraction: float

    def height(self, p_W: np.ndarray) -> np.ndarray:
        """Signed distance (metres) of ``p_W (N, 3)`` above the plane."""
        return np.asarray(p_W, dtype=float).reshape(-1, 3) @ self.normal_W + self.offset


def fit_table_plane(p_W: np.ndarray, *, distance: float, iterations: int, rng: np.random.Generator,
                    up_W: np.ndarray | None = (0.0, 0.0, 1.0), max_tilt_deg: float = 20.0,
                    p_WCamera: np.ndarray | None = None) -> TablePlane:
    """RANSAC plane through ``p_W (N, 3)`` with the most inliers within ``distance``.
    With ``up_W`` only planes within ``max_tilt_deg`` of it count, and the normal
    points along ``up_W``; otherwise it points towards ``p_WCamera`` when given."""
    p = np.asarray(p_W, dtype=float).reshape(-1, 3)
    if len(p) < 3:
        raise PerceptionError(f"table plane: need at least 3 points, got {len(p)}")
    idx = rng.integers(0, len(p), size=(iterations, 3))
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n[ok] /= norm[ok, None]
    if up_W is not None:
        up = np.asarray(up_W, dtype=float) / np.linalg.norm(up_W)
        ok &= np.abs(n @ up) >= np.cos(np.radians(max_tilt_deg))
    if not ok.any():
        raise PerceptionError(f"table plane: no plane within {max_tilt_deg} deg of up_W {up_W} among {iterations} "
                              "RANSAC hypotheses; is X_WC right (camera pose in world)?")
    n, d = n[ok], -np.einsum("ij,ij->i", n[ok], a[ok])
    best_count, best = -1, 0
    for start in range(0, len(n), 64):  # chunks keep memory at 64 x N
        counts = (np.abs(p @ n[start:start + 64].T + d[start:start + 64]) < distance).sum(axis=0)
        j = int(np.argmax(counts))
        if counts[j] > best_count:
            best_count, best = int(counts[j]), start + j
    normal, offset = n[best], d[best]
    for _ in range(2):  # least-squares refit on the inliers
        inliers = p[np.abs(p @ normal + offset) < distance]
        centre = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
        offset = -float(normal @ centre)
    if up_W is not None:
        flip = normal @ up < 0
    elif p_WCamera is not None:
        flip = normal @ np.asarray(p_WCamera, dtype=float) + offset < 0
    else:
        flip = False
    if flip:
        normal, offset = -normal, -offset
    if up_W is not None and np.degrees(np.arccos(np.clip(normal @ up, -1, 1))) > max_tilt_deg:
        raise PerceptionError(f"table plane: refined normal {normal.round(3).tolist()} is more than {max_tilt_deg} deg from up_W")
    fraction = float(np.mean(np.abs(p @ normal + offset) < distance))
    return TablePlane(normal_W=normal, offset=float(offset), inlier_fraction=fraction)


def cluster_points(p_W: np.ndarray, voxel: float, distance: float | None = None) -> tuple[np.ndarray, int]:
    """Euclidean clusters of ``p_W (N, 3)``: points are reduced to their ``voxel``
    means, means closer than ``distance`` (default ``1.5 * voxel``) are linked, and
    each point takes the connected component of its voxel.
    Returns ``(labels (N,) int, number of components)``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    p = np.asarray(p_W, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64), 0
    keys = np.floor(p / voxel).astype(np.int64)
    _, point_voxel, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    point_voxel = point_voxel.reshape(-1)
    means = np.zeros((len(counts), 3))
    np.add.at(means, point_voxel, p)
    means /= counts[:, None]
    pairs = cKDTree(means).query_pairs(distance or 1.5 * voxel, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(means),) * 2)
    count, voxel_label = connected_components(graph, directed=False)
    return voxel_label[point_voxel], int(count)


def cluster_with_attachment(p_W: np.ndarray, height: np.ndarray, config: SegmenterConfig) -> np.ndarray:
    """Cluster labels (N,) int, -1 = none. Clusters are found among the points at
    least ``core_height`` above the table (clear of the table's depth noise); those
    of ``min_cluster_voxels`` or more keep, and lower points join the cluster of the
    nearest core point within ``attach_distance`` (an object's bottom rim)."""
    from scipy.spatial import cKDTree

    labels = np.full(len(p_W), -1, dtype=np.int64)
    core = np.flatnonzero(height >= config.core_height)
    if len(core) == 0:
        return labels
    core_labels, count = cluster_points(p_W[core], config.cluster_voxel, config.cluster_distance)
    keys = np.floor(p_W[core] / config.cluster_voxel).astype(np.int64)
    voxel_ids = np.unique(np.column_stack([core_labels, keys]), axis=0)[:, 0]
    big = np.bincount(voxel_ids, minlength=count) >= config.min_cluster_voxels
    renumber = np.full(count, -1)
    renumber[big] = np.arange(int(big.sum()))
    labels[core] = renumber[core_labels]
    seeds = core[labels[core] >= 0]
    low = np.flatnonzero(height < config.core_height)
    if len(seeds) and len(low):
        dist, j = cKDTree(p_W[seeds]).query(p_W[low], distance_upper_bound=config.attach_distance)
        hit = np.isfinite(dist)
        labels[low[hit]] = labels[seeds[j[hit]]]
    return labels
