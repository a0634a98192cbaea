"""Rule-based instruction parser: the paper's nine tasks, paraphrases, and rejects.

Parsing is exact symbolic output, so the comparisons are equality (tolerance 0):
an almost-right TaskSpec is a wrong TaskSpec for the planner."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_twin.cli import main
from drake_twin.errors import InstructionParseError
from drake_twin.perception import ObjectRef, TaskSpec, parse_instruction, parse_object_phrase


def R(name, colour=None, attributes=(), qualifier=None, count=1):
    """Expected ref, compared without its ``phrase``."""
    return (name, colour, tuple(attributes), qualifier, count)


def _key(ref: ObjectRef):
    return (ref.name, ref.colour, ref.attributes, ref.qualifier, ref.count)


BOX2 = R("box", count=2)
CUTLERY = R("box", attributes=("long", "cutlery"))

# (sentence, manipulated, targets, relation, orientation)
PAPER = [
    ("put the banana into the basket", R("banana"), [R("basket")], "in", "any"),
    ("put the lemon into the white cup", R("lemon"), [R("cup", "white")], "in", "any"),
    ("put the yellow cube into the white box", R("cube", "yellow"), [R("box", "white")], "in", "any"),
    ("put the yellow cube into the blue can", R("cube", "yellow"), [R("can", "blue")], "in", "any"),
    ("stack the green cube on the yellow cube", R("cube", "green"), [R("cube", "yellow")], "stack_on", "any"),
    ("place the long cutlery box as a bridge on the two boxes", CUTLERY, [BOX2, BOX2], "bridge", "any"),
    ("put the long cutlery box into the gap between the two boxes", CUTLERY, [BOX2, BOX2], "in_gap", "any"),
    ("put the blue cup upright on the wooden box", R("cup", "blue"), [R("box", None, ["wooden"])], "on", "upright"),
    ("put the blue cup upside down on the wooden box", R("cup", "blue"), [R("box", None, ["wooden"])], "on",
     "upside_down"),
    ("put the blue cup standing with its opening upside on the right wooden block", R("cup", "blue"),
     [R("block", None, ["wooden"], "right")], "on", "upright"),
]

CUP, WOOD_BOX = R("cup", "blue"), R("box", None, ["wooden"])
PARAPHRASES = [
    # in: verbs, articles, prepositions, case, punctuation, spacing
    ("Place the banana in the basket.", R("banana"), [R("basket")], "in", "any"),
    ("move a banana into a basket", R("banana"), [R("basket")], "in", "any"),
    ("drop banana inside basket", R("banana"), [R("basket")], "in", "any"),
    ("  PUT   the Banana   INTO the BASKET!!  ", R("banana"), [R("basket")], "in", "any"),
    ("please put the banana inside of the basket", R("banana"), [R("basket")], "in", "any"),
    ("the banana goes in the basket", R("banana"), [R("basket")], "in", "any"),
    ("The lemon should go into the white cup.", R("lemon"), [R("cup", "white")], "in", "any"),
    ("insert the yellow cube into the blue can", R("cube", "yellow"), [R("can", "blue")], "in", "any"),
    ("set the lemon in an orange bowl", R("lemon"), [R("bowl", "orange")], "in", "any"),
    ("carefully put the red apple within the big brown basket", R("apple", "red"), [R("basket", "brown", ["big"])],
     "in", "any"),
    ("put the mustard bottle into the gray bin", R("bottle", None, ["mustard"]), [R("bin", "grey")], "in", "any"),
    ("put the lemon into the cup on the left", R("lemon"), [R("cup", qualifier="left")], "in", "any"),
    ("put the lemon into the leftmost cup", R("lemon"), [R("cup", qualifier="left")], "in", "any"),
    ("put the lemon in the middle basket", R("lemon"), [R("basket", qualifier="middle")], "in", "any"),
    ("put the smallest cube into the largest box", R("cube", qualifier="smallest"), [R("box", qualifier="biggest")],
     "in", "any"),
    ("Could you put the banana into the nearest basket?", R("banana"), [R("basket", qualifier="nearest")], "in",
     "any"),
    # on / stack_on
    ("place the blue cup on top of the wooden box", CUP, [WOOD_BOX], "on", "any"),
    ("set the blue cup onto the wooden box", CUP, [WOOD_BOX], "on", "any"),
    ("put the apple upon the plate", R("apple"), [R("plate")], "on", "any"),
    ("put the cup on the box on the right", R("cup"), [R("box", qualifier="right")], "on", "any"),
    ("put the cup on the right on the box", R("cup", qualifier="right"), [R("box")], "on", "any"),
    ("Stack the green cube on top of the yellow cube.", R("cube", "green"), [R("cube", "yellow")], "stack_on", "any"),
    ("stack the green cube onto the yellow one", R("cube", "green"), [R("cube", "yellow")], "stack_on", "any"),
    ("put the green cube on the yellow cube", R("cube", "green"), [R("cube", "yellow")], "stack_on", "any"),
    ("place the red block on the blue block", R("block", "red"), [R("block", "blue")], "stack_on", "any"),
    # orientation
    ("put the blue cup on the wooden box upright", CUP, [WOOD_BOX], "on", "upright"),
    ("place the blue cup right side up on the wooden box", CUP, [WOOD_BOX], "on", "upright"),
    ("put the blue cup on the wooden box with its opening facing up", CUP, [WOOD_BOX], "on", "upright"),
    ("put the blue cup opening up on the wooden box", CUP, [WOOD_BOX], "on", "upright"),
    ("put the blue cup on the wooden box so that it is upright", CUP, [WOOD_BOX], "on", "upright"),
    ("place the blue cup standing upright on the wooden box", CUP, [WOOD_BOX], "on", "upright"),
    ("put the blue cup upside-down on the wooden box", CUP, [WOOD_BOX], "on", "upside_down"),
    ("put the blue cup on the wooden box, upside down.", CUP, [WOOD_BOX], "on", "upside_down"),
    ("place the blue cup inverted on the wooden box", CUP, [WOOD_BOX], "on", "upside_down"),
    ("put the blue cup flipped on the wooden box", CUP, [WOOD_BOX], "on", "upside_down"),
    ("put the blue cup on the wooden box with its opening facing down", CUP, [WOOD_BOX], "on", "upside_down"),
    ("put the blue cup mouth down on the wooden box", CUP, [WOOD_BOX], "on", "upside_down"),
    ("put the blue cup on the wooden box with the mouth pointing downwards", CUP, [WOOD_BOX], "on", "upside_down"),
    # bridge
    ("lay the long cutlery box across the two boxes", CUTLERY, [BOX2, BOX2], "bridge", "any"),
    ("place the long cutlery box spanning the two boxes", CUTLERY, [BOX2, BOX2], "bridge", "any"),
    ("put the long cutlery box on both boxes", CUTLERY, [BOX2, BOX2], "bridge", "any"),
    ("use the long cutlery box as a bridge over the two boxes", CUTLERY, [BOX2, BOX2], "bridge", "any"),
    ("place the plank on top of the left box and the right box", R("plank"),
     [R("box", qualifier="left"), R("box", qualifier="right")], "bridge", "any"),
    ("lay the ruler across the boxes", R("ruler"), [BOX2, BOX2], "bridge", "any"),
    # in_gap
    ("put the long cutlery box between the two boxes", CUTLERY, [BOX2, BOX2], "in_gap", "any"),
    ("insert the long cutlery box in the gap between the left box and the right box", CUTLERY,
     [R("box", qualifier="left"), R("box", qualifier="right")], "in_gap", "any"),
    ("put the long cutlery box into the space between the box on the left and the box on the right", CUTLERY,
     [R("box", qualifier="left"), R("box", qualifier="right")], "in_gap", "any"),
    ("Place the cutlery box in between a pair of boxes.", R("box", None, ["cutlery"]), [BOX2, BOX2], "in_gap",
     "any"),
    ("put the long cutlery box between the red box and the blue box", CUTLERY, [R("box", "red"), R("box", "blue")],
     "in_gap", "any"),
    ("put the long cutlery box between the two wooden blocks", CUTLERY,
     [R("block", None, ["wooden"], count=2)] * 2, "in_gap", "any"),
]


@pytest.mark.parametrize("sentence, manipulated, targets, relation, orientation", PAPER + PARAPHRASES,
                         ids=[row[0] for row in PAPER + PARAPHRASES])
def test_parse_table(sentence, manipulated, targets, relation, orientation):
    spec = parse_instruction(sentence)
    assert _key(spec.manipulated) == manipulated
    assert [_key(t) for t in spec.targets] == targets
    assert (spec.relation, spec.orientation) == (relation, orientation)
    assert spec.instruction == sentence


def test_table_is_large_enough():
    # the brief asks for at least 40 paraphrases beyond the paper's ten sentences
    assert len(PARAPHRASES) >= 40


def test_phrases_keep_the_original_words():
    spec = parse_instruction("put the cup on the box on the left")
    assert spec.manipulated.phrase == "the cup"
    assert spec.targets[0].phrase == "the box on the left"
    spec = parse_instruction("place the long cutlery box as a bridge on the two boxes")
    assert [t.phrase for t in spec.targets] == ["the two boxes", "the two boxes"]


NEGATIVE = [
    ("pick up the banana", "'pick' is not a supported action verb"),
    ("throw the cup", "'throw' is not a supported action verb"),
    ("throw the cup into the basket", "'throw' is not a supported action verb"),
    ("", "the sentence is empty"),
    ("   ", "the sentence is empty"),
    ("put the banana", "no target object found"),
    ("put into the basket", "no manipulated object found"),
    ("put the banana into", "no target object found after 'into'"),
    ("move the banana to the basket", "the relation 'to' is not supported"),
    ("put the cup next to the box", "the relation 'next to' is not supported"),
    ("put the cup under the box", "the relation 'under' is not supported"),
    ("put the cup in front of the box", "the relation 'in front of' is not supported"),
    ("put the banana and the lemon into the basket", "more than one manipulated object"),
    ("put the two cubes into the box", "names 2 objects"),
    ("put the cube into the two boxes", "needs 1 target object(s), found 2"),
    ("put the long box between the box", "needs 2 target object(s), found 1"),
    ("place the long box across the red box", "needs 2 target object(s), found 1"),
    ("put the long box between the three boxes", "names 3 objects"),
    ("put the blue cup upright on the box upside down", "both 'upright' and 'upside_down'"),
    ("put the blue into the basket", "no object noun in the phrase 'the blue'"),
    ("put it into the basket", "no object noun"),
    ("put the cup into the box in the basket", "unexpected word 'in'"),
    ("use the banana in the basket", "'use' is only understood"),
    ("put the left right cup on the box", "two qualifiers"),
]


@pytest.mark.parametrize("sentence, reason", NEGATIVE, ids=[row[0] or "<empty>" for row in NEGATIVE])
def test_rejects_with_a_clear_error(sentence, reason):
    with pytest.raises(InstructionParseError) as info:
        parse_instruction(sentence)
    text = str(info.value)
    assert f'"{sentence}"' in text  # the sentence is quoted
    assert reason in text
    assert "Supported relations:" in text and "in_gap" in text and "bridge" in text


def test_taskspec_json_round_trip():
    for sentence, *_ in PAPER:
        spec = parse_instruction(sentence)
        again = TaskSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
        assert again == spec


@pytest.mark.parametrize("mutate, reason", [
    (lambda d: d.update(relation="under"), "relation 'under' is invalid"),
    (lambda d: d.update(orientation="sideways"), "orientation 'sideways' is invalid"),
    (lambda d: d.update(colour="blue"), "unknown key 'colour'"),
    (lambda d: d.update(version=99), "unsupported TaskSpec version 99"),
    (lambda d: d["targets"].pop(), "needs 2 target object(s), got 1"),
    (lambda d: d["manipulated"].update(qualifier="above"), "qualifier 'above' is invalid"),
    (lambda d: d["manipulated"].pop("name"), "taskspec.manipulated: required key 'name' is missing"),
    (lambda d: d["targets"][0].update(count=0), "taskspec.targets[0]: object count must be a positive integer"),
])
def test_taskspec_from_dict_rejects_bad_json(mutate, reason):
    data = parse_instruction("place the long cutlery box as a bridge on the two boxes").to_dict()
    mutate(data)
    with pytest.raises(InstructionParseError) as info:
        TaskSpec.from_dict(data)
    assert reason in str(info.value)


def test_object_phrase_on_its_own():
    ref = parse_object_phrase("the right wooden block")
    assert _key(ref) == R("block", None, ["wooden"], "right")
    assert parse_object_phrase("Blue Cup").colour == "blue"


def test_cli_parse_prints_json(capsys):
    rc = main(["parse", "put the blue cup upside down on the wooden box", "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    spec = TaskSpec.from_dict(json.loads(out))
    assert (spec.relation, spec.orientation, spec.manipulated.name) == ("on", "upside_down", "cup")


def test_cli_parse_prints_text(capsys):
    rc = main(["parse", "put the long cutlery box into the gap between the two boxes"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "relation:    in_gap" in out
    assert out.count("target ") == 2


def test_cli_parse_bad_sentence_exits_nonzero_without_traceback(capsys):
    rc = main(["parse", "pick up the banana"])
    captured = capsys.readouterr()
    assert rc == InstructionParseError.exit_code
    assert captured.out == ""
    assert 'cannot parse instruction "pick up the banana"' in captured.err
    assert "Traceback" not in captured.err


_NOUNS = ["banana", "lemon", "cup", "mug", "bottle", "apple", "bowl", "basket", "plate", "box", "can", "tray"]


@settings(max_examples=150, deadline=None)
@given(
    verb=st.sampled_from(["put", "place", "move", "drop", "set", "lay", "insert"]),
    art1=st.sampled_from(["the ", "a ", "an ", ""]),
    art2=st.sampled_from(["the ", "a ", ""]),
    colour1=st.sampled_from([None, "red", "blue", "white", "yellow"]),
    colour2=st.sampled_from([None, "green", "black", "brown"]),
    nouns=st.lists(st.sampled_from(_NOUNS), min_size=2, max_size=2, unique=True),
    prep=st.sampled_from([("into", "in"), ("inside", "in"), ("in", "in"), ("inside of", "in"), ("onto", "on"),
                          ("on top of", "on"), ("on", "on"), ("upon", "on")]),
    orientation=st.sampled_from([("", "any"), (" upright", "upright"), (" upside down", "upside_down"),
                                 (" with its opening facing down", "upside_down"), (" right side up", "upright")]),
    upper=st.booleans(),
    end=st.sampled_from(["", ".", "!", " ."]),
)
def test_generated_sentences_parse_to_their_parts(verb, art1, art2, colour1, colour2, nouns, prep, orientation,
                                                  upper, end):
    """Sentences generated from the grammar parse back to the parts they were built from."""
    obj = f"{art1}{colour1 + ' ' if colour1 else ''}{nouns[0]}"
    target = f"{art2}{colour2 + ' ' if colour2 else ''}{nouns[1]}"
    sentence = f"{verb} {obj}{orientation[0]} {prep[0]}  {target}{end}"
    if upper:
        sentence = sentence.upper()
    spec = parse_instruction(sentence)
    assert _key(spec.manipulated) == R(nouns[0], colour1)
    assert [_key(t) for t in spec.targets] == [R(nouns[1], colour2)]
    assert (spec.relation, spec.orientation) == (prep[1], orientation[1])
