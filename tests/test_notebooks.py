"""The analysis notebooks (notebooks/*.ipynb) executed with nbclient in quick mode
(DRAKE_TWIN_NOTEBOOK_QUICK=1): no cell may raise, every section draws at least one
picture, and the numbers the notebooks print on ``RESULT name = value`` lines are
within the bounds measured on the same inputs (each bound says why).

The kernel is the running interpreter's: jupyter_client replaces the 'python' of the
python3 kernelspec by ``sys.executable``, so ``.venv/bin/python -m pytest`` runs the
notebooks in the venv (checked by the first test). Timing on the 2-core machine:
01 about 30 s, 02 about 45 s, 03 about 3 s.
"""

from __future__ import annotations

import pathlib
import re
import sys

import pytest

nbformat = pytest.importorskip("nbformat", reason="notebook tests need the 'test' extra (nbclient, ipykernel)")
nbclient = pytest.importorskip("nbclient", reason="notebook tests need the 'test' extra (nbclient, ipykernel)")
pytest.importorskip("matplotlib", reason="notebook tests need matplotlib (the 'test' extra)")

from drake_twin.paths import REPO_ROOT, data_dir  # noqa: E402

NOTEBOOKS = REPO_ROOT / "notebooks"
_RESULT = re.compile(r"^RESULT (\w+) = ([-+]?[\d.]+(?:[eE][-+]?\d+)?)\s*$", re.MULTILINE)


def execute(nb, monkeypatch, **env) -> "nbformat.NotebookNode":
    """Run ``nb`` (a path or a notebook) in a fresh python3 kernel with ``env`` set."""
    monkeypatch.setenv("DRAKE_TWIN_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    for key, value in env.items():
        monkeypatch.setenv(key, str(value))
    if isinstance(nb, pathlib.Path):
        nb = nbformat.read(nb, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=240, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()
    return nb


def results(nb) -> dict[str, float]:
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                   if o.output_type == "stream" and o.get("name") == "stdout")
    return {k: float(v) for k, v in _RESULT.findall(text)}


def sections(nb) -> dict[str, dict[str, int]]:
    """Per '## ' / '### ' heading: how many image (PNG) and Markdown outputs its code cells made."""
    out, current = {}, "(top)"
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            heading = next((line for line in cell.source.splitlines() if line.startswith("##")), None)
            if heading:
                current = heading.lstrip("#").strip()
                out.setdefault(current, {"images": 0, "notes": 0})
            continue
        for o in cell.get("outputs", []):
            data = o.get("data", {})
            out.setdefault(current, {"images": 0, "notes": 0})
            out[current]["images"] += "image/png" in data
            out[current]["notes"] += "text/markdown" in data
    return out


def test_kernel_is_this_interpreter(monkeypatch):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("import sys; print(sys.executable)")])
    nb = execute(nb, monkeypatch)
    # the same file: the kernel runs in this venv, so the notebooks see the installed package
    assert pathlib.Path(nb.cells[0].outputs[0]["text"].strip()).resolve() == pathlib.Path(sys.executable).resolve()


def test_notebooks_are_stored_without_outputs():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        stale = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
        assert stale == [], f"{path.name}: cells {stale} hold outputs; strip them before committing"


def test_01_digital_twin(monkeypatch):
    nb = execute(NOTEBOOKS / "01_digital_twin.ipynb", monkeypatch)
    r, s = results(nb), sections(nb)
    have_data = (data_dir() / "m2t2_real_world").is_dir()
    for name, counts in s.items():
        if name.startswith("A.") and not have_data:
            assert counts["notes"] >= 1, f"section {name!r}: no 'data missing' note"
        elif name != "(top)":
            assert counts["images"] >= 1, f"section {name!r} drew no picture: {s}"
    # world masks are noise-free labels of two well-separated objects: measured 0.977 / 0.999
    assert r["world_mean_iou"] > 0.9
    # library box placed by two-stage alignment: measured 0.7 mm; fitted cube 1.8 mm; 6 mm is the
    # twin tests' bound (depth noise ~1.6 mm at 0.75 m plus the unseen back faces)
    assert r["box_position_error_mm"] < 6.0 and r["cube_position_error_mm"] < 6.0
    # inlier RMSE of the registration, the paper's 4-7 mm: measured 3.1 mm
    assert 0.0 < r["box_rmse_mm"] < 7.0
    # cardboard (the offline material of 'white box') over the library's 80 g: measured 1.39;
    # within 50 % of the library's mass
    assert 0.5 < r["box_mass_ratio"] < 1.5
    # the SDF holds the twin's mass: Drake parses it back to the float written (12+ digits)
    assert r["box_sdf_mass_difference"] < 1e-9
    # a coarse score is IoU (<= 1) minus a depth residual; the right hypothesis overlaps well: 0.91
    assert 0.6 < r["best_coarse_score"] <= 1.0
    if have_data:
        # M2T2 scene 00 in benchmarks/results/segmentation.md: 0.73; 0.6 leaves room for segmenter changes
        assert r["real_mean_iou"] > 0.6
        # a fitted primitive's RMS distance to its cloud: measured 5.7 mm (depth noise of a real D415 view)
        assert r["real_fit_residual_mm"] < 15.0


def test_02_strategy_ranking(monkeypatch):
    nb = execute(NOTEBOOKS / "02_strategy_ranking.ipynb", monkeypatch)
    r, s = results(nb), sections(nb)
    for name, counts in s.items():
        if name != "(top)":
            assert counts["images"] >= 1, f"section {name!r} drew no picture: {s}"
    assert r["num_candidates"] == 24  # quick mode's count, written by the planner
    assert 1 <= r["num_simulated"] <= 24 and 0.0 < r["success_fraction"] <= 1.0  # plan() found a successful one
    # the ranker is deterministic (seeded, same features from the same JSON poses): refit = planner's
    assert r["refit_max_difference"] < 1e-6
    # in-sample, the GP must not be worse than predicting the mean label for everyone (measured
    # 0.04 vs 0.24 on one run, 0.250 vs 0.248 on another: with ~10 simulated candidates the
    # sigmoid calibration can flatten the GP to the base rate; 0.01 is that rounding margin)
    assert r["brier"] <= r["brier_constant"] + 0.01
    # plan.json's probability is the chosen candidate's in candidates.json (printed to 3 decimals)
    assert r["plan_probability"] == pytest.approx(r["best_candidate_probability"], abs=1.5e-3)


def test_03_benchmarks_reads_the_results(monkeypatch):
    results_dir = REPO_ROOT / "benchmarks" / "results"
    nb = execute(NOTEBOOKS / "03_benchmarks.ipynb", monkeypatch, DRAKE_TWIN_RESULTS=results_dir)
    r = results(nb)
    if (results_dir / "segmentation.md").is_file():
        text = (results_dir / "segmentation.md").read_text()
        row = next(line for line in text.splitlines() if line.startswith("| all |"))
        # the notebook plots the file's current-defaults (last) column: its overall mean as written (3 decimals)
        assert r["segmentation_mean_iou"] == pytest.approx(float(re.findall(r"\d+\.\d+", row)[-1]), abs=5e-4)
    for kind in ("segmentation", "grasps", "alignment", "tasks"):
        present = (results_dir / f"{kind}.md").is_file()
        assert ("missing_" + kind in r) != present, f"{kind}: note shown {not present}, file present {present}"


def test_03_benchmarks_notes_missing_files(monkeypatch, tmp_path):
    nb = execute(NOTEBOOKS / "03_benchmarks.ipynb", monkeypatch, DRAKE_TWIN_RESULTS=tmp_path)
    r, s = results(nb), sections(nb)
    # every result file is missing: four notes, no error; the paper's Table II is still drawn
    assert {k for k in r if k.startswith("missing_")} == {"missing_segmentation", "missing_grasps",
                                                          "missing_alignment", "missing_tasks"}
    assert sum(c["notes"] for c in s.values()) == 4
    assert sum(c["images"] for c in s.values()) == 1
