"""A block RBF kernel for scikit-learn: one length scale per block of features.

``k(x, y) = exp(-sum_b |x_b - y_b|^2 / (2 l_b^2))`` with the features cut into
consecutive blocks of ``block_sizes`` (for the ranker: translation, then rotation
parts). scikit-learn's ``RBF`` has either one length scale (isotropic) or one per
feature (ARD, 12 here and slower to fit); this sits between the two. Gradients are
with respect to the log length scales, as scikit-learn's optimiser expects.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist
from sklearn.gaussian_process.kernels import Hyperparameter, Kernel, NormalizedKernelMixin, StationaryKernelMixin

__all__ = ["BlockRBF"]


class BlockRBF(StationaryKernelMixin, NormalizedKernelMixin, Kernel):
    """Product of RBF kernels, one per consecutive feature block.

    length_scale : (B,) float, one per block
    length_scale_bounds : (2,) or (B, 2) float
    block_sizes : (B,) int, the number of features in each block
    """

    def __init__(self, length_scale=(1.0, 1.0), length_scale_bounds=(1e-2, 1e2), block_sizes=(3, 9)):
        self.length_scale = length_scale
        self.length_scale_bounds = length_scale_bounds
        self.block_sizes = block_sizes

    @property
    def hyperparameter_length_scale(self):
        return Hyperparameter("length_scale", "numeric", self.length_scale_bounds, len(self.block_sizes))

    def _blocks(self, X):
        edges = np.cumsum((0,) + tuple(self.block_sizes))
        if X.shape[1] != edges[-1]:
            raise ValueError(f"BlockRBF expects {edges[-1]} features (blocks {self.block_sizes}), got {X.shape[1]}")
        return [X[:, a:b] for a, b in zip(edges[:-1], edges[1:])]

    def __call__(self, X, Y=None, eval_gradient=False):
        X = np.atleast_2d(X)
        if Y is not None and eval_gradient:
            raise ValueError("gradient can only be evaluated when Y is None")
        Y = X if Y is None else np.atleast_2d(Y)
        scales = np.broadcast_to(np.asarray(self.length_scale, dtype=float), (len(self.block_sizes),))
        scaled = [cdist(a, b, "sqeuclidean") / s**2 for a, b, s in zip(self._blocks(X), self._blocks(Y), scales)]
        K = np.exp(-0.5 * np.sum(scaled, axis=0))
        if not eval_gradient:
            return K
        if self.hyperparameter_length_scale.fixed:
            return K, np.empty((X.shape[0], X.shape[0], 0))
        return K, np.stack([K * d for d in scaled], axis=2)  # dK / d log(l_b) = K d_b^2 / l_b^2

    def __repr__(self):
        scales = ", ".join(f"{s:.3g}" for s in np.atleast_1d(self.length_scale))
        return f"{type(self).__name__}(length_scale=[{scales}], block_sizes={tuple(self.block_sizes)})"
