"""The hue rule of :func:`drake_twin.perception.split.split_touching`: the lit and the
shaded side of one coloured object differ in chroma magnitude, not in hue angle, so a
footprint split between them is joined again (world trials: an end-on cutlery box
and a cup lying on its side were cut in two, 4 of 9 tasks failed grounding at seed 4)."""

from __future__ import annotations

import numpy as np

from drake_twin.perception.split import _alike, split_touching


def _ab(chroma: float, hue_deg: float) -> np.ndarray:
    """CIELAB (a, b) on OpenCV's 0-255 scale (neutral at 128)."""
    h = np.radians(hue_deg)
    return 128.0 + chroma * np.array([np.cos(h), np.sin(h)])


def test_alike_by_hue_not_by_chroma_magnitude():
    # measured on the seed-4 cutlery box: top (chroma 67, hue 36) and end face (57, 35)
    assert _alike(_ab(67.2, 36.0), _ab(57.4, 35.0), 5.0, 8.0)
    # the hue rule off: 10 units of chroma apart are two objects, as before
    assert not _alike(_ab(67.2, 36.0), _ab(57.4, 35.0), 5.0, 0.0)
    # M2T2 scene 03's cheez-it box against the bowl: 13 degrees of hue apart stay two
    assert not _alike(_ab(45.0, 53.0), _ab(48.0, 40.0), 5.0, 8.0)
    # greys: hue angles of near-neutral colours are noise, so only the chroma distance counts
    assert not _alike(_ab(10.0, 0.0), _ab(3.0, 180.0), 5.0, 8.0)


def _dumbbell(rng: np.random.Generator, lab_left, lab_right):
    """Two 8 x 8 cm squares joined by a 1 cm wide neck, points on a 2 mm grid."""
    g = np.arange(0.0, 0.08, 0.002)
    square = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    neck = np.stack(np.meshgrid(np.arange(0.08, 0.10, 0.002), np.arange(0.035, 0.045, 0.002)), -1).reshape(-1, 2)
    xy = np.concatenate([square, neck, square + [0.10, 0.0]])
    p = np.column_stack([xy, np.full(len(xy), 0.03)]) + rng.normal(0, 1e-4, (len(xy), 3))
    lab = np.where((xy[:, 0] < 0.09)[:, None], np.r_[128.0, lab_left], np.r_[128.0, lab_right])
    return p, lab


def test_split_touching_joins_the_shaded_side_and_cuts_other_hues():
    rng = np.random.default_rng(0)
    for right, pieces in ((_ab(57.4, 35.0), 1), (_ab(60.0, 100.0), 2)):  # shaded red: one; yellow-green: two
        p, lab = _dumbbell(rng, _ab(67.2, 36.0), right)
        labels = split_touching(p, np.zeros(len(p), int), np.eye(3), cell=0.004, min_dynamic=0.024, lab=lab,
                                min_colour_delta=5.0, max_hue_delta_deg=8.0)
        # the neck's inscribed radius (5 mm) is far below the squares' (40 mm): the shape
        # alone splits it, so the count is decided by the colour rule
        assert len(np.unique(labels)) == pieces
