"""drake_twin.runtime.executors: serial and process pools give identical results for a seed."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import AdapterUnavailableError, ConfigError
from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.runtime.executors import ExecutorConfig, candidate_rng, make_executor
from drake_twin.sim.rollout import Candidate, PerturbationConfig

from sim_twins import SUPPORT, cube_on_box_spec


def on_support(outcome) -> float:
    """Module-level (picklable) judge: the cube ended on the support's top."""
    return float(outcome.X_WO["cube"][2, 3] > SUPPORT[2] - 0.01)


def _candidates(n: int) -> list[Candidate]:
    rng = np.random.default_rng(11)
    out = []
    for _ in range(n):
        R = rotation_from_axis_angle([0, 0, 1], rng.uniform(-np.pi, np.pi))
        out.append(Candidate(make_transform(R, [0.40 + rng.uniform(-0.06, 0.06), rng.uniform(-0.08, 0.08),
                                                SUPPORT[2] + 0.02])))
    return out


def test_serial_and_process_agree_exactly(tmp_path):
    spec = cube_on_box_spec(tmp_path)
    candidates = _candidates(6)
    perturbations = PerturbationConfig(count=2, position_sigma=0.003, rotation_sigma=0.03)
    with make_executor(spec, ExecutorConfig(kind="serial")) as ex:
        serial = ex.run(candidates, seed=7, perturbations=perturbations, judge=on_support)
    with make_executor(spec, ExecutorConfig(kind="process", workers=2)) as ex:
        pooled = ex.run(candidates, seed=7, perturbations=perturbations, judge=on_support)
    assert [r.index for r in pooled] == list(range(6))  # candidate order
    for a, b in zip(serial, pooled):
        assert a.label == b.label and a.successes == b.successes
        for oa, ob in zip(a.outcomes, b.outcomes):
            assert oa.perturbation == ob.perturbation  # exact: same per-candidate generator
            for name in oa.X_WO:
                # 1e-12 m: the same diagram and arithmetic in another process (measured: bit-identical)
                np.testing.assert_allclose(oa.X_WO[name], ob.X_WO[name], rtol=0, atol=1e-12)
            assert oa.settle_time == ob.settle_time
    # exact: a label is the success fraction of 2 judged rollouts
    assert {r.label for r in serial} <= {0.0, 0.5, 1.0}


def test_candidate_seeds_do_not_depend_on_the_batch():
    a = candidate_rng(3, 5).random(4)
    b = candidate_rng(3, 5).random(4)
    c = candidate_rng(3, 6).random(4)
    np.testing.assert_array_equal(a, b)  # exact: derived from (seed, index) only
    assert not np.array_equal(a, c)


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="Ray is installed: the error path cannot run")
def test_ray_missing_names_the_install(tmp_path):
    spec = cube_on_box_spec(tmp_path)
    with pytest.raises(AdapterUnavailableError, match=r"pip install 'drake_twin\[ray\]'"):
        make_executor(spec, ExecutorConfig(kind="ray"))


def test_executor_config_is_strict():
    assert load_config(ExecutorConfig, "kind: process\nworkers: 3") == ExecutorConfig("process", 3)
    with pytest.raises(ConfigError, match="invalid value 'threads'.*'process', 'ray', 'serial'"):
        load_config(ExecutorConfig, "kind: threads")
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        load_config(ExecutorConfig, "workers: 0")
