"""The reproduction grid (issue 20): learners x action spaces x tasks x seeds, a recipe run a cell.

Each cell is one run of an existing recipe (``examples/sac/sac.py``, ``ppo/ppo.py``,
``dreamer/dreamer.py``) in its own process, every cell with the same wall-clock budget
(``--budget_minutes``, a total over resumed segments), ``--workers`` cells at a time. Each recipe
sets one torch thread itself, so two cells on a 2-core machine get a core each.

Resumable across sessions and kills: a cell whose run holds ``summary.json`` is done and never
rerun; a cell with an earlier, unfinished run (a snapshot) continues with ``--resume true``; a cell
whose process exited non-zero is recorded in ``<cell>/failed.json`` (exit status, stderr tail),
reported at every run, and rerun only with ``--rerun_failed true`` (from its last snapshot).

    python examples/reproduce.py --grid smoke                      # toy tasks, seconds a cell
    python examples/reproduce.py --grid cpu                        # 48 cells, ~6 h on 2 cores
    python examples/reproduce.py --grid algorithms --tasks drawer-open --seeds 0
    python examples/reproduce.py --grid cpu --rerun_failed true
    python examples/reproduce.py --grid cpu --report true          # the table so far, runs nothing
    python examples/reproduce.py --grid paper                      # refuses without CUDA

Output, under ``<results_dir>/<grid>/``: ``cells/<cell>/run`` (the recipe's run directory),
``table.md`` (mean and 95% CI over seeds), ``plots/<learner>-<suite>-<task>.png`` (success vs
wall-clock and vs updates, one curve per action space) and ``manifest.json`` (commit, machine,
package versions, sessions, each cell's peak RSS).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import csv
import ctypes
import fcntl
import json
import platform
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import numpy as np

# No torchrl_raps (so no torch) at the top: a cell's process is forked from the runner, and its
# peak RSS (wait4's ru_maxrss) counts the runner's pages until the exec; torch would add ~700 MB.
# The plots import training.plots once the cells are done.

ROOT = Path(__file__).resolve().parents[1]
RECIPES = {name: ROOT / "examples" / name / f"{name}.py" for name in ("sac", "ppo", "dreamer")}
#: learner -> (recipe, the flags that make it that learner)
LEARNERS = {
    "sac-hybrid": ("sac", ["--loss", "hybrid"]),
    "sac-relaxed": ("sac", ["--loss", "relaxed"]),
    "ppo": ("ppo", []),
    "dreamer": ("dreamer", []),
}
ACTION_SPACES = ("raps", "raw", "raps-no-dummy")
GRIDS = ("smoke", "cpu", "algorithms", "paper")
STDERR_TAIL = 40  # lines of a failed cell's stderr kept in failed.json and printed

# The tasks of each grid, (suite, task); the paper's: its Kitchen table and its Metaworld set.
CPU_TASKS = [("metaworld", "drawer-open"), ("metaworld", "sweep-into"), ("metaworld", "assembly"),
             ("robosuite", "Lift"), ("robosuite", "Door"),
             ("kitchen", "microwave"), ("kitchen", "hinge-cabinet")]  # fmt: skip
ALGORITHM_TASKS = [("metaworld", "drawer-open"), ("kitchen", "microwave")]
PAPER_TASKS = [("kitchen", t) for t in ("microwave", "kettle", "light-switch", "slide-cabinet",
                                        "hinge-cabinet", "top-left-burner")] + [
    ("metaworld", t) for t in ("drawer-close", "soccer", "peg-unplug-side", "sweep-into",
                               "assembly", "disassemble")]  # fmt: skip


@dataclass(frozen=True)
class Cell:
    grid: str
    learner: str
    action_space: str
    suite: str
    task: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.learner}-{self.action_space}-{self.suite}-{self.task}-s{self.seed}"


def grid_cells(grid: str) -> tuple[list[tuple[str, str, str, str]], list[int], float]:
    """A grid's (learner, action space, suite, task) combinations, its seeds, its budget (min)."""
    both = ("raps", "raw")
    if grid == "smoke":  # sac.py --preset debug on the toy robot: seconds a cell
        return [("sac-hybrid", a, "toy", "reach") for a in both], [0, 1], 1.0
    if grid == "cpu":
        combos = [("sac-hybrid", a, s, t) for s, t in CPU_TASKS for a in both]
        combos += [("sac-hybrid", "raps-no-dummy", "kitchen", "hinge-cabinet"),
                   ("sac-hybrid", "raps-no-dummy", "metaworld", "drawer-open")]  # fmt: skip
        return combos, [0, 1, 2], 15.0
    if grid == "algorithms":
        # no sac-relaxed x raw: sac.py trains stock SACLoss on raw actions whatever --loss says,
        # so it would repeat sac-hybrid x raw run for run
        learners = {"sac-hybrid": both, "sac-relaxed": ("raps",), "ppo": both, "dreamer": both}
        combos = [
            (learner, a, s, t)
            for s, t in ALGORITHM_TASKS
            for learner, spaces in learners.items()
            for a in spaces
        ]
        return combos, [0, 1, 2], 15.0
    # paper: the recipes' --preset paper, from pixels; their total_frames end a run (a 24 h cap)
    learners = ("dreamer", "sac-relaxed", "ppo")
    combos = [(learner, a, s, t) for s, t in PAPER_TASKS for learner in learners for a in both]
    return combos, [0, 1, 2], 1440.0


def as_flags(**values: object) -> list[str]:
    """training.as_flags without importing torch: ``--name value`` per keyword."""
    return [token for name, value in values.items() for token in (f"--{name}", str(value))]


#: action space -> the recipe flags that make it; the no-dummy ablation is RAPS less go_to_pose
SPACE_FLAGS = {
    "raps": ["--action_space", "raps"],
    "raw": ["--action_space", "raw"],
    "raps-no-dummy": ["--action_space", "raps", "--drop_primitives", "go_to_pose"],
}


def recipe_argv(cell: Cell, run_dir: Path, budget: float, resume: bool) -> list[str]:
    """The recipe's command line for a cell: the grid's preset, the learner, the cell's values."""
    recipe, learner_flags = LEARNERS[cell.learner]
    sac_preset = "raw" if cell.action_space == "raw" else "raps"  # the default job's two runs
    preset = {
        "smoke": "debug",
        "cpu": sac_preset,
        "algorithms": {"sac": sac_preset, "ppo": None, "dreamer": "cpu"}[recipe],
        "paper": "paper",
    }[cell.grid]
    argv = ["--preset", preset] if preset else []
    if cell.grid == "algorithms" and recipe == "ppo":
        # PPO's 2-process collector, as its README result was measured: two PPO cells side by
        # side then run 4 env processes on 2 cores (each ~0.6x as fast, the same data)
        argv += ["--workers", "2"]
    if cell.grid in ("cpu", "algorithms"):  # the budget ends these runs, never the frames
        argv += ["--total_frames", "100000000"]
    return argv + learner_flags + SPACE_FLAGS[cell.action_space] + as_flags(
        suite=cell.suite, task=cell.task, seed=cell.seed,
        budget_minutes=budget, run_dir=run_dir, progress=False, resume=resume,
    )  # fmt: skip


# ---- the paper grid's time, estimated from this machine's measured update and step costs
#: What the estimate reads: seconds per update of each learner's --preset paper and seconds per
#: outer step of each suite from pixels, measured on this machine by benchmarks/paper_cost.py
PAPER_COST_FILE = ROOT / "benchmarks" / "paper_cost.json"
#: learner -> (the --preset paper run's outer steps, its updates per outer step), from the recipes'
#: presets (tests/test_reproduce.py checks them against the configs)
PAPER_RUN = {"sac-relaxed": (20_000, 1.0), "ppo": (500_000, 100 / 2040), "dreamer": (25_000, 1 / 3)}
PAPER_IMAGE_SIZE = {"sac-relaxed": 64, "ppo": 84, "dreamer": 64}


def paper_hours(cells: list[Cell], workers: int, cost: dict) -> float:
    """The cells' hours on ``workers`` at once, from ``cost`` (benchmarks/paper_cost.json): each
    cell's outer steps at its suite's measured cost plus its updates at its learner's."""
    seconds = 0.0
    for cell in cells:
        frames, updates_per_frame = PAPER_RUN[cell.learner]
        space = "raw" if cell.action_space == "raw" else "raps"
        step = cost["steps"][f"{cell.suite}-{space}-{PAPER_IMAGE_SIZE[cell.learner]}"]
        update = cost["updates"][f"{cell.learner}-{space}"]["seconds_per_update"]
        if update is None:
            raise KeyError(f"{cell.learner}-{space}: too few updates measured")
        seconds += frames * (step["seconds_per_step"] + updates_per_frame * update)
    return seconds / workers / 3600


def paper_estimate(cells: list[Cell], workers: int) -> str:
    """What the paper grid would take here, or why it cannot be said."""
    if not PAPER_COST_FILE.exists():
        return (f"its time here is not estimated: {PAPER_COST_FILE.relative_to(ROOT)} is missing "
                "(python benchmarks/paper_cost.py measures it)")  # fmt: skip
    cost = json.loads(PAPER_COST_FILE.read_text())
    try:
        hours = paper_hours(cells, workers, cost)
    except KeyError as missing:
        return (f"its time here is not estimated: {PAPER_COST_FILE.relative_to(ROOT)} lacks "
                f"{missing} (python benchmarks/paper_cost.py measures it)")  # fmt: skip
    per_update = ", ".join(f"{name} {entry['seconds_per_update']} s"
                           for name, entry in cost["updates"].items())  # fmt: skip
    return (
        f"Estimated time here: ~{hours:,.0f} h on {workers} workers, from seconds per update "
        f"and per outer step measured on {cost['device']} at commit {str(cost['commit'])[:7]} "
        f"({PAPER_COST_FILE.relative_to(ROOT)}: updates {per_update}). On a GPU: not measured "
        "(run benchmarks/paper_cost.py --device cuda there; sac.py and ppo.py have no --device "
        "and train on CPU wherever they run)"
    )


# ---- one cell's process: started, polled with wait4 (its own rusage: the peak RSS), recorded
def die_with_runner() -> None:
    """In the cell's process: SIGKILL it when the runner dies, so that a killed session leaves no
    orphan writing to the run (the next session resumes it from its last snapshot)."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def start(cell: Cell, cell_dir: Path, budget: float) -> tuple[subprocess.Popen, float]:
    run_dir = cell_dir / "run"
    # anything there is the recipe's own earlier run: a snapshot, or the logs of an attempt killed
    # before its first one (--resume true starts those over)
    resume = run_dir.is_dir() and any(run_dir.iterdir())
    argv = recipe_argv(cell, run_dir, budget, resume)
    cell_dir.mkdir(parents=True, exist_ok=True)
    (cell_dir / "failed.json").unlink(missing_ok=True)
    stamp = f"\n==== {now()} {'resume' if resume else 'start'}: {' '.join(argv)}\n"
    logs = [(cell_dir / name).open("a") for name in ("stdout.log", "stderr.log")]
    for log in logs:
        log.write(stamp)
        log.flush()
    recipe = RECIPES[LEARNERS[cell.learner][0]]
    process = subprocess.Popen([sys.executable, str(recipe), *argv], stdout=logs[0],
                               stderr=logs[1], preexec_fn=die_with_runner)  # fmt: skip
    for log in logs:
        log.close()  # the child holds its own copies
    snapshot = read_json(run_dir / "checkpoint.json")
    spent = snapshot.get("counters", {}).get("wall_clock", 0.0)
    # a run dir without a snapshot: an attempt killed before its first one, or a cell that was
    # mid-way in a clone (snapshots are not committed); the recipe's --resume starts it over
    how = f"resumed at {spent / 60:.1f} min" if snapshot else "no snapshot: from the start"
    print(f"start {cell.name} ({how if resume else 'fresh'})")
    return process, spent


def finished(process: subprocess.Popen) -> tuple[int, float] | None:
    """(exit status, peak RSS in MB) once the process has ended, else None."""
    pid, status, usage = os.wait4(process.pid, os.WNOHANG)
    if pid == 0:
        return None
    process.returncode = os.waitstatus_to_exitcode(status)  # -9: SIGKILL
    return process.returncode, usage.ru_maxrss / 1024  # Linux: ru_maxrss is in KB


def last3_and_first(run_dir: Path) -> tuple[float, float | None]:
    """Mean success of the last 3 evaluations; wall-clock of the first with success > 0."""
    with (run_dir / "evaluations.csv").open() as f:
        rows = list(csv.DictReader(f))
    rates = [float(r["success_rate"]) for r in rows]
    first = next((float(r["wall_clock"]) for r in rows if float(r["success_rate"]) > 0), None)
    return (float(np.mean(rates[-3:])) if rates else 0.0), first


def read_json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


# ---- what a grid leaves behind: the table, the plots, the manifest
def mean_ci(values: list[float], fmt: str = ",.0f") -> str:
    """Mean +- the 95% CI half-width over seeds (Student's t, as training.plots draws it), each
    in ``fmt``; one seed has no CI: its value alone.

    Examples:
        >>> mean_ci([1.0, 1.0, 0.0], ".2f"), mean_ci([5560.0]), mean_ci([])
        ('0.67 ± 1.43', '5,560', '-')
    """
    from torchrl_raps.training import seed_mean_ci  # (torch: only once the cells are over)

    if not values:
        return "-"
    mean, half = seed_mean_ci(values)
    return f"{mean:{fmt}}" if len(values) == 1 else f"{mean:{fmt}} ± {half:{fmt}}"


COUNTERS = ("updates", "frames", "low_level_steps")  # summary.json's, the table's last columns


def primitive_columns(summaries: list[dict]) -> list[str]:
    """Distinct primitives per episode (mean and CI over seeds) and the calls' histogram."""
    summaries = [s for s in summaries if "primitive_counts" in s]
    if not summaries:  # raw actions, or no cell done
        return ["-", "-"]
    calls: dict[str, int] = {}
    for summary in summaries:
        for name, count in summary["primitive_counts"].items():
            calls[name] = calls.get(name, 0) + count
    total = sum(calls.values()) or 1
    ranked = sorted(calls.items(), key=lambda item: -item[1])
    histogram = ", ".join(f"{name} {count / total:.0%}" for name, count in ranked)
    return [mean_ci([s["distinct_primitives"] for s in summaries], ".2f"), histogram]


def write_table(out: Path, grid: str, cells: list[Cell], cell_dirs: dict[Cell, Path]) -> Path:
    header = ["learner", "action space", "task", "seeds done", "last-3 success",
              "first success (s)", "updates", "primitive calls", "low-level steps",
              "distinct primitives / episode", "final policy's calls"]  # fmt: skip
    lines = [f"# {grid} grid", "", "| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    groups: dict[tuple, list[Cell]] = {}
    for cell in cells:
        groups.setdefault((cell.learner, cell.action_space, cell.suite, cell.task), []).append(cell)
    for (learner, space, suite, task), members in groups.items():
        done = [
            cell_dirs[c] / "run" for c in members if (cell_dirs[c] / "run/summary.json").exists()
        ]
        summaries = [read_json(d / "summary.json") for d in done]
        last3, firsts = zip(*(last3_and_first(d) for d in done)) if done else ((), ())
        solved = [f for f in firsts if f is not None]
        first = f"{mean_ci(solved)} ({len(solved)}/{len(done)})" if solved else "never"
        first = first if done else "-"
        failed = sum((cell_dirs[c] / "failed.json").exists() for c in members)
        row = [learner, space, f"{suite}/{task}",
               f"{len(done)}/{len(members)}" + (f", {failed} failed" if failed else ""),
               mean_ci(list(last3), ".2f"), first,
               *(mean_ci([s[k] for s in summaries]) for k in COUNTERS),
               *primitive_columns(summaries)]  # fmt: skip
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Last-3 success: the mean of a run's last 3 evaluations (the deterministic policy); ± is "
        "the 95% CI half-width over seeds (Student's t: t(0.975, n-1) s / sqrt(n), 2.48 s with "
        "3 seeds). First success: over the seeds that "
        "had one (how many in brackets). Primitive calls: outer steps. The last two columns "
        "are the paper's claim 4, from each seed's last evaluation (the deterministic policy): "
        "the distinct primitives an episode called, and the share of each primitive in the "
        "calls of all seeds together.",
    ]
    if any(c.suite == "kitchen" for c in cells):
        lines += ["", "Kitchen resets are deterministic: a Kitchen seed varies only the learner."]
    path = out / "table.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_plots(out: Path, cells: list[Cell], cell_dirs: dict[Cell, Path]) -> list[Path]:
    """Per learner and task: success vs wall-clock and vs updates, one curve per action space."""
    from torchrl_raps.training import plot_groups, plot_summary

    panels: dict[tuple, dict[str, list[str]]] = {}
    for cell in cells:
        run_dir = cell_dirs[cell] / "run"
        csv_path = run_dir / "evaluations.csv"
        if (run_dir / "summary.json").exists() and len(csv_path.read_text().splitlines()) > 1:
            key = (cell.learner, cell.suite, cell.task)
            panels.setdefault(key, {}).setdefault(cell.action_space, []).append(str(run_dir))
    plots = [plot_groups(groups, out / "plots" / f"{'-'.join(key)}.png")
             for key, groups in panels.items()]  # fmt: skip
    # one summary: each task's last-3 success per learner and action space, mean and 95% CI
    learners = {cell.learner for cell in cells}
    bars: dict[str, dict[str, list[float]]] = {}
    for cell in cells:
        run_dir = cell_dirs[cell] / "run"
        if (run_dir / "summary.json").exists():
            series = (
                cell.action_space if len(learners) == 1 else f"{cell.learner} {cell.action_space}"
            )
            last3 = last3_and_first(run_dir)[0]
            bars.setdefault(f"{cell.suite}/{cell.task}", {}).setdefault(series, []).append(last3)
    if bars:
        title = f"{next(iter(learners))}: " if len(learners) == 1 else ""
        plots.append(plot_summary(bars, out / "plots" / "summary.png",
                                  title=f"{title}last-3 success over seeds, 95% CI"))  # fmt: skip
    return plots


def machine_and_versions() -> dict:
    cpuinfo = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    models = [
        line.split(":", 1)[1].strip() for line in cpuinfo.splitlines() if "model name" in line
    ]
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    # tracked files changed (untracked ones, a venv link or a run directory, are not the code)
    dirty = subprocess.run(
        [*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
    ).stdout
    versions = {}
    for package in ("torch", "torchrl", "tensordict", "mujoco", "numpy"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {
        "commit": commit.strip() or None,
        "dirty": bool(dirty.strip()),
        "machine": {"cores": os.cpu_count(), "cpu": models[0] if models else platform.processor(),
                    "platform": platform.platform(), "python": platform.python_version()},
        "versions": versions,
    }  # fmt: skip


def hold_lock(out: Path):
    """An exclusive lock on ``<out>/runner.lock`` for as long as the runner lives (released by the
    kernel when it dies, however it dies), or an error naming the runner that holds it."""
    out.mkdir(parents=True, exist_ok=True)
    lock = (out / "runner.lock").open("a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        raise SystemExit(
            f"another runner holds {out / 'runner.lock'} ({lock.read().strip() or 'pid unknown'}): "
            "one runner a grid, or the same cells would run twice"
        ) from None
    lock.seek(0)
    lock.truncate()
    lock.write(f"pid {os.getpid()}, since {now()}\n")
    lock.flush()
    return lock


# ---- the runner
def report(out: Path, grid: str, cells: list[Cell]) -> int:
    """The table and the plots from the done cells only; nothing run, no lock, no manifest."""
    cell_dirs = {cell: (out / "cells" / cell.name).resolve() for cell in cells}
    done = sum((cell_dirs[c] / "run" / "summary.json").exists() for c in cells)
    out.mkdir(parents=True, exist_ok=True)
    print(f"{done} of {len(cells)} cells done")
    print("table:", write_table(out, grid, cells, cell_dirs))
    for plot in write_plots(out, cells, cell_dirs):
        print("plot:", plot)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--grid", required=True, choices=GRIDS)
    parser.add_argument("--learners", nargs="+", choices=list(LEARNERS), help="only these")
    parser.add_argument("--action_spaces", nargs="+", choices=ACTION_SPACES, help="only these")
    parser.add_argument("--tasks", nargs="+", help="only these tasks of the grid")
    parser.add_argument("--seeds", type=int, nargs="+", help="replace the grid's seeds")
    parser.add_argument(
        "--budget_minutes",
        type=float,
        help="per cell, a total over resumed segments; default: the grid's (smoke 1, cpu and "
        "algorithms 15, paper 1440)",
    )
    parser.add_argument("--workers", type=int, default=2, help="cells trained at the same time")
    parser.add_argument("--results_dir", default="results")
    parser.add_argument(
        "--rerun_failed",
        type=lambda text: text.lower() in ("true", "yes", "1"),
        default=False,
        help="rerun the cells that exited non-zero (from their last snapshot)",
    )
    parser.add_argument(
        "--report",
        type=lambda text: text.lower() in ("true", "yes", "1"),
        default=False,
        help="write table.md and the plots from the cells done so far and run nothing (safe "
        "beside a runner of the same grid: it takes no lock and leaves the manifest alone)",
    )
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")

    # ---- the cells, every name checked before anything runs
    combos, seeds, budget = grid_cells(args.grid)
    budget = args.budget_minutes if args.budget_minutes is not None else budget
    if budget <= 0:
        parser.error(f"--budget_minutes must be positive, got {budget}")
    for flag, position in (("learners", 0), ("action_spaces", 1), ("tasks", 3)):
        wanted, offered = getattr(args, flag), list(dict.fromkeys(c[position] for c in combos))
        unknown = [w for w in wanted or [] if w not in offered]
        if unknown:
            raise ValueError(f"--grid {args.grid} has no {flag} {unknown}; valid: {offered}")
        combos = [c for c in combos if wanted is None or c[position] in wanted]
    cells = [Cell(args.grid, *combo, seed) for combo in combos for seed in args.seeds or seeds]
    if args.grid == "paper" and not args.report:  # reading a grid's results needs no GPU
        # asked of a child: torch in the runner would count in every cell's peak RSS
        probe = "import torch; print(torch.cuda.is_available())"
        cuda = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
        if cuda.stdout.strip() != "True":
            raise SystemExit(
                f"--grid paper trains {len(cells)} cells from pixels with the recipes' --preset "
                f"paper: it needs a CUDA GPU, and this machine has none. "
                f"{paper_estimate(cells, args.workers)}."
            )

    out = Path(args.results_dir) / args.grid
    if args.report:
        return report(out, args.grid, cells)
    lock = hold_lock(out)  # one runner a grid: a second would start the same cells again
    cell_dirs = {cell: (out / "cells" / cell.name).resolve() for cell in cells}
    manifest = read_json(out / "manifest.json")
    manifest.setdefault("cells", {})
    session = {"start": now(), "argv": sys.argv[1:] if argv is None else list(argv)}
    manifest.setdefault("sessions", []).append(session)

    # ---- what each cell needs: nothing (done), a rerun on request (failed), or a (resumed) run
    pending = []
    for cell in cells:
        cell_dir = cell_dirs[cell]
        if (cell_dir / "run" / "summary.json").exists():
            print(f"done {cell.name}: last-3 {last3_and_first(cell_dir / 'run')[0]:.2f}")
        elif (cell_dir / "failed.json").exists() and not args.rerun_failed:
            status = read_json(cell_dir / "failed.json")["exit_status"]
            print(f"FAILED {cell.name} (exit status {status}): --rerun_failed true reruns it")
        else:
            pending.append(cell)
    eta = len(pending) * budget / args.workers  # the budgets: an upper bound
    print(f"{len(cells)} cells, {len(pending)} to run, {args.workers} at a time, "
          f"{budget:g} min each; ETA <= {eta:.1f} min")  # fmt: skip

    # ---- run them, --workers at a time; the ETA from the budgets left (an upper bound)
    running: dict[Cell, tuple[subprocess.Popen, float, float]] = {}  # process, spent, started at
    total = len(pending)
    grid_started, cell_seconds = time.monotonic(), 0.0
    manifest.update(machine_and_versions(), grid=args.grid, budget_minutes=budget)
    # a grid may span sessions and commits: each session, and each cell segment, says its own
    session.update(commit=manifest["commit"], dirty=manifest["dirty"])

    def save_manifest() -> None:
        """After every cell, and when interrupted: a kill loses no cell's record."""
        at = time.monotonic()
        # the cells' own time, the running ones' so far included (else a snapshot taken while
        # they run, or at an interruption, would count their slots as the runner's)
        busy = cell_seconds + sum(at - started for _, _, started in running.values())
        slots = (at - grid_started) * min(args.workers, max(total, 1))
        session.update(end=now(), cells_run=total, cell_seconds=round(busy, 1))
        if busy:  # the runner's overhead: the cells' own time against its slots
            session["cell_share_of_slots"] = round(busy / slots, 4)
        scratch = out / "manifest.json.tmp"
        scratch.write_text(json.dumps(manifest, indent=1))
        scratch.replace(out / "manifest.json")

    def stop(signum, frame):  # SIGTERM as Ctrl-C: the cells stop and resume next time
        raise KeyboardInterrupt(f"signal {signum}")

    previous_handler = signal.signal(signal.SIGTERM, stop)
    try:
        while pending or running:
            while pending and len(running) < args.workers:
                cell = pending.pop(0)
                process, spent = start(cell, cell_dirs[cell], budget)
                running[cell] = (process, spent, time.monotonic())
            for cell, (process, _, started) in list(running.items()):
                result = finished(process)
                if result is None:
                    continue
                del running[cell]
                status, peak_mb = result
                cell_dir, seconds = cell_dirs[cell], time.monotonic() - started
                cell_seconds += seconds
                record = manifest["cells"].setdefault(cell.name, {"segments": 0, "peak_rss_mb": 0})
                record["segments"] += 1
                record["peak_rss_mb"] = max(record["peak_rss_mb"], round(peak_mb, 1))
                record.update(exit_status=status, last_segment_s=round(seconds, 1))
                record.setdefault("commits", []).append(manifest["commit"])
                if status == 0 and (cell_dir / "run" / "summary.json").exists():
                    record["status"] = "done"
                    line = f"last-3 {last3_and_first(cell_dir / 'run')[0]:.2f}"
                else:  # recorded, reported, rerun only on request
                    tail = (cell_dir / "stderr.log").read_text().splitlines()[-STDERR_TAIL:]
                    failure = {"exit_status": status, "time": now(), "stderr_tail": tail}
                    (cell_dir / "failed.json").write_text(json.dumps(failure, indent=1))
                    record["status"] = "failed"
                    line = f"FAILED, exit status {status}, see {cell_dir / 'failed.json'}"
                left = [budget * 60 - s - (time.monotonic() - t) for _, s, t in running.values()]
                left += [budget * 60] * len(pending)
                eta = sum(max(x, 0) for x in left) / args.workers / 60
                print(f"[{total - len(pending) - len(running)}/{total}] end {cell.name}: {line}, "
                      f"{seconds / 60:.1f} min, peak {peak_mb:.0f} MB; ETA <= {eta:.1f} min",
                      flush=True)  # fmt: skip
                save_manifest()
            time.sleep(0.5)  # the runner's only cost: a poll every half second
    except KeyboardInterrupt:
        session["interrupted"] = now()
        raise
    finally:  # interrupted: the cells stop too and resume from their last snapshot next time
        for process, _, _ in running.values():
            process.kill()
            process.wait()
        save_manifest()
        signal.signal(signal.SIGTERM, previous_handler)

    # ---- the outputs, from every done cell (this session's and earlier ones')
    out.mkdir(parents=True, exist_ok=True)
    print("table:", write_table(out, args.grid, cells, cell_dirs))
    for plot in write_plots(out, cells, cell_dirs):
        print("plot:", plot)
    save_manifest()  # with the outputs' time: the cells' share of the slots, under 1 also when
    # fewer cells than workers were left to run
    if "cell_share_of_slots" in session:
        print(f"cells ran {session['cell_share_of_slots']:.1%} of the grid's wall-clock x workers")
    failed = [c for c in cells if (cell_dirs[c] / "failed.json").exists()]
    for cell in failed:  # never silently dropped: each failure, its status and its stderr's end
        failure = read_json(cell_dirs[cell] / "failed.json")
        print(f"\nFAILED {cell.name}, exit status {failure['exit_status']}; stderr ends:")
        print("\n".join("    " + line for line in failure["stderr_tail"][-10:]))
    if failed:
        print(f"\n{len(failed)} failed cells: --rerun_failed true reruns them (resumed)")
    lock.close()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
