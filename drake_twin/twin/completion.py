"""Symmetry completion of a partial cloud into a closed mesh (used by :mod:`fit`).

Works in the table frame T (z up from the table plane). The observed points give,
per ``voxel`` cell of the table, the height of the top surface. The footprint is
mirrored about the best vertical symmetry plane (yaw searched in 3° steps, offset
in voxel steps, kept when the mirrored footprint overlaps the observed one by an
IoU >= ``min_iou``): this fills the far side that the camera does not see.
Each column is then filled from the table (the unseen bottom) up to its top and
the voxel solid is meshed by marching cubes and lightly smoothed.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh
from scipy import ndimage

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import make_transform, rotation_from_axis_angle

__all__ = ["completed_mesh"]

log = logging.getLogger(__name__)


def _heightmap(xy: np.ndarray, z: np.ndarray, voxel: float):
    lo = xy.min(axis=0) - 4 * voxel
    ij = np.floor((xy - lo) / voxel).astype(int)
    shape = tuple(ij.max(axis=0) + 5)
    top = np.full(shape, -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), z)
    occupied = ndimage.binary_closing(np.isfinite(top), iterations=2)
    occupied = ndimage.binary_fill_holes(occupied)
    # Fill the heights of closed-in cells from their nearest observed cell.
    _, nearest = ndimage.distance_transform_edt(~np.isfinite(top), return_indices=True)
    top = np.where(np.isfinite(top), top, top[nearest[0], nearest[1]])
    return lo, np.where(occupied, top, -np.inf)


def _mirror(xy: np.ndarray, z: np.ndarray, voxel: float, min_iou: float):
    """Points reflected about the best vertical plane, or None when no plane fits."""
    lo, top = _heightmap(xy, z, voxel)
    mask = np.isfinite(top)
    cells = np.argwhere(mask)
    centres = lo + (cells + 0.5) * voxel
    centroid = centres.mean(axis=0)
    best = (0.0, None)
    for yaw in np.deg2rad(np.arange(0.0, 180.0, 3.0)):
        n = np.array([np.cos(yaw), np.sin(yaw)])
        for offset in np.arange(-10, 11) * voxel:
            d = (centres - centroid) @ n - offset
            mirrored = centres - 2 * d[:, None] * n
            ij = np.floor((mirrored - lo) / voxel).astype(int)
            inside = np.all((ij >= 0) & (ij < mask.shape), axis=1)
            hits = mask[ij[inside, 0], ij[inside, 1]].sum()
            iou = hits / (2 * len(cells) - hits)
            if iou > best[0]:
                best = (iou, (n, offset))
    if best[0] < min_iou:
        log.info("completion: no vertical symmetry plane (best IoU %.2f < %.2f)", best[0], min_iou)
        return None
    n, offset = best[1]
    d = (xy - centroid) @ n - offset
    log.info("completion: mirrored about a vertical plane (IoU %.2f)", best[0])
    return xy - 2 * d[:, None] * n


def completed_mesh(p_TP: np.ndarray, *, voxel: float = 0.003, min_iou: float = 0.6, smooth: int = 5):
    """Closed mesh of the object whose visible surface is ``p_TP (N, 3)`` (table frame).

    Returns ``(mesh in O, X_TO, residual_rms)``: O is at the footprint's centre on the
    table, x along its principal axis; the RMS is of the cloud to the mesh surface.
    ``mesh.metadata['mirrored']`` says whether a symmetry plane was used.
    The residual is to the nearest mesh vertex (no rtree needed).
    """
    xy, z = p_TP[:, :2], np.maximum(p_TP[:, 2], 0.0)
    mirrored = _mirror(xy, z, voxel, min_iou)
    if mirrored is not None:
        xy, z = np.vstack([xy, mirrored]), np.concatenate([z, z])
    lo, top = _heightmap(xy, z, voxel)
    if not np.isfinite(top).any():
        raise DrakeTwinError("completion: empty footprint")
    levels = (np.arange(int(np.ceil(np.nanmax(top[np.isfinite(top)]) / voxel)) + 1) + 0.5) * voxel
    solid = levels[None, None, :] <= top[:, :, None]
    solid = np.pad(solid, 1)
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(solid.astype(np.float32), level=0.5)
    # Index (i, j, k) of the padded grid has its cell centre at lo + (i - 1 + 0.5) voxel in
    # x, y and (k - 1 + 0.5) voxel in z; the 0.5 iso-surface lies on the cell faces.
    verts = (verts - 0.5) * voxel
    verts[:, :2] += lo
    verts[:, 2] = np.maximum(verts[:, 2], 0.0)
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)
    if smooth:
        trimesh.smoothing.filter_taubin(mesh, iterations=smooth)
        mesh.vertices[:, 2] = np.maximum(mesh.vertices[:, 2], 0.0)
    if not mesh.is_watertight:
        raise DrakeTwinError("completion: marching cubes gave a mesh that is not watertight")
    if mesh.volume < 0:
        mesh.invert()
    foot = mesh.vertices[:, :2]
    centre = (foot.min(axis=0) + foot.max(axis=0)) / 2
    evals, evecs = np.linalg.eigh(np.cov((foot - centre).T))
    yaw = float(np.arctan2(evecs[1, -1], evecs[0, -1]))
    X_TO = make_transform(rotation_from_axis_angle([0, 0, 1], yaw), [centre[0], centre[1], 0.0])
    mesh.apply_transform(np.linalg.inv(X_TO))
    mesh.metadata["mirrored"] = mirrored is not None
    p_O = (p_TP - X_TO[:3, 3]) @ X_TO[:3, :3]
    from scipy.spatial import cKDTree

    # Distance to the nearest vertex: vertices are about a voxel apart, so this
    # overstates the distance to the surface by at most ~voxel / 2.
    distance, _ = cKDTree(mesh.vertices).query(p_O)
    return mesh, X_TO, float(np.sqrt(np.mean(distance ** 2)))
