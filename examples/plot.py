"""Success rate against wall-clock and against updates, mean and 95% CI over seeds, RAPS vs raw.

Reads the ``evaluations.csv`` of each run directory (written by every recipe) and draws the
paper's Fig. 3 style: one panel per x-axis, one curve per group (e.g. ``raps`` and ``raw``).

    python examples/plot.py --group raps runs/ppo-raps-s0 runs/ppo-raps-s1 \
                            --group raw runs/ppo-raw-s0 runs/ppo-raw-s1 --out runs/success.png
"""

from __future__ import annotations

import argparse

from torchrl_raps.training.plots import plot_groups


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--group",
        nargs="+",
        action="append",
        required=True,
        metavar=("LABEL", "RUN_DIR"),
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
