"""TaskSpec → success condition: the predicate tree the geometric judge evaluates.

==========  ==========================  ======================================
relation    targets                     predicate (drake_twin.predicates)
==========  ==========================  ======================================
in          container                   ``in(manipulated, container)``
on          support                     ``on(manipulated, support)``
stack_on    base object                 ``stacked(manipulated, base)``
bridge      two supports                ``bridge(manipulated, a, b)``
in_gap      two sides                   ``in_gap(manipulated, a, b)``
==========  ==========================  ======================================

``orientation`` adds ``upright(manipulated)`` or ``upside_down(manipulated)``
(``any`` adds nothing); the two are joined with ``all``.
"""

from __future__ import annotations

from typing import Sequence

from drake_twin.errors import ConfigError, choices
from drake_twin.predicates import validate_condition

__all__ = ["RELATION_PREDICATES", "ORIENTATION_PREDICATES", "success_condition"]

#: TaskSpec relation → (predicate name, number of targets).
RELATION_PREDICATES: dict[str, tuple[str, int]] = {
    "in": ("in", 1), "on": ("on", 1), "stack_on": ("stacked", 1), "bridge": ("bridge", 2), "in_gap": ("in_gap", 2),
}
#: TaskSpec orientation → predicate name (None: unconstrained).
ORIENTATION_PREDICATES: dict[str, str | None] = {"any": None, "upright": "upright", "upside_down": "upside_down"}


def success_condition(relation: str, orientation: str, manipulated: str, targets: Sequence[str]) -> dict:
    """Condition tree for ``manipulated`` ending in ``relation`` with ``targets``
    (object names as in the judge's bodies), e.g.
    ``{"all": [{"on": ["cup", "box"]}, {"upright": ["cup"]}]}``."""
    if relation not in RELATION_PREDICATES:
        raise ConfigError(f"unknown relation {relation!r}. Valid choices: {choices(RELATION_PREDICATES)}")
    if orientation not in ORIENTATION_PREDICATES:
        raise ConfigError(f"unknown orientation {orientation!r}. Valid choices: {choices(ORIENTATION_PREDICATES)}")
    predicate, count = RELATION_PREDICATES[relation]
    targets = list(targets)
    if len(targets) != count:
        raise ConfigError(f"relation {relation!r} needs {count} target object(s), got {len(targets)}: {targets}")
    if manipulated in targets:
        raise ConfigError(f"the manipulated object {manipulated!r} cannot also be a target")
    condition: dict = {predicate: [manipulated, *targets]}
    extra = ORIENTATION_PREDICATES[orientation]
    if extra is not None:
        condition = {"all": [condition, {extra: [manipulated]}]}
    validate_condition(condition, {manipulated, *targets})
    return condition
