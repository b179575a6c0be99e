"""Figures of a comparison, as PNG and PDF: learning curves and equivariance errors (IQM line, 95% interval band)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_equivariant.experiments.stats import MIN_RUNS_FOR_INTERVALS, curve_iqm_ci, iqm
from sb3_equivariant.files import atomic_path

DPI = 150


def _band(ax, grid: np.ndarray, curves: np.ndarray, label: str) -> None:
    """The IQM curve over runs, with its interval band from ``MIN_RUNS_FOR_INTERVALS`` runs on."""
    valid = np.isfinite(curves).all(axis=0) if len(curves) else np.zeros(len(grid), dtype=bool)
    if not valid.any():
        return
    if len(curves) < MIN_RUNS_FOR_INTERVALS:
        ax.plot(grid[valid], iqm(curves[:, valid], axis=0), label=label)
        return
    mid, low, high = curve_iqm_ci(curves[:, valid])
    (line,) = ax.plot(grid[valid], mid, label=label)
    ax.fill_between(grid[valid], low, high, color=line.get_color(), alpha=0.2)


def _legends(axes) -> None:
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)


def _save(fig, out: Path, name: str, title: str, wide: bool) -> None:
    fig.suptitle(textwrap.fill(title, 130 if wide else 75), fontsize=10)
    fig.tight_layout()
    for suffix in ("png", "pdf"):
        with atomic_path(out / f"{name}.{suffix}") as path:
            fig.savefig(path, dpi=DPI, format=suffix)
    plt.close(fig)


def _panels(two: bool):
    """A figure of one panel, or of two side by side, and its axes as an array."""
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(11 if two else 6, 4))
    return fig, np.atleast_1d(axes)


def plot_learning_curves(
    grid: np.ndarray, curves: dict, out: Path, *, title: str, threshold: float | None, unit: str = "timesteps"
) -> None:
    """``learning_curves.{png,pdf}``: evaluation return, and the cumulative average return of training when logged."""
    has_cumulative = any(np.isfinite(c.cumulative).any() for c in curves.values())
    fig, axes = _panels(has_cumulative)
    for arm, data in curves.items():
        _band(axes[0], grid, data.returns, arm)
        if has_cumulative:
            _band(axes[1], grid, data.cumulative, arm)
    if threshold is not None:
        axes[0].axhline(threshold, color="grey", linestyle=":", linewidth=1, label=f"threshold {threshold:g}")
    axes[0].set(title="Deterministic evaluation return", xlabel=unit, ylabel="return (IQM over seeds)")
    if has_cumulative:
        axes[1].set(title="Cumulative average return (training)", xlabel=unit, ylabel="mean episode return so far")
    _legends(axes)
    _save(fig, out, "learning_curves", title, has_cumulative)


def _policy_error(ax, grid: np.ndarray, data, arm: str) -> bool:
    """
    An arm's policy error on the grid, or as dots when no evaluation point has a measurement at or after it (a budget
    of one rollout); whether it drew dots.
    """
    if np.isfinite(data.policy_error).any() or not any(r["equivariance"].get("policy") for r in data.runs):
        _band(ax, grid, np.maximum(data.policy_error, 1e-12), arm)
        return False
    points = [(t, v) for r in data.runs for t, v in zip(r["equivariance"]["timestep"], r["equivariance"]["policy"])]
    ax.scatter(*zip(*points), label=arm, s=12)
    return True


def plot_equivariance(grid: np.ndarray, curves: dict, out: Path, *, title: str, unit: str = "timesteps") -> None:
    """``equivariance.{png,pdf}``: policy error, and value / Q error when logged."""
    has_second = any(np.isfinite(c.second_error).any() for c in curves.values())
    fig, axes = _panels(has_second)
    off_grid = False
    for arm, data in curves.items():
        off_grid = _policy_error(axes[0], grid, data, arm) or off_grid
        if has_second:
            _band(axes[1], grid, np.maximum(data.second_error, 1e-12), arm)
    policy_title = "Policy equivariance error" + (" (dots: measured after the last evaluation)" if off_grid else "")
    axes[0].set(title=policy_title, xlabel=unit, ylabel="mean |pi(F s) - G pi(s)|", yscale="log")
    if has_second:
        axes[1].set(
            title="Value / Q invariance error",
            xlabel=unit,
            ylabel="mean |V(F s) - V(s)| or |Q(F s, G a) - Q(s, a)|",
            yscale="log",
        )
    _legends(axes)
    _save(fig, out, "equivariance", title, has_second)


def plot_comparison(
    grid: np.ndarray, curves: dict, out: Path, *, title: str, threshold: float | None, unit: str = "timesteps"
) -> None:
    """
    Write ``learning_curves.{png,pdf}`` (evaluation return, and the cumulative average return of training episodes
    when logged) and ``equivariance.{png,pdf}`` (policy error, and value / Q error when logged).

    :param grid: Evaluation points
    :param curves: Arm to its ``ArmCurves``
    :param out: Folder
    :param title: Figure title
    :param threshold: Drawn as a labelled line on the evaluation panel
    :param unit: What the x axis counts
    """
    plot_learning_curves(grid, curves, out, title=title, threshold=threshold, unit=unit)
    plot_equivariance(grid, curves, out, title=title, unit=unit)
