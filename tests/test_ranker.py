"""The GP success ranker: calibration on synthetic labels, quaternion-sign
invariance, isolation, fractional labels, degenerate data and bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from sklearn.calibration import calibration_curve

from drake_twin.config import load_config
from drake_twin.errors import ConfigError, DrakeTwinError
from drake_twin.geometry import make_transform, quaternion_from_rotation, rotation_from_axis_angle
from drake_twin.planning.ranker import RankerConfig, SuccessRanker, pose_features

NOISE = 0.1  # label flip probability of the synthetic task


def _tilted(tilt: float, tilt_axis_angle: float, yaw: float) -> np.ndarray:
    axis = [np.cos(tilt_axis_angle), np.sin(tilt_axis_angle), 0.0]
    return rotation_from_axis_angle(axis, tilt) @ rotation_from_axis_angle([0, 0, 1], yaw)


def synthetic_task(n: int, rng: np.random.Generator):
    """Poses over a 20 cm square at one release height, tilts up to 60 deg, any yaw.
    Success iff within 7 cm of the centre and tilted less than 30 deg, each label
    flipped with probability NOISE. Returns (X_WO (n, 4, 4), labels (n,), p_true (n,))."""
    p = np.column_stack([rng.uniform(-0.1, 0.1, (n, 2)), np.full(n, 0.02)])
    tilt = rng.uniform(0.0, np.deg2rad(60.0), n)
    X = np.array([make_transform(_tilted(t, a, y), pi) for t, a, y, pi in
                  zip(tilt, rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n), p)])
    inside = (np.hypot(p[:, 0], p[:, 1]) < 0.07) & (tilt < np.deg2rad(30.0))
    p_true = np.where(inside, 1.0 - NOISE, NOISE)
    return X, (rng.uniform(size=n) < p_true).astype(int), p_true


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    X_train, y_train, _ = synthetic_task(300, rng)
    X_test, y_test, p_test = synthetic_task(1000, rng)
    ranker = SuccessRanker().fit(X_train, y_train)
    return ranker, X_test, y_test, p_test


def test_brier_score_well_below_base_rate(fitted):
    ranker, X_test, y_test, _ = fitted
    p_hat = ranker.predict_proba(X_test)
    brier = float(np.mean((p_hat - y_test) ** 2))
    base = float(y_test.mean())
    base_brier = base * (1 - base)  # predicting the base rate everywhere (~0.19)
    floor = NOISE * (1 - NOISE)  # the Bayes-optimal predictor still pays the label noise
    # Threshold: the ranker must close at least a third of the gap between the
    # base-rate predictor and the noise floor (measured: 0.124; 0.124-0.143 over 5 seeds).
    assert np.isfinite(brier)
    assert brier < base_brier - (base_brier - floor) / 3.0, (brier, base_brier, floor)


def test_reliability_curve_near_diagonal(fitted):
    ranker, X_test, y_test, _ = fitted
    n_bins = 4
    p_hat = ranker.predict_proba(X_test)
    frac_pos, mean_pred = calibration_curve(y_test, p_hat, n_bins=n_bins, strategy="quantile")
    # Tolerance from the sample counts: each quantile bin holds 1000/4 = 250 test
    # labels, binomial standard error <= sqrt(0.25/250) = 0.032 (3 sigma: 0.095); the
    # model learnt each bin's frequency from ~300/4 = 75 training labels, standard
    # error <= sqrt(0.25/75) = 0.058 (2 sigma: 0.115). Measured max deviation 0.11
    # (0.06-0.13 over 5 seeds; 0.10-0.17 without calibration).
    tol = 3 * np.sqrt(0.25 / (len(y_test) / n_bins)) + 2 * np.sqrt(0.25 / (300 / n_bins))
    assert len(frac_pos) == n_bins
    assert np.all(np.abs(frac_pos - mean_pred) < tol), (frac_pos, mean_pred, tol)


def test_learns_that_yaw_does_not_matter(fitted):
    ranker = fitted[0]
    scales = ranker.length_scales_
    # The synthetic labels ignore yaw: its length scale must come out far longer than
    # the tilt one (chordal units; the largest distance between rotations is 2.83).
    assert scales is not None and scales["yaw"] > 3 * scales["tilt"], scales
    # The success disk has a 7 cm radius: the translation length scale should be of
    # that order, not at a bound (5 mm / 2 m).
    assert 0.02 < scales["translation"] < 0.5, scales


def test_quaternion_sign_gives_identical_probability(fitted):
    ranker, X_test, _, _ = fitted
    t = X_test[:20, :3, 3]
    q = np.array([quaternion_from_rotation(X[:3, :3]) for X in X_test[:20]])
    p_pos = ranker.predict_proba((t, q))
    p_neg = ranker.predict_proba((t, -q))
    # R(q) and R(-q) are computed from products of pairs of components: bitwise equal,
    # so the probabilities agree to rounding (1e-12 leaves room for BLAS order only).
    np.testing.assert_allclose(p_pos, p_neg, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_pos, ranker.predict_proba(X_test[:20]), rtol=0, atol=1e-9)


def test_features_are_sign_invariant_and_chordal():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(2, 4))
    t = np.zeros((2, 3))
    f_pos, f_neg = pose_features((t, q), 0.05), pose_features((t, -q), 0.05)
    np.testing.assert_array_equal(f_pos, f_neg)  # exact: products of pairs of components
    R = f_pos[:, 3:]
    theta = 2 * np.arccos(abs(np.dot(q[0], q[1])) / np.linalg.norm(q[0]) / np.linalg.norm(q[1]))
    # ||R1 - R2||_F = 2 sqrt(2) sin(theta/2); float64 rounding only.
    assert abs(np.linalg.norm(R[0] - R[1]) - 2 * np.sqrt(2) * np.sin(theta / 2)) < 1e-12


def _grid_poses(points_xy: np.ndarray) -> np.ndarray:
    return np.array([make_transform(np.eye(3), [x, y, 0.02]) for x, y in points_xy])


def test_isolated_success_ranks_below_success_inside_region():
    g = np.linspace(-0.1, 0.1, 11)  # 2 cm grid
    xy = np.array([(x, y) for x in g for y in g])
    labels = (np.hypot(xy[:, 0] + 0.05, xy[:, 1] + 0.05) < 0.035).astype(int)  # a 9-point region
    isolated = int(np.argmin(np.hypot(xy[:, 0] - 0.06, xy[:, 1] - 0.06)))
    labels[isolated] = 1
    centre = int(np.argmin(np.hypot(xy[:, 0] + 0.05, xy[:, 1] + 0.05)))
    ranker = SuccessRanker().fit(_grid_poses(xy), labels)
    p = ranker.predict_proba(_grid_poses(xy[[isolated, centre]]))
    order = ranker.rank(_grid_poses(xy))
    # A lone success among eight failing neighbours is likely a fluke: it must score
    # clearly lower (by > 0.1, a margin well above optimiser noise) than the centre
    # of a region where every neighbour succeeded, and come later in the ranking.
    assert p[0] + 0.1 < p[1], p
    assert list(order).index(isolated) > list(order).index(centre)


def test_fractional_labels_threshold_and_duplicate():
    rng = np.random.default_rng(5)
    xy = rng.uniform(-0.1, 0.1, (120, 2))
    fractions = np.where(xy[:, 0] < 0, 0.75, 0.25)
    X = _grid_poses(xy)
    probe = _grid_poses(np.array([[-0.05, 0.0], [0.05, 0.0]]))
    thresholded = SuccessRanker().fit(X, fractions).predict_proba(probe)
    # Threshold at 0.5: the left half is all successes, the right all failures.
    assert thresholded[0] > 0.7 and thresholded[1] < 0.3, thresholded
    duplicated = SuccessRanker(RankerConfig(fractional_labels="duplicate")).fit(X, fractions).predict_proba(probe)
    # Duplication keeps the fraction: 3 of 4 copies succeed on the left, 1 of 4 on
    # the right. 0.1: with ~60 poses (240 copies) a side the binomial standard error
    # of the learnt rate is ~0.03; 3 sigma.
    np.testing.assert_allclose(duplicated, [0.75, 0.25], atol=0.1)


@pytest.mark.parametrize("label, expected", [(0, 1 / 52), (1, 51 / 52)])
def test_one_class_predicts_smoothed_base_rate(label, expected, caplog):
    rng = np.random.default_rng(1)
    X, _, _ = synthetic_task(50, rng)
    with caplog.at_level(logging.INFO, logger="drake_twin.planning.ranker"):
        ranker = SuccessRanker().fit(X, np.full(50, label))
    p = ranker.predict_proba(X[:7])
    # Rule of succession (k + 1) / (n + 2) exactly; the reason is logged.
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-15)
    assert "no classifier can be fitted" in caplog.text
    np.testing.assert_array_equal(ranker.rank(X[:7]), np.arange(7))  # ties keep input order


def test_single_sample_predicts_base_rate_and_empty_is_an_error():
    X = _grid_poses(np.array([[0.0, 0.0]]))
    np.testing.assert_allclose(SuccessRanker().fit(X, [1]).predict_proba(X), [2 / 3], atol=1e-15)
    with pytest.raises(DrakeTwinError, match="empty training set"):
        SuccessRanker().fit(np.zeros((0, 4, 4)), [])


@pytest.mark.parametrize("calibration", ["none", "isotonic"])
def test_other_calibrations_keep_brier_low(fitted, calibration):
    _, X_test, y_test, _ = fitted
    rng = np.random.default_rng(0)
    X_train, y_train, _ = synthetic_task(300, rng)
    p_hat = SuccessRanker(RankerConfig(calibration=calibration)).fit(X_train, y_train).predict_proba(X_test)
    base = y_test.mean()
    # Same threshold as the default (a third of the way from base rate to floor);
    # measured 0.129 (none) and 0.127 (isotonic).
    assert np.mean((p_hat - y_test) ** 2) < base * (1 - base) - (base * (1 - base) - 0.09) / 3


def test_bad_input_errors():
    X = _grid_poses(np.array([[0.0, 0.0], [0.1, 0.0]]))
    with pytest.raises(DrakeTwinError, match="2 poses but 3 labels"):
        SuccessRanker().fit(X, [0, 1, 1])
    with pytest.raises(DrakeTwinError, match=r"fractions in \[0, 1\]"):
        SuccessRanker().fit(X, [0, 1.5])
    with pytest.raises(DrakeTwinError, match="shape"):
        SuccessRanker().fit(np.zeros((2, 3, 3)), [0, 1])
    with pytest.raises(DrakeTwinError, match=r"\(N, 3\) and \(N, 4\)"):
        SuccessRanker().fit((np.zeros((2, 3)), np.ones((2, 3))), [0, 1])
    bad = X.copy()
    bad[0, 0, 3] = np.nan
    with pytest.raises(DrakeTwinError, match="NaN"):
        SuccessRanker().fit(bad, [0, 1])
    with pytest.raises(DrakeTwinError, match="before fit"):
        SuccessRanker().predict_proba(X)


def test_config_from_yaml_and_bad_values():
    cfg = load_config(RankerConfig, "kernel: ard\ntranslation_length_bounds: [0.01, 0.5]\n")
    assert cfg.kernel == "ard" and cfg.translation_length_bounds == (0.01, 0.5)
    with pytest.raises(ConfigError, match="Valid choices: 'ard', 'isotropic'"):
        load_config(RankerConfig, "kernel: cubic\n")
    with pytest.raises(ConfigError, match="0 < low < high"):
        load_config(RankerConfig, "rotation_length_bounds: [1.0, 0.5]\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_config(RankerConfig, "kernal: ard\n")


def test_block_kernel_gradient_matches_finite_differences():
    from sklearn.gaussian_process.kernels import ConstantKernel

    from drake_twin.planning._block_kernel import BlockRBF

    rng = np.random.default_rng(2)
    X, _, _ = synthetic_task(30, rng)
    F = pose_features(X, 0.05)
    kernel = ConstantKernel(2.0) * BlockRBF([0.7, 1.3, 4.0], block_sizes=(3, 3, 6))
    _, gradient = kernel(F, eval_gradient=True)
    theta = kernel.theta
    for j in range(len(theta)):
        step = np.zeros_like(theta)
        step[j] = 1e-6
        numeric = (kernel.clone_with_theta(theta + step)(F) - kernel.clone_with_theta(theta - step)(F)) / 2e-6
        # Central differences on entries of order 1: truncation ~1e-12, rounding ~1e-10.
        np.testing.assert_allclose(gradient[:, :, j], numeric, rtol=0, atol=1e-7)


def test_too_few_minority_samples_skips_calibration(caplog):
    g = np.linspace(-0.1, 0.1, 6)
    xy = np.array([(x, y) for x in g for y in g])
    labels = np.zeros(len(xy), int)
    labels[:2] = 1  # 2 successes < 3 calibration folds
    with caplog.at_level(logging.INFO, logger="drake_twin.planning.ranker"):
        ranker = SuccessRanker().fit(_grid_poses(xy), labels)
    p = ranker.predict_proba(_grid_poses(xy))
    assert "skipping sigmoid calibration" in caplog.text
    # An uncalibrated GP still fits: the two successes score above the median failure
    # (no tolerance needed: an ordering).
    assert np.all(np.isfinite(p)) and p[:2].min() > np.median(p[2:])
