"""Report of the Table II benchmark from trial results (``TrialResult.to_dict()`` dicts).

:func:`build_report` writes, into one folder:

- ``table.md`` / ``table.json``: success per task next to the paper's Table II;
- ``stages.md`` / ``flow.png``: how many trials pass each stage (the paper's Sankey
  figure as a flow bar chart: survivors per stage, the ones lost there in red);
- ``failures.md`` / ``failures.png``: the failure-type matrix (tasks × failed stage);
- ``gap.md``: the sim-to-sim gap per task (twin vs true mesh, pose, mass, friction);
- ``timings.md``: median seconds per stage and task;
- ``trials.md``: one line per trial (stages, reason).

Pure functions of the dicts, so ``tests/test_bench_tasks.py`` checks them on
synthetic results without running a trial.
"""

from __future__ import annotations

import json
import pathlib
from collections import defaultdict
from typing import Iterable

import numpy as np

from drake_twin.runtime.files import atomic_write_json, atomic_write_text
from drake_twin.world.trial import STAGES

__all__ = ["PAPER_TABLE_II", "TASKS", "success_table", "stage_counts", "failure_matrix", "gap_summary",
           "build_report"]

PAPER_TABLE_II = {
    "banana_in_basket": 83.3, "lemon_in_white_cup": 75.0, "yellow_cube_in_white_box": 91.7,
    "yellow_cube_in_blue_can": 75.0, "stack_green_on_yellow": 50.0, "cutlery_bridge": 75.0,
    "cutlery_in_gap": 83.3, "blue_cup_upright_on_wooden_box": 33.3, "blue_cup_upside_down_on_wooden_box": 33.3,
}
"""Success rate (%) of the paper's real-robot trials (Table II, 12 trials per task)."""

TASKS = tuple(PAPER_TABLE_II)
GOAL = 90.0  # % per task


def _by_task(trials: Iterable[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = defaultdict(list)
    for t in trials:
        out[t["scenario"]].append(t)
    order = [k for k in TASKS if k in out] + sorted(k for k in out if k not in TASKS)
    return {k: sorted(out[k], key=lambda t: t["seed"]) for k in order}


def success_table(trials: Iterable[dict]) -> list[dict]:
    """One row per task: trials, successes, rate %, paper %, goal met."""
    rows = []
    for task, ts in _by_task(trials).items():
        n, k = len(ts), sum(bool(t["success"]) for t in ts)
        rate = 100.0 * k / n
        rows.append({"task": task, "trials": n, "successes": k, "rate": round(rate, 1),
                     "paper": PAPER_TABLE_II.get(task), "goal_met": rate >= GOAL})
    return rows


def stage_counts(trials: Iterable[dict]) -> dict[str, dict[str, int]]:
    """Per stage: trials that reached it (``reached``), ``passed`` and ``failed`` there.
    ``twin_ok`` is diagnostic: trials go on past a False; the others stop at a False."""
    out = {s: {"reached": 0, "passed": 0, "failed": 0} for s in STAGES}
    for t in trials:
        for s in STAGES:
            v = t["stages"].get(s)
            if v is None:
                continue
            out[s]["reached"] += 1
            out[s]["passed" if v else "failed"] += 1
    return out


def failure_matrix(trials: Iterable[dict]) -> tuple[list[str], list[str], np.ndarray]:
    """``(tasks, stages, counts)``: counts[i, j] = failed trials of task i whose
    ``failed_stage`` is stage j (``error``: the trial crashed); a last column counts failed trials whose twins were off
    (``twin_ok`` False) whatever stage failed."""
    by_task = _by_task(trials)
    columns = list(STAGES) + ["error", "twin off (any failure)"]  # error: the trial crashed
    counts = np.zeros((len(by_task), len(columns)), dtype=int)
    for i, ts in enumerate(by_task.values()):
        for t in ts:
            if t["success"]:
                continue
            counts[i, columns.index(t["failed_stage"] or "executed")] += 1
            if t["stages"].get("twin_ok") is False:
                counts[i, -1] += 1
    return list(by_task), columns, counts


def gap_summary(trials: Iterable[dict]) -> list[dict]:
    """Per task, role and phase: median twin errors over trials (mm, kg ratio, friction)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for t in trials:
        for phase, gaps in (t.get("gap") or {}).items():
            for g in gaps:
                groups[(t["scenario"], phase, g["true_object"], g["role"], g["source"])].append(g)
    rows = []
    for (task, phase, obj, role, source), gs in groups.items():
        med = lambda k: float(np.median([g[k] for g in gs if g[k] is not None])) if any(g[k] is not None for g in gs) else None  # noqa: E731
        rows.append({"task": task, "phase": phase, "object": obj, "role": role, "source": source, "n": len(gs),
                     "chamfer_mm": 1000 * med("chamfer"), "centroid_mm": 1000 * med("centroid_error"),
                     "extent_mm": 1000 * med("extent_error"), "mass_twin": med("mass_twin"), "mass_true": med("mass_true"),
                     "mu_twin": med("mu_twin"), "mu_true": med("mu_true")})
    order = {k: i for i, k in enumerate(TASKS)}
    return sorted(rows, key=lambda r: (order.get(r["task"], 99), r["task"], r["phase"], r["role"] != "manipulated", r["object"]))


def _md_table(header: list[str], rows: list[list]) -> str:
    fmt = lambda v: "–" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _plot_flow(counts: dict, n: int, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.2))
    x = np.arange(len(STAGES))
    passed = np.array([counts[s]["passed"] for s in STAGES])
    failed = np.array([counts[s]["failed"] for s in STAGES])
    ax.bar(x, passed, color="#4c9a5a", label="passed")
    ax.bar(x, failed, bottom=passed, color="#c8453a", label="failed here")
    for i in range(len(STAGES) - 1):  # the flow to the next stage
        ax.fill_between([x[i] + 0.4, x[i + 1] - 0.4], [0, 0], [passed[i], counts[STAGES[i + 1]]["reached"]],
                        color="#4c9a5a", alpha=0.25, linewidth=0)
    for i, s in enumerate(STAGES):
        ax.text(x[i], passed[i] + failed[i] + 0.02 * max(n, 1), f"{passed[i]}/{passed[i] + failed[i]}", ha="center", fontsize=8)
    ax.set_xticks(x, [s.replace("_", "\n") for s in STAGES], fontsize=8)
    ax.set_ylabel("trials")
    ax.set_ylim(0, max(n, 1) * 1.12)
    ax.set_title(f"stage-wise outcome of {n} trials (twin_ok is diagnostic: trials go on past it)")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_matrix(tasks: list[str], columns: list[str], counts: np.ndarray, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 0.45 * len(tasks) + 2.2))
    ax.imshow(counts, cmap="Reds", vmin=0, vmax=max(1, int(counts.max(initial=0))), aspect="auto")
    for i in range(counts.shape[0]):
        for j in range(counts.shape[1]):
            if counts[i, j]:
                dark = counts[i, j] > 0.6 * counts.max()
                ax.text(j, i, str(counts[i, j]), ha="center", va="center", fontsize=9, color="white" if dark else "black")
    ax.set_xticks(range(len(columns)), [c.replace("_", "\n").replace(" (", "\n(") for c in columns], fontsize=8)
    ax.set_yticks(range(len(tasks)), tasks, fontsize=8)
    ax.set_title("failed trials by the stage that failed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_report(trials: list[dict], out_dir: str | pathlib.Path, *, title: str = "Table II benchmark") -> dict:
    """Write the report files into ``out_dir``; returns the table, stage counts and matrix as a dict."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table = success_table(trials)
    n = sum(r["trials"] for r in table)
    k = sum(r["successes"] for r in table)
    total = {"trials": n, "successes": k, "rate": round(100.0 * k / n, 1) if n else None}
    md = [f"# {title}\n", f"{n} trials, {k} successes ({total['rate']} %); goal {GOAL:.0f} % per task.\n",
          _md_table(["task", "trials", "successes", "rate %", "paper %", f"≥ {GOAL:.0f} %"],
                    [[r["task"], r["trials"], r["successes"], r["rate"], r["paper"], "yes" if r["goal_met"] else "no"]
                     for r in table])]
    atomic_write_text(out / "table.md", "\n".join(md))
    counts = stage_counts(trials)
    atomic_write_text(out / "stages.md", "# Stage-wise outcome\n\n" + _md_table(
        ["stage", "reached", "passed", "failed"], [[s, c["reached"], c["passed"], c["failed"]] for s, c in counts.items()]))
    _plot_flow(counts, n, out / "flow.png")
    tasks, columns, matrix = failure_matrix(trials)
    atomic_write_text(out / "failures.md", "# Failure-type matrix (failed trials by failed stage)\n\n" + _md_table(
        ["task"] + columns, [[t] + [int(v) for v in row] for t, row in zip(tasks, matrix)]))
    _plot_matrix(tasks, columns, matrix, out / "failures.png")
    gaps = gap_summary(trials)
    atomic_write_text(out / "gap.md", "# Sim-to-sim gap (medians over trials)\n\nChamfer: mean symmetric surface "
                      "distance, twin at its estimated pose vs true mesh at the true pose.\n\n" + _md_table(
        ["task", "phase", "object", "role", "source", "n", "Chamfer mm", "centroid mm", "extent mm", "mass twin kg",
         "mass true kg", "μ twin", "μ true"],
        [[g["task"], g["phase"], g["object"], g["role"], g["source"], g["n"], g["chamfer_mm"], g["centroid_mm"],
          g["extent_mm"], g["mass_twin"], g["mass_true"], g["mu_twin"], g["mu_true"]] for g in gaps]))
    timing_keys = sorted({key for t in trials for key in t.get("timings", {})})
    by_task = _by_task(trials)
    atomic_write_text(out / "timings.md", "# Median seconds per stage\n\n" + _md_table(
        ["timing"] + list(by_task),
        [[key] + [float(np.median(v)) if (v := [t["timings"][key] for t in ts if key in t["timings"]]) else None
                  for ts in by_task.values()] for key in timing_keys]))
    atomic_write_text(out / "trials.md", "# Trials\n\n" + _md_table(
        ["task", "seed", "success", "failed stage", "reason"],
        [[t["scenario"], t["seed"], "yes" if t["success"] else "no", t["failed_stage"],
          (t.get("reason") or "").replace("|", "/").replace("\n", " ")[:200]] for ts in by_task.values() for t in ts]))
    summary = {"total": total, "table": table, "stages": counts,
               "failure_matrix": {"tasks": tasks, "stages": columns, "counts": matrix.tolist()}, "gap": gaps}
    atomic_write_json(out / "table.json", summary)
    return summary


def load_trials(folder: str | pathlib.Path) -> list[dict]:
    """Every ``trial.json`` under ``folder``."""
    return [json.loads(p.read_text()) for p in sorted(pathlib.Path(folder).rglob("trial.json"))]
