"""SAC-RAPS with the authors' primitives (``semantics="paper"``) against this project's first ones
(``"tuned"``), side by side on the same machine in one run.

Each seed trains one ``paper`` and one ``tuned`` run at the same time (one process and one torch
thread each, so on a 2-core machine each has a core and both share whatever else loads it), with the
SAC recipe's ``raps`` preset and fixed primitive horizons. It prints, per semantics, the mean over
seeds of: success as the mean of the last 3 evaluations, wall-clock to the first successful
evaluation, primitive calls, low-level steps per episode (5 primitive calls) and updates.

    python benchmarks/semantics_sac.py                                  # 3 seeds x 15 min
    python benchmarks/semantics_sac.py --budget_minutes 2 --seeds 0     # a quick look
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import csv
import statistics
from pathlib import Path

from torchrl_raps.training import as_flags, launch

SAC_RECIPE = Path(__file__).resolve().parents[1] / "examples" / "sac" / "sac.py"

SEMANTICS = ("paper", "tuned")
LAST_EVALS = 3


def summarise(run_dir: Path, summary: dict, horizon: int = 5) -> dict:
    with (run_dir / "evaluations.csv").open() as f:
        rows = list(csv.DictReader(f))
    rates = [float(r["success_rate"]) for r in rows]
    first = next((float(r["wall_clock"]) for r in rows if float(r["success_rate"]) > 0), None)
    frames = max(summary["frames"], 1)
    return {
        "last3": statistics.fmean(rates[-LAST_EVALS:]) if rates else 0.0,
        "first_success_s": first,
        "calls": summary["frames"],
        "steps_per_episode": summary["low_level_steps"] / frames * horizon,
        "updates": summary["updates"],
        "evaluations": len(rates),
    }


def main(argv: list[str] | None = None) -> dict[str, list[dict]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--suite", default="metaworld")
    parser.add_argument("--task", default="drawer-open")
    parser.add_argument("--budget_minutes", type=float, default=15.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--run_dir", default="runs/semantics")
    args, recipe_flags = parser.parse_known_args(argv)
    root = Path(args.run_dir)
    jobs = []
    for seed in args.seeds:
        for position, semantics in enumerate(SEMANTICS):
            run_flags = as_flags(
                preset="raps", suite=args.suite, task=args.task, semantics=semantics, seed=seed,
                budget_minutes=args.budget_minutes, total_frames=100_000_000,
                run_dir=root / f"{semantics}-s{seed}", progress_position=position,
            )  # fmt: skip
            jobs.append([*run_flags, *recipe_flags])
    summaries = launch(SAC_RECIPE, jobs, workers=len(SEMANTICS))  # one process per run

    results: dict[str, list[dict]] = {s: [] for s in SEMANTICS}
    for job, summary in zip(jobs, summaries):
        semantics = job[job.index("--semantics") + 1]
        results[semantics].append(summarise(Path(job[job.index("--run_dir") + 1]), summary))

    print(
        f"\nSAC-RAPS {args.suite}/{args.task} from state, {args.budget_minutes:g} min per run, "
        f"seeds {args.seeds}, 2 runs at a time on {os.cpu_count()} cores"
    )
    print(
        f"{'semantics':<10}{'seed':>5}{'last-3 success':>15}{'first success (s)':>19}{'calls':>8}"
        f"{'steps/episode':>15}{'updates':>9}"
    )
    for semantics, rows in results.items():
        for seed, row in zip(args.seeds, rows):
            first = "never" if row["first_success_s"] is None else f"{row['first_success_s']:.0f}"
            print(
                f"{semantics:<10}{seed:>5}{row['last3']:>15.2f}{first:>19}{row['calls']:>8}"
                f"{row['steps_per_episode']:>15.0f}{row['updates']:>9}"
            )
    for semantics, rows in results.items():
        firsts = [r["first_success_s"] for r in rows if r["first_success_s"] is not None]
        print(
            f"{semantics:<10} mean last-3 success "
            f"{statistics.fmean(r['last3'] for r in rows):.2f}, "
            f"first success in {len(firsts)}/{len(rows)} seeds"
            + (f" (mean {statistics.fmean(firsts):.0f} s)" if firsts else "")
            + f", {statistics.fmean(r['steps_per_episode'] for r in rows):.0f} low-level "
            "steps/episode"
        )
    return results


if __name__ == "__main__":
    main()
