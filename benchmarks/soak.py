"""Soak test: many RAPS episodes with pixels in one process; memory, fds, renderers, speed.

For each suite, one ``make_env(suite, task, from_pixels=True, seed=...)`` env runs ``--episodes``
RAPS episodes under a random policy (flat hybrid actions drawn from a seeded numpy generator,
independent of the env). Every ``--every`` episodes it prints:

- RSS now (``VmRSS``) and peak RSS (``VmHWM``; reset per suite through ``/proc/self/clear_refs``
  where the kernel allows it, so each suite's peak is its own),
- open file descriptors (``/proc/self/fd``),
- renderers alive (:attr:`MujocoFrameRenderer.open_count`, each holds a GL context) and the env's
own
  (:attr:`MujocoRobotEnv.open_renderers`),
- Python objects tracked by the garbage collector (a growing list shows up here),
- episodes per second over the last window.

At the end a summary per suite: peak RSS at ``--baseline`` (default 100) episodes and at the last
one (goal: growth < 5%), fds and renderers at both (goal: constant), episodes per second in the
first and the last window.

Examples::

    python benchmarks/soak.py --episodes 1000 --suites toy,metaworld,robosuite,kitchen
    python benchmarks/soak.py --episodes 200 --suites toy --every 50
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("RL_WARNINGS", "0")

import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

from torchrl_raps.envs import make_env  # noqa: E402
from torchrl_raps.envs.rendering import MujocoFrameRenderer  # noqa: E402

#: the task each suite soaks on
DEFAULT_TASKS = {
    "toy": "lift",
    "metaworld": "drawer-close",
    "robosuite": "Lift",
    "kitchen": "microwave",
}


def _status_kib(field_name: str) -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(field_name + ":"):
                return int(line.split()[1])
    raise KeyError(field_name)


def _reset_peak_rss() -> bool:
    """Reset ``VmHWM`` to the current RSS (Linux >= 4.0); ``False`` where not allowed."""
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
        return True
    except OSError:
        return False


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@dataclass
class Checkpoint:
    episode: int
    rss_mib: float
    peak_rss_mib: float
    fds: int
    renderers: int
    env_renderers: int
    gc_objects: int
    eps_per_s: float  # over the window since the previous checkpoint
    low_level_steps: int  # in that window


@dataclass
class SuiteResult:
    suite: str
    task: str
    episodes: int
    wall_s: float
    build_s: float
    peak_reset: bool
    checkpoints: list[Checkpoint] = field(default_factory=list)

    def at(self, episode: int) -> Checkpoint:
        return min(self.checkpoints, key=lambda c: abs(c.episode - episode))

    def summary(self, baseline: int) -> dict:
        first, last = self.at(baseline), self.checkpoints[-1]
        return {
            "suite": self.suite,
            "task": self.task,
            "episodes": self.episodes,
            "baseline_episode": first.episode,
            "peak_rss_mib_baseline": first.peak_rss_mib,
            "peak_rss_mib_end": last.peak_rss_mib,
            "peak_rss_growth_pct": 100.0 * (last.peak_rss_mib / first.peak_rss_mib - 1.0),
            "rss_mib_baseline": first.rss_mib,
            "rss_mib_end": last.rss_mib,
            "fds_baseline": first.fds,
            "fds_end": last.fds,
            "renderers_baseline": first.renderers,
            "renderers_end": last.renderers,
            "gc_objects_baseline": first.gc_objects,
            "gc_objects_end": last.gc_objects,
            "eps_per_s_start": self.checkpoints[0].eps_per_s,
            "eps_per_s_end": last.eps_per_s,
            "wall_s": self.wall_s,
        }


def soak_suite(
    suite: str, task: str, episodes: int, every: int, seed: int, image_size: int
) -> SuiteResult:
    """Run ``episodes`` RAPS episodes with pixels on one env, checkpointing every ``every``."""
    gc.collect()
    peak_reset = _reset_peak_rss()
    start = time.perf_counter()
    env = make_env(suite, task, from_pixels=True, image_size=image_size, seed=seed)
    build_s = time.perf_counter() - start
    base = env.base_env
    rng = np.random.default_rng(seed)
    action_dim = env.action_spec.shape[-1]
    result = SuiteResult(suite, task, episodes, 0.0, build_s, peak_reset)
    window_start, window_steps = time.perf_counter(), 0
    try:
        for episode in range(1, episodes + 1):
            td = env.reset()
            while True:
                td["action"] = torch.from_numpy(
                    rng.uniform(-1.0, 1.0, action_dim).astype(np.float32)
                )
                td = env.step(td)["next"]
                window_steps += int(td["low_level_steps"])
                if td["done"].item():
                    break
            if episode % every == 0 or episode == episodes:
                now = time.perf_counter()
                done_in_window = episode - (
                    result.checkpoints[-1].episode if result.checkpoints else 0
                )
                checkpoint = Checkpoint(
                    episode=episode,
                    rss_mib=_status_kib("VmRSS") / 1024,
                    peak_rss_mib=_status_kib("VmHWM") / 1024,
                    fds=_open_fds(),
                    renderers=MujocoFrameRenderer.open_count,
                    env_renderers=base.open_renderers,
                    gc_objects=len(gc.get_objects()),
                    eps_per_s=done_in_window / (now - window_start),
                    low_level_steps=window_steps,
                )
                result.checkpoints.append(checkpoint)
                print(f"  {suite:9s} {json.dumps(asdict(checkpoint))}", flush=True)
                window_start, window_steps = time.perf_counter(), 0
    finally:
        result.wall_s = time.perf_counter() - start
        env.close()
    return result


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=1000, help="RAPS episodes per suite")
    parser.add_argument(
        "--suites", default="toy,metaworld,robosuite,kitchen", help="comma-separated suites"
    )
    parser.add_argument("--every", type=int, default=100, help="episodes between checkpoints")
    parser.add_argument(
        "--baseline", type=int, default=100, help="episode the growth is measured from"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--json", default=None, help="write the summaries to this file")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.every < 1:
        parser.error("--episodes and --every must be >= 1")
    suites = [s.strip() for s in args.suites.split(",") if s.strip()]
    unknown = [s for s in suites if s not in DEFAULT_TASKS]
    if unknown:
        parser.error(f"unknown suites {unknown}; valid: {list(DEFAULT_TASKS)}")

    print(
        f"soak: {args.episodes} RAPS episodes per suite, pixels {args.image_size}px, seed "
        f"{args.seed}"
    )
    print(
        f"  python {sys.version.split()[0]}, torch {torch.__version__}, "
        f"MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    summaries = []
    for suite in suites:
        result = soak_suite(
            suite, DEFAULT_TASKS[suite], args.episodes, args.every, args.seed, args.image_size
        )
        summary = result.summary(args.baseline)
        summaries.append(summary)
        print(
            f"{suite} ({summary['task']}): {summary['episodes']} episodes in "
            f"{summary['wall_s']:.0f} s; "
            f"peak RSS {summary['peak_rss_mib_baseline']:.1f} MiB at {summary['baseline_episode']} "
            "-> "
            f"{summary['peak_rss_mib_end']:.1f} MiB at {summary['episodes']} "
            f"({summary['peak_rss_growth_pct']:+.2f}%); RSS {summary['rss_mib_baseline']:.1f} -> "
            f"{summary['rss_mib_end']:.1f} MiB; fds {summary['fds_baseline']} -> "
            f"{summary['fds_end']}; "
            f"renderers {summary['renderers_baseline']} -> {summary['renderers_end']}; "
            f"gc objects {summary['gc_objects_baseline']} -> {summary['gc_objects_end']}; "
            f"eps/s {summary['eps_per_s_start']:.2f} (first {args.every}) -> "
            f"{summary['eps_per_s_end']:.2f} (last window)",
            flush=True,
        )
        if not result.peak_reset:
            print("  (peak RSS could not be reset per suite: VmHWM is the process's peak)")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(summaries, out, indent=2)
    return summaries


if __name__ == "__main__":
    main()
