"""Speed of the two-stage alignment and of the whole twin, fast coarse path vs the reference.

    .venv/bin/python benchmarks/align_speed.py [--trials N] [--seed S] [--rows NAME ...]
        [--texture none|transferred] [--out benchmarks/results/align_speed.md]

Not part of ``make test`` (it takes minutes). For every Table I row (the paper's
objects, free on the table, and the mug held by the Gen3 Lite) and trial, the
observation and the "generated" mesh are made exactly as ``benchmarks/alignment.py``
makes them (``--texture transferred``: textured as Table I's column is, Hunyuan3D-Paint's
stand-in, so the selection's texture terms are timed too; default ``none``, bare meshes, as
the earlier results were measured); then the twin is built twice from the same inputs with
:func:`drake_twin.twin.builder.build_twin` (a mesh source that hands over the
generated mesh, so mesh generation is excluded):

* ``reference``: :func:`~drake_twin.twin.align.coarse.coarse_search` with
  ``reference=True`` (the plain pre-filter and local search the fast path replaced);
* ``fast``: the default.

The two runs of one trial follow each other (their order alternates), so both see
the same machine load: compare the ratio within a row, not the absolute times of a
busy machine with those of an idle one. Per row: coarse time (virtual crop, rotation
set, pre-filter, renders, local search), alignment (coarse + bbox scale +
RANSAC/ICP + selection) and the whole twin without mesh generation (cloud +
alignment + material, mass, inertia, collision pieces, SDF), coarse renders, and
MSSD success (< 10 % of the diameter, as in ``alignment.py``) of each path.
"""

from __future__ import annotations

import argparse
import functools
import os
import pathlib
import sys
import tempfile
import time
import zlib

import numpy as np
import trimesh

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import alignment as table_i  # noqa: E402  (the sibling Table I benchmark: scenes, meshes, errors)

from drake_twin.geometry import make_transform, rotation_from_axis_angle  # noqa: E402
from drake_twin.twin import builder  # noqa: E402
from drake_twin.twin.align import coarse, pipeline  # noqa: E402
from drake_twin.twin.mesh_source import SourceMesh  # noqa: E402

# (row name, library object, held by the arm)
ROWS = [("mug", "ycb_mug", False), ("box", "ycb_cracker_box", False), ("foam box", "ycb_foam_brick", False),
        ("bottle", "ycb_mustard_bottle", False), ("banana", "ycb_banana", False), ("cup", "blue_cup", False),
        ("mug held", "ycb_mug", True)]
PATHS = ("reference", "fast")


class _GivenMesh:
    """A mesh source that returns one fixed mesh (unit scale, pose unknown)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self._mesh = mesh

    def mesh_for(self, **_) -> SourceMesh:
        return SourceMesh(self._mesh.copy(), "benchmark", "generated", False)


def _trials(library: str, held: bool, trials: int, seed: int, texture: bool = False):
    """Yield ``(trial, view, mask, X_WO, mesh_G, c_G, extent, points, sym, exclude)`` as
    ``alignment.run_row`` makes them (same seeds, so the same observations; ``texture``:
    the generated mesh textured from the true one as there)."""
    from drake_twin.world import build_world, load_scenario

    world = build_world(load_scenario(table_i._scenario(library, held)))
    true_mesh = trimesh.load(world.objects["target"].visual_mesh, force="mesh")
    V_O = np.asarray(true_mesh.vertices)
    points = table_i.model_points(true_mesh)
    c_O = (V_O.min(0) + V_O.max(0)) / 2
    sym = table_i.symmetry_transforms(table_i.SYMMETRY[library], c_O)
    dense_O = table_i.grasp_samples(true_mesh) if held else None
    for trial in range(trials):
        rng = np.random.default_rng([seed, trial, zlib.crc32(library.encode()), int(held)])
        exclude = None
        if held:
            try:
                X_WO, exclude, _ = table_i.held_pose(world, dense_O, rng)  # the contact prior is off by default
            except RuntimeError:  # no reachable grasp for this trial's random draws: no observation
                continue
        else:
            X_WO = make_transform(rotation_from_axis_angle([0, 0, 1], rng.uniform(-np.pi, np.pi)),
                                  [0.35 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0005])
        world.set_object_poses({"target": X_WO})
        rendered = table_i._view(world, rng, X_WO[:3, 3] + X_WO[:3, :3] @ c_O)
        mask = rendered.mask("target")
        if np.count_nonzero(mask & np.isfinite(rendered.view.depth)) < 200:
            continue
        mesh_G, c_G, extent = table_i.generated_mesh(true_mesh, rng)
        if texture:
            mesh_G = table_i.transfer_texture(mesh_G, true_mesh, c_G, extent, rng)
        yield trial, rendered.view, mask, X_WO, mesh_G, c_G, extent, points, sym, exclude


def _twin(path: str, view, mask, mesh_G, exclude, trial: int, out_dir: pathlib.Path):
    """Build the twin with the ``path`` coarse stage; ``(twin, coarse renders)``."""
    renders = []
    search = functools.partial(coarse.coarse_search, reference=path == "reference")

    def counted(*args, **kwargs):
        result = search(*args, **kwargs)
        renders.append(result.renders)
        return result

    original_search, original_source = pipeline.coarse_search, builder.make_mesh_source
    pipeline.coarse_search, builder.make_mesh_source = counted, lambda _config: _GivenMesh(mesh_G)
    try:
        twin = builder.build_twin(view, mask, "object", rng=np.random.default_rng(trial), out_dir=out_dir,
                                  exclude_fn=exclude)
    finally:
        pipeline.coarse_search, builder.make_mesh_source = original_search, original_source
    return twin, renders[0]


def run_row(library: str, held: bool, trials: int, seed: int, texture: bool = False) -> dict:
    rows = {path: [] for path in PATHS}
    with tempfile.TemporaryDirectory(prefix="drake_twin_align_speed_") as tmp:
        for k, (trial, view, mask, X_WO, mesh_G, c_G, extent, points, sym, exclude) in enumerate(
                _trials(library, held, trials, seed, texture)):
            for path in PATHS if k % 2 == 0 else PATHS[::-1]:
                twin, renders = _twin(path, view, mask, mesh_G, exclude, trial, pathlib.Path(tmp) / path)
                t = twin.timings
                errors = table_i._errors(twin.alignment, X_WO, c_G, extent, points, sym, t["align"])
                rows[path].append({"ok": errors["ok"], "coarse": twin.alignment.timings["coarse"],
                                   "align": t["align"], "twin": t["total"] - t["mesh"], "renders": renders})
    return rows


def _mean(rows: list[dict], key: str) -> float:
    return float(np.mean([r[key] for r in rows])) if rows else float("nan")


HEADER = ["| row | trials | success ref / fast | coarse ref / fast (s) | coarse ratio | renders ref / fast | "
          "align ref / fast (s) | whole twin ref / fast (s) | twin ratio | load |",
          "|---|---|---|---|---|---|---|---|---|---|"]


def line(name: str, rows: dict, load: float) -> str:
    a, b = rows["reference"], rows["fast"]
    ok = lambda sel: sum(r["ok"] for r in sel)  # noqa: E731
    return (f"| {name} | {len(a)} | {ok(a)} / {ok(b)} | {_mean(a, 'coarse'):.2f} / {_mean(b, 'coarse'):.2f} | "
            f"{_mean(b, 'coarse') / _mean(a, 'coarse'):.2f} | {_mean(a, 'renders'):.0f} / {_mean(b, 'renders'):.0f} | "
            f"{_mean(a, 'align'):.2f} / {_mean(b, 'align'):.2f} | {_mean(a, 'twin'):.2f} / {_mean(b, 'twin'):.2f} | "
            f"{_mean(b, 'twin') / _mean(a, 'twin'):.2f} | {load:.1f} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rows", nargs="*", default=None, help=f"row names, from: {[r[0] for r in ROWS]}")
    parser.add_argument("--texture", choices=("none", "transferred"), default="none",
                        help="generated meshes bare (default) or textured from the true one, as Table I's are")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="Markdown table (printed when omitted)")
    args = parser.parse_args(argv)
    names = [r[0] for r in ROWS]
    unknown = sorted(set(args.rows or []) - set(names))
    if unknown:
        parser.error(f"unknown rows {unknown}; valid choices: {names}")
    start = time.perf_counter()
    lines, totals = list(HEADER), {path: [] for path in PATHS}
    for name, library, held in ROWS:
        if args.rows and name not in args.rows:
            continue
        rows = run_row(library, held, args.trials, args.seed, args.texture == "transferred")
        for path in PATHS:
            totals[path] += rows[path]
        lines.append(line(f"{name} ({library})", rows, os.getloadavg()[0]))
        print(lines[-1], flush=True)
    lines.append(line("**all**", totals, os.getloadavg()[0]))
    text = "\n".join([
        f"Alignment speed, reference vs fast coarse path: {args.trials} trial(s) per row, seed {args.seed}, "
        f"generated meshes {'textured' if args.texture == 'transferred' else 'untextured'}, "
        f"{time.perf_counter() - start:.0f} s on {os.cpu_count()} cores; 'load' is the 1-min load average after "
        "the row. Times are means per object; whole twin = total build_twin time minus mesh generation.",
        "", *lines, ""])
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
