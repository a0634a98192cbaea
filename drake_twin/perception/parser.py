"""Rule-based, offline instruction parser: one sentence → :class:`TaskSpec`.

The grammar is small and explicit; anything outside it is an
:class:`~drake_twin.errors.InstructionParseError` that quotes the sentence, says
what was missing and lists the supported relations — the parser never guesses.

Steps (on the lower-cased sentence with punctuation and hyphens turned to spaces):

1. Orientation phrases are found and removed: "upright", "right side up",
   "with its opening facing up", the paper's "standing with its opening upside"
   → ``upright``; "upside down", "inverted", "flipped", "mouth down" …
   → ``upside_down``. Two contradicting phrases are an error.
2. Post-nominal qualifiers ("the box on the left") are folded into their noun
   phrase so their "on"/"in" is not read as the relation.
3. The first relation marker splits the sentence: ``VERB <object> MARKER
   <targets>`` (verbs: put, place, move, drop, set, stack, lay, insert, position;
   "use <object> as a bridge on …") or ``<object> goes MARKER <targets>``.
   Markers: into / inside / in / within → ``in``; onto / on top of / on / upon
   → ``on`` (``stack_on`` when the verb is "stack" or both nouns are cubes /
   blocks / bricks; ``bridge`` when it names two targets); "as a bridge on",
   across, spanning, over → ``bridge``; "into the gap between", between →
   ``in_gap``. Known but unsupported relations ("next to", "under", "to") are
   rejected by name.
4. Noun phrases: article, count ("two", "both", "a pair of"), modifiers (colour
   words → ``colour``; left/right/front/back/middle/nearest/farthest/biggest/
   smallest and synonyms → ``qualifier``; other words → ``attributes``) and a
   head noun. "the yellow one" borrows the manipulated object's noun. Targets
   joined by "and" are separate refs; a counted group is expanded (see
   :mod:`drake_twin.perception.taskspec`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from drake_twin.errors import InstructionParseError
from drake_twin.perception.taskspec import TARGETS_PER_RELATION, ObjectRef, TaskSpec

__all__ = ["RelationCue", "parse_instruction", "parse_relation_cue", "parse_object_phrase", "resolve_relation"]

VERBS = ("put", "place", "move", "drop", "set", "stack", "lay", "insert", "position", "use")
_GO_WORDS = (("should", "go"), ("must", "go"), ("needs", "to", "go"), ("has", "to", "go"), ("goes",), ("belongs",))
SUPPORTED_RELATIONS_TEXT = (
    "in (into / inside / in), on (onto / on top of / on), stack_on (stack A on B), "
    "bridge (as a bridge on / across / spanning two objects), "
    "in_gap (into the gap between two objects)"
)

# marker words → relation kind; the longest marker at a position wins.
_MARKERS: dict[tuple[str, ...], str] = {}
for _text, _kind in [
    ("into the gap between", "in_gap"), ("in the gap between", "in_gap"), ("into the space between", "in_gap"),
    ("in the space between", "in_gap"), ("into the slot between", "in_gap"), ("in between", "in_gap"),
    ("between", "in_gap"),
    ("as a bridge on top of", "bridge"), ("as a bridge onto", "bridge"), ("as a bridge on", "bridge"),
    ("as a bridge over", "bridge"), ("as a bridge across", "bridge"), ("as a bridge between", "bridge"),
    ("as a bridge spanning", "bridge"), ("to bridge", "bridge"), ("across the top of", "bridge"),
    ("across", "bridge"), ("spanning", "bridge"), ("bridging", "bridge"), ("over", "bridge"),
    ("into", "in"), ("inside of", "in"), ("inside", "in"), ("within", "in"), ("in", "in"),
    ("on top of", "on"), ("onto", "on"), ("on to", "on"), ("on", "on"), ("upon", "on"), ("atop", "on"),
    # known relations this planner does not support: rejected by name, never guessed.
    ("next to", "unsupported"), ("beside", "unsupported"), ("behind", "unsupported"), ("under", "unsupported"),
    ("underneath", "unsupported"), ("below", "unsupported"), ("beneath", "unsupported"), ("near", "unsupported"),
    ("in front of", "unsupported"), ("to the left of", "unsupported"), ("to the right of", "unsupported"),
    ("on the left of", "unsupported"), ("on the right of", "unsupported"), ("above", "unsupported"),
    ("around", "unsupported"), ("towards", "unsupported"), ("toward", "unsupported"), ("to", "unsupported"),
    ("at", "unsupported"), ("by", "unsupported"), ("off", "unsupported"), ("out of", "unsupported"),
    ("from", "unsupported"),
]:
    _MARKERS[tuple(_text.split())] = _kind
_MAX_MARKER = max(len(m) for m in _MARKERS)

_ORIENT_PRE = r"(?:(?:so that|so|such that) it (?:is |stands |ends up |sits )?)?(?:standing |placed |stood |sitting )?"
_OPENING = r"(?:with )?(?:its |the )?(?:opening|mouth|open side|open end|rim)(?: side)? (?:facing |pointing )?"
_ORIENTATION_PATTERNS: list[tuple[str, str]] = [
    (_ORIENT_PRE + _OPENING + r"(?:up|upward|upwards|upside)(?! down)", "upright"),
    (_ORIENT_PRE + _OPENING + r"(?:down|downward|downwards)", "upside_down"),
    (_ORIENT_PRE + r"(?:upside down|inverted|flipped over|flipped|turned over|bottom up)", "upside_down"),
    (_ORIENT_PRE + r"(?:upright|right side up|(?:the )?right way up|standing up)", "upright"),
    (r"(?:so that |so )?(?:it is )?standing", "upright"),
]
_POST_QUALIFIER = re.compile(
    r"\b(on|to|at|in) the (left|right|front|back|middle|center|centre)(?: side)?"
    r"(?= (?:and|on|onto|in|into|inside|between|across|as|spanning|over|upon|atop|within)\b|$)"
)

_ARTICLES = {"the", "a", "an", "this", "that", "these", "those", "some"}
_COUNT_WORDS = {("two",): 2, ("2",): 2, ("both",): 2, ("both", "of", "the"): 2, ("both", "the"): 2,
                ("a", "pair", "of"): 2, ("the", "pair", "of"): 2, ("pair", "of"): 2, ("the", "two"): 2,
                ("three",): 3, ("3",): 3, ("the", "three"): 3}
COLOURS = {"red", "green", "blue", "yellow", "white", "black", "orange", "purple", "pink", "brown", "grey",
           "gray", "cyan", "magenta", "beige", "violet", "silver", "gold", "golden"}
_QUALIFIER_WORDS = {
    "left": "left", "leftmost": "left", "right": "right", "rightmost": "right", "front": "front",
    "frontmost": "front", "back": "back", "rear": "back", "backmost": "back", "middle": "middle",
    "center": "middle", "centre": "middle", "central": "middle", "nearest": "nearest", "closest": "nearest",
    "farthest": "farthest", "furthest": "farthest", "biggest": "biggest", "largest": "biggest",
    "smallest": "smallest", "tiniest": "smallest",
}
_STACKABLE = {"cube", "block", "brick"}
_NOT_IN_NOUN_PHRASE = {
    "in", "into", "on", "onto", "inside", "between", "across", "over", "under", "to", "of", "from", "at", "by",
    "with", "near", "behind", "beside", "above", "below", "upon", "atop", "within", "next", "and", "or", "not",
    "it", "them", "they", "its", "up", "down", *VERBS,
}
_FILLERS = {"please", "carefully", "gently", "kindly", "now", "slowly"}


@dataclass(frozen=True)
class RelationCue:
    """What the sentence's words say about the relation, before objects are known.
    ``kind`` is ``in`` / ``on`` / ``bridge`` / ``in_gap``; ``marker`` the words that
    said so; ``head`` / ``tail`` the word lists before and after the marker."""

    kind: str
    marker: str
    verb: str | None
    orientation: str
    head: tuple[str, ...]
    tail: tuple[str, ...]


def _fail(sentence: str, reason: str) -> InstructionParseError:
    return InstructionParseError(
        f'cannot parse instruction "{sentence}": {reason}. Supported relations: {SUPPORTED_RELATIONS_TEXT}; '
        f"supported verbs: {', '.join(VERBS)} (or '<object> goes into <target>')"
    )


def _normalise(sentence: str) -> str:
    s = sentence.lower().replace("\u2019", "'").replace("it's", "it is").replace("'s", "")
    s = re.sub(r"[-_]", " ", s)
    s = re.sub(r"[^a-z0-9@ ]+", " ", s)
    return " ".join(w for w in s.split() if w not in _FILLERS)


def _extract_orientation(sentence: str, text: str) -> tuple[str, str]:
    found: set[str] = set()
    for pattern, orientation in _ORIENTATION_PATTERNS:
        regex = re.compile(r"\b" + pattern + r"\b")
        while (m := regex.search(text)) is not None:
            found.add(orientation)
            text = (text[: m.start()] + " " + text[m.end():]).strip()
    if len(found) > 1:
        raise _fail(sentence, "it asks for both 'upright' and 'upside_down' orientations")
    return (found.pop() if found else "any"), " ".join(text.split())


def _fold_post_qualifiers(text: str) -> str:
    return _POST_QUALIFIER.sub(lambda m: f"@{m.group(2)}:{m.group(1)}_the_{m.group(2)}", text)


def parse_relation_cue(sentence: str) -> RelationCue:
    """Orientation and relation words of ``sentence`` (objects not yet parsed)."""
    if not isinstance(sentence, str) or not sentence.strip():
        raise _fail(str(sentence), "the sentence is empty")
    text = _normalise(sentence)
    text = re.sub(r"^(?:can|could|would|will) you ", "", text)
    orientation, text = _extract_orientation(sentence, text)
    words = _fold_post_qualifiers(text).split()
    for i in range(len(words)):
        for n in range(min(_MAX_MARKER, len(words) - i), 0, -1):
            kind = _MARKERS.get(tuple(words[i:i + n]))
            if kind is None:
                continue
            marker = " ".join(words[i:i + n])
            if kind == "unsupported":
                hint = " (say 'into' or 'onto')" if marker == "to" else ""
                raise _fail(sentence, f"the relation '{marker}' is not supported{hint}")
            head, tail = words[:i], words[i + n:]
            verb = head[0] if head and head[0] in VERBS else None
            if verb is None and not any(tuple(head[len(head) - len(g):]) == g for g in _GO_WORDS):
                first = f"'{head[0]}' is not a supported action verb" if head else "there is no action verb"
                raise _fail(sentence, first)
            if verb == "use" and kind != "bridge":
                raise _fail(sentence, "'use' is only understood as 'use <object> as a bridge on <two objects>'")
            return RelationCue(kind, marker, verb, orientation, tuple(head), tuple(tail))
    reason = "no relation word (into, on, between, ...) and no target object found"
    if words and words[0] not in VERBS:
        reason += f"; '{words[0]}' is not a supported action verb"
    raise _fail(sentence, reason)


def resolve_relation(cue: RelationCue, manipulated: ObjectRef, targets: tuple[ObjectRef, ...]) -> str:
    """The TaskSpec relation for ``cue`` once the objects are known."""
    if cue.kind == "on" and len(targets) == 2:
        return "bridge"  # resting on two objects at once spans them
    if cue.kind == "on" and (cue.verb == "stack" or (manipulated.name in _STACKABLE and targets
                                                     and targets[0].name in _STACKABLE)):
        return "stack_on"
    return cue.kind


def _singular(noun: str) -> str:
    if noun.endswith(("ss", "us", "is")) or len(noun) <= 3:
        return noun
    if noun.endswith("ies"):
        return noun[:-3] + "y"
    if noun.endswith(("xes", "ches", "shes", "sses")):
        return noun[:-2]
    return noun[:-1] if noun.endswith("s") else noun


def _phrase_text(words) -> str:
    return " ".join(w.split(":", 1)[1].replace("_", " ") if w.startswith("@") else w for w in words)


def parse_object_phrase(words: str | list[str] | tuple[str, ...], *, sentence: str | None = None,
                        implied_count: int = 1, noun_for_one: str | None = None) -> ObjectRef:
    """One noun phrase ("the right wooden box") → :class:`ObjectRef`.

    ``implied_count`` is the count of an uncounted plural ("between the boxes"
    implies two); ``noun_for_one`` the noun that "one" stands for."""
    if isinstance(words, str):
        words = _fold_post_qualifiers(_normalise(words)).split()
    words = list(words)
    quote = sentence if sentence is not None else _phrase_text(words)
    phrase = _phrase_text(words)
    if not words:
        raise _fail(quote, "an object phrase is empty")
    count = 1
    for n in (3, 2, 1):
        if tuple(words[:n]) in _COUNT_WORDS:
            count, words = _COUNT_WORDS[tuple(words[:n])], words[n:]
            break
    else:
        if words[0] in _ARTICLES:
            words = words[1:]
    qualifier = colour = None
    attributes: list[str] = []
    plain = [w for w in words if not w.startswith("@")]
    for w in words:
        q = _QUALIFIER_WORDS.get(w[1:].split(":")[0] if w.startswith("@") else w)
        if q is not None:
            if qualifier is not None and qualifier != q:
                raise _fail(quote, f"the object phrase '{phrase}' has two qualifiers ('{qualifier}', '{q}')")
            qualifier = q
    if not plain:
        raise _fail(quote, f"no object noun in the phrase '{phrase}'")
    *mods, head = plain
    for w in mods:
        if w in _NOT_IN_NOUN_PHRASE or w in _ARTICLES:
            raise _fail(quote, f"unexpected word '{w}' in the object phrase '{phrase}'")
        if w in _QUALIFIER_WORDS:
            continue
        if w in COLOURS and colour is None:
            colour = "grey" if w == "gray" else w
        else:
            attributes.append(w)
    if head in ("one", "ones"):
        if noun_for_one is None:
            raise _fail(quote, f"'{head}' in '{phrase}' refers to no object noun")
        head = noun_for_one
    elif head in _NOT_IN_NOUN_PHRASE or head in COLOURS or head in _QUALIFIER_WORDS or head in _ARTICLES:
        raise _fail(quote, f"no object noun in the phrase '{phrase}'")
    if count == 1 and implied_count > 1 and _singular(head) != head:
        count = implied_count
    if count > 1:
        head = _singular(head)
    return ObjectRef(name=head, colour=colour, attributes=tuple(attributes), qualifier=qualifier,
                     phrase=phrase, count=count)


def _split_and(words: tuple[str, ...]) -> list[list[str]]:
    groups: list[list[str]] = [[]]
    for w in words:
        if w == "and":
            groups.append([])
        else:
            groups[-1].append(w)
    return groups


def parse_instruction(sentence: str) -> TaskSpec:
    """Parse one instruction sentence into a :class:`TaskSpec` (rules only, offline).

    Raises :class:`InstructionParseError` quoting the sentence when it does not fit
    the grammar described in this module's docstring."""
    cue = parse_relation_cue(sentence)
    manip_words = list(cue.head[1:] if cue.verb else cue.head)
    if not cue.verb:
        for g in _GO_WORDS:
            if tuple(manip_words[len(manip_words) - len(g):]) == g:
                manip_words = manip_words[: len(manip_words) - len(g)]
                break
    if not manip_words:
        raise _fail(sentence, f"no manipulated object found before '{cue.marker}'")
    if not cue.tail:
        raise _fail(sentence, f"no target object found after '{cue.marker}'")
    if "and" in manip_words:
        raise _fail(sentence, "it names more than one manipulated object; one task moves one object")
    manipulated = parse_object_phrase(manip_words, sentence=sentence)
    if manipulated.count > 1:
        raise _fail(sentence, f"'{manipulated.phrase}' names {manipulated.count} objects; one task moves one object")
    pair_kind = cue.kind in ("bridge", "in_gap")
    groups = _split_and(cue.tail)
    if any(not g for g in groups):
        raise _fail(sentence, f"an empty object phrase around 'and' after '{cue.marker}'")
    targets: list[ObjectRef] = []
    for g in groups:
        ref = parse_object_phrase(g, sentence=sentence, implied_count=2 if pair_kind and len(groups) == 1 else 1,
                                  noun_for_one=manipulated.name)
        if ref.count > 2:
            raise _fail(sentence, f"'{ref.phrase}' names {ref.count} objects; relations take one or two targets")
        targets.extend([ref] * ref.count)
    relation = resolve_relation(cue, manipulated, tuple(targets))
    needed = TARGETS_PER_RELATION[relation]
    if len(targets) != needed:
        found = ", ".join(f"'{t.phrase}'" for t in dict.fromkeys(targets))
        raise _fail(sentence, f"the relation '{relation}' ('{cue.marker}') needs {needed} target object(s), "
                              f"found {len(targets)} ({found})")
    return TaskSpec(manipulated=manipulated, targets=tuple(targets), relation=relation,
                    orientation=cue.orientation, instruction=sentence)
