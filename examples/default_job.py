"""The default job: SAC with RAPS against SAC with raw actions on Metaworld drawer-open-v3, from
state (README, "Quick start").

The RAPS run trains HybridSACLoss (exact over the primitives, two temperatures) on the authors'
primitives; the raw run trains stock SACLoss on the raw end-effector action.

Both runs get the same wall-clock budget and run side by side, one process (one torch thread) each,
so on a 2-core machine each has a core. At the end it prints both evaluation success rates (the
deterministic policy) and writes the success-vs-wall-clock / vs-updates plot.

    python examples/default_job.py                       # 14-minute runs, ~15 minutes in all
    python examples/default_job.py --budget_minutes 5 --seeds 0 1
    python examples/default_job.py --overwrite true      # start over in runs/default

Any other flag goes to every run's ``examples/sac/sac.py`` (``--eval_episodes 5``, ...).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import csv
import math
import shlex
from pathlib import Path

from torchrl_raps.training import as_flags, launch, plot_groups
from torchrl_raps.training.run import TimeBreakdown, refuse_an_earlier_run

SAC_RECIPE = Path(__file__).resolve().parent / "sac" / "sac.py"


# What the default job's RAPS run uses, sac.py's defaults too: HybridSACLoss held drawer-open where
# the paper's relaxed SAC flickered (README, "Quick start": 1.00 against 0.22); "paper" primitives
# scored above "tuned" in benchmarks/semantics_sac.py (mean of the last 3 evaluations, 0.22 vs
# 0.11, within seed noise).
DEFAULT_LOSS = "hybrid"
DEFAULT_SEMANTICS = "paper"
#: A run counts as solved when the mean of its last 3 evaluations reaches this.
SOLVED = 0.8


def evaluation_summary(run_dir: Path) -> tuple[float, float, float]:
    """Best, final, and mean-of-the-last-3 evaluation success of a run."""
    with (run_dir / "evaluations.csv").open() as f:
        rates = [float(row["success_rate"]) for row in csv.DictReader(f)]
    if not rates:
        return 0.0, 0.0, 0.0
    return max(rates), rates[-1], sum(rates[-3:]) / len(rates[-3:])


def main(argv: list[str] | None = None) -> dict[str, list[dict]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--suite", default="metaworld", help="robot suite of both runs")
    parser.add_argument("--task", default="drawer-open", help="a task of the suite")
    parser.add_argument(
        "--budget_minutes",
        type=float,
        default=14.0,
        help="wall-clock training budget per run, a total: on --resume true the runs train up to "
        "this many minutes in all, earlier segments included (the whole job: ~15 min)",
    )
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[0], help="a RAPS and a raw run each"
    )
    parser.add_argument(
        "--run_dir", default="runs/default", help="the runs go to <run_dir>/sac-<raps|raw>-s<seed>"
    )
    parser.add_argument("--workers", type=int, default=2, help="runs trained at the same time")
    parser.add_argument(
        "--loss",
        default=DEFAULT_LOSS,
        help="SAC loss of the RAPS run: hybrid (sac.py's default) or relaxed",
    )
    parser.add_argument(
        "--semantics", default=DEFAULT_SEMANTICS, help="primitive definitions: paper or tuned"
    )
    for flag, meaning in (
        ("resume", "continue the runs"),
        ("overwrite", "delete them, start over"),
    ):
        parser.add_argument(
            f"--{flag}",
            type=lambda text: text.lower() in ("true", "yes", "1"),
            default=False,
            help=f"when --run_dir holds earlier runs: {meaning}",
        )
    args, recipe_flags = parser.parse_known_args(argv)
    if args.budget_minutes <= 0:
        parser.error(f"--budget_minutes must be positive, got {args.budget_minutes}")
    if args.resume and args.overwrite:
        parser.error(
            "--resume true continues the runs and --overwrite true deletes them: choose one"
        )

    root = Path(args.run_dir)
    runs = [(seed, action_space) for seed in args.seeds for action_space in ("raps", "raw")]
    for seed, action_space in runs:  # every run checked before the first starts
        refuse_an_earlier_run(
            root / f"sac-{action_space}-s{seed}", resume=args.resume, overwrite=args.overwrite
        )
    jobs, groups = [], {"raps": [], "raw": []}
    for seed in args.seeds:
        for position, action_space in enumerate(("raps", "raw")):
            run_dir = root / f"sac-{action_space}-s{seed}"
            groups[action_space].append(str(run_dir))
            raps_only = (
                ["--loss", args.loss, "--semantics", args.semantics]
                if action_space == "raps"
                else []
            )
            run_flags = as_flags(
                preset=action_space, suite=args.suite, task=args.task, action_space=action_space,
                seed=seed, budget_minutes=args.budget_minutes, total_frames=100_000_000,
                run_dir=run_dir, progress_position=position, resume=args.resume,
                overwrite=args.overwrite,
            )  # fmt: skip
            jobs.append([*run_flags, *raps_only, *recipe_flags])
    summaries = launch(SAC_RECIPE, jobs, workers=args.workers)  # one process per run

    print(
        f"\n{args.suite}/{args.task}, SAC from state, {args.budget_minutes:g} min per run, one "
        "core each; "
        f"RAPS: --loss {args.loss}, --semantics {args.semantics} primitives"
    )
    print(
        f"{'action space':<13}{'seed':>5}{'last-3 mean':>12}{'final eval':>11}{'best eval':>10}"
        f"{'updates':>9}"
        f"{'frames':>9}{'low-level':>11}"
    )
    results: dict[str, list[dict]] = {"raps": [], "raw": []}
    unsolved: dict[str, list[tuple[int, float]]] = {"raps": [], "raw": []}  # (seed, last-3 mean)
    for job, summary in zip(jobs, summaries):
        action_space, seed = job[job.index("--action_space") + 1], job[job.index("--seed") + 1]
        run_dir = Path(job[job.index("--run_dir") + 1])
        best, final, last3 = evaluation_summary(run_dir)
        results[action_space].append(summary)
        if last3 < SOLVED:
            unsolved[action_space].append((int(seed), last3))
        print(
            f"{action_space:<13}{seed:>5}{last3:>12.2f}{final:>11.2f}{best:>10.2f}{summary['updates']:>9}"
            f"{summary['frames']:>9}{summary['low_level_steps']:>11}"
        )
        time = summary["time"]  # where the run's wall-clock went
        evaluation_share = time["evaluation"]["share"] + time["snapshots"]["share"]
        print(
            f"{'':<18}time: {TimeBreakdown.format(time)}; evaluation + snapshots "
            f"{evaluation_share:.0%}"
        )
        print(
            f"{'':<18}checkpoints: last {run_dir / 'checkpoint.pt'}, best "
            f"{run_dir / 'best_checkpoint.pt'}"
        )
    print("plot:", plot_groups(groups, root / "success.png"))
    for seed, last3 in unsolved["raps"]:
        print(
            f"NOT SOLVED: raps seed {seed} ended its {args.budget_minutes:g}-minute budget "
            f"with a last-3 mean of {last3:.2f} (solved: >= {SOLVED:g})"
        )
    if unsolved["raw"]:  # the baseline the paper expects to fail, said once
        raw_seeds = [seed for seed, _ in unsolved["raw"]]
        print(f"raw actions: not solved on seeds {raw_seeds} (last-3 mean < {SOLVED:g})")
    if unsolved["raps"]:
        seeds = [seed for seed, _ in unsolved["raps"]]
        # --budget_minutes is a total: what the longest of those runs spent, plus the budget again
        # (rounded up to a tenth of a minute); a run overshoots its budget by up to a batch
        spent = max(
            summary["wall_clock"] / 60
            for job, summary in zip(jobs, summaries)
            if int(job[job.index("--seed") + 1]) in seeds
        )
        total = math.ceil(10 * (spent + args.budget_minutes)) / 10
        print(
            f"to continue those runs for {args.budget_minutes:g} more minutes (--budget_minutes "
            "is a total):\n  "
            + shlex.join(
                [
                    "python",
                    "examples/default_job.py",
                    "--seeds",
                    *map(str, seeds),
                    "--run_dir",
                    str(root),
                    "--resume",
                    "true",
                    "--budget_minutes",
                    f"{total:g}",
                    "--loss",
                    args.loss,
                    "--semantics",
                    args.semantics,
                    "--suite",
                    args.suite,
                    "--task",
                    args.task,
                    *recipe_flags,
                ]
            )  # fmt: skip
        )
    return results


if __name__ == "__main__":
    main()
