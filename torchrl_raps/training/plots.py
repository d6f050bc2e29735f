"""Success rate against wall-clock time and updates, mean and 95% CI over seeds (paper Fig. 3),
and a summary of many tasks' final success.

Reads the ``evaluations.csv`` of each run directory (written by every recipe's :class:`RunLog`).
The CIs are Student's t over seeds (:func:`ci_half_width`): with 3 seeds, 4.3 standard errors.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["ci_half_width", "load_run", "mean_ci", "plot_groups", "plot_summary", "seed_mean_ci"]

# Student's t, two-sided 95%, by degrees of freedom (1-30); beyond, the normal's 1.96
_T_975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
          2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
          2.060, 2.056, 2.052, 2.048, 2.045, 2.042)  # fmt: skip


def ci_half_width(std: np.ndarray | float, n: int) -> np.ndarray | float:
    """The 95% CI half-width of a mean of ``n`` seeds with sample std ``std`` (ddof=1): Student's
    t, ``t(0.975, n - 1) * std / sqrt(n)``; 0 for one seed.

    Examples:
        >>> round(ci_half_width(1.0, 3), 3), ci_half_width(1.0, 1)
        (2.484, 0.0)
    """
    if n < 2:
        return 0.0 * std
    t = _T_975[n - 2] if n - 1 <= len(_T_975) else 1.96
    return t * std / np.sqrt(n)


def seed_mean_ci(values: list[float]) -> tuple[float, float]:
    """The mean of one value per seed and its 95% CI half-width (:func:`ci_half_width`).

    Examples:
        >>> mean, half = seed_mean_ci([0.0, 0.5, 1.0])
        >>> mean, round(half, 3)
        (0.5, 1.242)
    """
    std = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    return float(np.mean(values)), float(ci_half_width(std, len(values)))


def _pyplot():
    # matplotlib is the plots' own dependency, and its backend must be chosen before pyplot loads
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, out: str | Path) -> Path:
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def load_run(run_dir: str | Path) -> dict[str, np.ndarray]:
    """A run's ``evaluations.csv`` as ``column -> array`` (empty when no evaluation was written)."""
    path = Path(run_dir) / "evaluations.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: is {run_dir} a recipe's run directory?")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]} if rows else {}


def mean_ci(runs: list[dict[str, np.ndarray]], x_key: str, points: int = 50):
    """Interpolate each seed's success curve on a common grid; mean and 95% CI (Student's t)."""
    runs = [r for r in runs if r and len(r[x_key])]
    if not runs:
        raise ValueError("no evaluations to plot")
    top = min(r[x_key].max() for r in runs)
    grid = np.linspace(0.0, top, points)
    curves = np.stack([np.interp(grid, r[x_key], r["success_rate"]) for r in runs])
    mean = curves.mean(0)
    half = ci_half_width(curves.std(0, ddof=1) if len(runs) > 1 else np.zeros_like(mean), len(runs))
    return grid, mean, half


def plot_groups(groups: dict[str, list[str]], out: str | Path) -> Path:
    """One panel per x-axis (wall-clock, updates), one curve per group (``raps``, ``raw``)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, dirs in groups.items():
        runs = [load_run(d) for d in dirs]
        for ax, key, xlabel in (
            (axes[0], "wall_clock", "wall-clock (s)"),
            (axes[1], "updates", "updates"),
        ):
            grid, mean, half = mean_ci(runs, key)
            ax.plot(grid, mean, label=f"{label} (n={len(runs)})")
            ax.fill_between(
                grid, np.clip(mean - half, 0, 1), np.clip(mean + half, 0, 1), alpha=0.25
            )
            ax.set_xlabel(xlabel)
    for ax in axes:
        ax.set_ylabel("eval success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend()
    return _save(plt, fig, out)


def plot_summary(bars: dict[str, dict[str, list[float]]], out: str | Path, title: str = "") -> Path:
    """One bar per (group, series): the mean of the seeds' values and its 95% CI, groups side by
    side (e.g. ``{"drawer-open": {"raps": [1, 1, 1], "raw": [0, 0, 0]}}``: tasks and action
    spaces); a series missing from a group leaves its slot empty."""
    plt = _pyplot()
    groups = list(bars)
    series = list(dict.fromkeys(name for group in bars.values() for name in group))
    width = 0.8 / max(len(series), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(groups) + 2), 3.8))
    for i, name in enumerate(series):
        xs, means, halves = [], [], []
        for j, group in enumerate(groups):
            values = bars[group].get(name)
            if values:
                xs.append(j + (i - (len(series) - 1) / 2) * width)
                mean, half = seed_mean_ci(values)
                means.append(mean)
                halves.append(half)
        ax.bar(xs, means, width, yerr=halves, capsize=3, label=name)
    ax.set_xticks(range(len(groups)), groups, rotation=20, ha="right")
    ax.set_ylabel("last-3 eval success")
    ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    return _save(plt, fig, out)
