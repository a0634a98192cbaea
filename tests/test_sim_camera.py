"""drake_twin.sim.camera: the outcome camera sees the interaction region."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.errors import ConfigError
from drake_twin.geometry import make_transform
from drake_twin.sim.camera import OutcomeCamera, OutcomeCameraConfig, outcome_camera_pose
from drake_twin.sim.rollout import rollout
from drake_twin.sim.scene import build_scene

from sim_twins import SUPPORT, cube_on_box_spec


def test_pose_is_front_facing_and_tilted_60_degrees_down():
    centre = np.array([0.4, 0.0, 0.05])
    X_WC = outcome_camera_pose(centre, 0.6)
    axis = X_WC[:3, 2]  # optical axis (+z of C) in W
    # the axis points at the centre from 0.6 m: float rounding only
    np.testing.assert_allclose(X_WC[:3, 3] + 0.6 * axis, centre, atol=1e-12)
    assert np.degrees(np.arcsin(-axis[2])) == pytest.approx(60.0, abs=1e-9)  # 60° below the horizontal
    assert X_WC[0, 3] > centre[0] and abs(X_WC[1, 3]) < 1e-12  # in front (+x), looking back at the robot
    assert X_WC[:3, 1] @ [0, 0, 1] < 0  # image +y (down) points downwards in W: the image is upright


def test_render_shows_the_target_in_view(tmp_path):
    scene = build_scene(cube_on_box_spec(tmp_path))
    out_camera = OutcomeCamera([0.4, 0.0, 0.05])
    out = rollout(scene, make_transform(p=[0.40, 0.0, SUPPORT[2] + 0.02]), rng=np.random.default_rng(0),
                  camera=out_camera)
    image = out.image
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    # the support's top-face centre projects inside the image, away from the border (> 50 px)
    (u, v), = out_camera.project([[0.40, 0.0, SUPPORT[2]]])
    assert 50 < u < 590 and 50 < v < 430
    # not blank: the cube (yellow, 0.9 0.8 0.1) sits on the support's top there
    patch = image[int(v) - 25:int(v) - 5, int(u) - 5:int(u) + 5].reshape(-1, 3).astype(float)
    r, g, b = patch.mean(axis=0)
    assert r > 100 and g > 80 and b < 0.6 * r  # yellow-ish under the lights (blue channel well below red)
    assert image.reshape(-1, 3).std(axis=0).max() > 20  # 0-255 levels: a scene, not a flat clear colour
    # the support itself (blue, 0.2 0.3 0.9) is visible below the cube
    (u2, v2), = out_camera.project([[0.44, 0.0, SUPPORT[2] / 2]])  # centre of its front face
    pix = image[int(v2), int(u2)].astype(float)
    assert pix[2] > pix[0] + 30  # blue over red by > 30 levels


def test_bad_camera_settings():
    with pytest.raises(ValueError, match="tilt_deg must be in"):
        OutcomeCameraConfig(tilt_deg=10.0)
    with pytest.raises(ValueError, match="near < distance"):
        OutcomeCameraConfig(distance=0.01)
    with pytest.raises(ConfigError, match="finite"):
        outcome_camera_pose([np.nan, 0, 0], 0.5)
