"""Gaussian-process success ranker over SE(3) placements.

Each candidate placement ``X_WO`` (the manipulated object's release pose in the
world) is mapped to 12 features (:func:`pose_features`)

    [p_WO / translation_scale (3),  R_WO[2, :] (3),  R_WO[0, :], R_WO[1, :] (6)]

The rotation part is the 9 entries of the rotation matrix. It is invariant to the
quaternion sign by construction (``R(q) == R(-q)`` exactly in floating point: each
entry is a sum of products of two quaternion components), smooth, and its
Euclidean distance is the chordal metric of SO(3):
``||R_1 - R_2||_F = 2 sqrt(2) sin(theta / 2)`` with ``theta`` the angle of
``R_1^T R_2``, so a stationary kernel on it depends only on the relative rotation
angle. (The 10-D upper triangle of ``q q^T`` has the same property; the matrix is
preferred because candidates arrive as ``X_WO`` and no conversion is needed.)
Row 2 of ``R_WO`` is world +z seen from the object: it says which face ends down,
which is what a drop outcome mostly depends on; rows 0 and 1 add the yaw.

Kernels (``RankerConfig.kernel``), all ``C * k`` with ``C`` and the length scales
fitted by maximising the Laplace marginal likelihood:

- ``translation_tilt_yaw`` (default): a product of RBFs on the three blocks above
  (:class:`~drake_twin.planning._block_kernel.BlockRBF`), 3 length scales. On the
  synthetic disk-and-tilt task of the tests it learns that yaw does not matter
  (yaw length scale at its bound) and reaches a Brier score close to ARD's.
- ``translation_rotation``: 2 length scales, translation and the whole rotation.
- ``isotropic``: one length scale; ``ard``: one per feature (12, ~4x slower).

Calibration (``RankerConfig.calibration``): the default ``sigmoid`` fits the GP on 3
folds and Platt-scales each on its held-out third (scikit-learn's
``CalibratedClassifierCV``, predictions averaged). Over 5 seeds of the synthetic task
(300 poses) the largest reliability-bin deviation fell from 0.10-0.17 (``none``) to
0.06-0.13, at about the cost of one full fit (three fits on 2/3 of the data:
3 (2/3)^3 = 0.9 of the cubic cost). With fewer minority-class samples than folds it is
skipped (logged). ``threshold`` / ``none`` / ``isotonic`` are the alternatives.

Measured on the 2-core machine with other jobs running (``benchmarks/ranker.py``):
default kernel, uncalibrated fit of 128 poses 0.13-0.4 s, 256 poses 0.5-1.5 s; ARD
256 poses 1.6-2.6 s. Single-threaded BLAS is forced during fit and predict
(``blas_threads``): multi-threaded OpenBLAS on the loaded machine made a 256 x 256
Cholesky 45x slower.

Labels may be binary outcomes or robustness fractions in ``[0, 1]`` (the share of
perturbed rollouts that succeeded). A GP classifier needs classes, so fractions are
either thresholded (``fraction >= 0.5`` counts as success; the default) or turned
into ``duplicate_copies`` copies of the pose whose labels are ``round(f * copies)``
ones and the rest zeros (duplicates keep the Laplace system well posed because it
solves with ``I + W^1/2 K W^1/2``). Only strictly fractional labels are duplicated;
copies of one pose may land in different calibration folds, which makes the
held-out calibration slightly optimistic.

Degenerate data: with one class only (all failures, all successes, or a single
sample) no classifier can be fitted; the ranker then predicts the smoothed base rate
``(successes + 1) / (n + 2)`` (Laplace's rule of succession) for every pose and logs
why. An empty training set is an error.
"""

from __future__ import annotations

import contextlib
import logging
import time
import warnings
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from drake_twin.errors import ConfigError, DrakeTwinError
from drake_twin.geometry import rotation_from_quaternion
from drake_twin.planning._block_kernel import BlockRBF

__all__ = ["RankerConfig", "SuccessRanker", "pose_features"]

log = logging.getLogger(__name__)


@dataclass
class RankerConfig:
    """How the success ranker is built.

    Length scales: translation ones in metres; rotation ones in chordal units
    ``||R_1 - R_2||_F = 2 sqrt(2) sin(theta / 2)`` (0.5 ~ 20 deg, 1.0 ~ 41 deg,
    2.83 = 180 deg; a length scale well above 2.83 means "rotation does not matter").
    ``translation_scale`` (metres) normalises the translation features.
    ``translation_length_init`` (metres) is where the optimiser starts; ``None``
    starts it at the median pairwise distance of the training translations, which
    avoided the "translation does not matter" local optimum that a 5 cm start fell
    into on 4 of 6 synthetic training sets (128-256 poses over a 20 cm square).
    ``blas_threads`` caps the BLAS threads during fit / predict: on a loaded 2-core
    machine a multi-threaded 256 x 256 Cholesky was measured 45x slower than a
    single-threaded one.
    """

    kernel: Literal["translation_rotation", "translation_tilt_yaw", "isotropic", "ard"] = "translation_tilt_yaw"
    translation_scale: float = 0.05
    translation_length_init: float | None = None
    translation_length_bounds: tuple[float, float] = (0.005, 2.0)
    rotation_length_init: float = 1.5
    rotation_length_bounds: tuple[float, float] = (0.05, 20.0)
    amplitude_init: float = 9.0
    amplitude_bounds: tuple[float, float] = (0.1, 1000.0)
    n_restarts: int = 0
    fractional_labels: Literal["threshold", "duplicate"] = "threshold"
    duplicate_copies: int = 4
    calibration: Literal["none", "sigmoid", "isotonic"] = "sigmoid"
    calibration_folds: int = 3
    random_seed: int = 0
    blas_threads: int | None = 1

    def __post_init__(self):
        if self.translation_length_init is not None and not self.translation_length_init > 0:
            raise ConfigError(f"translation_length_init must be > 0 metres or null, got {self.translation_length_init}")
        if not self.translation_scale > 0:
            raise ConfigError(f"translation_scale must be > 0 metres, got {self.translation_scale}")
        for name in ("translation_length_bounds", "rotation_length_bounds", "amplitude_bounds"):
            lo, hi = getattr(self, name)
            if not 0 < lo < hi:
                raise ConfigError(f"{name} must satisfy 0 < low < high, got ({lo}, {hi})")
        if not self.rotation_length_bounds[0] <= self.rotation_length_init <= self.rotation_length_bounds[1]:
            raise ConfigError(
                f"rotation_length_init {self.rotation_length_init} is outside rotation_length_bounds {self.rotation_length_bounds}"
            )
        if self.blas_threads is not None and self.blas_threads < 1:
            raise ConfigError(f"blas_threads must be >= 1 or null (no cap), got {self.blas_threads}")
        if self.n_restarts < 0:
            raise ConfigError(f"n_restarts must be >= 0, got {self.n_restarts}")
        if self.duplicate_copies < 2:
            raise ConfigError(f"duplicate_copies must be >= 2, got {self.duplicate_copies}")
        if self.calibration_folds < 2:
            raise ConfigError(f"calibration_folds must be >= 2, got {self.calibration_folds}")


Poses = Sequence[np.ndarray] | np.ndarray | tuple[np.ndarray, np.ndarray]


def _as_translation_rotation(poses: Poses) -> tuple[np.ndarray, np.ndarray]:
    """``(p (N, 3), R (N, 3, 3))`` from a list / array of ``X_WO (4, 4)`` or from
    ``(p (N, 3), q_wxyz (N, 4))``."""
    if isinstance(poses, tuple) and len(poses) == 2 and not (np.shape(poses[0]) == (4, 4)):
        p = np.asarray(poses[0], dtype=float)
        q = np.asarray(poses[1], dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or q.shape != (p.shape[0], 4):
            raise DrakeTwinError(
                f"poses as (translations, quaternions) need shapes (N, 3) and (N, 4), got {p.shape} and {q.shape}"
            )
        R = np.array([rotation_from_quaternion(qi) for qi in q]).reshape(-1, 3, 3)
    else:
        X = np.asarray(poses, dtype=float)
        if X.ndim == 2 and X.shape == (4, 4):
            X = X[None]
        if X.ndim != 3 or X.shape[1:] != (4, 4):
            raise DrakeTwinError(
                f"poses must be X_WO transforms (N, 4, 4) or (translations (N, 3), quaternions (N, 4)), got shape {X.shape}"
            )
        p, R = X[:, :3, 3], X[:, :3, :3]
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise DrakeTwinError("poses contain NaN or infinite values")
    return p, R


def pose_features(poses: Poses, translation_scale: float) -> np.ndarray:
    """``(N, 12)`` features: translation / ``translation_scale``, then rows 2, 0, 1 of
    ``R_WO`` (quaternion-sign invariant; see the module docstring)."""
    p, R = _as_translation_rotation(poses)
    return np.hstack([p / translation_scale, R[:, 2, :], R[:, 0, :], R[:, 1, :]])


class SuccessRanker:
    """Predicts the probability that a placement succeeds, from judged rollouts.

    ``fit(poses, labels)`` then ``predict_proba(poses) -> (M,)`` and
    ``rank(poses) -> (M,)`` indices, most promising first.
    """

    def __init__(self, config: RankerConfig | None = None):
        self.config = config if config is not None else RankerConfig()
        self._model = None
        self.base_rate_: float | None = None
        self.constant_reason_: str | None = None
        self.fit_seconds_: float | None = None

    # -- fitting ---------------------------------------------------------------
    def fit(self, poses: Poses, labels) -> "SuccessRanker":
        cfg = self.config
        X = pose_features(poses, cfg.translation_scale)
        y = np.asarray(labels, dtype=float).reshape(-1)
        if y.shape[0] != X.shape[0]:
            raise DrakeTwinError(f"got {X.shape[0]} poses but {y.shape[0]} labels")
        if X.shape[0] == 0:
            raise DrakeTwinError("cannot fit the success ranker on an empty training set")
        if not np.all(np.isfinite(y)) or np.any((y < 0) | (y > 1)):
            raise DrakeTwinError("labels must be success outcomes in {0, 1} or fractions in [0, 1]")
        X, y_class = self._classes(X, y)
        n_success = int(y_class.sum())
        self.base_rate_ = (n_success + 1.0) / (len(y_class) + 2.0)
        self._model = None
        self.constant_reason_ = None
        if n_success in (0, len(y_class)):
            outcome = "success" if n_success else "failure"
            self.constant_reason_ = (
                f"all {len(y_class)} training label(s) are {outcome}: no classifier can be fitted, "
                f"predicting the smoothed base rate {self.base_rate_:.3f}"
            )
            log.info(self.constant_reason_)
            return self
        start = time.perf_counter()
        from sklearn.exceptions import ConvergenceWarning

        with self._threads(), warnings.catch_warnings(record=True) as caught:
            # A length scale at its upper bound is an expected answer ("yaw does not
            # matter"); scikit-learn warns about it, the log keeps it at debug level.
            warnings.simplefilter("always", ConvergenceWarning)
            self._model = self._build(y_class, X[:, :3]).fit(X, y_class)
        for warning in caught:
            if issubclass(warning.category, ConvergenceWarning):
                log.debug("GP fit: %s", warning.message)
            else:
                warnings.warn(warning.message, warning.category, stacklevel=2)
        self.fit_seconds_ = time.perf_counter() - start
        log.debug("success ranker fitted on %d samples in %.2f s", len(y_class), self.fit_seconds_)
        return self

    def _classes(self, X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.config.fractional_labels == "threshold":
            return X, (y >= 0.5).astype(int)
        k = self.config.duplicate_copies
        fractional = (y > 0) & (y < 1)
        keep_X, keep_y = [X[~fractional]], [y[~fractional].astype(int)]
        for xi, fi in zip(X[fractional], y[fractional]):
            ones = int(round(fi * k))
            keep_X.append(np.repeat(xi[None], k, axis=0))
            keep_y.append(np.r_[np.ones(ones, int), np.zeros(k - ones, int)])
        return np.vstack(keep_X), np.concatenate(keep_y)

    def _kernel(self, t_features: np.ndarray):
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel

        cfg = self.config
        t_bounds = tuple(b / cfg.translation_scale for b in cfg.translation_length_bounds)
        if cfg.translation_length_init is not None:
            t0 = cfg.translation_length_init / cfg.translation_scale
        else:
            from scipy.spatial.distance import pdist

            distances = pdist(t_features[: 512])  # a subset is enough for a median
            t0 = float(np.median(distances)) if distances.size and np.median(distances) > 0 else 1.0
        t0 = float(np.clip(t0, *t_bounds))
        r_bounds = cfg.rotation_length_bounds
        amplitude = ConstantKernel(cfg.amplitude_init, cfg.amplitude_bounds)
        r0 = cfg.rotation_length_init
        if cfg.kernel == "translation_rotation":
            return amplitude * BlockRBF([t0, r0], [t_bounds, r_bounds], block_sizes=(3, 9))
        if cfg.kernel == "translation_tilt_yaw":
            return amplitude * BlockRBF([t0, r0, r0], [t_bounds, r_bounds, r_bounds], block_sizes=(3, 3, 6))
        if cfg.kernel == "isotropic":
            return amplitude * RBF(np.sqrt(t0 * r0), (min(t_bounds[0], r_bounds[0]), max(t_bounds[1], r_bounds[1])))
        return amplitude * RBF(np.r_[np.full(3, t0), np.full(9, r0)], np.array([t_bounds] * 3 + [r_bounds] * 9))

    def _build(self, y_class: np.ndarray, t_features: np.ndarray):
        from sklearn.gaussian_process import GaussianProcessClassifier

        cfg = self.config
        gpc = GaussianProcessClassifier(
            kernel=self._kernel(t_features), n_restarts_optimizer=cfg.n_restarts, random_state=cfg.random_seed,
        )
        if cfg.calibration == "none":
            return gpc
        minority = int(min(y_class.sum(), len(y_class) - y_class.sum()))
        if minority < cfg.calibration_folds:
            log.info("only %d samples of the minority class: skipping %s calibration", minority, cfg.calibration)
            return gpc
        from sklearn.calibration import CalibratedClassifierCV

        return CalibratedClassifierCV(gpc, method=cfg.calibration, cv=cfg.calibration_folds)

    def _threads(self):
        from threadpoolctl import threadpool_limits

        if self.config.blas_threads is None:
            return contextlib.nullcontext()
        return threadpool_limits(limits=self.config.blas_threads, user_api="blas")

    # -- prediction ------------------------------------------------------------
    def _check_fitted(self):
        if self.base_rate_ is None:
            raise DrakeTwinError("SuccessRanker.predict_proba called before fit()")

    def predict_proba(self, poses: Poses) -> np.ndarray:
        """Success probability ``(M,)`` of each pose."""
        self._check_fitted()
        X = pose_features(poses, self.config.translation_scale)
        if self._model is None:
            return np.full(X.shape[0], self.base_rate_)
        with self._threads():
            return self._model.predict_proba(X)[:, 1]

    def rank(self, poses: Poses) -> np.ndarray:
        """Indices of ``poses`` from most to least likely to succeed (stable for ties)."""
        return np.argsort(-self.predict_proba(poses), kind="stable")

    @property
    def length_scales_(self) -> dict[str, float] | None:
        """Fitted length scales of the block kernels: ``translation`` in metres, then
        ``rotation`` (or ``tilt`` and ``yaw``) in chordal units; with cross-validated
        calibration the median over the fold models. ``None`` for the other kernels,
        for a constant (one-class) fit or before a fit."""
        if self._model is None:
            return None
        folds = getattr(self._model, "calibrated_classifiers_", None)
        models = [c.estimator for c in folds] if folds is not None else [self._model]
        blocks = [getattr(getattr(m, "kernel_", None), "k2", None) for m in models]
        if not all(isinstance(b, BlockRBF) for b in blocks):
            return None
        names = ("translation", "rotation") if len(blocks[0].block_sizes) == 2 else ("translation", "tilt", "yaw")
        scales = np.median([np.atleast_1d(b.length_scale).astype(float) for b in blocks], axis=0)
        out = dict(zip(names, scales.tolist()))
        out["translation"] *= self.config.translation_scale
        return out
