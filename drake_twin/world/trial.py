"""One trial of the paper's two-phase loop, stage by stage: ``run_trial``.

world render → plan grasp → world execute → plan place (from the held-object
Episode) → world execute. Everything crosses through Episode folders and plan.json
files; the planner never sees the world. ``drake-twin demo`` and the Table II
benchmark (``benchmarks/tasks.py``) both run this loop.

Layout of ``out_dir``::

    episode/ episode_1/ episode_2/   what the planner reads
    plan_grasp/ plan_place/          the planner's run folders
    world_session/                   true state, gt/<episode>/, outcome_<step>.png, report_<step>.yaml
    trial.json                       the TrialResult

Stages (:data:`STAGES`, in order) and how each is decided, from the files:

- ``perceived``: the instruction's objects were grounded in the grasp view (the run
  folder got ``perception.json``, or perception failed only at grasp proposal, a
  PlanningError);
- ``grasp_planned``: the grasp ``plan()`` returned a Plan (grasps proposed, filtered,
  reachable and collision-free);
- ``grasp_executed``: the world's grasp check holds the manipulated object;
- ``twin_ok``: the place phase built its twins and every twin is within
  ``twin_chamfer_ok`` (Chamfer, m) of its true object (:func:`~drake_twin.world.gap.measure_gap`);
  a diagnostic — the loop goes on when it fails, and it is a trial's
  ``failed_stage`` only when the place phase built no twins;
- ``reachable``: ``plan_place/candidates.json`` has an IK-reachable candidate;
- ``sim_success``: a rollout of one was judged a success;
- ``trajectory``: a collision-free trajectory to one was found (the place Plan);
- ``executed``: the world's ground-truth task condition holds after the release.
"""

from __future__ import annotations

import json
import logging
import pathlib
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from drake_twin.errors import DrakeTwinError, PlanningError

log = logging.getLogger(__name__)

__all__ = ["STAGES", "TrialResult", "run_trial"]

STAGES = ("perceived", "grasp_planned", "grasp_executed", "twin_ok", "reachable", "sim_success",
          "trajectory", "executed")

TWIN_CHAMFER_OK = 0.01
"""m: a twin whose mean Chamfer distance to its true object is below this is 'OK'
(about the finger-pad half-width; a larger error moves a release off a 5 cm cube)."""


@dataclass
class TrialResult:
    """Outcome of one trial. ``stages``: stage → True / False / None (not reached);
    ``failed_stage``: the first False stage of a failed trial (None on success);
    ``timings`` in s; ``gap``: per phase, the :class:`~drake_twin.world.gap.TwinGap` dicts."""

    scenario: str
    seed: int
    success: bool
    stages: dict[str, bool | None]
    failed_stage: str | None
    reason: str
    timings: dict[str, float] = field(default_factory=dict)
    gap: dict[str, list[dict]] = field(default_factory=dict)
    predicted: float | None = None
    out_dir: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrialResult":
        return cls(**data)


def _place_stages(run_dir: pathlib.Path) -> dict[str, bool | None]:
    """``reachable`` / ``sim_success`` from a place run folder's candidates.json."""
    path = run_dir / "candidates.json"
    if not path.is_file():
        return {"reachable": None, "sim_success": None}
    stored = json.loads(path.read_text())
    rows = stored.get("data", stored).get("candidates", [])
    reachable = [r for r in rows if r.get("reachable")]
    return {"reachable": bool(reachable),
            "sim_success": (any((r.get("label") or 0) > 0 for r in reachable) if reachable else None)}


def _plan_timings(run_dir: pathlib.Path, prefix: str) -> dict[str, float]:
    """Stage timings the planner wrote (plan.json metadata or candidates.json)."""
    out = {}
    for name in ("plan.json", "candidates.json"):
        path = run_dir / name
        if path.is_file():
            data = json.loads(path.read_text())
            data = data.get("data", data)
            timings = data.get("metadata", {}).get("timings", data.get("timings", {})) if isinstance(data, dict) else {}
            out.update({f"{prefix}.{k}": float(v) for k, v in timings.items()})
    return out


def run_trial(scenario, seed: int, out_dir: str | pathlib.Path, planner_config=None, *,
              twin_chamfer_ok: float = TWIN_CHAMFER_OK, review_html: bool = False, session=None) -> TrialResult:
    """Run one trial of ``scenario`` (name, path or Scenario) with ``seed`` (layout, yaw,
    sensor and execution noise) into ``out_dir``; ``planner_config``: a
    :class:`drake_twin.planning.planner.PlanConfig` (None: the planner's defaults).
    ``session``: a :class:`~drake_twin.world.session.WorldSession` that has already
    rendered ``out_dir/episode`` (the demo's), else one is started. Planner errors end
    the trial at their stage; they are not raised. Writes ``out_dir/trial.json``."""
    from drake_twin.planning.planner import PlanConfig, plan
    from drake_twin.runtime.files import atomic_write_json
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.gap import measure_gap
    from drake_twin.world.session import start_session

    out = pathlib.Path(out_dir)
    config = planner_config or PlanConfig()
    stages: dict[str, bool | None] = {s: None for s in STAGES}
    timings: dict[str, float] = {}
    gap: dict[str, list[dict]] = {}
    reason, predicted = "", None
    t = time.perf_counter()
    if session is None:
        session = start_session(scenario, seed, path=out / "world_session")
        session.observe(out / "episode")
        session.save()
    timings["world_render_s"] = time.perf_counter() - t
    episode = out / "episode"
    for step, phase in enumerate(("grasp", "place")):
        run_dir = out / f"plan_{phase}"
        t = time.perf_counter()
        error = None
        try:
            previous = out / "plan_grasp" if phase == "place" else None  # the grasp run folder is the place prior
            result = plan(episode, config, out_dir=run_dir, seed=seed, phase=phase, review_html=review_html,
                          previous_run=previous)
        except DrakeTwinError as exc:
            result, error, reason = None, exc, f"{phase} planning ({type(exc).__name__}): {exc}"
        timings[f"{phase}_plan_s"] = time.perf_counter() - t
        timings.update(_plan_timings(run_dir, phase))
        gap[phase] = [g.to_dict() for g in measure_gap(run_dir, session.path / "gt" / episode.name, session.world)]
        if phase == "grasp":
            # grasp proposal runs inside perception and raises PlanningError: the objects were grounded
            stages["perceived"] = (run_dir / "perception.json").is_file() or isinstance(error, PlanningError)
            stages["grasp_planned"] = (result is not None) if stages["perceived"] else None
        else:
            twins_built = (run_dir / "twins" / "twins.json").is_file()
            stages["twin_ok"] = twins_built and bool(gap[phase]) and all(g["chamfer"] <= twin_chamfer_ok for g in gap[phase])
            stages.update(_place_stages(run_dir))
            stages["trajectory"] = result is not None if stages["sim_success"] else None
        if result is None:
            break
        t = time.perf_counter()
        report = execute_plan(session, result, out=out / f"episode_{step + 1}")
        session.save()
        timings[f"{phase}_execute_s"] = time.perf_counter() - t
        stages["grasp_executed" if phase == "grasp" else "executed"] = bool(report.success)
        reason = f"{phase} execution: {report.reason}"
        if phase == "place":
            predicted = result.success_probability
        log.info("trial %s seed %d: %s planned in %.1f s, executed: %s (%s)", session.scenario.name, seed, phase,
                 timings[f"{phase}_plan_s"], "success" if report.success else "FAILURE", report.reason)
        if not report.success:
            break
        episode = out / f"episode_{step + 1}"
    success = stages["executed"] is True
    failed = None
    if not success:  # twin_ok is a diagnostic: it is the failed stage only when no twin could be built
        failed = next((s for s in STAGES if s != "twin_ok" and stages[s] is False), None)
        failed = failed or ("twin_ok" if stages["twin_ok"] is False else "executed")
    trial = TrialResult(scenario=session.scenario.name, seed=int(seed), success=success, stages=stages,
                        failed_stage=failed, reason=reason, timings={k: round(v, 3) for k, v in timings.items()},
                        gap=gap, predicted=predicted, out_dir=str(out))
    atomic_write_json(out / "trial.json", trial.to_dict())
    return trial
