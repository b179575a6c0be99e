"""
Statistics over seeds: interquartile mean with 95% bootstrap confidence intervals (scipy, imported when first used:
it takes a second or two, which a command that refuses its input before any run should not spend).
"""

from __future__ import annotations

import numpy as np

N_RESAMPLES = 2000
#: Fewer runs than this give no bootstrap interval worth printing or drawing
MIN_RUNS_FOR_INTERVALS = 3


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end)."""
    from scipy import stats

    return stats.trim_mean(values, 0.25, axis=axis)


def iqm_ci(values: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """
    IQM over runs and its 95% percentile-bootstrap interval. With one task, rliable's stratified bootstrap resamples
    the runs of that task, which is this.

    :param values: One value per run
    :param seed: Seed of the resampling
    :return: (iqm, low, high); the interval collapses to the point for fewer than 2 runs or identical values
    """
    values = np.asarray(values, dtype=float)
    point = float(iqm(values))
    if len(values) < 2 or np.ptp(values) == 0:
        return point, point, point
    from scipy import stats

    res = stats.bootstrap((values,), iqm, n_resamples=N_RESAMPLES, method="percentile", random_state=seed)
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def ratio_ci(numerator: np.ndarray, denominator: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """
    ``IQM(numerator) / IQM(denominator)`` and its 95% percentile-bootstrap interval, resampling both groups of runs
    independently.

    :param numerator: One value per run of the first arm
    :param denominator: One value per run of the second arm
    :param seed: Seed of the resampling
    """
    numerator, denominator = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    point = float(iqm(numerator) / iqm(denominator))
    if min(len(numerator), len(denominator)) < 2:
        return point, point, point
    from scipy import stats

    res = stats.bootstrap(
        (numerator, denominator),
        lambda x, y, axis=-1: iqm(x, axis=axis) / iqm(y, axis=axis),
        n_resamples=N_RESAMPLES,
        method="percentile",
        random_state=seed,
    )
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def curve_iqm_ci(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    IQM and 95% bootstrap interval at every point of a set of curves.

    :param curves: Array (n_runs, n_points)
    :return: (iqm, low, high), each (n_points,)
    """
    out = np.array([iqm_ci(curves[:, i], seed) for i in range(curves.shape[1])])
    return out[:, 0], out[:, 1], out[:, 2]
