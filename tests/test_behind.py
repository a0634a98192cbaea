"""Objects standing behind another (:mod:`drake_twin.perception.behind`): a piece with no
point near the table is an object of its own when nothing of the object in front lies
right under it and the table under it is out of sight behind that object (M2T2 scene
03: the spray bottle behind the granola box shows only its cap, in the box's depth
cluster; before this step it was in no mask, IoU 0). Synthetic geometry: a camera 1 m
in front (-x) and 0.3 m up, points on a 2 mm grid."""

from __future__ import annotations

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import ConfigError
from drake_twin.perception.behind import grow_behind, stands_behind
from drake_twin.perception.segment import SegmenterConfig

CAMERA = np.array([-1.0, 0.0, 0.3])
UP = np.array([0.0, 0.0, 1.0])


def _grid(a, b, c, step: float = 0.002) -> np.ndarray:
    """Points of the parallelogram at corner ``a`` spanned by ``b - a`` and ``c - a``."""
    a, b, c = (np.asarray(x, dtype=float) for x in (a, b, c))
    s = np.arange(0.0, 1.0 + 1e-9, step / np.linalg.norm(b - a))
    t = np.arange(0.0, 1.0 + 1e-9, step / np.linalg.norm(c - a))
    S, T = np.meshgrid(s, t)
    return a + S.reshape(-1, 1) * (b - a) + T.reshape(-1, 1) * (c - a)


def _top(x: float, z0: float) -> np.ndarray:
    """A 2.4 cm wide patch facing the camera at ``x``, from height ``z0`` to 16 cm."""
    return _grid([x, -0.012, z0], [x, 0.012, z0], [x, -0.012, 0.16])


def _box_with_top_behind(gap_x: float = 0.009) -> tuple[np.ndarray, np.ndarray]:
    """A 16 x 2 x 12 cm box (its front face at x = 0 and its top face: what the camera
    sees) and the top of an object ``gap_x`` behind its back edge, seen only above the
    line of sight over that edge (z >= 0.12 - 0.175 gap_x)."""
    front = _grid([0, -0.08, 0], [0, 0.08, 0], [0, -0.08, 0.12])
    top = _grid([0, -0.08, 0.12], [0, 0.08, 0.12], [0.02, -0.08, 0.12])
    piece = _top(0.02 + gap_x, 0.12 - 0.175 * gap_x)
    return np.concatenate([front, top, piece]), np.r_[np.zeros(len(front) + len(top), bool), np.ones(len(piece), bool)]


def _bottle_with_cap() -> tuple[np.ndarray, np.ndarray]:
    """A 16 cm wide body up to 10 cm, a shoulder sloping back to x = 1 cm at 12 cm, and a
    cap from there up to 16 cm: the cap's foot is hidden too, inside the body."""
    front = _grid([0, -0.08, 0], [0, 0.08, 0], [0, -0.08, 0.10])
    shoulder = _grid([0, -0.08, 0.10], [0, 0.08, 0.10], [0.01, -0.08, 0.12])
    cap = _top(0.01, 0.122)
    return np.concatenate([front, shoulder, cap]), np.r_[np.zeros(len(front) + len(shoulder), bool), np.ones(len(cap), bool)]


def _behind(p: np.ndarray, piece: np.ndarray, gap: float = 0.01, rise: float = 0.03) -> bool:
    return stands_behind(p, piece, p[:, 2], CAMERA, UP, voxel=0.006, link=0.012, min_gap=gap, min_rise=rise,
                         support_gap=0.03)


def test_top_of_an_object_behind_a_box_stands_behind_it():
    assert _behind(*_box_with_top_behind())


def test_cap_on_its_bottle_is_a_part():
    # the shoulder lies right under the cap (3 mm sideways, median; the gap must be 1 cm)
    assert not _behind(*_bottle_with_cap())


def test_flat_or_standing_pieces_are_not_behind():
    p, piece = _box_with_top_behind()
    assert not _behind(p, piece, rise=0.05)  # the top rises 4.2 cm: below 5 cm it counts as flat (a lid, a wing)
    # a piece reaching down to the table stands on it itself
    tall = np.concatenate([p[~piece], _top(0.029, 0.0)])
    assert not _behind(tall, np.r_[np.zeros(int((~piece).sum()), bool), np.ones(len(tall) - int((~piece).sum()), bool)])


@pytest.mark.parametrize("gap", [0.008, 0.012])
def test_answers_hold_for_nearby_gaps(gap):
    # robustness of the 1 cm default: 8 and 12 mm give the same two answers (the object
    # behind has nothing of the box within 2.9 cm under it, the cap its shoulder 3 mm sideways, median)
    assert _behind(*_box_with_top_behind(), gap=gap)
    assert not _behind(*_bottle_with_cap(), gap=gap)


def test_grow_behind_takes_the_rim_not_the_surface_in_front():
    p, piece = _box_with_top_behind()
    seed = piece & (p[:, 2] > 0.13)  # what GrabCut took out: the top without its lowest 1.4 cm
    grown = grow_behind(p, seed, CAMERA, reach=0.005)
    # the whole top comes back (its points lie no nearer than the seed's nearest twentieth,
    # within 2 mm of each other), and none of the box, 9 mm and more nearer
    assert grown[piece].all() and not grown[~piece].any()


def test_bad_behind_settings_raise_clear_errors():
    with pytest.raises(ConfigError, match="behind_gap >= 0"):
        load_config(SegmenterConfig, "behind_gap: -0.01")
    with pytest.raises(ConfigError, match="behind_min_px >= 1"):
        load_config(SegmenterConfig, "behind_min_px: 0")
