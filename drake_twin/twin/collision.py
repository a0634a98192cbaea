"""Convex collision geometry for twins.

Drake's hydroelastic contact cost grows with the collision mesh (NOTES-drake.md:
a 2,684-face hull took 1.7 s per rollout, 236 faces 0.33 s), so a twin collides
through its convex hull simplified to a face budget (a spread subset of the hull's
vertices, re-hulled, so the result stays convex and inside the true hull). For
non-convex objects (a basket, a mug handle) :func:`convex_collision` can
instead split the mesh into convex parts with CoACD (optional extra
``decomposition``: ``pip install 'drake_twin[decomposition]'``).
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from drake_twin.errors import AdapterUnavailableError, DrakeTwinError

__all__ = ["convex_collision", "simplified_hull"]

log = logging.getLogger(__name__)


def simplified_hull(mesh: trimesh.Trimesh, *, max_faces: int = 250) -> trimesh.Trimesh:
    """Convex hull of ``mesh`` with at most ``max_faces`` triangles (convex, watertight).

    Keeps ``K = max_faces // 2 + 2`` hull vertices chosen by farthest-point sampling
    (deterministic, starting from the vertex farthest from the centroid) and returns
    their hull; a triangulated convex polytope of K vertices has at most 2K - 4 faces,
    so the budget holds by construction. The result is inscribed in the true hull.
    Quadric decimation (open3d) gave the same volume (95-96 % of a sphere's or a
    torus' hull at 250 faces) but took 2.4 s on a 3k-face hull against ~20 ms here,
    and its vertices needed snapping back onto the hull anyway.
    """
    if max_faces < 4:
        raise DrakeTwinError(f"simplified_hull: max_faces must be >= 4 (a tetrahedron), got {max_faces}")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if len(vertices) < 4 or not np.all(np.isfinite(vertices)):
        raise DrakeTwinError(f"simplified_hull: need >= 4 finite vertices, got {len(vertices)}")
    hull = _hull(vertices)
    keep = max_faces // 2 + 2
    if len(hull.faces) > max_faces:
        hull = _hull(_farthest_points(np.asarray(hull.vertices), keep))
    hull.fix_normals()
    return hull


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    try:
        hull = trimesh.convex.convex_hull(points)
    except Exception as exc:  # qhull raises on flat input
        raise DrakeTwinError(f"simplified_hull: mesh has no 3-D convex hull (flat or degenerate): {exc}") from None
    if not hull.volume > 1e-15:
        raise DrakeTwinError("simplified_hull: mesh has no 3-D convex hull (flat or degenerate)")
    return hull


def _farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """``k`` of ``points (n, 3)`` spread by greedy farthest-point sampling. The first
    four span the largest simplex greedily (farthest from centroid, from that point,
    from their line, from their plane), so even k = 4 is never flat."""
    centred = points - points.mean(axis=0)
    chosen = [int(np.argmax(np.linalg.norm(centred, axis=1)))]
    chosen.append(int(np.argmax(np.linalg.norm(points - points[chosen[0]], axis=1))))
    axis = points[chosen[1]] - points[chosen[0]]
    rel = points - points[chosen[0]]
    chosen.append(int(np.argmax(np.linalg.norm(np.cross(rel, axis), axis=1))))
    normal = np.cross(axis, points[chosen[2]] - points[chosen[0]])
    chosen.append(int(np.argmax(np.abs(rel @ normal))))
    distance = np.min(np.linalg.norm(points[:, None, :] - points[chosen][None], axis=2), axis=1)
    for _ in range(min(k, len(points)) - len(chosen)):
        nxt = int(np.argmax(distance))
        chosen.append(nxt)
        distance = np.minimum(distance, np.linalg.norm(points - points[nxt], axis=1))
    return points[chosen[:k]]


def convex_collision(mesh: trimesh.Trimesh, *, max_faces: int = 250, decompose: bool = False,
                     threshold: float = 0.1, max_parts: int = 16) -> list[trimesh.Trimesh]:
    """Convex collision pieces for ``mesh`` (its frame, metres), each with at most
    ``max_faces`` faces.

    Default: one piece, the simplified hull. ``decompose=True``: CoACD convex
    decomposition at concavity ``threshold`` (0.05 fine .. 0.2 coarse; NOTES-drake.md:
    0.2 gave 9 parts in ~6 s for 5k faces) limited to ``max_parts``; each part is then
    simplified to the face budget.
    """
    if not decompose:
        return [simplified_hull(mesh, max_faces=max_faces)]
    try:
        import coacd
    except ImportError:
        raise AdapterUnavailableError(
            "convex decomposition needs the optional package 'coacd': "
            "pip install 'drake_twin[decomposition]' (or pip install coacd), "
            "or call convex_collision(..., decompose=False) for a single hull"
        ) from None
    if not 0 < threshold <= 1:
        raise DrakeTwinError(f"convex_collision: threshold must be in (0, 1], got {threshold}")
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
                            threshold=threshold, max_convex_hull=max_parts)
    log.info("convex_collision: CoACD split %d faces into %d parts", len(mesh.faces), len(parts))
    return [simplified_hull(trimesh.Trimesh(v, f), max_faces=max_faces) for v, f in parts]
