"""World rendering: depth back-projects onto the true surfaces, the noise model has
the configured statistics, and the written Episode loads with the right camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drake_twin.episode import load_episode
from drake_twin.geometry import depth_to_points, invert, transform_points
from drake_twin.world.builder import base_camera_pose, build_world
from drake_twin.world.observe import add_depth_noise, depth_sigma, render_camera
from drake_twin.world.scenario import NoiseSpec, load_scenario, sample_object_poses
from drake_twin.world.session import load_session, start_session

from world_scenes import primitive_scenario_yaml


def _surface_distance(name: str, p_O: np.ndarray) -> np.ndarray:
    """Signed distance (m) to the true primitive (see world_scenes): 4 cm cube, 3.5 x 9 cm can."""
    if name == "cube":
        q = np.abs(p_O - [0, 0, 0.02]) - 0.02
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    radial = np.linalg.norm(p_O[:, :2], axis=1) - 0.035
    axial = np.abs(p_O[:, 2] - 0.045) - 0.045
    q = np.column_stack([radial, axial])
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    scenario = load_scenario(primitive_scenario_yaml(tmp_path_factory.mktemp("meshes"), noise=False))
    world = build_world(scenario)
    poses = sample_object_poses(scenario, {k: o.vertices_O for k, o in world.objects.items()}, seed=3)
    world.set_object_poses(poses)
    return world


def test_noise_free_depth_lies_on_true_surfaces(world):
    view = render_camera(world, "base")
    K, X_WC = view.view.intrinsics, view.view.X_WC
    for name, obj in world.objects.items():
        mask = view.mask(name)
        # Each object covers hundreds of pixels at ~0.7 m; fewer means the camera misses it.
        assert mask.sum() > 200, f"{name} is barely visible ({mask.sum()} px)"
        p_W = transform_points(X_WC, depth_to_points(view.true_depth, K, mask))
        X_WO = world.object_poses()[name]
        p_O = transform_points(invert(X_WO), p_W)
        distance = np.abs(_surface_distance(name, p_O))
        # 1 mm: float32 depth at < 1 m is exact to ~0.1 mm; the 48-gon cylinder deviates
        # from the analytic one by 0.08 mm.
        assert np.isfinite(distance).all()
        assert np.percentile(distance, 99) < 1e-3, f"{name}: 99th percentile {np.percentile(distance, 99):.4f} m"


def test_base_camera_is_tilted_25_degrees(world):
    X_WC = base_camera_pose(world.scenario)
    elevation = math.degrees(math.asin(-X_WC[2, 2]))  # optical axis below the horizontal
    # The paper's base camera has a 25° elevation; the pose is built from it exactly.
    assert abs(elevation - 25.0) < 1e-6


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_depth_noise_std_matches_model(z):
    noise = NoiseSpec(edge_dropout=0.0, hole_fraction=0.0)
    depth = np.full((200, 200), z, dtype=np.float32)
    noisy = add_depth_noise(depth, noise, np.random.default_rng(7))
    expected = depth_sigma(z, noise)
    measured = float(np.nanstd(noisy - z))
    # 40k samples: the sample std is within ~0.4 % of sigma (1/sqrt(2N)); 3 % leaves room for float32.
    assert abs(measured - expected) / expected < 0.03, (measured, expected)
    assert abs(float(np.nanmean(noisy - z))) < 0.1 * expected  # unbiased


def test_depth_noise_drops_edges_and_out_of_range():
    noise = NoiseSpec(edge_dropout=1.0, hole_fraction=0.0, max_range=1.5)
    depth = np.full((50, 50), 0.6, dtype=np.float32)
    depth[:, 25:] = 0.9  # a 0.3 m discontinuity at column 25
    depth[0, 0] = 2.0  # beyond range
    noisy = add_depth_noise(depth, noise, np.random.default_rng(0))
    # Dropout probability 1: exactly the two columns beside the jump vanish, plus the far pixel.
    assert np.isnan(noisy[:, 24:26]).all()
    assert np.isnan(noisy[0, 0])
    assert np.isfinite(noisy[2:, 2:24]).all()  # away from both discontinuities


def test_rendered_episode_loads_with_camera(tmp_path):
    scenario = load_scenario(primitive_scenario_yaml(tmp_path / "meshes"))
    session = start_session(scenario, 0, path=tmp_path / "world_session")
    session.observe(tmp_path / "episode")
    session.save()
    episode = load_episode(tmp_path / "episode")
    assert episode.color.shape == (480, 640, 3)
    K = episode.camera.intrinsics
    f = 240 / math.tan(math.radians(58.0) / 2)  # D405-like 58° vertical FOV
    assert abs(K.fx - f) < 1e-6 and abs(K.fy - f) < 1e-6
    assert episode.instruction == "put the cube next to the can"
    # Noisy depth: most of the image (table + objects) has a return; mm encoding => 1 mm error.
    assert np.isfinite(episode.depth).mean() > 0.5
    # Ground truth is outside the Episode folder.
    assert not list((tmp_path / "episode").rglob("labels*"))
    assert (tmp_path / "world_session" / "gt" / "episode" / "base" / "labels.png").is_file()
    reloaded = load_session(tmp_path / "world_session")
    for name, X in session.world.object_poses().items():
        # Poses round-trip through YAML floats (~1e-12).
        assert np.allclose(reloaded.world.object_poses()[name], X, atol=1e-9)


def test_noisy_render_is_reproducible_from_the_seed(world):
    import dataclasses

    noisy = dataclasses.replace(world, scenario=dataclasses.replace(world.scenario, noise=NoiseSpec()))
    a = render_camera(noisy, "base", rng=np.random.default_rng(11))
    b = render_camera(noisy, "base", rng=np.random.default_rng(11))
    c = render_camera(noisy, "base", rng=np.random.default_rng(12))
    # Same generator seed, same images bit for bit (NaN holes in the same places).
    assert np.array_equal(a.view.depth, b.view.depth, equal_nan=True)
    assert np.array_equal(a.view.color, b.view.color)
    assert not np.array_equal(a.view.depth, c.view.depth, equal_nan=True)
