"""Fit time and quality of the GP success ranker per kernel.

Draws the synthetic task of ``tests/test_ranker.py`` (success iff within 7 cm of the
centre and tilted under 30 deg, 10 % label noise, any yaw), fits
:class:`drake_twin.planning.SuccessRanker` with each kernel on ``--sizes`` training
poses, and prints the median fit time over ``--repeats`` seeds, the Brier score on
2000 held-out poses (the Bayes floor is 0.09, the base rate about 0.19) and the
fitted length scales of the block kernels.

    python benchmarks/ranker.py [--sizes 128 256] [--repeats 3] [--kernels ...]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from drake_twin.geometry import make_transform, rotation_from_axis_angle
from drake_twin.planning import RankerConfig, SuccessRanker

KERNELS = ("translation_tilt_yaw", "translation_rotation", "isotropic", "ard")


def synthetic_task(n: int, rng: np.random.Generator, noise: float = 0.1):
    p = np.column_stack([rng.uniform(-0.1, 0.1, (n, 2)), np.full(n, 0.02)])
    tilt = rng.uniform(0.0, np.deg2rad(60.0), n)
    axis_angle, yaw = rng.uniform(-np.pi, np.pi, (2, n))
    X = np.array([
        make_transform(rotation_from_axis_angle([np.cos(a), np.sin(a), 0.0], t) @ rotation_from_axis_angle([0, 0, 1], y), pi)
        for t, a, y, pi in zip(tilt, axis_angle, yaw, p)
    ])
    inside = (np.hypot(p[:, 0], p[:, 1]) < 0.07) & (tilt < np.deg2rad(30.0))
    return X, (rng.uniform(size=n) < np.where(inside, 1 - noise, noise)).astype(int)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--kernels", nargs="+", default=list(KERNELS), choices=KERNELS)
    args = parser.parse_args()
    X_test, y_test = synthetic_task(2000, np.random.default_rng(12345))
    print(f"{'kernel':<22} {'n':>4} {'fit s':>7} {'brier':>6}  length scales (m / chordal)")
    for kernel in args.kernels:
        for n in args.sizes:
            times, briers, scales = [], [], None
            for seed in range(args.repeats):
                X, y = synthetic_task(n, np.random.default_rng(seed))
                ranker = SuccessRanker(RankerConfig(kernel=kernel))
                start = time.perf_counter()
                ranker.fit(X, y)
                times.append(time.perf_counter() - start)
                briers.append(float(np.mean((ranker.predict_proba(X_test) - y_test) ** 2)))
                scales = ranker.length_scales_
            shown = "" if scales is None else ", ".join(f"{k} {v:.3g}" for k, v in scales.items())
            print(f"{kernel:<22} {n:>4} {statistics.median(times):>7.2f} {statistics.median(briers):>6.3f}  {shown}")


if __name__ == "__main__":
    main()
