"""benchmarks/alignment.py: its ground-truth error measure, and (slow) one quick run."""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

from drake_twin.geometry import rotation_from_axis_angle, rotation_from_quaternion

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "alignment.py"
_spec = importlib.util.spec_from_file_location("alignment_benchmark", _PATH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_rotation_error_is_modulo_the_symmetry():
    rng = np.random.default_rng(0)
    R = rotation_from_quaternion(rng.normal(size=4))
    spin = rotation_from_axis_angle([0, 0, 1], 1.0)
    flip = rotation_from_axis_angle([1, 0, 0], np.pi)
    # symmetric copies are exact (float error only, 1e-6 rad)
    assert bench.rotation_error(R @ spin, R, "axial") < 1e-6
    assert bench.rotation_error(R @ flip, R, "axial_flip") < 1e-6
    assert bench.rotation_error(R @ flip, R, "box") < 1e-6
    assert len(bench.symmetry_group("cube")) == 24
    # ... and asymmetric objects count them in full: 1 rad and pi
    assert bench.rotation_error(R @ spin, R, "none") == pytest.approx(1.0, abs=1e-9)
    assert bench.rotation_error(R @ flip, R, "axial") == pytest.approx(np.pi, abs=1e-6)
    small = rotation_from_axis_angle([0, 1, 0], 0.1)
    assert bench.rotation_error(R @ small @ flip, R, "box") == pytest.approx(0.1, abs=1e-9)


def test_generated_mesh_is_unit_scale_and_recentred():
    import trimesh

    mesh = trimesh.creation.box((0.2, 0.1, 0.05))
    mesh.apply_translation((0.3, 0.0, 0.025))
    gen, c_O, extent = bench.generated_mesh(mesh.subdivide().subdivide(), np.random.default_rng(1))
    np.testing.assert_allclose(c_O, [0.3, 0.0, 0.025], atol=1e-12)
    assert extent == pytest.approx(0.2)
    # unit largest extent within the +-3 % anisotropic scale and 0.5 % vertex noise
    assert abs(np.max(gen.extents) - 1.0) < 0.05 and np.abs(gen.bounds.mean(axis=0)).max() < 0.03


@pytest.mark.slow
def test_quick_benchmark_row_succeeds(tmp_path):
    """One free mug trial: the two-stage method meets the benchmark's own thresholds."""
    out = tmp_path / "alignment.md"
    assert bench.main(["--quick", "--out", str(out)]) == 0
    row = next(line for line in out.read_text().splitlines() if line.startswith("| mug (ycb_mug) | free"))
    assert float(row.split("|")[4]) == 100.0  # 1 cm / 15 deg; measured 1 mm / 1.4 deg
