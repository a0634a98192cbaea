"""The sim-to-sim gap of one planning run: the planner's twins against the world's truth.

The world simulates true meshes and physics; the planner sees only the twins it
built from noisy Episodes. This module measures how far apart they are, from the
files alone: the run folder's ``twins/twins.json`` and ``<slug>.twin.json`` (what
the planner believed) and the session's ``gt/<episode>/objects.yaml`` (the true
poses when that Episode was rendered) plus the scenario's true objects.

Per twin: the true object it stands for (nearest true centroid), the symmetric
mean Chamfer distance between the twin's surface at its estimated pose and the true
surface at the true pose (m; pose and shape error together, blind to symmetries),
the centroid error (m), the error of the sorted bounding-box extents (m), twin vs
true mass (kg) and static friction.
"""

from __future__ import annotations

import logging
import pathlib
from dataclasses import asdict, dataclass

import numpy as np
import yaml

from drake_twin.geometry import pose_from_dict, transform_points

log = logging.getLogger(__name__)

__all__ = ["TwinGap", "measure_gap"]

_SAMPLES = 2000  # surface samples per mesh: ~1 mm Chamfer resolution on 10 cm objects


@dataclass(frozen=True)
class TwinGap:
    """The gap of one twin. Lengths in metres, masses in kg."""

    twin: str
    role: str
    true_object: str
    source: str
    chamfer: float
    centroid_error: float
    extent_error: float
    mass_twin: float
    mass_true: float
    mu_twin: float | None
    mu_true: float

    def to_dict(self) -> dict:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def _surface(mesh_path: pathlib.Path, seed: int = 0) -> np.ndarray:
    import trimesh

    mesh = trimesh.load(mesh_path, force="mesh")
    points, _ = trimesh.sample.sample_surface(mesh, _SAMPLES, seed=seed)
    return np.asarray(points, dtype=float)


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(0.5 * (d_ab.mean() + d_ba.mean()))


def _extents(points: np.ndarray) -> np.ndarray:
    return np.sort(points.max(axis=0) - points.min(axis=0))


def measure_gap(run_dir: str | pathlib.Path, gt_dir: str | pathlib.Path, world) -> list[TwinGap]:
    """Gap of every twin of run folder ``run_dir`` against the truth in ``gt_dir``
    (a session's ``gt/<episode>/``) and ``world``'s true objects. Empty when the run
    built no twins."""
    run_dir, gt_dir = pathlib.Path(run_dir), pathlib.Path(gt_dir)
    twins_file = run_dir / "twins" / "twins.json"
    truth_file = gt_dir / "objects.yaml"
    if not twins_file.is_file() or not truth_file.is_file():
        return []
    import json

    stored = json.loads(twins_file.read_text())
    twins = stored.get("data", stored) if "key" in stored else stored  # RunFolder.store wraps {key, data}
    truth = {n: pose_from_dict(p, where=f"{truth_file}:{n}") for n, p in yaml.safe_load(truth_file.read_text()).items()}
    true_points = {n: transform_points(truth[n], _surface(world.objects[n].visual_mesh)) for n in truth
                   if n in world.objects}
    gaps = []
    for key, tw in twins.items():
        if not isinstance(tw, dict) or "mesh" not in tw:
            continue
        p_twin = transform_points(pose_from_dict(tw["X_WO"]), _surface(pathlib.Path(tw["mesh"])))
        centre = p_twin.mean(axis=0)
        name = min(true_points, key=lambda n: float(np.linalg.norm(true_points[n].mean(axis=0) - centre)))
        p_true = true_points[name]
        summary = pathlib.Path(tw["sdf"]).with_suffix(".twin.json")
        mu = json.loads(summary.read_text()).get("mu_static") if summary.is_file() else None
        obj = world.objects[name]
        gaps.append(TwinGap(
            twin=key, role=str(tw.get("role")), true_object=name, source=str(tw.get("source")),
            chamfer=_chamfer(p_twin, p_true), centroid_error=float(np.linalg.norm(centre - p_true.mean(axis=0))),
            extent_error=float(np.max(np.abs(_extents(p_twin) - _extents(p_true)))),
            mass_twin=float(tw.get("mass", float("nan"))), mass_true=float(obj.mass),
            mu_twin=None if mu is None else float(mu), mu_true=float(obj.static_friction)))
    return gaps
