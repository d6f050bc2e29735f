"""Run a recipe script several times in parallel, one process per run; collect the summaries."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["as_flags", "launch"]


def as_flags(**values: object) -> list[str]:
    """``as_flags(seed=0, run_dir="runs/a")`` -> ``["--seed", "0", "--run_dir", "runs/a"]``."""
    return [token for name, value in values.items() for token in (f"--{name}", str(value))]


def launch(
    script: str | Path, jobs: Sequence[Sequence[str]], *, workers: int = 2, poll_s: float = 0.2
) -> list[dict]:
    """Run ``python script *argv`` for each ``argv`` of ``jobs``, ``workers`` at a time.

    Each run is its own interpreter (MuJoCo/EGL state and torch threads are per process). Every
    ``argv`` must name a ``--run_dir``; the recipe writes ``<run_dir>/summary.json`` when it ends,
    and that is what is returned, in the order of ``jobs``.

    Raises:
        RuntimeError: a run exited with a non-zero status (the other runs are killed), naming it.
        ValueError: ``workers < 1`` or a job without ``--run_dir``.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    for argv in jobs:
        if "--run_dir" not in argv:
            raise ValueError(
                f"every job needs --run_dir (where summary.json is written), got {list(argv)}"
            )
    pending, running, done = list(enumerate(jobs)), [], {}
    try:
        while pending or running:
            while pending and len(running) < workers:
                index, argv = pending.pop(0)
                running.append(
                    (index, list(argv), subprocess.Popen([sys.executable, str(script), *argv]))
                )
            for entry in list(running):
                index, argv, process = entry
                if process.poll() is None:
                    continue
                running.remove(entry)
                if process.returncode != 0:
                    raise RuntimeError(
                        f"{Path(script).name} {' '.join(argv)} exited with status "
                        f"{process.returncode}"
                    )
                run_dir = Path(argv[argv.index("--run_dir") + 1])
                done[index] = json.loads((run_dir / "summary.json").read_text())
            time.sleep(poll_s)
    finally:
        for _, _, process in running:
            process.kill()
            process.wait()
    return [done[i] for i in range(len(jobs))]
