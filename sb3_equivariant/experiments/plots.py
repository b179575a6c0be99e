"""PNG figures of a comparison: learning curves and equivariance errors (IQM line, 95% interval band)."""

from __future__ import annotations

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


def plot_comparison(grid, curves: dict, cumulative: dict, errors: dict, out: Path, title: str, threshold) -> None:
    """Write ``learning_curves.png`` (evaluation and cumulative average return) and ``equivariance.png``."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for arm in curves:
        _band(axes[0], grid, curves[arm], arm)
        _band(axes[1], grid, cumulative[arm], arm)
    if threshold is not None:
        axes[0].axhline(threshold, color="grey", linestyle=":", linewidth=1)
    axes[0].set(title="Deterministic evaluation return", xlabel="timesteps", ylabel="return (IQM, 95% CI)")
    axes[1].set(title="Cumulative average return (training)", xlabel="timesteps")
    axes[0].legend()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for arm, (policy, second) in errors.items():
        _band(axes[0], grid, np.maximum(policy, 1e-12), arm)
        _band(axes[1], grid, np.maximum(second, 1e-12), arm)
    axes[0].set(title="Policy equivariance error", xlabel="timesteps", yscale="log")
    axes[1].set(title="Value / Q invariance error", xlabel="timesteps", yscale="log")
    axes[0].legend()
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "equivariance.png", dpi=110)
    plt.close(fig)
