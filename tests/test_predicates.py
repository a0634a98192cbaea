"""Property tests of the task predicates on simple analytic shapes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_twin.errors import ConfigError
from drake_twin.geometry import make_transform, rotation_from_axis_angle, rotation_from_rpy
from drake_twin.predicates import Body, Tolerances, bridge, evaluate, in_gap, inside, on, upright, upside_down


def box_points(sx, sy, sz, n=6):
    """Surface grid of a box with O at the bottom-face centre (the library convention)."""
    g = np.linspace(-0.5, 0.5, n)
    pts = np.array([[x, y, z] for x in g for y in g for z in g])
    pts = pts[np.any(np.abs(pts) == 0.5, axis=1)]
    return pts * [sx, sy, sz] + [0, 0, sz / 2]


def open_box_points(sx, sy, sz, wall=0.005):
    """Outer and inner wall surfaces and floor of an open-top box."""
    outer = box_points(sx, sy, sz)
    outer = outer[outer[:, 2] < sz - 1e-9]  # no lid
    inner = box_points(sx - 2 * wall, sy - 2 * wall, sz - wall)
    inner = inner[inner[:, 2] < sz - wall - 1e-9] + [0, 0, wall]
    return np.vstack([outer, inner])


def at(p, yaw=0.0):
    return make_transform(rotation_from_axis_angle([0, 0, 1], yaw), p)


CUBE = box_points(0.04, 0.04, 0.04)
OPEN_BOX = open_box_points(0.16, 0.12, 0.08)
SUPPORT = box_points(0.08, 0.08, 0.10)
LONG = box_points(0.26, 0.06, 0.04)
UP = np.array([0.0, 0.0, 1.0])

# Offsets well inside the box's interior: 0.16 x 0.12 box, 5 mm walls, 4 cm cube.
inner_xy = st.tuples(st.floats(-0.05, 0.05), st.floats(-0.03, 0.03))
yaws = st.floats(-np.pi, np.pi)


@settings(max_examples=40, deadline=None)
@given(xy=inner_xy, yaw=yaws, box_yaw=yaws, base=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)))
def test_cube_translated_inside_open_box_is_in_and_lifted_is_not(xy, yaw, box_yaw, base):
    X_WB = at([base[0], base[1], 0.7], box_yaw)
    box = Body("box", X_WB, OPEN_BOX, opening_axis_O=UP)
    # The offset is expressed in the box frame so the cube stays inside whatever the box yaw.
    p_W = X_WB[:3, :3] @ np.array([xy[0] * 0.9, xy[1] * 0.9, 0.005]) + X_WB[:3, 3]
    cube = Body("cube", at(p_W, yaw), CUBE)
    assert inside(cube, box)
    assert not on(cube, box)
    lifted = Body("cube", at(p_W + [0, 0, 0.10], yaw), CUBE)  # 10 cm up: centre above the 8 cm rim
    assert not inside(lifted, box)


@settings(max_examples=40, deadline=None)
@given(xy=st.tuples(st.floats(-0.02, 0.02), st.floats(-0.02, 0.02)), yaw=yaws, gap=st.floats(0.0, 0.01))
def test_cube_resting_on_box_is_on_until_moved_off_or_lifted(xy, yaw, gap):
    support = Body("support", at([0.4, 0.0, 0.7]), SUPPORT)
    top = 0.7 + 0.10
    cube = Body("cube", at([0.4 + xy[0], xy[1], top + gap], yaw), CUBE)
    assert on(cube, support)  # gap <= 1 cm is within the 1.5 cm contact tolerance
    assert not on(Body("cube", at([0.4 + xy[0], xy[1], top + 0.05], yaw), CUBE), support)  # 5 cm above
    assert not on(Body("cube", at([0.4 + 0.10, xy[1], top], yaw), CUBE), support)  # centre off the 8 cm top


@settings(max_examples=40, deadline=None)
@given(rpy=st.tuples(st.floats(-0.35, 0.35), st.floats(-0.35, 0.35), yaws))
def test_flipping_a_cup_swaps_upright_and_upside_down(rpy):
    # |roll|, |pitch| <= 0.35 rad tilt the axis by at most acos(cos(0.35)^2) = 28 deg < the 30 deg tolerance
    R = rotation_from_rpy(rpy)
    cup = Body("cup", make_transform(R), CUBE, opening_axis_O=UP)
    flip = rotation_from_axis_angle([1, 0, 0], np.pi)
    flipped = Body("cup", make_transform(R @ flip), CUBE, opening_axis_O=UP)
    assert upright(cup) and not upside_down(cup)
    assert upside_down(flipped) and not upright(flipped)
    side = Body("cup", make_transform(rotation_from_axis_angle([1, 0, 0], np.pi / 2)), CUBE, opening_axis_O=UP)
    assert not upright(side) and not upside_down(side)


def test_container_on_its_side_holds_nothing():
    R_side = rotation_from_axis_angle([1, 0, 0], np.pi / 2)
    box = Body("box", make_transform(R_side, [0, 0, 0.06]), OPEN_BOX, opening_axis_O=UP)
    cube = Body("cube", at([0, -0.04, 0.01]), CUBE)
    assert not inside(cube, box)


def _two_supports(spacing):
    b = Body("b", at([0.4, -spacing / 2, 0.7]), SUPPORT)
    c = Body("c", at([0.4, spacing / 2, 0.7]), SUPPORT)
    return b, c


@pytest.mark.parametrize("spacing", [0.16, 0.18])
def test_bridge_and_gap(spacing):
    b, c = _two_supports(spacing)  # 8 cm supports: gaps of 8 and 10 cm
    spanning = Body("a", at([0.4, 0.0, 0.80], np.pi / 2), LONG)  # 26 cm long, across both tops
    assert bridge(spanning, b, c)
    assert not in_gap(spanning, b, c)
    only_b = Body("a", at([0.4, -spacing / 2, 0.80]), LONG)  # lengthwise along x on b only
    assert not bridge(only_b, b, c)
    dropped = Body("a", at([0.4, 0.0, 0.70]), box_points(0.06, 0.06, 0.04))  # 6 cm block in the gap
    assert in_gap(dropped, b, c)
    assert not bridge(dropped, b, c)
    beside = Body("a", at([0.4 + 0.2, 0.0, 0.70]), box_points(0.06, 0.06, 0.04))  # out of the corridor
    assert not in_gap(beside, b, c)


def test_evaluate_combines_and_reports_each_predicate():
    support = Body("wooden_box", at([0.4, 0.0, 0.7]), SUPPORT)
    cup = Body("blue_cup", at([0.4, 0.0, 0.8]), CUBE, opening_axis_O=UP)
    ok, details = evaluate({"all": [{"on": ["blue_cup", "wooden_box"]}, {"upright": ["blue_cup"]}]},
                           {"blue_cup": cup, "wooden_box": support})
    assert ok and details == {"on(blue_cup, wooden_box)": True, "upright(blue_cup)": True}
    ok, details = evaluate({"all": [{"on": ["blue_cup", "wooden_box"]}, {"upside_down": ["blue_cup"]}]},
                           {"blue_cup": cup, "wooden_box": support})
    assert not ok and details["upside_down(blue_cup)"] is False
    ok, _ = evaluate({"not": {"upside_down": ["blue_cup"]}}, {"blue_cup": cup, "wooden_box": support})
    assert ok


@pytest.mark.parametrize(
    "condition, message",
    [
        ({"onn": ["a", "b"]}, "unknown predicate 'onn'. Valid choices:"),
        ({"on": ["a"]}, "expected a list of 2 object name(s)"),
        ({"on": ["a", "zzz"]}, "unknown object 'zzz'. Objects in the scene:"),
        ({"all": []}, "non-empty list"),
        ("on a b", "a mapping with one key"),
    ],
)
def test_bad_conditions_name_the_problem(condition, message):
    bodies = {"a": Body("a", at([0, 0, 0]), CUBE), "b": Body("b", at([1, 0, 0]), CUBE)}
    with pytest.raises(ConfigError) as err:
        evaluate(condition, bodies)
    assert message in str(err.value)


def test_orientation_of_object_without_opening_is_an_error():
    with pytest.raises(ConfigError, match="has no opening axis"):
        upright(Body("cube", at([0, 0, 0]), CUBE))


def test_tolerances_are_respected():
    support = Body("s", at([0, 0, 0]), SUPPORT)
    cube = Body("c", at([0, 0, 0.10 + 0.012]), CUBE)  # 12 mm air gap
    assert on(cube, support)
    assert not on(cube, support, Tolerances(contact=0.005))
