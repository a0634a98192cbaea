"""drake_twin.vlm: an optional vision-language model behind one Protocol.

:class:`OpenAIChatClient` talks to any OpenAI-compatible chat-completions server
(standard library only); :mod:`~drake_twin.vlm.prompts` holds the paper's
questions and their JSON schemas, :mod:`~drake_twin.vlm.answers` the strict
answer parsers, :func:`taskspec_from_vlm` the VLM route to a TaskSpec (see
docs/architecture.md).
"""

from drake_twin.vlm.answers import parse_material, parse_objects_answer, parse_yes_no
from drake_twin.vlm.client import OpenAIChatClient
from drake_twin.vlm.prompts import (
    OBJECTS_SCHEMA,
    YES_NO_SCHEMA,
    grasp_prompt,
    material_prompt,
    material_schema,
    objects_prompt,
    outcome_prompt,
)
from drake_twin.vlm.protocol import VLM, VLMConfig, encode_png
from drake_twin.vlm.tasks import taskspec_from_vlm

__all__ = [
    "OBJECTS_SCHEMA",
    "OpenAIChatClient",
    "VLM",
    "VLMConfig",
    "YES_NO_SCHEMA",
    "encode_png",
    "grasp_prompt",
    "material_prompt",
    "material_schema",
    "objects_prompt",
    "outcome_prompt",
    "parse_material",
    "parse_objects_answer",
    "parse_yes_no",
    "taskspec_from_vlm",
]
