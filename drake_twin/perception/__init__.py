"""drake_twin.perception (see docs/architecture.md)."""

from drake_twin.perception.parser import (
    RelationCue,
    parse_instruction,
    parse_object_phrase,
    parse_relation_cue,
    resolve_relation,
)
from drake_twin.perception.taskspec import (
    ORIENTATIONS,
    QUALIFIERS,
    RELATIONS,
    TARGETS_PER_RELATION,
    ObjectRef,
    TaskSpec,
)

__all__ = [
    # instruction → TaskSpec
    "ORIENTATIONS",
    "QUALIFIERS",
    "RELATIONS",
    "TARGETS_PER_RELATION",
    "ObjectRef",
    "RelationCue",
    "TaskSpec",
    "parse_instruction",
    "parse_object_phrase",
    "parse_relation_cue",
    "resolve_relation",
]
