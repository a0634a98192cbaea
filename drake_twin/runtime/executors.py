"""Run candidate rollouts serially, in a pool of worker processes, or on Ray.

Every executor builds the planning scene from a picklable
:class:`~drake_twin.sim.scene.SceneSpec` once per worker (serial: once) and keeps
it for every batch. Candidate ``i`` of a batch gets its own generator from
``SeedSequence(seed, spawn_key=(first_index + i,))``, so its perturbations and
noise do not depend on which worker runs it, on the batch size or on the
executor: the same seed gives identical results everywhere (``tests/test_executors.py``).
Results come back in candidate order.

A ``judge`` given to the process or Ray executor must be picklable (a module-level
function, or an instance of a module-level class such as
:class:`drake_twin.planning.judges.GeometricJudge`); a stateful judge (one that
counts calls or talks to a server) belongs in the caller, applied to the returned
outcomes in order. A rollout whose contact solve diverges (Drake raises a
RuntimeError on NaN poses) does not stop the batch: its result has no outcomes
and ``extra["diverged"]`` holds the message.

The serial executor can reuse a scene the caller already built
(``make_executor(spec, config, scene=scene)``); the process pool starts its
workers when it is made, so they build their scenes while the caller does other
work (IK, say).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from drake_twin.errors import AdapterUnavailableError, ConfigError

log = logging.getLogger(__name__)

__all__ = ["ExecutorConfig", "RolloutExecutor", "make_executor", "candidate_rng"]


@dataclass(frozen=True)
class ExecutorConfig:
    """``kind``: where rollouts run; ``workers``: processes or Ray actors (ignored by
    ``serial``); ``start_method`` of the process pool (``spawn``: workers share no
    Drake or VTK state with the parent)."""

    kind: Literal["serial", "process", "ray"] = "serial"
    workers: int = 2
    start_method: Literal["spawn", "forkserver", "fork"] = "spawn"

    def __post_init__(self):
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


def candidate_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of candidate ``index`` under run seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(index),)))


@dataclass(frozen=True)
class _Job:
    index: int
    candidate: object  # sim.rollout.Candidate
    seed: int
    perturbations: object  # PerturbationConfig | list[Perturbation]
    judge: Callable | None
    camera: tuple | None  # (p_W_center, OutcomeCameraConfig)


def _evaluate(scene, job: _Job, cameras: dict):
    from drake_twin.sim.camera import OutcomeCamera
    from drake_twin.sim.rollout import CandidateResult, evaluate_candidate

    camera = None
    if job.camera is not None:
        key = (tuple(np.asarray(job.camera[0], dtype=float)), job.camera[1])
        camera = cameras.get(key) or cameras.setdefault(key, OutcomeCamera(job.camera[0], job.camera[1]))
    try:
        return evaluate_candidate(scene, job.candidate, index=job.index, perturbations=job.perturbations,
                                  rng=candidate_rng(job.seed, job.index), judge=job.judge, camera=camera)
    except RuntimeError as exc:  # a diverging contact solve (NaN poses): reported, the batch goes on
        log.warning("candidate %d: rollout diverged (%s)", job.index, str(exc)[:80])
        return CandidateResult(job.index, [], extra={"diverged": str(exc)})


def _ready() -> bool:
    return True


class RolloutExecutor:
    """Base: :meth:`run` a batch of candidates; :meth:`close` frees the workers."""

    kind = "base"

    def run(self, candidates: Sequence, *, seed: int, perturbations=None, judge: Callable | None = None,
            camera: tuple | None = None, first_index: int = 0, indices: Sequence[int] | None = None) -> list:
        """One :class:`~drake_twin.sim.rollout.CandidateResult` per candidate, in order.
        ``perturbations``: a PerturbationConfig (default: one nominal rollout) or a
        list of Perturbation; ``camera``: ``(p_W_center, OutcomeCameraConfig)`` to
        render every outcome; ``first_index`` offsets the candidates' seeds so
        later batches of one run draw fresh noise; ``indices`` (one per candidate)
        replaces ``first_index + i`` as each candidate's index and seed, so a subset
        of a candidate list keeps the indices and noise it has in the whole list."""
        from drake_twin.sim.rollout import PerturbationConfig

        perturbations = PerturbationConfig(count=1) if perturbations is None else perturbations
        if indices is None:
            indices = range(first_index, first_index + len(candidates))
        elif len(indices) != len(candidates):
            raise ConfigError(f"indices has {len(indices)} entries for {len(candidates)} candidates")
        jobs = [_Job(int(k), c, int(seed), perturbations, judge, camera) for k, c in zip(indices, candidates)]
        return self._map(jobs) if jobs else []

    def _map(self, jobs: list[_Job]) -> list:
        raise NotImplementedError

    def close(self) -> None:
        """Free the workers (the serial executor holds only its scene)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _SerialExecutor(RolloutExecutor):
    kind = "serial"

    def __init__(self, spec, scene=None):
        from drake_twin.sim.scene import build_scene

        self.scene = build_scene(spec) if scene is None else scene
        self._cameras: dict = {}

    def _map(self, jobs):
        return [_evaluate(self.scene, job, self._cameras) for job in jobs]


# Per worker process: the scene that process built in its initializer. Lives only
# in pool workers (never set in the parent process).
_WORKER: dict = {}


def _init_worker(spec) -> None:
    from drake_twin.sim.scene import build_scene

    _WORKER["scene"] = build_scene(spec)
    _WORKER["cameras"] = {}


def _run_in_worker(job: _Job):
    return _evaluate(_WORKER["scene"], job, _WORKER["cameras"])


class _ProcessExecutor(RolloutExecutor):
    kind = "process"

    def __init__(self, spec, config: ExecutorConfig):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = config.workers
        self._pool = ProcessPoolExecutor(max_workers=config.workers,
                                         mp_context=multiprocessing.get_context(config.start_method),
                                         initializer=_init_worker, initargs=(spec,))
        self._pool.submit(_ready)  # start the workers now: they build their scenes in the background

    def _map(self, jobs):
        chunk = max(1, len(jobs) // (4 * self.workers))
        return list(self._pool.map(_run_in_worker, jobs, chunksize=chunk))

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class _RayExecutor(RolloutExecutor):
    kind = "ray"

    def __init__(self, spec, config: ExecutorConfig):
        try:
            import ray
        except ImportError:
            raise AdapterUnavailableError(
                "executor 'ray' needs the Ray package, which is not installed: "
                "pip install 'drake_twin[ray]' (or choose executor kind 'serial' or 'process')") from None
        if not ray.is_initialized():
            ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False)

        @ray.remote
        class _Actor:
            def __init__(self, spec):
                _init_worker(spec)

            def run(self, job):
                return _run_in_worker(job)

        self._ray = ray
        self._actors = [_Actor.remote(spec) for _ in range(config.workers)]

    def _map(self, jobs):
        from ray.util import ActorPool

        return list(ActorPool(self._actors).map(lambda actor, job: actor.run.remote(job), jobs))

    def close(self):
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []


def make_executor(spec, config: ExecutorConfig = ExecutorConfig(), *, scene=None) -> RolloutExecutor:
    """An executor for ``spec`` (a :class:`~drake_twin.sim.scene.SceneSpec`) of the
    configured kind. ``scene``: a PlanningScene already built from ``spec``, reused
    by the serial executor (the others build one per worker). Use it as a context
    manager, or call ``close()``."""
    if scene is not None and scene.spec is not spec:
        raise ConfigError("make_executor: the scene given was not built from this spec (scene.spec is not spec)")
    if config.kind == "serial":
        return _SerialExecutor(spec, scene)
    if config.kind == "process":
        return _ProcessExecutor(spec, config)
    if config.kind == "ray":
        return _RayExecutor(spec, config)
    raise AdapterUnavailableError(f"unknown executor kind {config.kind!r}. Valid kinds: 'process', 'ray', 'serial'")
