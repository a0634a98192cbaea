"""An ``in`` target aligned opening-down is turned opening-up on its support
(:mod:`drake_twin.planning.upright`; Table II lemon seed 3: the white cup's twin came
out upside down in both phases and none of the 27 reachable candidates was free)."""

from __future__ import annotations

import numpy as np
import trimesh

from drake_twin.geometry import make_transform
from drake_twin.objects import get_object
from drake_twin.planning.upright import opening_up, turn_upright


def _rot(axis, angle):
    return trimesh.transformations.rotation_matrix(angle, axis)[:3, :3]


def test_upside_down_cup_is_turned_up_onto_the_table():
    cup = get_object("white_cup")
    mesh = trimesh.load(cup.visual_mesh, force="mesh")
    v_O = np.asarray(mesh.vertices)
    # truth: upright, yawed, resting on the table at z = 0
    R_true = _rot([0, 0, 1], 0.7)
    X_true = make_transform(R_true, [0.35, 0.10, -float((v_O @ R_true.T)[:, 2].min())])
    # the seen part: points of the rim, the interior and the outer wall facing a camera up and to the -x side
    p_O, faces = trimesh.sample.sample_surface(mesh, 4000, seed=1)
    n_W = mesh.face_normals[faces] @ X_true[:3, :3].T
    p_W = p_O @ X_true[:3, :3].T + X_true[:3, 3]
    seen = p_W[n_W @ np.array([-0.5, 0.0, 0.85]) > 0.2]
    # the aligner's answer: upside down (a half turn about x through the centre) and tilted 10 degrees
    centre = p_W.mean(axis=0)
    flip = make_transform(_rot([0, 1, 0], np.radians(10)) @ _rot([1, 0, 0], np.pi), None)
    X_bad = make_transform(None, centre) @ flip @ make_transform(None, -centre) @ X_true
    assert opening_up(X_bad, cup.opening_axis_O) < -0.9
    points_O = np.concatenate([v_O, trimesh.sample.sample_surface(mesh, 3000, seed=2)[0]])
    X_up, info = turn_upright(points_O, X_bad, cup.opening_axis_O, seen, 0.0, rng=np.random.default_rng(0))
    # opening within ~8 degrees of vertical (cos 0.99): ICP of the seen side settles the tilt
    assert opening_up(X_up, cup.opening_axis_O) > 0.99 and info["turned"]
    # resting on the table: the lowest vertex within 3 mm of z = 0 (ICP may move it by the cloud's fit)
    assert abs(float((v_O @ X_up[:3, :3].T + X_up[:3, 3])[:, 2].min())) < 0.003
    # and where the cup is: bounding-box centres within 5 mm (the cup is ~8 cm across)
    box = lambda X: (lambda q: 0.5 * (q.min(0) + q.max(0)))(v_O @ X[:3, :3].T + X[:3, 3])
    assert np.linalg.norm(box(X_up) - box(X_true)) < 0.005


def test_upright_twin_is_left_alone_by_opening_up():
    cup = get_object("white_cup")
    assert opening_up(np.eye(4), cup.opening_axis_O) > 0.999  # the library frame has the opening along +z
