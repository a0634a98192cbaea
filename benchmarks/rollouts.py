"""Rollout throughput of the planning scene: diagram build vs one rollout, serial vs
a process pool, and what point contact does to settling.

Scene: a 45 mm cube twin released 2 cm above a support-box twin (both written by
``write_sdf``, compliant hydroelastic) on the table, with the Gen3 Lite at its base
(``--no-robot`` leaves it out). 32 candidates, random yaw and an offset of up to
6 cm, one nominal rollout each. Ratios come from one run on one machine:

    python benchmarks/rollouts.py [--candidates 32] [--workers 2] [--out benchmarks/results/rollouts.md]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import tempfile
import time

import numpy as np
import trimesh

from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.runtime.executors import ExecutorConfig, make_executor
from drake_twin.sim.rollout import Candidate, rollout
from drake_twin.sim.scene import RobotSpec, SceneSpec, SimSettings, TableSpec, TwinSpec, build_scene
from drake_twin.twin.sdf import SdfModel, write_sdf

SUPPORT_H = 0.08


def _box(folder: pathlib.Path, name: str, size, mass: float, rgba) -> pathlib.Path:
    size = np.asarray(size, dtype=float)
    mesh = trimesh.creation.box(extents=size)
    mesh.apply_translation([0.0, 0.0, size[2] / 2.0])
    src = folder / f"{name}.obj"
    src.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    a, b, c = size
    I = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return write_sdf(SdfModel(name=name, visual_mesh=src, collision_meshes=[src], mass=mass, p_OCom=(0, 0, c / 2),
                              I_Com=I, mu_static=0.6, mu_dynamic=0.5, hydroelastic_modulus=1e6, dissipation=2.0,
                              rgba=rgba), folder / "twins")


def make_spec(folder: pathlib.Path, *, robot: bool, settings: SimSettings = SimSettings()) -> SceneSpec:
    cube = _box(folder, "cube", (0.045,) * 3, 0.08, (0.9, 0.8, 0.1, 1.0))
    support = _box(folder, "support", (0.08, 0.12, SUPPORT_H), 0.3, (0.2, 0.3, 0.9, 1.0))
    return SceneSpec(twins=(TwinSpec("cube", cube, make_transform(p=[0.25, -0.25, 0.0]), manipulated=True),
                            TwinSpec("support", support, make_transform(p=[0.40, 0.0, 0.0]))),
                     table=TableSpec(), robot=RobotSpec() if robot else None, settings=settings)


def candidates(n: int) -> list[Candidate]:
    rng = np.random.default_rng(0)
    return [Candidate(make_transform(rotation_from_axis_angle([0, 0, 1], rng.uniform(-np.pi, np.pi)),
                                     [0.40 + rng.uniform(-0.06, 0.06), rng.uniform(-0.06, 0.06), SUPPORT_H + 0.02]))
            for _ in range(n)]


def point_contact_drop(folder: pathlib.Path) -> str:
    """The 2 cm cube-on-box drop with point contact (one contact point per mesh pair)."""
    lines = []
    for model, h in (("point", 0.001), ("point", 0.005), ("hydroelastic_with_fallback", 0.005)):
        settings = SimSettings(contact_model=model, time_step=h, horizon=1.5)
        scene = build_scene(make_spec(folder, robot=False, settings=settings))
        out = rollout(scene, make_transform(p=[0.40, 0.0, SUPPORT_H + 0.02]), rng=np.random.default_rng(0))
        lines.append(f"| {model} | {h * 1000:.0f} ms | {out.at_rest} | {out.settle_time:.2f} s | {out.max_speed:.3f} | "
                     f"{(out.X_WO['cube'][2, 3] - SUPPORT_H) * 1000:+.1f} mm |")
    return "\n".join(["| contact model | h | at rest | sim time | final max speed (m/s, rad/s) | height error |",
                      "|---|---|---|---|---|---|", *lines])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=32)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-robot", action="store_true")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    folder = pathlib.Path(tempfile.mkdtemp(prefix="rollouts-bench-"))
    spec = make_spec(folder, robot=not args.no_robot)
    cands = candidates(args.candidates)

    builds = []
    for _ in range(3):
        t = time.perf_counter()
        scene = build_scene(spec)
        builds.append(time.perf_counter() - t)
    rng = np.random.default_rng(0)
    singles = [rollout(scene, c.X_WO, rng=rng).wall_seconds for c in cands[:8]]
    build_s, single_s = statistics.median(builds), statistics.median(singles)

    t = time.perf_counter()
    with make_executor(spec, ExecutorConfig(kind="serial")) as ex:
        t_ready = time.perf_counter()
        serial = ex.run(cands, seed=0)
        serial_s = time.perf_counter() - t_ready
    serial_total = time.perf_counter() - t
    t = time.perf_counter()
    with make_executor(spec, ExecutorConfig(kind="process", workers=args.workers)) as ex:
        ex.run(cands[: args.workers], seed=0)  # warm-up: workers start and build their scenes
        t_ready = time.perf_counter()
        pooled = ex.run(cands, seed=0)
        pooled_s = time.perf_counter() - t_ready
    pooled_total = time.perf_counter() - t
    same = all(np.array_equal(a.outcomes[0].X_WO["cube"], b.outcomes[0].X_WO["cube"]) for a, b in zip(serial, pooled))
    n = len(cands)
    report = "\n".join([
        f"# Planning rollouts ({'with' if spec.robot else 'without'} robot, {n} candidates, one run)",
        "",
        "| measure | value |", "|---|---|",
        f"| diagram build (median of 3) | {build_s * 1000:.0f} ms |",
        f"| one rollout (median of 8) | {single_s * 1000:.0f} ms |",
        f"| build / rollout | {build_s / single_s:.1f} |",
        f"| serial: rollouts/s (warm) | {n / serial_s:.1f} |",
        f"| process({args.workers}): rollouts/s (warm) | {n / pooled_s:.1f} |",
        f"| process / serial speed-up (warm) | {serial_s / pooled_s:.2f} |",
        f"| serial total incl. build | {serial_total:.2f} s |",
        f"| process total incl. worker start + build | {pooled_total:.2f} s |",
        f"| serial == process results | {same} |",
        f"| median simulated settle time | {statistics.median(r.outcomes[0].settle_time for r in serial):.2f} s |",
        "",
        "## Point contact vs hydroelastic (2 cm cube-on-box drop)",
        "",
        point_contact_drop(folder),
        "",
    ])
    print(report)
    if args.out is not None:
        from drake_twin.runtime.files import atomic_write_text

        atomic_write_text(args.out, report)


if __name__ == "__main__":
    main()
