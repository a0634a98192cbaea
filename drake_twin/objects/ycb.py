"""YCB meshes from the real-data folder as library objects.

Two snapshots live in :func:`drake_twin.paths.data_dir` (see their SOURCE.txt):
``ycb_meshes_isaacgymenvs/<id>/textured.obj`` in CENTIMETRES, in the YCB-Video model
frame (centred; for the four objects here +z is up, the mug opens towards +z), and
``ycb_meshes_robotlocomotion/ycb/meshes/<id>_textured.{gltf,obj}`` in METRES, glTF
y-up (rotated here to z-up, which gives the google_16k resting frame of the .obj).

Each mesh is re-centred to the object frame convention (bottom-face centre of the
bounding box, +z up). Collision: the convex hull simplified to at most
:data:`MAX_HULL_FACES` faces (hydroelastic cost grows with the hull, NOTES-drake.md),
or, for sources in :data:`DECOMPOSE`, a CoACD convex decomposition when the optional
``coacd`` package is installed (``pip install coacd``); without it the hull is used
and a warning is logged.
"""

from __future__ import annotations

import logging
import pathlib

import numpy as np
import trimesh

from drake_twin.errors import ModelError, choices
from drake_twin.objects.shapes import ShapeMeshes
from drake_twin.paths import data_dir

__all__ = ["ycb_available", "ycb_source_files", "load_ycb", "load_ycb_visual", "MAX_HULL_FACES", "DECOMPOSE"]

_log = logging.getLogger(__name__)

MAX_HULL_FACES = 250
DECOMPOSE = frozenset({"isaacgymenvs/025_mug"})  # non-convex objects worth a decomposition

# dataset -> (folder under data_dir(), file pattern, metres per unit, R_OM rotating the mesh to z-up)
_R_Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_DATASETS = {
    "isaacgymenvs": ("ycb_meshes_isaacgymenvs", "{id}/textured.obj", 0.01, np.eye(3)),
    "robotlocomotion": ("ycb_meshes_robotlocomotion", "ycb/meshes/{id}_textured.gltf", 1.0, _R_Y_UP_TO_Z_UP),
}


def _parse(source: str) -> tuple[pathlib.Path, float, np.ndarray]:
    dataset, _, object_id = source.partition("/")
    if dataset not in _DATASETS or not object_id:
        raise ModelError(f"YCB source {source!r} must be '<dataset>/<object id>' with dataset one of {choices(_DATASETS)}")
    folder, pattern, scale, R = _DATASETS[dataset]
    return data_dir() / folder / pattern.format(id=object_id), scale, R


def ycb_available(source: str) -> bool:
    """Whether the mesh of ``source`` is present in the data folder."""
    return _parse(source)[0].is_file()


def ycb_source_files(source: str) -> list[pathlib.Path]:
    """The mesh file of ``source`` (for cache fingerprints). Raises when missing."""
    path = _parse(source)[0]
    if not path.is_file():
        raise ModelError(f"YCB mesh '{path}' is missing: the real-data folder {data_dir()} is absent or "
                         f"incomplete (set DRAKE_TWIN_DATA to the folder holding ycb_meshes_*)")
    return [path]


def load_ycb_visual(source: str) -> trimesh.Trimesh:
    """The visual mesh of ``source`` (with its texture) in frame O, in metres."""
    (path,) = ycb_source_files(source)
    _, scale, R = _parse(source)
    mesh = trimesh.load(path, force="mesh")
    X = np.eye(4)
    X[:3, :3] = scale * R
    mesh.apply_transform(X)
    lo, hi = mesh.bounds
    mesh.apply_translation(-np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]))
    return mesh


def load_ycb(source: str) -> ShapeMeshes:
    """Visual mesh (with its texture) and convex collision pieces of ``source``, in O."""
    mesh = load_ycb_visual(source)
    collision = None
    if source in DECOMPOSE:
        collision = _decompose(mesh, source)
    if collision is None:
        collision = [_simplified_hull(mesh.vertices)]
    return ShapeMeshes(mesh, collision)


def _simplified_hull(points: np.ndarray, max_faces: int = MAX_HULL_FACES) -> trimesh.Trimesh:
    """Convex hull with at most ``max_faces`` faces: the hull of a subset of the hull's
    vertices chosen by farthest-point sampling (stays inside the true hull, deviates
    from it by well under a millimetre for YCB-sized objects)."""
    hull = trimesh.convex.convex_hull(points)
    if len(hull.faces) <= max_faces:
        return hull
    vertices = hull.vertices
    n_keep = max_faces // 2 + 2  # a triangulated convex polytope has 2V - 4 faces
    while True:
        chosen = [int(np.argmax(vertices[:, 2]))]
        d = np.linalg.norm(vertices - vertices[chosen[0]], axis=1)
        for _ in range(n_keep - 1):
            chosen.append(int(np.argmax(d)))
            d = np.minimum(d, np.linalg.norm(vertices - vertices[chosen[-1]], axis=1))
        # keep the bounding-box extremes so the size and resting face are exact
        chosen += [int(i) for i in np.argmin(vertices, axis=0)] + [int(i) for i in np.argmax(vertices, axis=0)]
        reduced = trimesh.convex.convex_hull(vertices[sorted(set(chosen))])
        if len(reduced.faces) <= max_faces or n_keep < 8:
            return reduced
        n_keep -= 4


def _decompose(mesh: trimesh.Trimesh, source: str) -> list[trimesh.Trimesh] | None:
    try:
        import coacd
    except ImportError:
        _log.warning("coacd is not installed (pip install coacd): %s gets a single convex hull, "
                     "so its cavity is filled for contact", source)
        return None
    coacd.set_log_level("error")
    # Settings tuned for speed: about 50 s and 10 parts for the 15k-face mug on a
    # shared 2-core machine (defaults took 285 s); the result is cached.
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.1, max_convex_hull=10,
                            resolution=1000, mcts_iterations=60, mcts_max_depth=2, preprocess_resolution=30)
    pieces = [_simplified_hull(np.asarray(v), max_faces=120) for v, _ in parts]
    return pieces
