"""MeshRenderer's depth engines: the ray-cast image is VTK's, and its triangles are right.

The alignment renders ~380 depth images an object; the default engine casts one ray per
pixel (open3d's RaycastingScene) instead of rasterising with Drake's RenderEngineVtk. These
tests hold it to VTK's image (pixel centres, clipping, scale) and check the per-pixel
triangles and barycentric coordinates it adds (the exact texture lookup's input)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import CameraIntrinsics, look_at
from drake_twin.twin.render import DEPTH_ENGINES, MeshRenderer

COARSE = CameraIntrinsics(160, 120, 150.0, 150.0, 79.5, 59.5)
FINE = CameraIntrinsics(320, 240, 300.0, 300.0, 160.3, 119.7)  # off-centre principal point


@pytest.fixture(scope="module")
def mug() -> trimesh.Trimesh:
    """A unit-size mug: an open cylinder shell with a handle (thin walls, concavities and a
    hole: the cases where a rasteriser and a ray caster could disagree)."""
    outer = trimesh.creation.cylinder(radius=0.4, height=1.0, sections=48)
    inner = trimesh.creation.cylinder(radius=0.36, height=1.0, sections=48)
    inner.apply_translation([0.0, 0.0, 0.06])
    handle = trimesh.creation.torus(major_radius=0.22, minor_radius=0.05, major_sections=32, minor_sections=12)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.55, 0.0, 0.0])
    body = trimesh.util.concatenate([outer, inner.invert(), handle])
    return body


def _poses(rng, n: int, distance: float = 0.5):
    """Camera poses ``X_OC`` looking at the object from random directions at ``distance``."""
    for _ in range(n):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        target = rng.uniform(-0.03, 0.03, 3)
        yield look_at(target + distance * direction, target)


@pytest.mark.parametrize("intrinsics", [COARSE, FINE], ids=["160x120", "320x240"])
def test_raycast_depth_is_vtks_image(mug, intrinsics):
    """30 random views of a 12 cm mug: the silhouettes differ in at most 0.2 % of the seen
    pixels (a pixel centre grazing a triangle edge: measured 0.01 %; a half-pixel shift of
    the pixel centres would give ~5 %), the depths where both see the mug within 1e-5 m at
    the 99th percentile (measured ~4e-7: float32 rounding at 0.5 m is 3e-8, VTK's depth
    buffer ~1e-7; the rest are the mug's rim pixels, where a hair's shift changes the
    surface hit)."""
    vtk, ray = MeshRenderer(mug, depth_engine="vtk"), MeshRenderer(mug)
    assert ray.depth_engine == "raycast"
    xor, seen, p99 = 0, 0, []
    for X_OC in _poses(np.random.default_rng(0), 30):
        a = vtk.render_depth(X_OC, intrinsics, scale=0.12, near=0.3, far=0.7)
        b = ray.render_depth(X_OC, intrinsics, scale=0.12, near=0.3, far=0.7)
        fa, fb = np.isfinite(a), np.isfinite(b)
        xor, seen = xor + np.count_nonzero(fa ^ fb), seen + np.count_nonzero(fa)
        both = fa & fb
        p99.append(np.percentile(np.abs(a[both] - b[both]), 99))
    assert seen > 30 * 200 and xor <= 0.002 * seen, (xor, seen)
    assert max(p99) < 1e-5, max(p99)


def test_raycast_clips_like_vtk(mug):
    """A near plane through the mug shows what lies behind it, a far plane hides what lies
    beyond: both engines agree (the rays start on the near plane)."""
    X_OC = look_at([0.0, -0.5, 0.2], [0.0, 0.0, 0.0])  # the mug seen 0.47-0.55 m away
    for near, far in ((0.5, 0.7), (0.4, 0.52)):
        a = MeshRenderer(mug, depth_engine="vtk").render_depth(X_OC, FINE, scale=0.12, near=near, far=far)
        b = MeshRenderer(mug).render_depth(X_OC, FINE, scale=0.12, near=near, far=far)
        fa, fb = np.isfinite(a), np.isfinite(b)
        assert fa.sum() > 1000 and np.count_nonzero(fa ^ fb) <= 0.005 * fa.sum(), (fa.sum(), (fa ^ fb).sum())
        assert np.nanmin(b) >= near - 1e-6 and np.nanmax(b) <= far + 1e-6
        both = fa & fb
        assert np.percentile(np.abs(a[both] - b[both]), 99) < 1e-5


def test_surface_names_the_triangle_and_point_each_pixel_shows(mug):
    """The point ``(1 - b1 - b2) v0 + b1 v1 + b2 v2`` of each pixel's triangle is where its
    ray meets the mesh: back-projected from the depth it agrees within 1e-6 of the 12 cm
    mug (float32 rays); pixels that show nothing name no triangle."""
    renderer = MeshRenderer(mug)
    X_OC = look_at([0.3, -0.4, 0.25], [0.0, 0.0, 0.0])
    surface = renderer.render_surface(X_OC, FINE, scale=0.12, near=0.01, far=3.0)
    seen = np.isfinite(surface.depth)
    assert seen.sum() > 2000 and np.array_equal(seen, surface.face >= 0)
    np.testing.assert_array_equal(surface.depth[seen], renderer.render_depth(X_OC, FINE, scale=0.12)[seen])
    v, u = np.nonzero(seen)
    z = surface.depth[seen].astype(float)
    p_C = np.column_stack([(u + 0.5 - FINE.cx) / FINE.fx * z, (v + 0.5 - FINE.cy) / FINE.fy * z, z])
    p_O = (p_C @ X_OC[:3, :3].T + X_OC[:3, 3]) / 0.12  # the unit mesh's frame
    tri = np.asarray(mug.vertices)[np.asarray(mug.faces)[surface.face[seen]]]
    b = surface.bary[seen].astype(float)
    q_O = (1 - b[:, :1] - b[:, 1:]) * tri[:, 0] + b[:, :1] * tri[:, 1] + b[:, 1:] * tri[:, 2]
    assert np.abs(p_O - q_O).max() < 1e-5 / 0.12


def test_depth_engines_are_checked(mug):
    assert DEPTH_ENGINES == ("raycast", "vtk")
    with pytest.raises(DrakeTwinError, match=r"unknown depth_engine 'gl'.*'raycast', 'vtk'"):
        MeshRenderer(mug, depth_engine="gl")
    with pytest.raises(DrakeTwinError, match="needs depth_engine='raycast'"):
        MeshRenderer(mug, depth_engine="vtk").render_surface(np.eye(4), FINE)


def test_a_view_that_misses_the_mesh_is_empty(mug):
    """The camera looking away: no ray is cast inside the (empty) window, nothing seen."""
    X_OC = look_at([0.0, -3.0, 0.0], [0.0, -6.0, 0.0])
    surface = MeshRenderer(mug).render_surface(X_OC, COARSE, scale=0.12)
    assert np.all(np.isnan(surface.depth)) and np.all(surface.face == -1)


def test_a_remembered_depth_gives_the_same_surface(mug):
    """A depth render's triangles are filled only when asked for (``SurfaceImage`` keeps the
    cast's hits): the surface of an image rendered for its depth first, then asked for
    again, is bit-equal to a fresh renderer's, and the remembered image is not re-cast."""
    X_OC = look_at([0.35, 0.3, -0.2], [0.0, 0.0, 0.0])
    fresh = MeshRenderer(mug).render_surface(X_OC, FINE, scale=0.12)
    renderer = MeshRenderer(mug)
    depth = renderer.render_depth(X_OC, FINE, scale=0.12)
    casts = []
    cast = renderer._raycast.render
    renderer._raycast.render = lambda *a, **k: casts.append(1) or cast(*a, **k)
    later = renderer.render_surface(X_OC, FINE, scale=0.12)
    assert casts == []
    np.testing.assert_array_equal(depth, fresh.depth)
    for a, b in ((later.depth, fresh.depth), (later.face, fresh.face), (later.bary, fresh.bary)):
        np.testing.assert_array_equal(a, b)
    assert (later.face >= 0).sum() > 2000


def test_the_seen_pixels_hits_equal_the_filled_images(mug):
    """``SurfaceImage.seen()`` (what the texture lookup reads) gives each finite-depth pixel's
    triangle and barycentric point straight from the cast's hits, bit-equal to indexing the
    filled images; a copy keeps the hits unfilled and is equal too, and writing into the
    copy's depth leaves the remembered image alone."""
    renderer = MeshRenderer(mug)
    X_OC = look_at([0.3, -0.4, 0.25], [0.0, 0.0, 0.0])
    surface = renderer.render_surface(X_OC, FINE, scale=0.12)
    assert surface._hits is not None  # the copy the renderer hands out is still lazy
    face, bary = surface.seen()
    seen = np.isfinite(surface.depth)
    assert len(face) == seen.sum() > 2000 and face.dtype == np.int32 and bary.dtype == np.float32
    np.testing.assert_array_equal(face, surface.face[seen])
    np.testing.assert_array_equal(bary, surface.bary[seen])
    filled = surface.copy()  # of a filled image: its own arrays
    np.testing.assert_array_equal(filled.seen()[0], face)
    surface.depth[:] = np.nan
    again = renderer.render_surface(X_OC, FINE, scale=0.12)
    np.testing.assert_array_equal(np.isfinite(again.depth), seen)


@pytest.mark.parametrize("engine", DEPTH_ENGINES)
def test_a_non_positive_scale_is_a_clear_error(mug, engine):
    """Depth and colour renders name a zero or negative scale (VTK's depth path divided by it
    first: a ZeroDivisionError)."""
    renderer = MeshRenderer(mug, depth_engine=engine)
    for scale in (0.0, -0.1):
        with pytest.raises(DrakeTwinError, match="scale must be positive"):
            renderer.render_depth(np.eye(4), COARSE, scale=scale)
        with pytest.raises(DrakeTwinError, match="scale must be positive"):
            renderer.render_color(np.eye(4), COARSE, scale=scale)
