"""The place phase's IK reachability and contact rollouts (``PlacePhase.candidates``).

Reachability (:func:`reach_candidates`): each candidate's tool pose is solved from
the current arm configuration first, then warm-started from the solutions of the
``neighbours`` nearest candidates solved before it (tool position + 0.1 m per unit
of rotation difference), and only then with a few random restarts. Measured on
cube_in_box seed 0, 128 candidates (one run, load ~8.8 on 2 cores): 8 random
restarts found 51 reachable in 826 solves, 13.4 s; warm starts from 2 neighbours +
2 random restarts found 53 in 461 solves, 5.1 s. Each attempt stops after 100
SNOPT major iterations (``IKConfig.max_iterations``): the same 52 + 52 reachable on
cube_in_box and stack_green_on_yellow, IK 15-30 % faster. Candidates are solved in
index order, so the result is deterministic for a seed.

Rollouts (:func:`roll_out`): the reachable candidates go to the configured
executor (:mod:`drake_twin.runtime.executors`) in chunks (for progress); each
candidate's noise comes from its index, so serial and process executors give the
same results. The geometric judge is picklable and runs with the rollouts; a
stateful judge (VLM, both) runs here, on the outcomes in candidate order.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from drake_twin.planning.candidates import PlaceCandidates

Progress = Callable[[int, int], None]


def reach_candidates(scene, c: PlaceCandidates, q0: np.ndarray, ik_config, rng: np.random.Generator, *,
                     neighbours: int = 2, restarts: int = 2, progress: Progress | None = None) -> PlaceCandidates:
    """Fill ``c.reachable`` and ``c.q_arm`` (rad) by IK of every ``c.X_WG``:
    seeds ``q0``, then the ``neighbours`` nearest solved candidates' solutions, then
    ``restarts`` random ones (``rng``)."""
    import dataclasses

    from drake_twin.sim.ik import solve_ik

    plant, ctx = scene.plant, scene.plant_context
    arm = scene.robot.arm_position_indices(plant)
    limit = ik_config.max_iterations or 100  # see IKConfig.max_iterations
    single = dataclasses.replace(ik_config, restarts=0, max_iterations=limit)
    last = dataclasses.replace(ik_config, restarts=restarts, max_iterations=limit)
    solved_X, solved_q = [], []
    oks, qs = [], []
    for i, X_WG in enumerate(c.X_WG):
        seeds = [np.asarray(q0, dtype=float)]
        if solved_X and neighbours > 0:
            P = np.array(solved_X)
            d = np.linalg.norm(P[:, :3, 3] - X_WG[:3, 3], axis=1) + \
                0.1 * np.linalg.norm(P[:, :3, :3] - X_WG[:3, :3], axis=(1, 2))
            seeds += [solved_q[k] for k in np.argsort(d, kind="stable")[:neighbours]]
        result = None
        for k, q_arm in enumerate(seeds):
            seed = plant.GetPositions(ctx).copy()
            seed[arm] = q_arm
            result = solve_ik(plant, ctx, scene.robot.tool_frame, X_WG, arm, q_seed=seed, rng=rng,
                              config=last if k == len(seeds) - 1 else single)
            if result.success:
                solved_X.append(np.asarray(X_WG))
                solved_q.append(result.q_arm)
                break
        oks.append(bool(result.success))
        qs.append(result.q_arm)
        if progress is not None:
            progress(i + 1, len(c))
    c.reachable = np.array(oks, dtype=bool)
    c.q_arm = np.array([q if ok else np.full(len(q), np.nan) for q, ok in zip(qs, oks)])
    return c


def make_rollout_executor(scene, config):
    """An executor of ``config`` (:class:`~drake_twin.runtime.executors.ExecutorConfig`)
    for ``scene``'s spec; the serial one reuses ``scene`` itself."""
    from drake_twin.runtime.executors import make_executor

    return make_executor(scene.spec, config, scene=scene if config.kind == "serial" else None)


def roll_out(executor, c: PlaceCandidates, *, seed: int, perturbations, judge, camera_at: tuple | None = None,
             progress: Progress | None = None, chunks: int = 10) -> dict[int, object]:
    """Roll out the reachable candidates of ``c`` on ``executor``; ``{index:
    CandidateResult}`` (a diverged one has no outcomes and ``extra["diverged"]``).
    ``camera_at``: ``(p_W_center, OutcomeCameraConfig)`` to render every outcome."""
    from drake_twin.planning.judges import GeometricJudge
    from drake_twin.sim.rollout import Candidate

    indices = [int(i) for i in np.flatnonzero(c.reachable)]
    inside = judge is None or executor.kind == "serial" or isinstance(judge, GeometricJudge)
    out: dict[int, object] = {}
    step = max(1, math.ceil(len(indices) / max(1, chunks)))
    for start in range(0, len(indices), step):
        part = indices[start:start + step]
        results = executor.run([Candidate(c.X_WO[i], c.q_arm[i]) for i in part], indices=part, seed=seed,
                               perturbations=perturbations, judge=judge if inside else None, camera=camera_at)
        for r in results:
            if not inside and r.outcomes:
                r.successes = [0.0 if o.started_in_penetration else float(judge(o)) for o in r.outcomes]
                r.label = float(np.mean(r.successes))
            out[r.index] = r
        if progress is not None:
            progress(start + len(part), len(indices))
    return out
