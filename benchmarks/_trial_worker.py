"""The worker of ``benchmarks/tasks.py``: one trial in a fresh process (importable
by name, so a spawned pool can unpickle it)."""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import time
import traceback

log = logging.getLogger("benchmarks.tasks")

__all__ = ["planner_config", "run_one"]


def planner_config(config_path: str | None, candidates: int | None):
    """The PlanConfig of every trial: ``config_path`` (YAML) or the defaults, with
    ``candidates`` placement candidates when given."""
    from drake_twin.config import load_config
    from drake_twin.planning.planner import PlanConfig

    config = load_config(PlanConfig, config_path)
    if candidates is not None:
        config = dataclasses.replace(config, candidates=dataclasses.replace(config.candidates, num_candidates=int(candidates)))
    return config


def run_one(task: str, seed: int, out_dir: str, config_path: str | None, candidates: int | None) -> dict:
    """Worker: one trial; any crash becomes a failed trial at stage ``error`` with its traceback."""
    from drake_twin.world.trial import STAGES, TrialResult, run_trial

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(out / "trial.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger().addHandler(handler)
    logging.getLogger().setLevel(logging.INFO)
    start = time.perf_counter()
    try:
        result = run_trial(task, seed, out, planner_config(config_path, candidates))
        return result.to_dict()
    except Exception as exc:  # noqa: BLE001 - a benchmark records a crash and goes on
        log.error("trial %s seed %d crashed:\n%s", task, seed, traceback.format_exc())
        result = TrialResult(scenario=task, seed=seed, success=False, stages={s: None for s in STAGES},
                             failed_stage="error", reason=f"{type(exc).__name__}: {exc}",
                             timings={"trial_s": round(time.perf_counter() - start, 3)}, out_dir=str(out))
        (out / "trial.json").write_text(json.dumps(result.to_dict(), indent=1))
        return result.to_dict()
