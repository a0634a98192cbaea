"""``plan(episode, config)``: one phase of the paper's two-phase loop, as a Plan.

Grasp phase (the gripper holds nothing): perceive → twins of the task objects →
planning scene → the ranked, instance-filtered grasps in order: IK of pre-grasp and
grasp, a collision-checked trajectory (:mod:`.trajectory`); the first feasible one
is the plan, the next feasible ones its alternatives.

Place phase (the gripper holds the manipulated object): targets + held object →
twins (the held one with its estimated ``X_GO``) → interaction region → candidates
(:mod:`.candidates`) → IK → contact rollouts of each release in the planning scene
(K perturbations each; K = 1 is the paper) → judge labels (:mod:`.judges`) → GP
ranker over SE(3) → the most probable candidate whose trajectory is collision-free.

Mesh sources (``mesh_source: auto``, the default): an object whose label names an
object-library *container* (basket, box, can, cup) gets the library mesh, aligned
to the view (the role the paper's Hunyuan3D plays) and collides through the
library's hollow pieces, so "in" is possible in simulation; every other object gets
the fitted primitive (true scale and pose from the cloud, no alignment: fast). The
log and ``twins/twins.json`` say which source each twin used.

Everything goes to the run folder (:mod:`drake_twin.runtime.run_folder`); twins and
rollouts are cached there by the hash of the inputs and the config.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from drake_twin.config import to_dict
from drake_twin.episode import Episode, load_episode
from drake_twin.errors import ConfigError, PlanningError
from drake_twin.geometry import invert, pose_from_dict, pose_to_dict
from drake_twin.perception.pipeline import PerceptionConfig
from drake_twin.plan import Plan, save_plan
from drake_twin.planning.candidates import CandidateConfig
from drake_twin.planning.judges import JudgeConfig
from drake_twin.planning.ranker import RankerConfig
from drake_twin.planning.trajectory import TrajectoryConfig
from drake_twin.runtime.executors import ExecutorConfig
from drake_twin.runtime.run_folder import RunFolder, hash_folder, stage_key
from drake_twin.sim.rollout import PerturbationConfig
from drake_twin.sim.scene import SimSettings
from drake_twin.twin.builder import TwinConfig
from drake_twin.vlm.protocol import VLMConfig

__all__ = ["PlanConfig", "plan", "decide_phase"]

log = logging.getLogger(__name__)


@dataclass
class PlanConfig:
    """The planning config (YAML via :func:`drake_twin.config.load_config`).

    ``held_width``: m; a gripper opening below it means the robot holds the object
    (``phase: auto``). ``max_grasps``: grasps tried in rank order. ``top_k``:
    alternatives kept in the plan. ``weld_targets``: targets are welded in rollouts
    (light thin-walled containers need 1 ms steps to settle as free bodies).
    ``obstacles``: the segments no task object was grounded to go into the planning
    scene as welded fitted twins, so trajectories avoid them.
    ``vlm``: the OpenAI-compatible server the ``vlm`` / ``both`` judges ask (None:
    no VLM; ``plan(vlm=...)`` may pass a client instead).
    ``robust_top``: the most probable simulated successes rolled out again under
    ``robust_perturbations`` (0: off); the plan takes the most robust of them.
    ``executor``: where the candidate rollouts run (serial, a process pool, Ray);
    every kind gives the same candidates and plan for a seed."""

    random_seed: int = 0
    phase: Literal["auto", "grasp", "place"] = "auto"
    robot: str = "kinova_gen3_lite"
    held_width: float = 0.08
    mesh_source: Literal["auto", "fit", "library"] = "auto"
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    perturbations: PerturbationConfig = field(default_factory=lambda: PerturbationConfig(count=1))
    robust_top: int = 8
    robust_perturbations: PerturbationConfig = field(default_factory=lambda: PerturbationConfig(
        count=4, include_nominal=False, position_sigma=0.005, rotation_sigma=0.05))
    sim: SimSettings = field(default_factory=SimSettings)
    weld_targets: bool = True
    judge: JudgeConfig = field(default_factory=JudgeConfig)
    ranker: RankerConfig = field(default_factory=RankerConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    max_grasps: int = 40
    top_k: int = 5
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    vlm: VLMConfig | None = None
    obstacles: bool = True

    def __post_init__(self):
        if self.max_grasps < 1 or self.top_k < 0 or self.robust_top < 0:
            raise ValueError("max_grasps must be >= 1, top_k >= 0 and robust_top >= 0")


def decide_phase(episode: Episode, config: PlanConfig, phase: str | None = None) -> str:
    """``grasp`` when the gripper holds nothing (no robot state, or open wider than
    ``held_width``), ``place`` otherwise; an explicit ``phase`` wins."""
    phase = phase or config.phase
    if phase not in ("auto", "grasp", "place"):
        raise ConfigError(f"unknown phase {phase!r}. Valid choices: 'auto', 'grasp', 'place'")
    if phase != "auto":
        return phase
    state = episode.robot_state
    if state is None or state.gripper_width is None:
        return "grasp"
    return "place" if state.gripper_width < config.held_width else "grasp"


def plan(episode: Episode | str | pathlib.Path, config: PlanConfig | None = None, *, out_dir: str | pathlib.Path,
         seed: int | None = None, phase: str | None = None, vlm=None, review_html: bool = True,
         previous_run: str | pathlib.Path | None = None) -> Plan:
    """Plan one phase for ``episode`` and write the run folder ``out_dir``.
    ``seed`` overrides ``config.random_seed``; ``vlm``: anything with
    ``ask(prompt, images, *, schema)`` for the ``vlm`` / ``both`` judges (default: an
    :class:`drake_twin.vlm.OpenAIChatClient` on ``config.vlm`` when the judge needs
    one); ``review_html`` also writes ``review.html`` (Meshcat,
    :func:`drake_twin.viz.write_review_html`, ~1-2 s). ``previous_run``: the grasp
    phase's run folder, a prior for the place phase (:mod:`drake_twin.planning.prior`:
    the held twin predicted from the grasp and refined locally, the targets reused;
    its hash joins the cache key); ignored by the grasp phase. Progress of the long stages is
    logged on ``drake_twin.planning.progress`` (``candidates 40/128``). Raises
    PlanningError when nothing is feasible."""
    from drake_twin.planning import _phases

    config = config or PlanConfig()
    if seed is not None:
        config = dataclasses.replace(config, random_seed=int(seed))
    if not isinstance(episode, Episode):
        episode = load_episode(episode)
    if vlm is None and config.vlm is not None and config.judge.needs_image:
        from drake_twin.vlm import OpenAIChatClient

        vlm = OpenAIChatClient(config.vlm)
    run = RunFolder(out_dir)
    with run.logging_to():
        start = time.perf_counter()
        chosen = decide_phase(episode, config, phase)
        inputs = {"episode": str(episode.path) if episode.path else None,
                  "files": hash_folder(episode.path) if episode.path else {}, "seed": config.random_seed,
                  "phase": chosen, "instruction": episode.instruction}
        prior = None
        if previous_run is not None and chosen == "place":
            from drake_twin.planning.prior import load_grasp_prior

            prior = load_grasp_prior(previous_run)
            inputs["previous_run"] = {"path": str(prior.path), "sha256": prior.sha256}
            log.info("plan: grasp-phase prior %s (sha %s)", prior.path, prior.sha256[:12])
        elif previous_run is not None:
            log.info("plan: previous run %s ignored by the grasp phase", previous_run)
        config_dict = to_dict(config)
        run.write_yaml("config.yaml", config_dict)
        run.write_json("inputs.json", inputs)
        # the executor changes where rollouts run, not their results: not part of the cache key
        key = stage_key(inputs, {k: v for k, v in config_dict.items() if k != "executor"})
        log.info("plan: %s phase for %s (seed %d, key %s)", chosen, inputs["episode"], config.random_seed, key[:12])
        runner = _phases.GraspPhase if chosen == "grasp" else _phases.PlacePhase
        result = runner(episode, config, run, key, vlm=vlm, prior=prior).run()
        result.metadata.setdefault("timings", {})["total_s"] = round(time.perf_counter() - start, 3)
        save_plan(result, run / "plan.json")
        log.info("plan: %s plan written to %s in %.1f s", chosen, run / "plan.json", time.perf_counter() - start)
        if review_html:
            _write_review(run)
    return result


def _write_review(run: RunFolder) -> None:
    """``review.html`` in the run folder; viz is optional, so a failure only warns."""
    try:
        from drake_twin.viz import write_review_html

        write_review_html(run.path)
    except Exception as exc:  # noqa: BLE001 - the plan is written; the page is a convenience
        log.warning("plan: review.html not written (%s: %s)", type(exc).__name__, exc)
