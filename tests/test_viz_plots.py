"""drake_twin.viz.plots: the notebooks' plotting glue, checked on known answers."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import CameraIntrinsics, look_at, make_transform
from drake_twin.viz.plots import (PlotError, calibration_bins, markdown_tables, mask_overlay, mesh_points_W,
                                  project_to_image, table_column)

TABLE = """Caption line.

| scene | object | IoU |
|---|---|---|
| 00 | cup | **0.750** |
| 00 | box | 0.5 |
| all | **mean** | – |

text
"""


def test_markdown_tables_and_columns():
    (table,) = markdown_tables(TABLE)
    assert table.caption == "Caption line." and table.header == ["scene", "object", "IoU"]
    assert table_column(table, "object", numeric=False) == ["cup", "box", "mean"]  # bold marks removed
    iou = table_column(table, "iou")
    # the numbers as written (exact decimal strings) and NaN for a dash
    assert iou[:2] == [0.75, 0.5] and np.isnan(iou[2])
    with pytest.raises(PlotError, match=r"no column 'mass'. Valid choices: \['scene', 'object', 'IoU'\]"):
        table_column(table, "mass")


def test_calibration_bins_known_answer():
    p = np.array([0.05, 0.15, 0.85, 0.95, 0.9])
    y = np.array([0.0, 1.0, 1.0, 1.0, 0.0])
    bins = calibration_bins(p, y, bins=2)
    # two bins: [0, 0.5) holds p 0.05, 0.15 (labels 0, 1); [0.5, 1] the other three (labels 1, 1, 0)
    np.testing.assert_allclose(bins.predicted, [0.10, 0.90], atol=1e-12)  # means of exact inputs: float error only
    np.testing.assert_allclose(bins.observed, [0.5, 2 / 3], atol=1e-12)
    assert bins.counts.tolist() == [2, 3]
    assert bins.brier == pytest.approx(np.mean((p - y) ** 2), abs=1e-15)
    with pytest.raises(PlotError, match="as many probabilities as labels"):
        calibration_bins([0.5], [1.0, 0.0])
    with pytest.raises(PlotError, match=r"in \[0, 1\]"):
        calibration_bins([1.5], [1.0])


def test_mask_overlay_tints_only_the_mask():
    color = np.full((4, 5, 3), 100, np.uint8)
    mask = np.zeros((4, 5), bool)
    mask[1:3, 2:4] = True
    out = mask_overlay(color, [mask], alpha=0.5)
    assert np.array_equal(out[~mask], color[~mask])  # untouched outside the mask, exactly
    assert np.any(out[mask] != 100)
    with pytest.raises(PlotError, match=r"mask 0 has shape \(3, 3\)"):
        mask_overlay(color, [np.zeros((3, 3), bool)])


def test_project_to_image_centre_and_behind():
    K = CameraIntrinsics.from_fov_y(64, 48, np.radians(50))
    X_WC = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], up_W=(1.0, 0.0, 0.0))
    view = CameraView(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64), np.float32), CameraInfo(K, X_WC))
    uv = project_to_image(view, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]]))  # the second is behind the camera
    assert uv.shape == (1, 2)
    np.testing.assert_allclose(uv[0], [K.cx, K.cy], atol=1e-9)  # the optical axis hits the principal point


def test_mesh_points_lie_on_the_posed_surface():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    X_WO = make_transform(None, [1.0, 2.0, 3.0])
    p_W = mesh_points_W(box, X_WO, scale=2.0, count=500, rng=np.random.default_rng(0))
    half = np.array([0.1, 0.2, 0.3])  # scale 2 doubles the half extents (0.05, 0.1, 0.15)
    p_O = np.abs(p_W - [1.0, 2.0, 3.0])
    assert np.all(p_O <= half + 1e-12)
    # every sample lies on a face: at least one coordinate at its half extent (float error only)
    assert np.all(np.min(np.abs(p_O - half), axis=1) < 1e-12)
