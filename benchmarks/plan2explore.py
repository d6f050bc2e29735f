"""Plan2Explore with primitives (issue 21): does reward-free exploration move the toy's block more
than random primitives, and does fine-tuning from the explored model succeed in fewer updates?

Every run is ``examples/dreamer/dreamer.py --preset cpu`` (one torch thread, its own process,
``--workers`` at a time), seeds ``--seeds``, on the toy robot's lift unless ``--suite`` /
``--task`` say otherwise (``finetune`` only: the real-task figure):

* ``spread``: for ``--calls`` primitive calls, ``--explore plan2explore`` (a random prefill of
  ``--prefill`` calls, then the exploration actor; no loss reads the reward) against random
  primitives (``--prefill_frames`` = ``--calls``: the recipe's own uniform prefill). Read from the
  run's replay buffer, over the calls after the prefill (the exploration actor's own): the share of
  calls that leave the block more than 1 cm from where its episode started (also by windows of
  ``--window`` calls), the share that lift it more than 2 cm, and how many distinct 2 cm cells its
  end-of-call positions occupy (the block's start is drawn anew each episode: most of those),
  and the share of those calls' episodes that succeeded (lifted it 5 cm; no loss read that).
* ``finetune``: ``--explore plan2explore --explore_frames E`` then the task, against Dreamer from
  scratch (``E`` counts the preset's random prefill, 500 calls: the recipe refuses an ``E`` not
  above it), both for ``--calls`` calls; from each run's evaluations of the task phase: the first
  with any success and the first at 1.00 (updates in all, task updates: those after the
  reward-free phase, calls, seconds) and the mean of the last 3 evaluations.

``--flags`` are passed to every Plan2Explore run (e.g. ``"--explore_reward_scale 10"``),
``--common`` to every run of both arms (e.g. ``"--eval_every 250"``).

    python benchmarks/plan2explore.py spread --calls 1000 --out /tmp/p2e
    python benchmarks/plan2explore.py finetune --explore_calls 1000 --calls 2500 --out /tmp/p2e
    python benchmarks/plan2explore.py finetune --suite metaworld --task drawer-close \
        --explore_calls 1000 --calls 4000 --out /tmp/p2e-mw
    python benchmarks/plan2explore.py finetune --analyse results/plan2explore/drawer-close
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "examples" / "dreamer" / "dreamer.py"
BLOCK = slice(8, 11)  # the toy's observation: ee 3, quat 4, gripper 1, block position 3, ...
MOVED, LIFTED, CELL = 0.01, 0.02, 0.02  # metres


def dreamer_argv(
    run_dir: Path, seed: int, calls: int, *flags: str, suite: str = "toy", task: str = "lift"
) -> list[str]:
    """The recipe's command line of one run (flags later on the line win)."""
    return [sys.executable, str(RECIPE), "--preset", "cpu", "--suite", suite, "--task", task,
            "--seed", str(seed), "--total_frames", str(calls), "--progress", "false",
            "--overwrite", "true", "--run_dir", str(run_dir), *flags]  # fmt: skip


def run_all(jobs: dict[str, list[str]], workers: int) -> None:
    """The jobs' processes, ``workers`` at a time; a failure stops everything with its stderr."""
    pending, running = list(jobs.items()), {}
    while pending or running:
        while pending and len(running) < workers:
            name, argv = pending.pop(0)
            env = dict(os.environ, OMP_NUM_THREADS="1")
            running[name] = (
                subprocess.Popen(
                    argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
                ),
                argv,
            )
        for name, (process, argv) in list(running.items()):
            if process.poll() is None:
                continue
            del running[name]
            stderr = process.stderr.read()
            if process.returncode != 0:
                for other, _ in running.values():
                    other.kill()
                raise RuntimeError(f"{shlex.join(argv)} failed:\n{stderr[-3000:]}")
            print(f"done {name}", flush=True)
        time.sleep(0.5)


def block_moves(run_dir: Path) -> tuple:
    """Per call of the run's buffer: the block's displacement from where its episode started,
    where it ended, the call's episode and its reward (the buffer read once)."""
    import torch
    from tensordict import TensorDict

    snapshot = sorted((run_dir / "snapshots").iterdir())[-1] / "replay_buffer" / "storage"
    stored = json.loads((run_dir / "summary.json").read_text())["frames"]  # the filled part
    td = TensorDict.load_memmap(snapshot)[:stored]
    episode = td["episode"].reshape(-1)
    first = torch.ones_like(episode, dtype=torch.bool)
    first[1:] = episode[1:] != episode[:-1]
    start = td["observation"][first][:, BLOCK][torch.cumsum(first.long(), 0) - 1]
    final = td["next", "observation"][:, BLOCK]
    return final - start, final, episode, td["next", "reward"].reshape(-1)


def spread(displacement, final, episode, reward, skip: int, end: int) -> dict:
    """How far calls ``skip`` to ``end`` moved the block (:func:`block_moves`' arrays), and the
    share of their episodes that succeeded (the toy's sparse reward: 1 on success)."""
    import torch

    displacement, distance = displacement[skip:end], displacement[skip:end].norm(dim=-1)
    cells = {tuple(c) for c in torch.floor(final[skip:end] / CELL).long().tolist()}
    episodes = episode[skip:end].unique()
    succeeded = episode[skip:end][reward[skip:end] > 0].unique()
    return {
        "calls": len(distance),
        "moved_share": round(float((distance > MOVED).float().mean()), 4),
        "lifted_share": round(float((displacement[:, 2] > LIFTED).float().mean()), 4),
        "cells": len(cells),
        "episodes": len(episodes),
        "successful_episode_share": round(len(succeeded) / max(len(episodes), 1), 4),
    }


def first_success(run_dir: Path, phase_updates: int) -> dict:
    """From the run's evaluations of its task phase (the rows after ``phase_updates`` updates:
    all of them from scratch), the first with any success and the first at 1.00 (updates in all,
    task updates, calls, seconds), and the mean of the last 3."""
    rows = list(csv.DictReader((run_dir / "evaluations.csv").open()))
    summary = json.loads((run_dir / "summary.json").read_text())
    task = [r for r in rows if int(r["updates"]) > phase_updates]
    result = {"last3": round(statistics.fmean(float(r["success_rate"]) for r in rows[-3:]), 3)}
    for name, reached in (("first_success", lambda rate: rate > 0),
                          ("first_full_success", lambda rate: rate == 1.0)):  # fmt: skip
        hit = next((r for r in task if reached(float(r["success_rate"]))), None)
        result.update({
            f"{name}_updates": None if hit is None else int(hit["updates"]),
            f"{name}_task_updates": None if hit is None else int(hit["updates"]) - phase_updates,
            f"{name}_calls": None if hit is None else int(hit["frames"]),
            f"{name}_s": None if hit is None else round(float(hit["wall_clock"]), 1),
        })  # fmt: skip
    return {
        **result,
        "updates": summary["updates"],
        "wall_clock_s": round(summary["wall_clock"], 1),
    }


def phase_updates(run_dir: Path, explore_calls: int) -> int | None:
    """The updates made in the reward-free phase: the run's ``summary.json`` says (its
    ``reward_free_phase``). A run recorded before it did: from the evaluation row at exactly
    ``explore_calls`` (the phase's last episode), less the task updates that episode made (the
    recipe's ``pretrain_updates`` and ``updates_per_iteration``); None when no row is there."""
    summary = json.loads((run_dir / "summary.json").read_text())
    if summary.get("reward_free_phase"):
        return int(summary["reward_free_phase"]["updates"])
    config = json.loads((run_dir / "config.json").read_text())
    rows = list(csv.DictReader((run_dir / "evaluations.csv").open()))
    at = [int(r["updates"]) for r in rows if int(r["frames"]) == explore_calls]
    if not at:
        return None
    return at[0] - config["pretrain_updates"] - config["updates_per_iteration"]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("what", choices=["spread", "finetune"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--prefill", type=int, default=100, help="spread: P2E's random calls")
    parser.add_argument(
        "--explore_calls", type=int, default=1000, help="finetune: reward-free, prefill included"
    )
    parser.add_argument("--window", type=int, default=500, help="spread: calls per window")
    parser.add_argument("--flags", default="", help="more dreamer.py flags for the P2E runs")
    parser.add_argument("--common", default="", help="more dreamer.py flags for every run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--suite", default="toy", help="finetune: any suite (spread: toy only)")
    parser.add_argument("--task", default="lift", help="finetune: a task of the suite")
    parser.add_argument("--out", type=Path, help="the runs go to OUT/spread or OUT/finetune")
    parser.add_argument(
        "--analyse", type=Path, help="run nothing: read the finished runs in this folder (an "
        "earlier OUT/<what>, e.g. results/plan2explore/drawer-close) and rewrite its results.json"
    )  # fmt: skip
    args = parser.parse_args(argv)
    if (args.out is None) == (args.analyse is None):
        parser.error("give --out (run, then read) or --analyse (read only), one of the two")
    if args.what == "spread" and (args.suite, args.task) != ("toy", "lift"):
        parser.error("spread reads the toy lift's block from the buffer: --suite toy --task lift")
    where = {"suite": args.suite, "task": args.task}
    extra, common = shlex.split(args.flags), shlex.split(args.common)
    out = args.analyse or args.out / args.what
    jobs = {}
    for seed in args.seeds:
        if args.what == "spread":
            jobs[f"p2e-s{seed}"] = dreamer_argv(
                out / f"p2e-s{seed}", seed, args.calls, "--explore", "plan2explore",
                "--explore_frames", str(args.calls), "--prefill_frames", str(args.prefill),
                "--eval_every", str(args.calls), *common, *extra)  # fmt: skip
            jobs[f"random-s{seed}"] = dreamer_argv(
                out / f"random-s{seed}", seed, args.calls, "--prefill_frames", str(args.calls),
                "--eval_every", str(args.calls), *common)  # fmt: skip
        else:
            jobs[f"p2e-s{seed}"] = dreamer_argv(
                out / f"p2e-s{seed}", seed, args.calls, "--explore", "plan2explore",
                "--explore_frames", str(args.explore_calls), *common, *extra, **where)  # fmt: skip
            jobs[f"scratch-s{seed}"] = dreamer_argv(
                out / f"scratch-s{seed}", seed, args.calls, *common, **where)  # fmt: skip
    if args.analyse is None:
        run_all(jobs, args.workers)
    results = {}
    for name in jobs:
        run_dir = out / name
        if args.what == "spread":  # both: the calls after P2E's prefill, the same window
            moves = block_moves(run_dir)
            results[name] = spread(*moves, args.prefill, args.calls)
            # and by windows of --window calls: exploration's share grows as it learns
            results[name]["moved_share_by_window"] = [
                spread(*moves, a, min(a + args.window, args.calls))["moved_share"]
                for a in range(args.prefill, args.calls, args.window)
            ]
        else:
            before = phase_updates(run_dir, args.explore_calls) if name.startswith("p2e") else 0
            if before is None:
                raise RuntimeError(f"{run_dir}: where its reward-free phase ended is unknown")
            results[name] = {"reward_free_updates": before, **first_success(run_dir, before)}
        print(name, results[name], flush=True)
    record = {"what": args.what, "argv": sys.argv[1:] if argv is None else argv,
              "results": results}  # fmt: skip
    if args.analyse is not None and (out / "results.json").exists():  # the runs' own command
        earlier = json.loads((out / "results.json").read_text())
        record["runs_argv"] = earlier.get("runs_argv", earlier["argv"])
    (out / "results.json").write_text(json.dumps(record, indent=1))
    return record


if __name__ == "__main__":
    main()
