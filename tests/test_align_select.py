"""The selection's texture term (drake_twin/twin/align/select.py): the texture sampler, the
albedo image of a hypothesis, the chromaticity agreement and their sum.

Observations are synthetic: a textured box rendered lit by MeshRenderer (its headlight)
from a 320x240 camera, brightened and offset (x 1.4 + 15) so the camera's lights are not
the renderer's, with 1 mm depth noise, as in tests/test_align.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from drake_twin.geometry import invert, make_transform, rotation_angle, rotation_from_rpy
from drake_twin.twin.align import AlignConfig, AlignmentError, Observation, align_two_stage
from drake_twin.twin.align.coarse import make_crop
from drake_twin.twin.align.select import (TextureSampler, albedo_image, box_turn_seeds, chroma_agreement,
                                          color_agreement, texture_agreement, turned, view_score)
from drake_twin.twin.render import MeshRenderer
from textured_views import observe as observe_textured

BOX = np.array([1.0, 0.6, 0.45])   # unit mesh extents (x front-back, y, z up)
SCALE = 0.12                       # a 12 cm box
YELLOW, RED, BLUE = (200, 190, 30), (200, 40, 40), (40, 40, 200)  # red and blue alike in grey (93.3)


def labelled_box() -> trimesh.Trimesh:
    """The mustard bottle's case: a yellow box with a label band across its +y and -y
    faces, red on +y, blue on -y, alike in grey level: the half turn about z (which swaps the
    two faces) has the same geometry and the same grey print; only the hue tells them apart."""
    from PIL import Image

    tile = 64
    image = np.zeros((tile, 6 * tile, 3), np.uint8)
    image[:] = YELLOW
    image[tile // 3: 2 * tile // 3, 0:tile] = RED          # tile 0: +y face's band
    image[tile // 3: 2 * tile // 3, tile:2 * tile] = BLUE  # tile 1: -y face's band
    half = BOX / 2.0
    vertices, faces, uv = [], [], []
    for index, (axis, sign) in enumerate([(1, 1.0), (1, -1.0), (0, 1.0), (0, -1.0), (2, 1.0), (2, -1.0)]):
        a, b = [k for k in range(3) if k != axis]
        n0 = len(vertices)
        for s_a, s_b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            p = np.zeros(3)
            p[axis], p[a], p[b] = sign * half[axis], s_a * half[a], s_b * half[b]
            vertices.append(p)
            uv.append(((index + (0.02 + 0.96 * (s_a + 1) / 2)) / 6.0, 0.02 + 0.96 * (s_b + 1) / 2))
        c = vertices[n0:]
        outward = np.cross(c[1] - c[0], c[2] - c[0]) @ (np.eye(3)[axis] * sign) > 0
        quad = [(n0, n0 + 1, n0 + 2), (n0, n0 + 2, n0 + 3)]
        faces += quad if outward else [f[::-1] for f in quad]
    visual = trimesh.visual.TextureVisuals(uv=np.array(uv), image=Image.fromarray(image))
    return trimesh.Trimesh(np.array(vertices), np.array(faces), visual=visual, process=False)


def observe(mesh, X_WO, rng) -> Observation:
    return observe_textured(mesh, X_WO, rng, SCALE)


@pytest.fixture(scope="module")
def scene():
    mesh = labelled_box()
    # the camera sits at -y, +x: the -y (blue) face, +x end and top are in view
    X_WO = make_transform(rotation_from_rpy([0.0, 0.0, 0.3]), [0.0, 0.0, SCALE * BOX[2] / 2])
    obs = observe(mesh, X_WO, np.random.default_rng(3)).validated()
    config = AlignConfig()
    crop = make_crop(obs, obs.p_WP, config.refine_render_size, config.crop_margin, None)
    return mesh, X_WO, obs, crop, MeshRenderer(mesh), TextureSampler(mesh)


def _render(renderer, crop, X):
    X_OV = invert(invert(crop.X_WV) @ X)
    depth = renderer.render_depth(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)
    return depth, renderer.render_color(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)


def test_texture_sampler_returns_the_texture_colour(scene):
    mesh, *_, sampler = scene
    half = BOX / 2.0
    # face centres, away from the band's edges: the nearest lattice point lies in the same
    # uniform patch of the texture, so the colour is exact (0 tolerance beyond float rounding)
    p_O = np.array([[0.0, half[1], 0.0], [0.0, -half[1], 0.0], [0.0, half[1], 0.9 * half[2]], [half[0], 0.0, 0.0]])
    np.testing.assert_allclose(sampler(p_O), [RED, BLUE, YELLOW, YELLOW], atol=1e-6)
    # a barycentric lattice of k = ceil(longest edge / (0.02 x extent)) steps a triangle,
    # (k + 1)(k + 2) / 2 points each (edges shared by two triangles counted twice): exact
    triangles = mesh.triangles
    longest = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    k = np.ceil(longest / 0.02).astype(int)
    assert len(sampler) == int(np.sum((k + 1) * (k + 2) // 2))


def test_texture_sampler_is_the_same_on_one_core_and_on_all(scene, monkeypatch):
    """Small queries run on one thread, large ones on every core; the nearest lattice
    point, so the colour, is the same either way (0 tolerance)."""
    sampler = scene[-1]
    p_O = np.random.default_rng(0).uniform(-0.6, 0.6, (3000, 3)) * BOX
    one_core = sampler(p_O)  # 3000 < PARALLEL_QUERIES: one thread
    monkeypatch.setattr(TextureSampler, "PARALLEL_QUERIES", 1)
    np.testing.assert_array_equal(sampler(p_O), one_core)


def test_texture_sampler_rejects_untextured_meshes_and_bad_spacing(scene):
    mesh = scene[0]
    with pytest.raises(AlignmentError, match="no texture"):
        TextureSampler(trimesh.creation.box())
    with pytest.raises(AlignmentError, match="spacing must be in"):
        TextureSampler(mesh, spacing=0.0)


def test_albedo_image_is_the_texture_without_the_lights(scene):
    mesh, X_WO, obs, crop, renderer, sampler = scene
    depth, color = _render(renderer, crop, X_WO)
    albedo = albedo_image(sampler, depth, crop, X_WO, SCALE)
    seen = np.isfinite(depth)
    assert np.all(np.isnan(albedo[~seen])) and np.all(np.isfinite(albedo[seen]))
    # every shown pixel has one of the three texture colours, whatever the face's lighting
    # (the render's own colours spread over the shades of each); 2 % slack for lattice points
    # across a face's edge or the band's border
    palette = np.array([YELLOW, RED, BLUE], dtype=float)
    nearest = np.abs(albedo[seen][:, None, :] - palette[None]).sum(axis=2).min(axis=1)
    assert np.mean(nearest < 1.0) > 0.98
    assert len(np.unique(color[seen].reshape(-1, 3), axis=0)) > 20  # the lit render is shaded


def test_exact_texels_from_the_rendered_triangles(scene):
    """With the ray-cast image's triangles (render_surface) each shown pixel gets the texel at
    its own surface point: one of the three texture colours exactly, and the band's pixels
    where the band is (0 tolerance: the texture's patches are uniform); the lattice lookup
    gives the same colour on all but its lattice spacing's worth of border pixels (measured
    0.5 %; 3 % allowed)."""
    mesh, X_WO, obs, crop, renderer, sampler = scene
    X_OV = invert(invert(crop.X_WV) @ X_WO)
    surface = renderer.render_surface(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)
    seen = np.isfinite(surface.depth)
    exact = albedo_image(sampler, surface.depth, crop, X_WO, SCALE, surface)
    lattice = albedo_image(sampler, surface.depth, crop, X_WO, SCALE)
    palette = np.array([YELLOW, RED, BLUE], dtype=float)
    distance = np.abs(exact[seen][:, None, :] - palette[None]).sum(axis=2)
    assert seen.sum() > 1000 and np.all(distance.min(axis=1) == 0.0)
    # the blue band (the middle third of the -y face, one of the three faces in view: measured
    # 0.127 of the shown pixels); the red one is on the +y face, out of view
    assert 0.08 < np.mean(distance.argmin(axis=1) == 2) < 0.2 and not np.any(distance.argmin(axis=1) == 1)
    assert np.mean(np.all(exact[seen] == lattice[seen], axis=1)) > 0.97
    with pytest.raises(AlignmentError, match="face indices must be in"):
        sampler.at_faces(np.array([len(mesh.faces)]), np.zeros((1, 2)))


def test_textured_renderer_depth_is_the_bare_meshs_and_its_colour_the_texture(scene):
    """A textured mesh's depth is rendered from its bare copy (no texture written for depth:
    the renderer's set-up was ~0.45 s of a textured alignment with a 2048x2048 texture); its
    colour from the textured scene, built at the first colour render."""
    mesh, X_WO, obs, crop, renderer, sampler = scene
    bare = MeshRenderer(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False))
    assert renderer.textured and not bare.textured
    depth, color = _render(renderer, crop, X_WO)
    depth_bare, color_bare = _render(bare, crop, X_WO)
    seen = np.isfinite(depth)
    # the same geometry in the same kind of scene: the same depth image, bit for bit
    assert seen.sum() > 1000 and np.array_equal(seen, np.isfinite(depth_bare))
    assert np.array_equal(depth[seen], depth_bare[seen])
    # the -y face's blue band is in view, dimly lit (~(10, 10, 49)): pixels with blue above twice
    # red in the textured colour (measured 0.12 of the seen), none in the bare grey
    def blue(c):
        c = c[seen].astype(int)
        return np.mean((c[:, 2] > 2 * c[:, 0] + 15) & (c[:, 2] > 30))
    assert blue(color) > 0.05 and blue(color_bare) == 0.0, (blue(color), blue(color_bare))


def test_repeated_depth_render_is_remembered_not_shared(scene, monkeypatch):
    """The same inputs give the renderer's remembered image again, bit for bit, as a copy
    (a caller that writes into it changes no later render); another pose or scale renders
    anew; at most RECENT_DEPTH images are kept."""
    mesh, X_WO, obs, crop, *_ = scene
    renderer = MeshRenderer(mesh)
    X_OV = invert(invert(crop.X_WV) @ X_WO)
    calls = []
    engine = renderer._raycast
    monkeypatch.setattr(engine, "render", lambda *a: calls.append(1) or type(engine).render(engine, *a))
    first = renderer.render_depth(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)
    first[np.isfinite(first)] = 0.0  # the caller's copy
    again = renderer.render_depth(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)
    assert len(calls) == 1 and np.nanmin(again) > 0.1
    fresh = MeshRenderer(mesh).render_depth(X_OV, crop.intrinsics, scale=SCALE, near=0.05, far=3.0)
    seen = np.isfinite(fresh)
    assert np.array_equal(np.isfinite(again), seen) and np.array_equal(again[seen], fresh[seen])
    renderer.render_depth(X_OV, crop.intrinsics, scale=1.01 * SCALE, near=0.05, far=3.0)
    assert len(calls) == 2
    for k in range(MeshRenderer.RECENT_DEPTH + 2):
        renderer.render_depth(X_OV, crop.intrinsics, scale=SCALE * (1.0 + 0.001 * k), near=0.05, far=3.0)
    assert len(renderer._recent_depth) == MeshRenderer.RECENT_DEPTH


def test_chroma_agreement_ignores_shading(scene):
    """Chromaticity is the same on a lit and a dim face: the observed colour darkened by 0.3
    to 1.0 per pixel (a smooth ramp) correlates with the albedo as before."""
    mesh, X_WO, obs, crop, renderer, sampler = scene
    depth, _ = _render(renderer, crop, X_WO)
    albedo = albedo_image(sampler, depth, crop, X_WO, SCALE)
    flat = np.nan_to_num(albedo).astype(np.uint8)
    ramp = np.linspace(0.3, 1.0, crop.color.shape[1])[None, :, None]
    shaded = dataclasses.replace(crop, color=np.clip(flat * ramp, 0, 255).astype(np.uint8))
    # the texture's own colours: 1 up to 8-bit rounding of the darkened colours; 0.95 leaves that room
    assert chroma_agreement(albedo, depth, dataclasses.replace(crop, color=flat)) > 0.95
    assert chroma_agreement(albedo, depth, shaded) > 0.95
    # too few shared pixels: no evidence either way
    assert chroma_agreement(albedo, np.full_like(depth, np.nan), crop) == 0.0


def test_chroma_agreement_on_the_objects_window_equals_the_whole_image(scene):
    """chroma_agreement blurs and erodes only a window around the object (its bounding box
    plus the kernel's reach): the same value to float rounding as the whole-image formula
    (normalised Gaussian blur of both images within the shared pixels, 1-px erosion, the
    mean Pearson correlation of the two chromaticity channels), here for a pose whose
    window does not touch the image border (columns 85-236 of 320) and one cut by it
    (181-319)."""
    import cv2

    mesh, X_WO, obs, crop, renderer, sampler = scene
    X_edge = X_WO.copy()
    X_edge[:3, 3] += crop.X_WV[:3, :3] @ [0.09, 0.0, 0.0]  # moved right in the view: the silhouette leaves the crop
    anywhere = dataclasses.replace(crop, mask=np.ones_like(crop.mask))  # shared wherever the model shows
    for X, crop in ((X_WO, crop), (X_edge, anywhere)):
        depth, _ = _render(renderer, crop, X)
        albedo = albedo_image(sampler, depth, crop, X, SCALE)
        both = np.isfinite(depth) & crop.mask & ~crop.ignore
        inner = cv2.erode(both.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        weight = cv2.GaussianBlur(both.astype(np.float32), (0, 0), 1.0)
        values = []
        for image in (np.nan_to_num(albedo).astype(np.float32), crop.color.astype(np.float32)):
            blurred = cv2.GaussianBlur(np.where(both[..., None], image, 0).astype(np.float32), (0, 0), 1.0)
            image = (blurred / np.maximum(weight, 1e-6)[..., None])[inner]
            chroma = image[:, :2] / np.maximum(image.sum(axis=1, keepdims=True), 1.0)
            values.append(chroma - chroma.mean(axis=0))
        a, b = values
        expected = np.mean((a * b).sum(axis=0) / np.sqrt((a * a).sum(axis=0) * (b * b).sum(axis=0)))
        assert both.sum() > 500
        assert chroma_agreement(albedo, depth, crop) == pytest.approx(expected, abs=1e-12)


def test_hue_tells_the_half_turned_label_apart(scene):
    """The half turn about z shows the red band where the blue one is: the same geometry and
    grey print (the former term, the lit render's grey levels, scores both alike), opposite hue."""
    mesh, X_WO, obs, crop, renderer, sampler = scene
    X_turned = turned(X_WO, SCALE, np.zeros(3), [0.0, 0.0, 1.0], np.pi)
    (d_right, c_right), (d_turned, c_turned) = _render(renderer, crop, X_WO), _render(renderer, crop, X_turned)
    # geometry and grey print alike: view score 0.934 vs 0.934, grey 0.223 vs 0.224 (the box is
    # symmetric under the turn, the two bands equally grey)
    assert abs(view_score(d_right, crop, AlignConfig()) - view_score(d_turned, crop, AlignConfig())) < 0.01
    assert abs(color_agreement(c_right, d_right, crop) - color_agreement(c_turned, d_turned, crop)) < 0.1
    right = texture_agreement(sampler, d_right, crop, X_WO, SCALE)
    wrong = texture_agreement(sampler, d_turned, crop, X_turned, SCALE)
    # hue: measured 1.19 vs 0.22 of [-2, 2] (chromaticity 0.98 vs 0.00); half that gap is far
    # above the geometric differences (< 0.01) the selection has to outweigh between such twins
    assert right - wrong > 0.5, (right, wrong)


def test_two_stage_picks_the_label_by_its_hue(scene):
    mesh, X_WO, *_ = scene
    obs = observe(mesh, X_WO, np.random.default_rng(3))
    result = align_two_stage(mesh, obs, AlignConfig(), rng=np.random.default_rng(4))
    # the box's half turn about x keeps the blue band in view and looks the same: allowed
    X_sym = [X_WO, X_WO @ make_transform(rotation_from_rpy([np.pi, 0.0, 0.0]))]
    angle = min(rotation_angle(X[:3, :3].T @ result.X_WO[:3, :3]) for X in X_sym)
    # the test_align tolerances (5 mm, 5 deg): ICP on 1 mm noise lands well within them
    # (measured 0.2 deg, 1.2 mm); with selection_color_source 'render' (the lit render's
    # grey print) this draw ends on the half turn about z, 179.9 deg off
    assert angle < np.radians(5.0), np.degrees(angle)
    assert np.linalg.norm(result.X_WO[:3, 3] - X_WO[:3, 3]) < 0.005


def test_bad_selection_color_source_is_a_clear_error():
    with pytest.raises(ValueError, match="selection_color_source must be 'texture' or 'render'"):
        AlignConfig(selection_color_source="hue")


def test_box_turn_seeds_every_60_degrees():
    X_WO = make_transform(rotation_from_rpy([0.2, -0.1, 0.7]), [0.3, 0.1, 0.05])
    center_O = np.array([0.05, -0.02, 0.1])
    # steps 4 are the former seeds (180, +90, -90 deg about each axis), to rounding
    former = [turned(X_WO, SCALE, center_O, axis, a) for a in (np.pi, np.pi / 2, -np.pi / 2) for axis in np.eye(3)]
    np.testing.assert_allclose(box_turn_seeds(X_WO, SCALE, center_O), former, atol=1e-12)
    seeds = box_turn_seeds(X_WO, SCALE, center_O, steps=6)
    assert len(seeds) == 15 and len(box_turn_seeds(X_WO, SCALE, center_O, quarter=False, steps=6)) == 3
    # every seed is X_WO turned about one of O's axes (that axis fixed) by a multiple of 60 deg,
    # the box centre staying put (1e-9: rotation-matrix rounding)
    p_W = X_WO[:3, :3] @ (SCALE * center_O) + X_WO[:3, 3]
    angles = []
    for X in seeds:
        np.testing.assert_allclose(X[:3, :3] @ (SCALE * center_O) + X[:3, 3], p_W, atol=1e-9)
        R = X_WO[:3, :3].T @ X[:3, :3]
        assert min(np.linalg.norm(R @ e - e) for e in np.eye(3)) < 1e-9
        angles.append(round(np.degrees(rotation_angle(R))))
    assert sorted(angles) == [60] * 6 + [120] * 6 + [180] * 3
    with pytest.raises(AlignmentError, match="steps must be an integer >= 2"):
        box_turn_seeds(X_WO, SCALE, center_O, steps=1)
    with pytest.raises(ValueError, match="turn_steps must be >= 2"):
        AlignConfig(turn_steps=1)
    # a near-symmetry axis (a mug's z) left out: the turns about x and y only, the same poses
    only_xy = box_turn_seeds(X_WO, SCALE, center_O, steps=6, axes=(0, 1))
    assert len(only_xy) == 10
    np.testing.assert_allclose(only_xy, [X for i, X in enumerate(seeds) if i % 3 != 2], atol=1e-12)
    with pytest.raises(AlignmentError, match="axes must be indices 0, 1, 2"):
        box_turn_seeds(X_WO, SCALE, center_O, axes=(3,))


def _interior_loop(groups: np.ndarray, both: np.ndarray) -> np.ndarray:
    """The pixels of ``both`` whose 8 neighbours are all in ``both`` with the same group label, by a plain loop."""
    labels = np.full(both.shape, -1)
    labels[both] = groups
    inside = []
    for v, u in zip(*np.nonzero(both)):
        patch = labels[max(v - 1, 0): v + 2, max(u - 1, 0): u + 2]
        inside.append(patch.shape == (3, 3) and np.all(patch == labels[v, u]))
    return np.array(inside)


def test_color_agreement_equals_its_pooled_formula(scene):
    """The pooled grey correlation by bincount is the formula of the docstring, group by
    group: a plain loop over the interior pixels of each normal group (its 8 neighbours in
    the same group; groups of < 10 such pixels left out) computing sum_g n_g cov_g /
    sum_g n_g max(s_g, 1) max(s'_g, 1) gives the same value to float rounding (1e-12)."""
    from drake_twin.twin.align.select import _normal_groups

    mesh, X_WO, obs, crop, renderer, sampler = scene
    X_turned = turned(X_WO, SCALE, np.zeros(3), [0.0, 0.0, 1.0], 0.4)
    for X in (X_WO, X_turned):
        depth, color = _render(renderer, crop, X)
        both = np.isfinite(depth) & crop.mask & ~crop.ignore
        groups = _normal_groups(depth, crop, both, 2.0)
        inside = _interior_loop(groups, both)
        a_all = color.astype(float)[both].mean(axis=1)
        b_all = crop.color.astype(float)[both].mean(axis=1)
        covariance, spread = 0.0, 0.0
        for g in np.unique(groups[inside]):
            members = inside & (groups == g)
            if members.sum() < 10:
                continue
            a, b = a_all[members], b_all[members]
            covariance += np.sum((a - a.mean()) * (b - b.mean()))
            spread += members.sum() * max(a.std(), 1.0) * max(b.std(), 1.0)
        assert color_agreement(color, depth, crop) == pytest.approx(covariance / spread, abs=1e-12)


def test_color_agreement_ignores_a_groups_border(scene):
    """A group's border mixes in what lies beyond it (the background, another face's light, a
    smoothed hole wall's): an observation that is the albedo's grey print times a gain per
    normal group, except on the groups' border pixels where it is the opposite (255 - value),
    correlates fully over the groups' interiors; over all pixels the border pulls it down."""
    from drake_twin.twin.align.select import _group_interiors, _normal_groups

    mesh, X_WO, obs, crop, renderer, sampler = scene
    depth, _ = _render(renderer, crop, X_WO)
    albedo = albedo_image(sampler, depth, crop, X_WO, SCALE)
    both = np.isfinite(depth) & crop.mask & ~crop.ignore
    groups = _normal_groups(depth, crop, both, 2.0)
    groups -= groups.min()
    inside = _group_interiors(groups, both)
    gain = 0.3 + 0.7 * (groups % 3) / 2.0  # the camera's lights: another gain on each face
    grey = np.nan_to_num(albedo).mean(axis=2)[both]
    value = np.where(inside, gain * grey, 255.0 - gain * grey)
    observed = np.zeros_like(crop.color)
    observed[both] = np.clip(value, 0, 255).astype(np.uint8)[:, None]
    mixed = dataclasses.replace(crop, color=observed)
    # interiors: 1 up to the 8-bit rounding of the observation (measured 0.989); all pixels:
    # the border's opposite values (13 % of the shared pixels here) take it to 0.29
    interior = color_agreement(albedo, depth, mixed)
    everything = color_agreement(albedo, depth, mixed, interiors=False)
    assert interior > 0.98 and interior - everything > 0.2, (interior, everything)
