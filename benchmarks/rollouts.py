"""Planning speed: rollouts per second of the planner's rollouts against a naive loop,
and the wall time of whole place-phase plans.

For each task (default: cube_in_box and stack_green_on_yellow, world seed 0) the world
renders an episode, the planner plans and the world executes the grasp, and
``plan()`` plans the place phase with ``--candidates`` (128) candidates and offline
adapters: its wall time and stage timings are the whole-plan figures. The reachable
candidates of that plan, in its own planning scene (the twins it built), are then
rolled out three ways in the same process, one after the other:

- **naive**: the diagram is rebuilt for every candidate and simulated for a fixed
  1.5 s at h = 1 ms (no early stop), on the first ``--naive`` candidates;
- **serial**: this implementation (one diagram and context reused, h = 5 ms, early
  stop once everything is at rest), on the same first candidates and on all;
- **process(N)**: the same through a pool of N workers, each with its own diagram
  (timed after a warm-up batch, and in total with the workers' start).

A last table keeps the contact-model measurement :mod:`drake_twin.sim.scene` cites:
a 45 mm cube twin dropped 2 cm onto a box twin with point contact (one contact point
per mesh pair: it keeps rocking) and hydroelastic contact.

The machine is shared: the load average is printed with every figure, and ratios
are taken within one run.

    python benchmarks/rollouts.py [--candidates 128] [--naive 6] [--workers 2] [--out benchmarks/results/rollouts.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import shutil
import tempfile
import time
import types

import numpy as np

from drake_twin.config import load_config
from drake_twin.episode import load_episode
from drake_twin.geometry import pose_from_dict
from drake_twin.planning import PlanConfig, plan
from drake_twin.runtime.executors import ExecutorConfig, make_executor
from drake_twin.runtime.run_folder import RunFolder
from drake_twin.sim.rollout import Candidate, rollout
from drake_twin.sim.scene import build_scene

GOALS = {"rollouts_per_s": 20.0, "speedup_vs_naive": 10.0, "plan_s": 10.0}


def _load() -> str:
    """The 1-minute load average now (the machine is shared)."""
    return f"{os.getloadavg()[0]:.1f}"


def point_contact_drop(folder: pathlib.Path) -> str:
    """The 2 cm cube-on-box drop with point contact and with hydroelastic contact."""
    import trimesh

    from drake_twin.geometry import make_transform
    from drake_twin.sim.scene import SceneSpec, SimSettings, TableSpec, TwinSpec
    from drake_twin.twin.sdf import SdfModel, write_sdf

    def box(name, size, mass):
        size = np.asarray(size, dtype=float)
        mesh = trimesh.creation.box(extents=size)
        mesh.apply_translation([0.0, 0.0, size[2] / 2.0])
        src = folder / f"{name}.obj"
        src.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
        a, b, c = size
        inertia = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        return write_sdf(SdfModel(name=name, visual_mesh=src, collision_meshes=[src], mass=mass, p_OCom=(0, 0, c / 2),
                                  I_Com=inertia, mu_static=0.6, mu_dynamic=0.5, hydroelastic_modulus=1e6,
                                  dissipation=2.0), folder / "twins")

    folder.mkdir(parents=True, exist_ok=True)
    cube, support = box("cube", (0.045,) * 3, 0.08), box("support", (0.08, 0.12, 0.08), 0.3)
    lines = []
    for model, h in (("point", 0.001), ("point", 0.005), ("hydroelastic_with_fallback", 0.005)):
        spec = SceneSpec(twins=(TwinSpec("cube", cube, make_transform(p=[0.25, -0.25, 0.0]), manipulated=True),
                                TwinSpec("support", support, make_transform(p=[0.40, 0.0, 0.0]))),
                         table=TableSpec(), robot=None, settings=SimSettings(contact_model=model, time_step=h, horizon=1.5))
        out = rollout(build_scene(spec), make_transform(p=[0.40, 0.0, 0.10]), rng=np.random.default_rng(0))
        lines.append(f"| {model} | {h * 1000:.0f} ms | {out.at_rest} | {out.settle_time:.2f} s | {out.max_speed:.3f} | "
                     f"{(out.X_WO['cube'][2, 3] - 0.08) * 1000:+.1f} mm |")
    return "\n".join(["| contact model | h | at rest | sim time | final max speed (m/s, rad/s) | height error |",
                      "|---|---|---|---|---|---|", *lines])


def place_episode(root: pathlib.Path, scenario: str, seed: int) -> pathlib.Path:
    """``root/ep1``: the scenario's scene with the manipulated object in the gripper."""
    from drake_twin.world.execute import execute_plan
    from drake_twin.world.session import start_session

    session = start_session(scenario, seed, path=root / "session")
    session.observe(root / "ep0")
    config = load_config(PlanConfig, "candidates: {num_candidates: 24}\nmax_grasps: 20\n")
    grasp = plan(root / "ep0", config, out_dir=root / "run_grasp", seed=0, review_html=False)
    report = execute_plan(session, grasp, out=root / "ep1")
    if not report.success:
        raise RuntimeError(f"{scenario}: the grasp failed in the world ({report.reason}); no place episode")
    return root / "ep1"


def planning_scene(run: pathlib.Path, episode: pathlib.Path, config: PlanConfig):
    """The place plan's own planning scene, rebuilt from its run folder."""
    from drake_twin.planning._phases import PlacePhase

    twins = json.loads((run / "twins" / "twins.json").read_text())["data"]
    table = json.loads((run / "perception.json").read_text())["data"]["table_height"]
    phase = PlacePhase(load_episode(episode), config, RunFolder(run.parent / "scratch"), "bench")
    return phase.scene(twins, types.SimpleNamespace(table_height=table))


def compare_rollouts(scene, cands: list[Candidate], n_naive: int, workers: int) -> dict:
    spec = scene.spec
    first = cands[:n_naive]
    naive_spec = dataclasses.replace(spec, settings=dataclasses.replace(
        spec.settings, time_step=0.001, horizon=1.5, min_settle_time=1.5))
    t = time.perf_counter()
    for c in first:
        rollout(build_scene(naive_spec), c.X_WO, q_robot=c.q_robot, rng=np.random.default_rng(0))
    naive_s = time.perf_counter() - t
    load_naive = _load()
    with make_executor(spec, ExecutorConfig(kind="serial"), scene=scene) as ex:
        t = time.perf_counter()
        ex.run(first, seed=0)
        serial_first_s = time.perf_counter() - t
        t = time.perf_counter()
        serial = ex.run(cands, seed=0)
        serial_s = time.perf_counter() - t
    load_serial = _load()
    t0 = time.perf_counter()
    with make_executor(spec, ExecutorConfig(kind="process", workers=workers)) as ex:
        ex.run(cands[:workers], seed=0)  # warm-up: the workers start and build their scenes
        t = time.perf_counter()
        pooled = ex.run(cands, seed=0)
        pooled_s = time.perf_counter() - t
    pooled_total = time.perf_counter() - t0
    same = all(np.array_equal(a.outcomes[0].X_WO[spec.manipulated], b.outcomes[0].X_WO[spec.manipulated])
               for a, b in zip(serial, pooled) if a.outcomes and b.outcomes)
    settle = [r.outcomes[0].settle_time for r in serial if r.outcomes]
    return dict(n=len(cands), n_naive=len(first), naive_rps=len(first) / naive_s, load_naive=load_naive,
                serial_first_rps=len(first) / serial_first_s, serial_rps=len(cands) / serial_s,
                load_serial=load_serial, pooled_rps=len(cands) / pooled_s, pooled_total=pooled_total,
                load_pooled=_load(), same=same, settle=float(np.median(settle)) if settle else float("nan"),
                build_s=scene.build_seconds)


def run_task(root: pathlib.Path, scenario: str, args) -> dict:
    episode = place_episode(root, scenario, args.seed)
    config = load_config(PlanConfig, f"candidates: {{num_candidates: {args.candidates}}}\n")
    t = time.perf_counter()
    place = plan(episode, config, out_dir=root / "run_place", seed=0, review_html=False)
    wall = time.perf_counter() - t
    load_plan = _load()
    # the same plan with the rollouts on a process pool, from the serial run's perception
    # and twins (the executor is not part of the cache key): IK + rollouts compared
    shutil.copytree(root / "run_place", root / "run_place_pool")
    for name in ("candidates.json", "plan.json"):
        (root / "run_place_pool" / name).unlink()
    pool_config = dataclasses.replace(config, executor=ExecutorConfig(kind="process", workers=args.workers))
    pooled = plan(episode, pool_config, out_dir=root / "run_place_pool", seed=0, review_html=False)
    load_pool_plan = _load()
    rows = json.loads((root / "run_place" / "candidates.json").read_text())["data"]["candidates"]
    cands = [Candidate(pose_from_dict(r["X_WO"]), np.asarray(r["q_arm"])) for r in rows if r["reachable"]]
    scene = planning_scene(root / "run_place", episode, config)
    out = compare_rollouts(scene, cands, args.naive, args.workers)
    out.update(scenario=scenario, plan_s=wall, load_plan=load_plan, timings=place.metadata["timings"],
               pool_timings=pooled.metadata["timings"], load_pool_plan=load_pool_plan,
               same_plan=bool(np.array_equal(pooled.place.X_WO, place.place.X_WO)),
               reachable=len(cands), successes=sum((r["label"] or 0) > 0 for r in rows))
    return out


def report(results: list[dict], args) -> str:
    lines = [f"# Planning speed (place phase, {args.candidates} candidates, offline adapters, one run)", "",
             f"{os.cpu_count()} cores, shared with other jobs: load averages (1 min) are given with every figure; "
             "compare ratios within a row.", "",
             "Goals on 2 cores: >= 20 rollouts/s, >= 10x the naive loop (diagram rebuilt per candidate, "
             "fixed 1.5 s at h = 1 ms), a whole plan of 128 candidates <= 10 s.", "",
             "| task | naive rollouts/s | serial, same candidates | ratio | serial, all reachable | "
             f"process({args.workers}) warm | process total incl. start | serial == process | load naive / serial / pool |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['scenario']} | {r['naive_rps']:.2f} ({r['n_naive']}) | {r['serial_first_rps']:.1f} | "
                     f"**{r['serial_first_rps'] / r['naive_rps']:.0f}x** | {r['serial_rps']:.1f} ({r['n']}) | "
                     f"{r['pooled_rps']:.1f} | {r['pooled_total']:.1f} s | {r['same']} | "
                     f"{r['load_naive']} / {r['load_serial']} / {r['load_pooled']} |")
    lines += ["", "| task | whole place plan | perception | twins | scene | IK | rollouts | ranker | trajectory | "
              "reachable / successes | median settle (sim) | load |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        t = r["timings"]
        cols = " | ".join(f"{t.get(k, float('nan')):.1f} s" for k in
                          ("perception_s", "twins_s", "scene_s", "ik_s", "rollouts_s", "ranker_s", "trajectory_s"))
        lines.append(f"| {r['scenario']} | **{r['plan_s']:.1f} s** | {cols} | {r['reachable']} / {r['successes']} | "
                     f"{r['settle']:.2f} s | {r['load_plan']} |")
    lines += ["", f"IK + rollouts inside plan(), serial vs process({args.workers}) (the pool is started before the IK; "
              "same perception and twins):", "",
              "| task | serial IK + rollouts | process IK + rollouts | same chosen placement | load serial / pool |",
              "|---|---|---|---|---|"]
    for r in results:
        t, q = r["timings"], r["pool_timings"]
        lines.append(f"| {r['scenario']} | {t['ik_s']:.1f} + {t['rollouts_s']:.1f} s | {q['ik_s']:.1f} + {q['rollouts_s']:.1f} s | "
                     f"{r['same_plan']} | {r['load_plan']} / {r['load_pool_plan']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["cube_in_box", "stack_green_on_yellow"])
    parser.add_argument("--seed", type=int, default=0, help="world seed")
    parser.add_argument("--candidates", type=int, default=128)
    parser.add_argument("--naive", type=int, default=6, help="candidates rolled out by the naive loop")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    root = pathlib.Path(tempfile.mkdtemp(prefix="rollouts-bench-"))
    try:
        results = [run_task(root / name, name, args) for name in args.tasks]
        contact = point_contact_drop(root / "drop")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    text = report(results, args) + "\n## Point contact vs hydroelastic (2 cm cube-on-box drop)\n\n" + contact + "\n"
    print(text)
    if args.out is not None:
        from drake_twin.runtime.files import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
