"""Success rate against wall-clock time and updates, mean and 95% CI over seeds (paper Fig. 3).

Reads the ``evaluations.csv`` of each run directory (written by every recipe's :class:`RunLog`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["load_run", "mean_ci", "plot_groups"]


def load_run(run_dir: str | Path) -> dict[str, np.ndarray]:
    """A run's ``evaluations.csv`` as ``column -> array`` (empty when no evaluation was written)."""
    path = Path(run_dir) / "evaluations.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: is {run_dir} a recipe's run directory?")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]} if rows else {}


def mean_ci(runs: list[dict[str, np.ndarray]], x_key: str, points: int = 50):
    """Interpolate each seed's success curve on a common grid; mean and 95% CI (normal approx.)."""
    runs = [r for r in runs if r and len(r[x_key])]
    if not runs:
        raise ValueError("no evaluations to plot")
    top = min(r[x_key].max() for r in runs)
    grid = np.linspace(0.0, top, points)
    curves = np.stack([np.interp(grid, r[x_key], r["success_rate"]) for r in runs])
    mean = curves.mean(0)
    half = (
        1.96 * curves.std(0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else np.zeros_like(mean)
    )
    return grid, mean, half


def plot_groups(groups: dict[str, list[str]], out: str | Path) -> Path:
    """One panel per x-axis (wall-clock, updates), one curve per group (``raps``, ``raw``)."""
    # matplotlib is the plots' own dependency, and its backend must be chosen before pyplot loads
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
