"""The questions the pipeline asks a VLM, worded as in the paper, and the JSON
schemas their answers must follow (strict: every key required, nothing extra).

=================  =====================================  ======================
question           images                                 answer schema
=================  =====================================  ======================
objects involved   the scene view                         ``OBJECTS_SCHEMA``
outcome judge      one rendered outcome of a simulation   ``YES_NO_SCHEMA``
grasp check        the gripper camera after closing       ``YES_NO_SCHEMA``
material           a crop or view of the object           ``material_schema``
=================  =====================================  ======================
"""

from __future__ import annotations

from typing import Sequence

from drake_twin.errors import VLMError

__all__ = [
    "OBJECTS_SCHEMA",
    "YES_NO_SCHEMA",
    "material_schema",
    "objects_prompt",
    "outcome_prompt",
    "grasp_prompt",
    "material_prompt",
]

OBJECTS_SCHEMA: dict = {
    "title": "objects_involved",
    "type": "object",
    "properties": {
        "manipulated": {"type": "array", "items": {"type": "string"},
                        "description": "directly manipulated objects (the one the robot moves)"},
        "others": {"type": "array", "items": {"type": "string"},
                   "description": "other interactive objects (containers, supports)"},
    },
    "required": ["manipulated", "others"],
    "additionalProperties": False,
}

YES_NO_SCHEMA: dict = {
    "title": "yes_no",
    "type": "object",
    "properties": {"answer": {"type": "string", "enum": ["yes", "no"]}},
    "required": ["answer"],
    "additionalProperties": False,
}

_JSON_OBJECTS = ('Answer only with JSON: {"manipulated": ["<name>"], "others": ["<name>", ...]}, '
                 "one short noun phrase per object, with its colour or position when that tells it apart.")
_JSON_YES_NO = 'Answer only with JSON: {"answer": "yes"} or {"answer": "no"}.'


def material_schema(materials: Sequence[str]) -> dict:
    """Schema of a material answer restricted to ``materials``."""
    valid = _check_materials(materials)
    return {
        "title": "material",
        "type": "object",
        "properties": {"material": {"type": "string", "enum": valid}},
        "required": ["material"],
        "additionalProperties": False,
    }


def objects_prompt(instruction: str) -> str:
    """The paper's object question for the scene image."""
    return (
        f"What objects in the picture are involved in the task '{instruction}'? Return their names in two "
        "categories as directly manipulated objects and other interactive objects. " + _JSON_OBJECTS
    )


def outcome_prompt(instruction: str) -> str:
    """Judge one simulated outcome image against the instruction (strict yes / no)."""
    return (
        f"The picture shows the result of a robot executing the task '{instruction}' in simulation. "
        "Does the scene satisfy the task exactly, including the required object, target and orientation "
        "(upright means the opening faces up, upside down means it faces down)? If you are unsure, "
        "answer no. " + _JSON_YES_NO
    )


def grasp_prompt(object_name: str) -> str:
    """Did the gripper grasp ``object_name``? (gripper camera image after closing)."""
    return (
        f"The picture is taken by the robot's wrist camera after the gripper closed. Is the {object_name} held "
        "between the gripper fingers (not on the table, not beside the fingers)? If you are unsure, answer no. "
        + _JSON_YES_NO
    )


def material_prompt(object_name: str, materials: Sequence[str]) -> str:
    """Which of ``materials`` is ``object_name`` made of?"""
    valid = _check_materials(materials)
    listed = ", ".join(valid)
    return (
        f"What material is the {object_name} in the picture mainly made of? Choose exactly one of: {listed}. "
        'Answer only with JSON: {"material": "<one of the choices>"}.'
    )


def _check_materials(materials: Sequence[str]) -> list[str]:
    valid = [str(m) for m in materials]
    if not valid or any(not m.strip() for m in valid) or len(set(valid)) != len(valid):
        raise VLMError(f"the material question needs a non-empty list of distinct names, got {list(materials)!r}")
    return valid
