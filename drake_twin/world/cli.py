"""Entry points of ``drake-twin world render``, ``world execute`` and ``demo``
(dispatched from ``drake_twin.cli``). Argument handling only; the work is in the
session, observation and execution modules."""

from __future__ import annotations

import logging
import pathlib
import time

log = logging.getLogger(__name__)

__all__ = ["render", "execute", "demo", "demo_report", "default_session_dir"]


def default_session_dir(episode_dir: pathlib.Path) -> pathlib.Path:
    """The world session folder beside an Episode folder: ``EPISODE/../world_session``."""
    return pathlib.Path(episode_dir).resolve().parent / "world_session"


def render(args) -> int:
    from drake_twin.world.session import start_session

    session_dir = getattr(args, "session", None) or default_session_dir(args.out)
    start = time.perf_counter()
    session = start_session(args.scenario, args.seed, path=session_dir)
    built = time.perf_counter()
    session.observe(args.out)
    session.save()
    log.info("world '%s' seed %d: built in %.2f s, rendered %s in %.2f s; session %s",
             session.scenario.name, args.seed, built - start, args.out, time.perf_counter() - built, session_dir)
    if getattr(args, "html", None):
        from drake_twin.world.html import write_scene_html

        write_scene_html(session.world, args.html)
        log.info("scene HTML: %s", args.html)
    return 0


def execute(args) -> int:
    from drake_twin.plan import load_plan
    from drake_twin.world.session import load_session

    plan = load_plan(args.plan)
    session = load_session(args.session)
    from drake_twin.world.execute import execute_plan

    report = execute_plan(session, plan, out=args.out)
    session.save()
    log.info("%s phase: %s%s", plan.phase, "success" if report.success else "FAILURE",
             "" if report.success else f" ({report.reason})")
    return 0 if report.success else 1


def demo(args) -> int:
    from drake_twin.world.session import start_session

    out = pathlib.Path(args.out)
    session = start_session(args.scenario, args.seed, path=out / "world_session")
    session.observe(out / "episode")
    session.save()
    from drake_twin.world.html import write_scene_html

    write_scene_html(session.world, out / "scene.html")
    log.info("demo: Episode %s, scene %s", out / "episode", out / "scene.html")
    if getattr(args, "observe_only", False):
        return 0
    return _demo_loop(session, out, args)


DEMO_CANDIDATES = 48
"""Placement candidates in the demo (the planner's default is 128): keeps ``make demo``
within a few minutes on 2 cores; the cube-in-box task needs few."""


def _demo_loop(session, out: pathlib.Path, args) -> int:
    """Plan grasp → execute → plan place (from the held-object Episode) → execute
    (:func:`drake_twin.world.trial.run_trial`); everything crosses through Episode
    folders and plan.json files."""
    import dataclasses

    from drake_twin.config import load_config
    from drake_twin.planning.planner import PlanConfig
    from drake_twin.runtime.files import atomic_write_yaml
    from drake_twin.world.trial import run_trial

    config = load_config(PlanConfig, getattr(args, "config", None))
    if getattr(args, "config", None) is None:
        config = dataclasses.replace(config, candidates=dataclasses.replace(config.candidates, num_candidates=DEMO_CANDIDATES))
    trial = run_trial(session.scenario, args.seed, out, config, session=session, review_html=True)
    atomic_write_yaml(out / "summary.yaml", trial.to_dict())
    print(demo_report(trial, out))
    log.info("demo: task %s%s; summary %s", "SUCCEEDED" if trial.success else "FAILED",
             "" if trial.success else f" at {trial.failed_stage} ({trial.reason})", out / "summary.yaml")
    return 0 if trial.success else 1


def demo_report(trial, out: pathlib.Path) -> str:
    """The demo's short report of a :class:`~drake_twin.world.trial.TrialResult`: the
    verdict, each stage, the times, the predicted success and where to look."""
    mark = {True: "ok", False: "FAILED", None: "-"}
    lines = [f"demo: task {trial.scenario} (seed {trial.seed}): " + ("SUCCESS" if trial.success else
             f"FAILURE at {trial.failed_stage} ({trial.reason})")]
    lines.append("  stages: " + ", ".join(f"{k} {mark[v]}" for k, v in trial.stages.items()))
    t = trial.timings
    times = [f"{k.removesuffix('_s').replace('_', ' ')} {t[k]:.1f} s" for k in
             ("world_render_s", "grasp_plan_s", "grasp_execute_s", "place_plan_s", "place_execute_s") if k in t]
    lines.append("  times: " + ", ".join(times))
    if trial.predicted is not None:
        lines.append(f"  predicted success of the place plan: {trial.predicted:.2f}")
    pages = [p for p in (out / "plan_grasp" / "review.html", out / "plan_place" / "review.html") if p.is_file()]
    lines.append("  review: " + (", ".join(str(p) for p in pages) if pages else "no review page written"))
    lines.append(f"  summary: {out / 'summary.yaml'}")
    return "\n".join(lines)
