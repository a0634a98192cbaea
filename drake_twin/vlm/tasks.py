"""TaskSpec from a VLM: the paper's object question plus the rule parser's relation.

Design: the two sources are each used for what they are good at.

- The relation and orientation come from the *sentence's words*
  (:func:`~drake_twin.perception.parse_relation_cue`): "into", "as a bridge on",
  "upside down" are unambiguous text, and a VLM answer that disagreed with them
  would be wrong. The cue is parsed before the VLM is asked, so a sentence
  without a supported relation fails fast and offline.
- The object names come from the *VLM*, which sees the image and can name what
  the sentence only describes ("the fruit" → "banana").
- When the rule parser also understands the whole sentence, each VLM name is
  matched to the sentence's ref with the same noun, which contributes what the
  VLM left out (colour, qualifier such as "right", attributes, the phrase).
  "the two boxes" answered as one name "box" is expanded to the two targets the
  sentence asked for.

The VLM must name exactly one manipulated object and exactly the number of
other objects the relation needs (1, or 2 for bridge / in_gap); otherwise a
:class:`~drake_twin.errors.VLMError` quotes its answer.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drake_twin.errors import InstructionParseError, VLMError
from drake_twin.perception import (
    TARGETS_PER_RELATION,
    ObjectRef,
    TaskSpec,
    parse_instruction,
    parse_object_phrase,
    parse_relation_cue,
    resolve_relation,
)
from drake_twin.vlm.answers import parse_objects_answer
from drake_twin.vlm.prompts import OBJECTS_SCHEMA, objects_prompt
from drake_twin.vlm.protocol import VLM

__all__ = ["taskspec_from_vlm"]


def _ref_from_name(name: str, answer: str, *, implied_count: int = 1, noun_for_one: str | None = None) -> ObjectRef:
    try:
        return parse_object_phrase(name, implied_count=implied_count, noun_for_one=noun_for_one)
    except InstructionParseError:
        raise VLMError(f"the VLM named an object {name!r} that is not a noun phrase; its answer: {answer[:200]!r}") from None


def _merge(ref: ObjectRef, sentence_refs: list[ObjectRef]) -> ObjectRef:
    """``ref`` completed by the first unused sentence ref with the same noun (consumed)."""
    for i, s in enumerate(sentence_refs):
        if s.name == ref.name:
            del sentence_refs[i]
            return dataclasses.replace(
                ref,
                colour=ref.colour or s.colour,
                qualifier=ref.qualifier or s.qualifier,
                attributes=ref.attributes or s.attributes,
                phrase=s.phrase,
                count=max(ref.count, s.count),
            )
    return ref


def taskspec_from_vlm(vlm: VLM, image: np.ndarray, instruction: str) -> TaskSpec:
    """Ask ``vlm`` which objects in ``image`` (``(H, W, 3)`` uint8 RGB scene view) the
    ``instruction`` involves, and combine with the sentence's relation words."""
    cue = parse_relation_cue(instruction)
    answer = vlm.ask(objects_prompt(instruction), [image], schema=OBJECTS_SCHEMA)
    manipulated_names, other_names = parse_objects_answer(answer)
    if len(manipulated_names) != 1:
        raise VLMError(f"the VLM named {len(manipulated_names)} manipulated objects {manipulated_names}; a task "
                       f"moves exactly one. Its answer: {answer[:200]!r}")
    pair = cue.kind in ("bridge", "in_gap")
    try:
        rule: TaskSpec | None = parse_instruction(instruction)
    except InstructionParseError:
        rule = None
    manipulated = _ref_from_name(manipulated_names[0], answer)
    others = [_ref_from_name(n, answer, implied_count=2 if pair and len(other_names) == 1 else 1,
                             noun_for_one=manipulated.name) for n in other_names]
    if rule is not None:
        manipulated = _merge(manipulated, [rule.manipulated])
        sentence_targets = list(rule.targets)
        others = [_merge(o, sentence_targets) for o in others]
    # one name for a counted group ("box" for "the two boxes") stands for the whole group
    targets = [others[0]] * others[0].count if len(others) == 1 else list(others)
    relation = resolve_relation(cue, manipulated, tuple(targets))
    needed = TARGETS_PER_RELATION[relation]
    if len(targets) != needed:
        raise VLMError(
            f"the VLM named {len(other_names)} other object(s) {other_names} for the instruction "
            f"{instruction!r}, but its relation {relation!r} ('{cue.marker}') needs {needed}. "
            f"Its answer: {answer[:200]!r}"
        )
    return TaskSpec(manipulated=manipulated, targets=tuple(targets), relation=relation,
                    orientation=cue.orientation, instruction=instruction)
