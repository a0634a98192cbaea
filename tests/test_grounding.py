"""Grounding TaskSpec refs to segments: unique, ambiguous, absent, two identical refs,
qualifiers, on synthetic segmentations; and on world-rendered paper scenarios against
the world's ground-truth label images."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from drake_twin.errors import GroundingError
from drake_twin.perception import ObjectDescriptors, Segment, parse_instruction
from drake_twin.perception.cloud import Cloud
from drake_twin.perception.grounding import ground_taskspec, score_refs

# Base camera as in the world scenarios: on +x looking back at the robot, so image
# right is world +y (look_at with z = -x, up = +z gives x_C = +y).
X_WC = np.array([[0.0, 0, -1, 1.0], [1, 0, 0, 0], [0, -1, 0, 0.3], [0, 0, 0, 1]])


def seg(i, colour, shape, extents, centre, *, purity=0.9):
    hist = {colour: purity, "grey": 1.0 - purity} if colour != "grey" else {"grey": 1.0}
    d = ObjectDescriptors(colour=colour, colour_histogram=hist, centre_W=np.asarray(centre, float), R_WB=np.eye(3),
                          extents=np.asarray(extents, float), height=float(extents[2]), shape=shape)
    return Segment(id=i, mask=np.zeros((4, 4), bool), cloud=Cloud(np.zeros((0, 3)), None, np.zeros((0, 2), int)),
                   descriptors=d)


def ids(grounding):
    return [o.segment.id for o in grounding.objects]


def test_unique_match_by_colour_and_shape():
    segments = [seg(0, "brown", "container", [0.27, 0.19, 0.10], [0.4, 0.12, 0.05]),
                seg(1, "yellow", "elongated", [0.19, 0.05, 0.035], [0.4, -0.2, 0.02]),
                seg(2, "yellow", "sphere", [0.06, 0.045, 0.05], [0.3, 0.0, 0.03])]
    g = ground_taskspec(parse_instruction("put the banana into the basket"), segments, X_WC=X_WC)
    assert ids(g) == [1, 0]  # banana -> the elongated yellow, basket -> the container
    g = ground_taskspec(parse_instruction("put the lemon in the basket"), segments, X_WC=X_WC)
    assert ids(g) == [2, 0]
    # scores are in [0, 1]; the matches score 1 here (all factors saturate)
    assert g.manipulated.score == pytest.approx(1.0, abs=1e-9) and np.all((g.scores >= 0) & (g.scores <= 1))


def test_white_matches_shaded_white_that_reads_grey():
    segments = [seg(0, "yellow", "box", [0.05, 0.05, 0.05], [0.3, -0.1, 0.02]),
                seg(1, "grey", "container", [0.16, 0.12, 0.07], [0.4, 0.1, 0.04]),
                seg(2, "blue", "container", [0.09, 0.09, 0.11], [0.4, -0.2, 0.05])]
    g = ground_taskspec(parse_instruction("put the yellow cube in the white box"), segments, X_WC=X_WC)
    assert ids(g) == [0, 1]
    # colour: white weighs grey 0.8 (shading), saturating at half the pixels: 0.8 / 0.5 -> 1;
    # shape: the prior of a 'box' being seen as an open container is 0.8
    assert g.targets[0].score == pytest.approx(0.8, abs=1e-9)


def test_two_identical_refs_get_different_segments():
    segments = [seg(0, "red", "box", [0.26, 0.06, 0.04], [0.28, -0.23, 0.02]),
                seg(1, "blue", "box", [0.12, 0.085, 0.08], [0.44, 0.17, 0.04]),
                seg(2, "grey", "box", [0.12, 0.085, 0.08], [0.45, -0.07, 0.04])]
    spec = parse_instruction("use the long cutlery box as a bridge between the two boxes")
    g = ground_taskspec(spec, segments, X_WC=X_WC)
    assert g.manipulated.segment.id == 0  # 'long': aspect 4.3 vs 1.4
    assert sorted(o.segment.id for o in g.targets) == [1, 2]
    assert g.ignored_words == ("cutlery",)


def test_ambiguous_without_qualifier_lists_what_was_seen():
    segments = [seg(0, "yellow", "box", [0.05, 0.05, 0.05], [0.3, -0.1, 0.02]),
                seg(1, "green", "box", [0.05, 0.05, 0.05], [0.3, 0.1, 0.02]),
                seg(2, "green", "box", [0.05, 0.05, 0.05], [0.4, 0.0, 0.02])]
    with pytest.raises(GroundingError, match="ambiguous") as err:
        ground_taskspec(parse_instruction("stack the green cube on the yellow cube"), segments, X_WC=X_WC)
    message = str(err.value)
    for i in range(3):
        assert f"segment {i}: " in message  # every segment is listed with its description
    assert "green box, 5.0 x 5.0 x 5.0 cm" in message


@pytest.mark.parametrize("qualifier, expected", [("right", 1), ("left", 0), ("front", 0), ("back", 2),
                                                 ("nearest", 0), ("farthest", 2)])
def test_qualifier_breaks_the_tie(qualifier, expected):
    # image right = world +y; front = nearer the camera at x = 1 m; nearest = to the world origin
    segments = [seg(0, "green", "box", [0.05, 0.05, 0.05], [0.45, -0.10, 0.02]),
                seg(1, "green", "box", [0.05, 0.05, 0.05], [0.35, 0.10, 0.02]),
                seg(2, "green", "box", [0.05, 0.05, 0.05], [0.20, 0.00, 0.02]),
                seg(3, "yellow", "box", [0.05, 0.05, 0.05], [0.3, 0.3, 0.02])]
    if qualifier in ("nearest", "farthest"):  # distance from the origin: 0.46 / 0.36 / 0.20
        expected = {"nearest": 2, "farthest": 0}[qualifier]
    elif qualifier in ("front", "back"):  # camera depth along -x: x 0.45 is nearest the camera
        expected = {"front": 0, "back": 2}[qualifier]
    g = ground_taskspec(parse_instruction(f"stack the {qualifier} green cube on the yellow cube"), segments, X_WC=X_WC)
    assert ids(g) == [expected, 3]


def test_biggest_and_big_prefer_size():
    segments = [seg(0, "blue", "box", [0.08, 0.08, 0.08], [0.3, 0.0, 0.04]),
                seg(1, "blue", "box", [0.04, 0.04, 0.04], [0.4, 0.1, 0.02]),
                seg(2, "white", "container", [0.2, 0.15, 0.1], [0.4, -0.2, 0.05])]
    assert ids(ground_taskspec(parse_instruction("put the biggest blue cube in the white box"), segments))[0] == 0
    assert ids(ground_taskspec(parse_instruction("put the small blue cube in the white box"), segments))[0] == 1


def test_absent_colour_and_absent_second_box():
    segments = [seg(0, "yellow", "box", [0.05, 0.05, 0.05], [0.3, -0.1, 0.02]),
                seg(1, "blue", "container", [0.09, 0.09, 0.11], [0.4, 0.1, 0.05])]
    with pytest.raises(GroundingError, match="no segment matches 'the red cube'") as err:
        ground_taskspec(parse_instruction("put the red cube into the blue can"), segments)
    assert "segment 1: blue container" in str(err.value)
    with pytest.raises(GroundingError, match="no segment matches 'the yellow lemon'"):
        # only the blue can is left: not yellow
        ground_taskspec(parse_instruction("put the yellow lemon into the white cup"), segments[1:])
    # both 'box' refs could take the cube or the grey box, but three refs need three segments
    with pytest.raises(GroundingError, match="cannot all be matched to different segments"):
        ground_taskspec(parse_instruction("put the yellow cube into the gap between the two boxes"),
                        segments[:1] + [seg(2, "grey", "box", [0.12, 0.08, 0.08], [0.4, 0, 0.04])])


def test_missing_descriptors_is_an_error():
    s = seg(0, "yellow", "box", [0.05] * 3, [0, 0, 0])
    s.descriptors = None
    with pytest.raises(GroundingError, match="no descriptors"):
        score_refs([parse_instruction("put the cube in the box").manipulated], [s])


# --- world-rendered paper scenarios -------------------------------------------------------------

SCENARIOS = {
    # scenario: (true name of each ref, manipulated first)
    "lemon_in_white_cup": ("lemon", "white_cup"),
    "stack_green_on_yellow": ("green_cube", "yellow_cube"),
    "cutlery_bridge": ("cutlery_box", {"support_box_a", "support_box_b"}),
    "yellow_cube_in_blue_can": ("yellow_cube", "blue_can"),
}


def render_world_episode(name: str, folder: pathlib.Path, seed: int = 0):
    """Render scenario ``name`` without the robot (its model may be absent); returns the
    Episode folder and the base label image + names from the world's session folder."""
    import cv2
    import yaml

    from drake_twin.paths import REPO_ROOT
    from drake_twin.world.scenario import load_scenario
    from drake_twin.world.session import start_session

    scenario = dataclasses.replace(load_scenario(REPO_ROOT / "scenarios" / f"{name}.yaml"), robot=None)
    session = start_session(scenario, seed, path=folder / "session")
    session.observe(folder / "episode")
    gt = folder / "session" / "gt" / "episode" / "base"
    labels = cv2.imread(str(gt / "labels.png"), cv2.IMREAD_UNCHANGED).astype(int)
    names = yaml.safe_load((gt / "labels.yaml").read_text())["labels"]
    return folder / "episode", labels, names


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_grounding_on_world_rendered_episode(scenario, tmp_path):
    from drake_twin.episode import load_episode
    from drake_twin.perception import segment_scene

    folder, labels, names = render_world_episode(scenario, tmp_path)
    episode = load_episode(folder)
    segmentation = segment_scene(episode.view, rng=np.random.default_rng(0))
    g = ground_taskspec(parse_instruction(episode.instruction), segmentation.segments, X_WC=episode.camera.X_WC)
    truth = SCENARIOS[scenario]
    expected = [truth[0], *([truth[1]] if isinstance(truth[1], str) else sorted(truth[1]))]
    got = []
    for obj in g.objects:
        mask = obj.segment.mask
        overlap = {n: np.logical_and(mask, labels == k).sum() / max(mask.sum(), 1) for k, n in names.items()}
        best = max(overlap, key=overlap.get)
        # The grounded mask lies mostly on its true object: >= 80 % of its pixels (the
        # rest are table pixels at the border and depth-colour edge effects).
        assert overlap[best] >= 0.8, (obj.key, overlap)
        got.append(best)
    assert got[0] == expected[0]
    assert sorted(got[1:]) == sorted(expected[1:])
