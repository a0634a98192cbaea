"""Mesh fitting from synthetic partial clouds: only the camera-visible side, seeded
1 mm Gaussian noise, as a depth camera above the table would see it."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.twin.fit import FitConfig, fit_mesh

TABLE_Z = 0.72
CAMERA = np.array([0.5, -0.3, TABLE_Z + 0.5])  # ~40° elevation, 0.8 m away
NOISE = 0.001


def _visible(points, normals, seed, camera=CAMERA, stride=1):
    """Back-face culled points (exact visibility for convex shapes) with noise."""
    rng = np.random.default_rng(seed)
    keep = np.einsum("ij,ij->i", normals, camera - points) > 0
    pts = points[keep][::stride]
    return pts + rng.normal(0.0, NOISE, pts.shape)


def _partial(mesh, seed, n=6000):
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return _visible(pts, mesh.face_normals[face], seed)


def _yaw(X):
    return np.arctan2(X[1, 0], X[0, 0])


def test_box_dims_and_yaw():
    size, yaw = np.array([0.12, 0.07, 0.05]), 0.4
    box = trimesh.creation.box(extents=size)
    box.apply_transform(make_transform(rotation_from_axis_angle([0, 0, 1], yaw), [0.05, 0.02, TABLE_Z + 0.025]))
    fit = fit_mesh(_partial(box, seed=1), table_height=TABLE_Z)
    assert fit.kind == "box"
    # Spec tolerance: 3 mm on dims with 1 mm noise; yaw 3° modulo the box's 180° symmetry.
    np.testing.assert_allclose(fit.params["size"], size, atol=3e-3)
    dyaw = (_yaw(fit.X_WO) - yaw + np.pi / 2) % np.pi - np.pi / 2
    assert abs(np.degrees(dyaw)) < 3.0
    # Frame O is on the table under the box centre (3 mm: same fit accuracy).
    np.testing.assert_allclose(fit.X_WO[:3, 3], [0.05, 0.02, TABLE_Z], atol=3e-3)
    assert fit.mesh.is_watertight and fit.residual_rms < 2 * NOISE  # rms ≈ the noise


def test_upright_cylinder():
    r, h = 0.035, 0.11
    cyl = trimesh.creation.cylinder(radius=r, height=h, sections=128)
    cyl.apply_translation([0.0, 0.05, TABLE_Z + h / 2])
    fit = fit_mesh(_partial(cyl, seed=2), table_height=TABLE_Z)
    assert fit.kind == "cylinder"
    assert fit.params["radius"] == pytest.approx(r, abs=3e-3)  # spec: 3 mm
    assert fit.params["height"] == pytest.approx(h, abs=3e-3)
    np.testing.assert_allclose(fit.X_WO[:2, 3], [0.0, 0.05], atol=3e-3)


def test_sphere():
    r = 0.04
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    sphere.apply_translation([0.02, -0.01, TABLE_Z + r])
    fit = fit_mesh(_partial(sphere, seed=3), table_height=TABLE_Z)
    assert fit.kind == "sphere"
    # Spec: 2 mm. The icosphere's faces sit up to 0.1 mm inside the true sphere.
    assert fit.params["radius"] == pytest.approx(r, abs=2e-3)
    # The fitted mesh in world is where the sphere is (volume-weighted centre, 2 mm).
    centre_W = fit.X_WO[:3, :3] @ fit.mesh.centroid + fit.X_WO[:3, 3]
    np.testing.assert_allclose(centre_W, [0.02, -0.01, TABLE_Z + r], atol=2e-3)


def test_lying_capsule():
    capsule = trimesh.creation.capsule(height=0.12, radius=0.02)
    capsule.apply_transform(make_transform(rotation_from_axis_angle([0, 1, 0], np.pi / 2), [0, 0, TABLE_Z + 0.02]))
    fit = fit_mesh(_partial(capsule, seed=4), table_height=TABLE_Z)
    assert fit.kind == "capsule"
    assert fit.params["radius"] == pytest.approx(0.02, abs=2e-3)  # like the sphere: 2 mm
    assert fit.params["length"] == pytest.approx(0.16, abs=3e-3)  # 3 mm as for a box side


def _banana(rng, R=0.1, r=0.018, angle=np.deg2rad(100), n=20000):
    """Points and normals of a curved tube lying on the table (z = 0), with round caps."""
    s = rng.uniform(-angle / 2, angle / 2, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    radial = np.column_stack([np.cos(s), np.sin(s), np.zeros(n)])
    normals = np.cos(phi)[:, None] * radial + np.sin(phi)[:, None] * [0.0, 0.0, 1.0]
    points = R * radial + [0.0, 0.0, r] + r * normals
    for sign in (-1, 1):
        end = np.array([R * np.cos(sign * angle / 2), R * np.sin(sign * angle / 2), r])
        tangent = sign * np.array([-np.sin(sign * angle / 2), np.cos(sign * angle / 2), 0.0])
        d = rng.normal(size=(n // 10, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        d[d @ tangent < 0] *= -1
        points, normals = np.vstack([points, end + r * d]), np.vstack([normals, d])
    return points + [-0.05, 0.0, 0.0], normals


def test_curved_tube_is_completed_and_covers_the_shape():
    rng = np.random.default_rng(5)
    points, normals = _banana(rng)
    camera = np.array([0.6, 0.0, 0.5])
    cloud = _visible(points, normals, seed=5, camera=camera, stride=3)
    fit = fit_mesh(cloud, table_height=0.0)
    assert fit.kind == "completed" and fit.mesh.is_watertight
    surface = trimesh.sample.sample_surface(fit.mesh, 20000, seed=0)[0]
    surface_W = surface @ fit.X_WO[:3, :3].T + fit.X_WO[:3, 3]
    to_true = cKDTree(points).query(surface_W)[0].mean()
    to_mesh = cKDTree(surface_W).query(points)[0].mean()
    # Symmetric mean Chamfer distance < 5 mm (spec): columns filled down to the table
    # overfill under the tube's round sides by up to 0.41 r = 7 mm, on a small area.
    assert (to_true + to_mesh) / 2 < 5e-3
    # Covers the whole tube, including the far side the camera did not see (1 cm).
    assert to_mesh < 5e-3 and cKDTree(surface_W).query(points)[0].max() < 0.01


def test_tilted_table_normal():
    normal = np.array([0.0, np.sin(0.2), np.cos(0.2)])
    R = rotation_from_axis_angle([1, 0, 0], -0.2)  # maps +z to the normal
    assert np.allclose(R @ [0, 0, 1], normal)
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.04))
    box.apply_transform(make_transform(R, R @ [0, 0, 0.02] + 0.3 * normal))
    fit = fit_mesh(_partial(box, seed=6), table_height=0.3, table_normal=normal)
    assert fit.kind == "box"
    np.testing.assert_allclose(fit.params["size"], [0.1, 0.06, 0.04], atol=3e-3)  # as above
    np.testing.assert_allclose(fit.X_WO[:3, 2], normal, atol=1e-9)  # O's z is the normal exactly


@pytest.mark.parametrize("cloud, match", [
    (np.random.default_rng(0).normal(size=(10, 3)), "at least 30"),
    (np.outer(np.linspace(0, 1, 100), [1.0, 2.0, 0.5]), "degenerate"),
    (np.vstack([np.random.default_rng(0).normal(size=(99, 3)), [[np.nan, 0, 0]]]), "NaN"),
    (np.zeros((50, 2)), r"\(N, 3\)"),
    (np.random.default_rng(0).normal(size=(100, 3)) * [0.1, 0.1, 0.0] + [0, 0, -0.05], "below the table"),
])
def test_bad_clouds(cloud, match):
    with pytest.raises(DrakeTwinError, match=match):
        fit_mesh(cloud)


def test_bad_config():
    with pytest.raises(ValueError, match="Valid choices"):
        FitConfig(kinds=("box", "pyramid"))
    with pytest.raises(DrakeTwinError, match="table_normal"):
        fit_mesh(np.random.default_rng(0).normal(size=(100, 3)), table_normal=(0, 0, 0))
