"""Success rate against wall-clock and against updates, mean and 95% CI over seeds, RAPS vs raw.

Reads the ``evaluations.csv`` of each run directory (written by every recipe) and draws the
paper's Fig. 3 style: one panel per x-axis, one curve per group (e.g. ``raps`` and ``raw``).

    python examples/plot.py --group raps runs/ppo-raps-s0 runs/ppo-raps-s1 \
                            --group raw runs/ppo-raw-s0 runs/ppo-raw-s1 --out runs/success.png
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

__all__ = ["load_run", "mean_ci", "plot_groups"]


def load_run(run_dir: str | Path) -> dict[str, np.ndarray]:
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
    half = 1.96 * curves.std(0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else np.zeros_like(mean)
    return grid, mean, half


def plot_groups(groups: dict[str, list[str]], out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for label, dirs in groups.items():
        runs = [load_run(d) for d in dirs]
        for ax, key, xlabel in ((axes[0], "wall_clock", "wall-clock (s)"), (axes[1], "updates", "updates")):
            grid, mean, half = mean_ci(runs, key)
            ax.plot(grid, mean, label=f"{label} (n={len(runs)})")
            ax.fill_between(grid, np.clip(mean - half, 0, 1), np.clip(mean + half, 0, 1), alpha=0.25)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--group", nargs="+", action="append", required=True, metavar=("LABEL", "RUN_DIR"),
        help="a label and its run directories (one per seed)",
    )
    parser.add_argument("--out", default="runs/success.png")
    args = parser.parse_args()
    groups = {}
    for label, *dirs in args.group:
        if not dirs:
            parser.error(f"--group {label} needs at least one run directory")
        groups[label] = dirs
    print(plot_groups(groups, args.out))


if __name__ == "__main__":
    main()
