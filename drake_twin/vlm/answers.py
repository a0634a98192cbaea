"""Strict parsers of VLM answers to the questions of :mod:`drake_twin.vlm.prompts`.

Each accepts the JSON its schema describes — optionally inside a Markdown code
fence, which local servers without ``response_format`` support often add — and,
for one-word questions, the bare word ("yes", "No.", "wood"). Anything else is a
:class:`~drake_twin.errors.VLMError` quoting (truncated) the answer: an
ambiguous answer is never read as yes.
"""

from __future__ import annotations

import json
import re
from typing import Any, Sequence

from drake_twin.errors import VLMError, choices

__all__ = ["parse_objects_answer", "parse_yes_no", "parse_material"]

_QUOTE_CHARS = 200
_FENCE = re.compile(r"^```(?:json)?\s*(.*?)\s*```$", re.DOTALL | re.IGNORECASE)


def _quote(text: str) -> str:
    text = str(text)
    return repr(text if len(text) <= _QUOTE_CHARS else text[:_QUOTE_CHARS] + "...")


def _json_object(text: str, what: str, keys: Sequence[str]) -> dict[str, Any]:
    if not isinstance(text, str):
        raise VLMError(f"the VLM's {what} answer is not text: {_quote(text)}")
    body = text.strip()
    fenced = _FENCE.match(body)
    if fenced:
        body = fenced.group(1)
    try:
        data = json.loads(body)
    except json.JSONDecodeError:
        raise VLMError(f"the VLM's {what} answer is not JSON with keys {choices(keys)}: {_quote(text)}") from None
    if not isinstance(data, dict):
        raise VLMError(f"the VLM's {what} answer is not a JSON object: {_quote(text)}")
    missing = [k for k in keys if k not in data]
    extra = sorted(set(data) - set(keys))
    if missing or extra:
        problem = f"missing key {missing[0]!r}" if missing else f"unexpected key {extra[0]!r}"
        raise VLMError(f"the VLM's {what} answer has {problem} (expected keys {choices(keys)}): {_quote(text)}")
    return data


def _names(value: Any, key: str, text: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise VLMError(f"the VLM's objects answer: {key!r} must be a list of non-empty names: {_quote(text)}")
    return [" ".join(v.split()) for v in value]


def parse_objects_answer(text: str) -> tuple[list[str], list[str]]:
    """``(manipulated, others)`` object names from the objects-involved answer."""
    data = _json_object(text, "objects", ("manipulated", "others"))
    manipulated = _names(data["manipulated"], "manipulated", text)
    others = _names(data["others"], "others", text)
    if not manipulated:
        raise VLMError(f"the VLM's objects answer names no manipulated object: {_quote(text)}")
    return manipulated, others


def _bare_word(text: str) -> str | None:
    word = text.strip().strip(".!\"'`").strip().lower()
    return word if re.fullmatch(r"[a-z][a-z _-]*", word) else None


def parse_yes_no(text: str) -> bool:
    """``True`` for yes, ``False`` for no; anything else is an error."""
    word = _bare_word(text) if isinstance(text, str) else None
    if word in ("yes", "no"):
        return word == "yes"
    data = _json_object(text, "yes/no", ("answer",))
    answer = data["answer"]
    if isinstance(answer, bool):
        return answer
    if isinstance(answer, str) and answer.strip().lower().rstrip(".") in ("yes", "no"):
        return answer.strip().lower().rstrip(".") == "yes"
    raise VLMError(f"the VLM's yes/no answer is neither 'yes' nor 'no': {_quote(text)}")


def parse_material(text: str, valid: Sequence[str]) -> str:
    """The material named in ``text``, spelled as in ``valid`` (case-insensitive match)."""
    by_lower = {str(v).lower(): str(v) for v in valid}
    if not by_lower:
        raise VLMError("parse_material needs a non-empty list of valid materials")
    word = _bare_word(text) if isinstance(text, str) else None
    if word is None or word not in by_lower:
        if isinstance(text, str) and text.strip().startswith(("{", "`")):
            value = _json_object(text, "material", ("material",))["material"]
            word = value.strip().lower() if isinstance(value, str) else None
    if word not in by_lower:
        raise VLMError(f"the VLM's material answer is not one of {choices(by_lower.values())}: {_quote(text)}")
    return by_lower[word]
