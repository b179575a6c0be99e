"""PNG figures of a comparison: learning curves and equivariance errors (IQM line, 95% interval band)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_equivariant.experiments.stats import curve_iqm_ci


def _band(ax, grid: np.ndarray, curves: np.ndarray, label: str) -> None:
    valid = np.isfinite(curves).all(axis=0)
    if not valid.any() or len(curves) == 0:
        return
    mid, low, high = curve_iqm_ci(curves[:, valid])
    (line,) = ax.plot(grid[valid], mid, label=label)
    ax.fill_between(grid[valid], low, high, color=line.get_color(), alpha=0.2)


def plot_comparison(grid, curves: dict, cumulative: dict | None, errors: dict, out: Path, title: str, threshold,
                    unit: str = "timesteps") -> None:  # fmt: skip
    """
    Write ``learning_curves.png`` (evaluation return, and cumulative average return when given) and
    ``equivariance.png`` (policy error, and value / Q error when logged).
    """
    fig, axes = plt.subplots(1, 2 if cumulative is not None else 1, figsize=(11 if cumulative is not None else 6, 4))
    axes = np.atleast_1d(axes)
    for arm in curves:
        _band(axes[0], grid, curves[arm], arm)
        if cumulative is not None:
            _band(axes[1], grid, cumulative[arm], arm)
    if threshold is not None:
        axes[0].axhline(threshold, color="grey", linestyle=":", linewidth=1)
    axes[0].set(title="Deterministic evaluation return", xlabel=unit, ylabel="return (IQM, 95% CI)")
    if cumulative is not None:
        axes[1].set(title="Cumulative average return (training)", xlabel=unit)
    axes[0].legend()
    fig.suptitle(textwrap.fill(title, 130 if cumulative is not None else 75), fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=110)
    plt.close(fig)

    has_second = any(np.isfinite(second).any() for _, second in errors.values())
    fig, axes = plt.subplots(1, 2 if has_second else 1, figsize=(11 if has_second else 6, 4))
    axes = np.atleast_1d(axes)
    for arm, (policy, second) in errors.items():
        _band(axes[0], grid, np.maximum(policy, 1e-12), arm)
        if has_second:
            _band(axes[1], grid, np.maximum(second, 1e-12), arm)
    axes[0].set(title="Policy equivariance error", xlabel=unit, yscale="log")
    if has_second:
        axes[1].set(title="Value / Q invariance error", xlabel=unit, yscale="log")
    axes[0].legend()
    fig.suptitle(textwrap.fill(title, 130 if has_second else 75), fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "equivariance.png", dpi=110)
    plt.close(fig)
