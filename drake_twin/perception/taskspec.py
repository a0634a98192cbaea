"""The TaskSpec: what one instruction sentence asks the robot to do.

A TaskSpec names the *manipulated* object (the one the robot grasps), the
*targets* (the other interactive objects of the paper: the container, the
support, the two supports of a bridge) and the relation the manipulated object
must end in with respect to the targets:

============  =========  ====================================================
relation      targets    meaning
============  =========  ====================================================
``in``        1          inside a container (basket, cup, box, can)
``on``        1          resting on top of a support
``stack_on``  1          stacked on another stackable object (cube on cube)
``bridge``    2          resting on *both* targets at once, spanning them
``in_gap``    2          inside the gap between the two targets
============  =========  ====================================================

``orientation`` constrains the manipulated object's final attitude:
``upright`` (its opening faces up, +z), ``upside_down`` (opening down) or ``any``.

Groups: "the two boxes" is expanded into two identical :class:`ObjectRef` s
in ``targets`` (same name, colour, phrase), each with ``count=2``. ``count`` is the size of the group the phrase names, so grounding
knows that identical refs must be matched to *distinct* segments. A ref named on
its own ("the left box") has ``count=1``. The planner can therefore always rely
on ``len(targets)`` being the number of objects the relation needs.

JSON form (``to_dict``/``from_dict``) is versioned with ``format`` and ``version``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from drake_twin.errors import InstructionParseError, choices

__all__ = [
    "RELATIONS",
    "ORIENTATIONS",
    "QUALIFIERS",
    "TARGETS_PER_RELATION",
    "TASKSPEC_FORMAT",
    "TASKSPEC_VERSION",
    "ObjectRef",
    "TaskSpec",
]

TASKSPEC_FORMAT = "drake_twin.taskspec"
TASKSPEC_VERSION = 1

Relation = Literal["in", "on", "stack_on", "bridge", "in_gap"]
Orientation = Literal["any", "upright", "upside_down"]

RELATIONS: tuple[str, ...] = ("in", "on", "stack_on", "bridge", "in_gap")
ORIENTATIONS: tuple[str, ...] = ("any", "upright", "upside_down")
QUALIFIERS: tuple[str, ...] = (
    "left", "right", "front", "back", "middle", "nearest", "farthest", "biggest", "smallest",
)
TARGETS_PER_RELATION: dict[str, int] = {"in": 1, "on": 1, "stack_on": 1, "bridge": 2, "in_gap": 2}

_REF_KEYS = ("name", "colour", "attributes", "qualifier", "phrase", "count")
_SPEC_KEYS = ("format", "version", "instruction", "relation", "orientation", "manipulated", "targets")


@dataclass(frozen=True)
class ObjectRef:
    """One object as the sentence describes it.

    ``name`` is the canonical singular noun ("cup", "box"); ``colour`` the first
    colour word; ``attributes`` the other modifiers in sentence order ("long",
    "cutlery", "wooden"); ``qualifier`` a spatial or size selector, one of
    :data:`QUALIFIERS`; ``phrase`` the original words; ``count`` the size of the
    group the phrase names (see the module docstring)."""

    name: str
    colour: str | None = None
    attributes: tuple[str, ...] = ()
    qualifier: str | None = None
    phrase: str = ""
    count: int = 1

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise InstructionParseError(f"an object reference needs a non-empty name, got {self.name!r}")
        if self.qualifier is not None and self.qualifier not in QUALIFIERS:
            raise InstructionParseError(
                f"object qualifier {self.qualifier!r} is invalid. Valid choices: {choices(QUALIFIERS)}"
            )
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 1:
            raise InstructionParseError(f"object count must be a positive integer, got {self.count!r}")
        object.__setattr__(self, "attributes", tuple(self.attributes))

    def describe(self) -> str:
        """Short text: ``"right wooden box"``."""
        words = [w for w in (self.qualifier, self.colour, *self.attributes, self.name) if w]
        return " ".join(words)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "colour": self.colour,
            "attributes": list(self.attributes),
            "qualifier": self.qualifier,
            "phrase": self.phrase,
            "count": self.count,
        }

    @classmethod
    def from_dict(cls, data: Any, *, where: str = "object") -> "ObjectRef":
        if not isinstance(data, dict):
            raise InstructionParseError(f"{where}: expected a JSON object, got {data!r}")
        unknown = sorted(set(data) - set(_REF_KEYS))
        if unknown:
            raise InstructionParseError(f"{where}: unknown key {unknown[0]!r}. Valid keys: {choices(_REF_KEYS)}")
        if "name" not in data:
            raise InstructionParseError(f"{where}: required key 'name' is missing")
        attributes = data.get("attributes", [])
        if not isinstance(attributes, list) or not all(isinstance(a, str) for a in attributes):
            raise InstructionParseError(f"{where}: 'attributes' must be a list of strings, got {attributes!r}")
        try:
            return cls(
                name=data["name"],
                colour=data.get("colour"),
                attributes=tuple(attributes),
                qualifier=data.get("qualifier"),
                phrase=str(data.get("phrase", "")),
                count=data.get("count", 1),
            )
        except InstructionParseError as exc:
            raise InstructionParseError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class TaskSpec:
    """What the instruction asks: ``manipulated`` must end ``relation`` the
    ``targets`` with ``orientation``. ``len(targets)`` is
    ``TARGETS_PER_RELATION[relation]``; the constructor checks it."""

    manipulated: ObjectRef
    targets: tuple[ObjectRef, ...]
    relation: Relation
    orientation: Orientation = "any"
    instruction: str = ""

    def __post_init__(self):
        object.__setattr__(self, "targets", tuple(self.targets))
        if self.relation not in RELATIONS:
            raise InstructionParseError(f"relation {self.relation!r} is invalid. Valid choices: {choices(RELATIONS)}")
        if self.orientation not in ORIENTATIONS:
            raise InstructionParseError(
                f"orientation {self.orientation!r} is invalid. Valid choices: {choices(ORIENTATIONS)}"
            )
        needed = TARGETS_PER_RELATION[self.relation]
        if len(self.targets) != needed:
            raise InstructionParseError(
                f"relation {self.relation!r} needs {needed} target object(s), got {len(self.targets)}"
                + (f" ({', '.join(t.describe() for t in self.targets)})" if self.targets else "")
            )

    def describe(self) -> str:
        """Human-readable multi-line summary (what ``drake-twin parse`` prints)."""
        lines = [
            f"instruction: {self.instruction}",
            f"manipulated: {_describe_ref(self.manipulated)}",
        ]
        for i, t in enumerate(self.targets):
            lines.append(f"target {i}:    {_describe_ref(t)}")
        lines.append(f"relation:    {self.relation}")
        lines.append(f"orientation: {self.orientation}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "format": TASKSPEC_FORMAT,
            "version": TASKSPEC_VERSION,
            "instruction": self.instruction,
            "relation": self.relation,
            "orientation": self.orientation,
            "manipulated": self.manipulated.to_dict(),
            "targets": [t.to_dict() for t in self.targets],
        }

    @classmethod
    def from_dict(cls, data: Any, *, where: str = "taskspec") -> "TaskSpec":
        if not isinstance(data, dict):
            raise InstructionParseError(f"{where}: expected a JSON object, got {type(data).__name__}")
        if data.get("format") != TASKSPEC_FORMAT:
            raise InstructionParseError(f"{where}: 'format' must be {TASKSPEC_FORMAT!r}, got {data.get('format')!r}")
        if data.get("version") != TASKSPEC_VERSION:
            raise InstructionParseError(
                f"{where}: unsupported TaskSpec version {data.get('version')!r}; this version reads {TASKSPEC_VERSION}"
            )
        unknown = sorted(set(data) - set(_SPEC_KEYS))
        if unknown:
            raise InstructionParseError(f"{where}: unknown key {unknown[0]!r}. Valid keys: {choices(_SPEC_KEYS)}")
        for key in ("relation", "manipulated", "targets"):
            if key not in data:
                raise InstructionParseError(f"{where}: required key {key!r} is missing")
        if not isinstance(data["targets"], list):
            raise InstructionParseError(f"{where}: 'targets' must be a list, got {data['targets']!r}")
        try:
            return cls(
                manipulated=ObjectRef.from_dict(data["manipulated"], where=f"{where}.manipulated"),
                targets=tuple(
                    ObjectRef.from_dict(t, where=f"{where}.targets[{i}]") for i, t in enumerate(data["targets"])
                ),
                relation=data["relation"],
                orientation=data.get("orientation", "any"),
                instruction=str(data.get("instruction", "")),
            )
        except InstructionParseError as exc:
            msg = str(exc)
            raise InstructionParseError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def _describe_ref(ref: ObjectRef) -> str:
    extra = f", one of {ref.count}" if ref.count > 1 else ""
    return f"{ref.describe()}  (\"{ref.phrase}\"{extra})"
