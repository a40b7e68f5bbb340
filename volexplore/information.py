"""Mutual information between the Gaussian TSDF and predicted measurements (Sec. IV).

Under independent Gaussian voxels and Gaussian measurements the information of a
measurement is closed-form (eq. 19-21).  These are the reference formulas; the
planner evaluates the same expressions inside :func:`volexplore.kernels.prediction.tree_values`.
"""

from __future__ import annotations

import numpy as np


def gaussian_entropy(variance: np.ndarray | float) -> np.ndarray:
    """Differential entropy ``1/2 log(2 pi e sigma^2)`` of a Gaussian (eq. 20)."""
    return 0.5 * np.log(2.0 * np.pi * np.e * np.asarray(variance, dtype=np.float64))


def step_information(prior_var: np.ndarray | float, zeta2: np.ndarray | float) -> np.ndarray:
    """``I(m_i; z_t | z_1:t-1) = 1/2 log((sigma_{t-1}^2 + zeta_t^2) / zeta_t^2)`` (eq. 21)."""
    prior_var = np.asarray(prior_var, dtype=np.float64)
    zeta2 = np.asarray(zeta2, dtype=np.float64)
    return 0.5 * np.log1p(prior_var / zeta2)


def posterior_variance(prior_var: np.ndarray | float, zeta2: np.ndarray | float) -> np.ndarray:
    """The variance update of eq. (14): ``(1/sigma^2 + 1/zeta^2)^-1``."""
    return 1.0 / (1.0 / np.asarray(prior_var, dtype=np.float64) + 1.0 / np.asarray(zeta2, dtype=np.float64))


def path_information(prior_var: float, zeta2_along_path: np.ndarray) -> float:
    """Information of one voxel over a path (eq. 18, 22): the sum over steps of eq. (21)
    with the variance recursion, in the equivalent closed form
    ``1/2 log(1 + sigma_0^2 sum_t 1/zeta_t^2)``."""
    zeta2 = np.asarray(zeta2_along_path, dtype=np.float64)
    return float(0.5 * np.log1p(prior_var * np.sum(1.0 / zeta2)))
