"""The paper's Table II end to end: nine pick-and-place tasks, N trials each, every
trial the full two-phase loop (:func:`drake_twin.world.trial.run_trial`) through
Episode folders only — the world uses the true meshes and physics, the planner
only its own twins (a sim-to-sim gap standing in for the paper's sim-to-real gap).

Trial ``k`` of a task has seed ``k``: layout and yaw of the objects, sensor noise
and execution noise all follow from it. Trials run in a pool of worker processes
(one fresh process per trial: no Drake state survives a trial); finished trials
(``trial.json``) are reused on a rerun, so an interrupted run resumes.

    python benchmarks/tasks.py [--trials 12] [--workers 2] [--tasks a,b] [--candidates N]
                               [--config plan.yaml] [--out runs/bench_tasks/NAME] [--quick]
                               [--results benchmarks/results/tasks_generated.md]

``--quick``: 1 trial per task and 8 placement candidates (the notebook test's
smoke run). Output under ``--out``: ``trials/<task>_<seed>/`` (episodes, plan run
folders, world session with ground truth and outcome pictures, trial.json) and the
report of :func:`benchmarks.report.build_report` (table, stage flow, failure matrix,
gap, timings). Not part of ``make test``: the full run takes hours on 2 cores.
"""

from __future__ import annotations

import argparse
import concurrent.futures as futures
import importlib.util
import json
import logging
import multiprocessing
import pathlib
import sys
import time


def _load_report():
    """benchmarks/report.py by path (a site-packages 'benchmarks' package shadows the folder)."""
    name = "drake_twin_bench_report"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, pathlib.Path(__file__).resolve().parent / "report.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_report = _load_report()
TASKS, build_report, load_trials = _report.TASKS, _report.build_report, _report.load_trials
# The worker lives in a module importable by name from this folder, so spawned workers
# can unpickle it however this file was loaded (script, or importlib in a test).
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _trial_worker import planner_config, run_one  # noqa: E402

log = logging.getLogger("benchmarks.tasks")

QUICK_CANDIDATES = 8


def run_benchmark(tasks: list[str], trials: int, out: pathlib.Path, *, workers: int = 2,
                  config_path: str | None = None, candidates: int | None = None) -> list[dict]:
    """Run (or reuse) every trial of ``tasks`` × seeds ``0 .. trials-1`` into ``out/trials``."""
    jobs, done = [], []
    for seed in range(trials):  # seed-major: a partial run covers every task
        for task in tasks:
            folder = out / "trials" / f"{task}_{seed}"
            if (folder / "trial.json").is_file():
                done.append(json.loads((folder / "trial.json").read_text()))
            else:
                jobs.append((task, seed, str(folder)))
    total = len(jobs) + len(done)
    log.info("%d trials to run, %d reused, %d workers", len(jobs), len(done), workers)
    context = multiprocessing.get_context("spawn")
    with futures.ProcessPoolExecutor(max_workers=workers, mp_context=context, max_tasks_per_child=1) as pool:
        pending = {pool.submit(run_one, task, seed, folder, config_path, candidates): (task, seed)
                   for task, seed, folder in jobs}
        for future in futures.as_completed(pending):
            task, seed = pending[future]
            result = future.result()
            done.append(result)
            log.info("[%d/%d] %s seed %d: %s%s", len(done), total, task, seed, "success" if result["success"] else f"FAILED at {result['failed_stage']}",
                     "" if result["success"] else f" ({result['reason'][:160]})")
    return done


def _report_markdown(out: pathlib.Path) -> str:
    parts = [(out / name).read_text() for name in ("table.md", "stages.md", "failures.md", "gap.md", "timings.md", "trials.md")]
    figures = "![stage flow](flow.png)\n\n![failure matrix](failures.png)\n"
    return "\n".join(parts[:3]) + "\n" + figures + "\n" + "\n".join(parts[3:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=12, help="trials (seeds 0..N-1) per task")
    parser.add_argument("--workers", type=int, default=2, help="trials run in parallel (processes)")
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated scenarios (default: {', '.join(TASKS)})")
    parser.add_argument("--candidates", type=int, default=None, help="placement candidates per place phase")
    parser.add_argument("--config", default=None, help="PlanConfig YAML for every trial")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="run folder (default runs/bench_tasks/<time>)")
    parser.add_argument("--quick", action="store_true", help=f"1 trial per task, {QUICK_CANDIDATES} candidates")
    parser.add_argument("--results", type=pathlib.Path, default=None, help="also write the whole report as one Markdown file")
    parser.add_argument("--report-only", action="store_true", help="rebuild the report from the trial.json files under --out")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from drake_twin.world.scenario import list_scenarios

    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    known = list_scenarios()
    unknown = [t for t in tasks if t not in known]
    if unknown:
        parser.error(f"unknown task {unknown[0]!r}. Valid choices: {', '.join(known)}")
    if args.workers < 1 or args.trials < 1:
        parser.error("--workers and --trials must be >= 1")
    trials, candidates = (1, args.candidates or QUICK_CANDIDATES) if args.quick else (args.trials, args.candidates)
    out = (args.out or pathlib.Path("runs/bench_tasks") / time.strftime("%Y%m%d-%H%M%S")).resolve()
    if args.report_only:
        results = load_trials(out / "trials")
    else:
        planner_config(args.config, candidates)  # a bad config fails here, not in every worker
        start = time.perf_counter()
        results = run_benchmark(tasks, trials, out, workers=args.workers, config_path=args.config, candidates=candidates)
        log.info("benchmark: %d trials in %.0f s", len(results), time.perf_counter() - start)
    summary = build_report(results, out, title=f"Table II benchmark ({out.name})")
    if args.results:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(_report_markdown(out).replace("](flow.png)", f"]({(out / 'flow.png').resolve()})")
                                .replace("](failures.png)", f"]({(out / 'failures.png').resolve()})"))
    for row in summary["table"]:
        log.info("%-36s %2d/%2d = %5.1f %%  (paper %s %%)", row["task"], row["successes"], row["trials"], row["rate"], row["paper"])
    log.info("report: %s", out / "table.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
