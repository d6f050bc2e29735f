"""What the paper grid (``examples/reproduce.py --grid paper``) costs on this machine, measured.

``--grid paper`` trains each learner's ``--preset paper`` from pixels; on a CPU-only machine it
refuses and prints its estimated time. This script measures what that estimate is made of and
writes it to ``benchmarks/paper_cost.json``, which the runner reads:

* **seconds per update**, per learner and action space: the learner's own recipe, run with
  ``--preset paper`` for ``--minutes`` on Metaworld drawer-close, its warm-up cut to a few
  episodes (the updates are the paper's: batch, widths, RAD encoder or RSSM, pixels); the run's
  ``summary.json`` time breakdown, ``updates`` seconds over its updates;
* **seconds per outer step**, per suite, action space and image size: the paper's env
  (``make_env(..., from_pixels=True)``, the suite's paper primitives on the simulator's step)
  stepped with uniformly random actions, episodes reset as in training; with the low-level steps
  per outer step.

Each measurement runs in its own process with one torch thread, one after the other (run it on an
otherwise idle machine: the figures are wall-clock). A run that made fewer than ``--min_updates``
updates is reported as such, and its learner's estimate is refused rather than guessed.

    python benchmarks/paper_cost.py                    # 6 recipe runs of 4 minutes + the envs
    python benchmarks/paper_cost.py --minutes 2 --learners dreamer
    python benchmarks/paper_cost.py --device cuda      # on a GPU: dreamer.py's updates there
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "paper_cost.json"

#: learner -> (recipe, its flags): the paper grid's learners (examples/reproduce.py)
LEARNERS = {
    "dreamer": ("examples/dreamer/dreamer.py", []),
    "sac-relaxed": ("examples/sac/sac.py", ["--loss", "relaxed"]),
    "ppo": ("examples/ppo/ppo.py", []),
}
#: each recipe's warm-up cut to a few episodes, and no buffer bigger than the run needs
SHORT = {
    # the budget is checked between iterations: 3 pretrain updates and 3 a iteration (the paper's
    # 100 and 20 at the paper's batch would outlast any short budget), the batch the paper's
    "dreamer": ["--prefill_frames", "50", "--pretrain_updates", "3",
                "--updates_per_iteration", "3", "--collect_episodes", "1",
                "--buffer_size", "100000", "--save_buffer", "false"],
    "sac-relaxed": ["--init_random_frames", "20", "--buffer_size", "100000",
                    "--buffer_on_disk", "false", "--save_buffer", "false"],
    # the paper's 12 env workers would share this machine's cores: 2 collect the same batch
    "ppo": ["--workers", "2"],
}  # fmt: skip
#: (suite, task) per suite of the paper grid; the image size per learner (PPO: 84 px)
SUITES = {"kitchen": "microwave", "metaworld": "drawer-close"}
IMAGE_SIZE = {"dreamer": 64, "sac-relaxed": 64, "ppo": 84}
UPDATE_TASK = ("metaworld", "drawer-close")


def update_cost(
    learner: str,
    space: str,
    minutes: float,
    device: str | None = None,
    task: tuple[str, str] = UPDATE_TASK,
) -> dict:
    """One short ``--preset paper`` run of the learner's recipe on ``task`` (suite, task): seconds
    per update from its summary's time breakdown."""
    recipe, flags = LEARNERS[learner]
    suite, task = task
    with tempfile.TemporaryDirectory() as scratch:
        run_dir = Path(scratch) / "run"
        argv = [sys.executable, str(ROOT / recipe), "--preset", "paper", *flags, *SHORT[learner],
                "--action_space", space, "--suite", suite, "--task", task, "--seed", "0",
                "--total_frames", "100000000", "--budget_minutes", str(minutes),
                "--eval_every", "100000000", "--eval_episodes", "1", "--progress", "false",
                "--run_dir", str(run_dir)]  # fmt: skip
        if device is not None and learner == "dreamer":  # only dreamer.py has --device
            argv += ["--device", device]
        started = time.monotonic()
        done = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stderr[-3000:]}")
        summary = json.loads((run_dir / "summary.json").read_text())
    updates = summary["updates"]
    seconds = summary["time"]["updates"]["seconds"]
    return {
        "updates": updates,
        "update_seconds": round(seconds, 2),
        "seconds_per_update": round(seconds / updates, 4) if updates else None,
        "frames": summary["frames"],
        "wall_clock_s": round(time.monotonic() - started, 1),
    }


def step_cost(suite: str, space: str, size: int, steps: int) -> dict:
    """The paper's env from pixels, random actions: seconds and low-level steps per outer step."""
    import torch

    from torchrl_raps.envs import make_env

    torch.set_num_threads(1)
    env = make_env(suite, SUITES[suite], action_space=space, from_pixels=True, image_size=size,
                   seed=0)  # fmt: skip
    td = env.reset()
    env.rand_step(td)  # the renderer and the first call's caches, untimed
    td = env.reset()
    low_level, times = 0, []
    for _ in range(steps):
        started = time.perf_counter()
        td = env.rand_step(td)
        # the call's low-level steps, read from its output before a reset replaces it
        low_level += int(td["next", "low_level_steps"].sum()) if space == "raps" else 1
        if td["next", "done"].item():
            td = env.reset()
        else:
            td = td["next"].exclude("reward", "done", "terminated", "truncated")
        times.append(time.perf_counter() - started)
    env.close()
    return {
        "steps": steps,
        "seconds_per_step": round(statistics.fmean(times), 5),
        "low_level_steps_per_step": round(low_level / steps, 1),
    }


def _step_cost_in_child(suite: str, space: str, size: int, steps: int) -> dict:
    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]); from paper_cost import step_cost; "
        "print(json.dumps(step_cost(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(Path(__file__).parent), suite, space, str(size),
         str(steps)],
        capture_output=True, text=True, cwd=ROOT,
    )  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"step cost of {suite} {space} {size}px failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=4.0, help="budget of each recipe run")
    parser.add_argument("--learners", nargs="+", default=list(LEARNERS), choices=list(LEARNERS))
    parser.add_argument("--spaces", nargs="+", default=["raps", "raw"], choices=["raps", "raw"])
    parser.add_argument("--raps_steps", type=int, default=20, help="outer steps per RAPS env")
    parser.add_argument("--raw_steps", type=int, default=300, help="outer steps per raw env")
    parser.add_argument("--min_updates", type=int, default=3)
    parser.add_argument("--device", default=None, help="dreamer.py's --device (e.g. cuda)")
    parser.add_argument(
        "--update_task",
        nargs=2,
        default=list(UPDATE_TASK),
        metavar=("SUITE", "TASK"),
        help="where the recipes' updates are timed",
    )
    parser.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES))
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    if args.minutes <= 0:
        parser.error(f"--minutes must be positive, got {args.minutes}")

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()  # fmt: skip
    result = {
        "commit": commit or None,
        "machine": {"cores": os.cpu_count(), "platform": platform.platform()},
        "device": args.device or "cpu",
        "minutes_per_run": args.minutes,
        "updates": {},
        "steps": {},
    }
    for learner in args.learners:
        for space in args.spaces:
            measured = update_cost(learner, space, args.minutes, args.device,
                                   tuple(args.update_task))  # fmt: skip
            if measured["updates"] < args.min_updates:
                measured["seconds_per_update"] = None  # too few to say: refused, not guessed
            result["updates"][f"{learner}-{space}"] = measured
            print(f"update {learner} {space}: {measured}", flush=True)
    sizes = sorted({IMAGE_SIZE[learner] for learner in args.learners})
    for suite in args.suites:
        for space in args.spaces:
            for size in sizes:
                steps = args.raps_steps if space == "raps" else args.raw_steps
                measured = _step_cost_in_child(suite, space, size, steps)
                result["steps"][f"{suite}-{space}-{size}"] = measured
                print(f"step {suite} {space} {size}px: {measured}", flush=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print("wrote", args.out)
    return result


if __name__ == "__main__":
    main()
