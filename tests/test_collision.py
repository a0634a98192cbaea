"""Convex collision simplification: face budget, convexity, volume kept."""

import builtins

import numpy as np
import pytest
import trimesh

from drake_twin.errors import AdapterUnavailableError, DrakeTwinError
from drake_twin.twin.collision import convex_collision, simplified_hull

MESHES = {
    "torus": trimesh.creation.torus(0.08, 0.02, major_sections=64, minor_sections=48),  # hull 3,196 faces
    "sphere": trimesh.creation.icosphere(subdivisions=5, radius=0.05),  # hull 20,480 faces
    "cylinder": trimesh.creation.cylinder(radius=0.04, height=0.1, sections=256),
    "capsule": trimesh.creation.capsule(height=0.2, radius=0.03),
}
# Volume kept relative to the full hull. A sphere is the worst case (curvature
# everywhere): even the 320-face icosphere, a near-optimal polytope with MORE faces
# than 250, keeps only 96.6 % of the ball, so 250 faces cannot keep much more than
# ~95.5 %; we require 94 %. Shapes with flat or ruled parts keep more.
MIN_VOLUME_RATIO = {"torus": 0.95, "sphere": 0.94, "cylinder": 0.995, "capsule": 0.95}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_simplified_hull_budget_convexity_volume(name):
    mesh = MESHES[name]
    full = mesh.convex_hull
    hull = simplified_hull(mesh, max_faces=250)
    assert len(hull.faces) <= 250 < len(full.faces)
    assert hull.is_watertight and hull.is_winding_consistent
    # Convex: the hull of the result is the result (same volume to rounding, 1e-9),
    # and every vertex lies on or behind every face plane (1e-9 m: float rounding).
    assert trimesh.convex.convex_hull(hull.vertices).volume == pytest.approx(hull.volume, rel=1e-9)
    offsets = (hull.vertices @ hull.face_normals.T) - np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])
    assert offsets.max() < 1e-9
    # Inscribed: its vertices are hull vertices, so it cannot exceed the full hull.
    ratio = hull.volume / full.volume
    assert MIN_VOLUME_RATIO[name] <= ratio <= 1 + 1e-9


def test_small_hull_is_returned_unchanged():
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    (hull,) = convex_collision(box, max_faces=250)
    assert len(hull.faces) == 12
    assert hull.volume == pytest.approx(0.006, rel=1e-9)  # exact box, rounding only


@pytest.mark.parametrize("budget", [4, 20, 64])
def test_tiny_budgets_hold(budget):
    hull = simplified_hull(MESHES["sphere"], max_faces=budget)
    assert 4 <= len(hull.faces) <= budget
    assert hull.volume > 0


def test_bad_input():
    with pytest.raises(DrakeTwinError, match="max_faces"):
        simplified_hull(MESHES["sphere"], max_faces=3)
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(DrakeTwinError, match="flat or degenerate"):
        simplified_hull(flat)
    nan = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]], [[0, 1, 2]], process=False)
    with pytest.raises(DrakeTwinError, match="finite"):
        simplified_hull(nan)


def test_decomposition_without_coacd_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_coacd(name, *args, **kwargs):
        if name == "coacd":
            raise ImportError("No module named 'coacd'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_coacd)
    with pytest.raises(AdapterUnavailableError, match=r"drake_twin\[decomposition\]"):
        convex_collision(MESHES["torus"], decompose=True)


def test_decomposition_of_torus_into_convex_parts():
    pytest.importorskip("coacd", reason="optional extra 'decomposition' (pip install coacd) not installed")
    torus = trimesh.creation.torus(0.08, 0.02, major_sections=16, minor_sections=8)
    parts = convex_collision(torus, decompose=True, threshold=0.2, max_faces=64)
    # A ring cannot be one convex piece: the hole needs at least 3 parts around it.
    assert len(parts) >= 3
    for part in parts:
        assert len(part.faces) <= 64 and part.is_watertight
    # The parts cover the ring (CoACD parts are hulls of pieces, which slightly
    # overfill each piece): total volume within 0.7..1.6 of the torus, far below its
    # full hull (3.2x the torus volume), so the hole stays open.
    total = sum(p.volume for p in parts)
    assert 0.7 * torus.volume < total < 1.6 * torus.volume < torus.convex_hull.volume
