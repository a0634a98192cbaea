"""Outcome judges: was a simulated release a success?

A judge is called on one :class:`~drake_twin.sim.rollout.Outcome` and answers
``True`` / ``False`` (the rollout code accepts a float in [0, 1] as well).

- :class:`GeometricJudge`: the task's condition tree (:mod:`.taskmap`) evaluated by
  :func:`drake_twin.predicates.evaluate` on the twins at their final poses; each
  twin is a :class:`~drake_twin.predicates.Body` from its mesh vertices (in its
  frame O) and its opening axis when it is a container. An outcome that started in
  penetration, or in which the manipulated twin fell off the table, fails without
  looking further.
- :class:`VLMJudge`: the outcome image (rendered by the outcome camera) and the
  instruction go to a VLM with :func:`drake_twin.vlm.outcome_prompt`; the answer is
  parsed strictly by :func:`drake_twin.vlm.parse_yes_no`. ``vlm`` is anything with
  ``ask(prompt, images, *, schema)`` (duck-typed; :class:`drake_twin.vlm.OpenAIChatClient`).
- :class:`BothJudge`: success only when both agree it is; every disagreement is
  logged and kept in ``disagreements`` (the paper's checker failures were mostly
  upright vs upside-down confusions: these are the cases to look at).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np

from drake_twin.errors import ConfigError, DrakeTwinError
from drake_twin.predicates import Body, Tolerances, evaluate, validate_condition
from drake_twin.sim.camera import OutcomeCameraConfig

__all__ = ["JudgeConfig", "TwinGeometry", "GeometricJudge", "VLMJudge", "BothJudge", "make_judge"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JudgeConfig:
    """``kind``: which judge labels rollouts; ``require_rest``: an outcome still moving
    at the horizon fails (the drop has not finished). Tolerances in metres / degrees
    (see :class:`drake_twin.predicates.Tolerances`). ``camera``: the outcome camera
    (aimed at the interaction region's centre) that renders each rollout for the VLM
    (kinds ``vlm`` and ``both``); the planner saves its pictures as ``outcomes/<i>.png``."""

    kind: Literal["geometric", "vlm", "both"] = "geometric"
    require_rest: bool = False
    contact: float = 0.015
    penetration: float = 0.01
    footprint_margin: float = 0.005
    tilt_deg: float = 30.0
    camera: OutcomeCameraConfig = field(default_factory=OutcomeCameraConfig)

    @property
    def needs_image(self) -> bool:
        """True when the judge looks at the rendered outcome (``vlm``, ``both``)."""
        return self.kind in ("vlm", "both")

    def tolerances(self) -> Tolerances:
        return Tolerances(contact=self.contact, penetration=self.penetration,
                          footprint_margin=self.footprint_margin, tilt=float(np.deg2rad(self.tilt_deg)))


@dataclass(frozen=True)
class TwinGeometry:
    """A twin for the judge: ``points_O (N, 3)`` mesh vertices in its frame O (m) and
    the unit ``opening_axis_O`` of a container (None otherwise)."""

    points_O: np.ndarray
    opening_axis_O: np.ndarray | None = None


class GeometricJudge:
    """Predicates on the final twin poses. ``condition``: a condition tree over the
    names of ``geometry``; ``manipulated``: the released twin's name."""

    def __init__(self, condition: Mapping, geometry: Mapping[str, TwinGeometry], manipulated: str, *,
                 config: JudgeConfig = JudgeConfig()):
        validate_condition(condition, set(geometry))
        if manipulated not in geometry:
            raise ConfigError(f"manipulated twin {manipulated!r} has no geometry; twins: {sorted(geometry)}")
        self.condition, self.geometry, self.manipulated, self.config = dict(condition), dict(geometry), manipulated, config
        self._tol = config.tolerances()

    def details(self, outcome) -> tuple[bool, dict[str, bool | str]]:
        """``(success, {predicate: value, ...})``; ``reason`` says why a rejected outcome failed."""
        if outcome.started_in_penetration:
            return False, {"reason": "started in penetration"}
        if self.manipulated in outcome.fallen:
            return False, {"reason": "fell off the table"}
        if self.config.require_rest and not outcome.at_rest:
            return False, {"reason": "not at rest at the horizon"}
        missing = [n for n in self.geometry if n not in outcome.X_WO]
        if missing:
            raise DrakeTwinError(f"outcome has no pose for twin(s) {missing}; it has {sorted(outcome.X_WO)}")
        bodies = {n: Body(n, outcome.X_WO[n], g.points_O, g.opening_axis_O) for n, g in self.geometry.items()}
        ok, details = evaluate(self.condition, bodies, self._tol)
        return bool(ok), dict(details)

    def __call__(self, outcome) -> bool:
        return self.details(outcome)[0]


class VLMJudge:
    """Asks ``vlm`` whether the rendered outcome satisfies ``instruction``."""

    def __init__(self, vlm, instruction: str):
        if not callable(getattr(vlm, "ask", None)):
            raise ConfigError(f"the VLM judge needs an object with ask(prompt, images, *, schema); got {type(vlm).__name__}")
        if not instruction or not instruction.strip():
            raise ConfigError("the VLM judge needs a non-empty instruction")
        self.vlm, self.instruction = vlm, instruction.strip()

    def __call__(self, outcome) -> bool:
        from drake_twin.vlm import YES_NO_SCHEMA, outcome_prompt, parse_yes_no

        if outcome.started_in_penetration:
            return False
        if outcome.image is None:
            raise DrakeTwinError("the VLM judge needs the outcome image: roll out with an outcome camera "
                                 "(drake_twin.sim.camera) or use the geometric judge")
        return parse_yes_no(self.vlm.ask(outcome_prompt(self.instruction), [outcome.image], schema=YES_NO_SCHEMA))


@dataclass
class BothJudge:
    """Success only when the geometric and the VLM judge both say so."""

    geometric: GeometricJudge
    vlm: VLMJudge
    disagreements: list[dict] = field(default_factory=list)
    calls: int = 0

    def __call__(self, outcome) -> bool:
        self.calls += 1
        geo, details = self.geometric.details(outcome)
        seen = self.vlm(outcome)
        if geo != seen:
            entry = {"call": self.calls, "geometric": geo, "vlm": seen, "predicates": details}
            self.disagreements.append(entry)
            log.info("judges disagree on rollout %d: geometric %s, VLM %s (%s)", self.calls, geo, seen, details)
        return bool(geo and seen)


def make_judge(config: JudgeConfig, condition: Mapping, geometry: Mapping[str, TwinGeometry], manipulated: str, *,
               instruction: str = "", vlm=None):
    """The judge ``config.kind`` names. A VLM judge without ``vlm`` is an error."""
    if config.kind == "geometric":
        return GeometricJudge(condition, geometry, manipulated, config=config)
    if vlm is None:
        raise ConfigError(f"judge.kind is {config.kind!r} but no VLM is configured; set vlm: in the planning config "
                          "or use judge.kind: geometric")
    if config.kind == "vlm":
        return VLMJudge(vlm, instruction)
    return BothJudge(GeometricJudge(condition, geometry, manipulated, config=config), VLMJudge(vlm, instruction))
