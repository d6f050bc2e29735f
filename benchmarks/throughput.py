"""Per-suite throughput of RAPS envs: one env against a ``ParallelEnv`` of 2, render cost, overhead.

For each suite (Metaworld drawer-open, Robosuite Lift and Door, Kitchen microwave) with
``make_env(..., action_space="raps")`` and uniformly random primitive actions (fixed seed):

  - primitives/s and low-level steps/s of one env, and of a ``ParallelEnv`` of 2 (workers forked
    from a preloaded forkserver; start-up and the first step are not timed; ``use_buffers=False``
    by default: with shared buffers TorchRL 0.14's parent spin-polls the workers' done flags, a
    whole core of the two, measured 0.4-0.7x against 0.85-1.1x without, side by side on a busy
    machine; ``--use-buffers`` measures TorchRL's default), and the 2-env/1-env
    ratio of low-level steps/s (goal >= 1.8x on 2 free cores; random primitives differ in length,
    so steps/s is the steadier column). Episodes end after the default 5 calls and are reset, as
    in training, so resets are part of the rates;
  - ms per rendered 64x64 frame (``robot.render()``, the renderer already built);
  - the overhead of ``PrimitiveTransform`` over the bare closed loop on the same simulator
    (A/B of ``benchmarks/primitive_overhead.py``, whose functions run it; goal <= 1.05).

    python benchmarks/throughput.py                  # ~2-3 minutes on 2 cores
    python benchmarks/throughput.py --seconds 20 --suites kitchen
"""
from __future__ import annotations

import argparse
import functools
import multiprocessing
import os
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from torchrl.envs import ParallelEnv  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from primitive_overhead import random_actions, run_bare, run_transform  # noqa: E402

from torchrl_raps.envs import make_env, primitive_transform_of  # noqa: E402

SUITES = {
    "metaworld": ("metaworld", "drawer-open"),
    "lift": ("robosuite", "Lift"),
    "door": ("robosuite", "Door"),
    "kitchen": ("kitchen", "microwave"),
}
# imported once by the forkserver, so that each ParallelEnv worker starts by a fork of it
_PRELOAD = [
    "torchrl_raps.envs", "torchrl_raps.envs.metaworld", "torchrl_raps.envs.robosuite",
    "torchrl_raps.envs.kitchen", "metaworld", "robosuite", "gymnasium_robotics",
]  # fmt: skip


def rates(env, seconds: float, seed: int) -> tuple[float, float]:
    """Primitives/s and low-level steps/s of random primitive calls on ``env`` (any batch size)."""
    torch.manual_seed(seed)
    td = env.reset()
    td["action"] = env.action_spec.rand()
    _, td = env.step_and_maybe_reset(td)  # warm-up: first-call costs are not throughput
    primitives = steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        td["action"] = env.action_spec.rand()
        stepped, td = env.step_and_maybe_reset(td)
        primitives += stepped.numel()
        steps += int(stepped["next", "low_level_steps"].sum())
    elapsed = time.perf_counter() - start
    return primitives / elapsed, steps / elapsed


def ms_per_frame(robot, frames: int) -> float:
    robot.render()  # builds the renderer
    start = time.perf_counter()
    for _ in range(frames):
        robot.render()
    return 1e3 * (time.perf_counter() - start) / frames


def overhead(env, episodes: int, calls: int, seed: int) -> float:
    """Median A/B of primitive_overhead.py: the transform's step over the bare closed loop.

    ``env`` must be warm (first-call costs paid): :func:`rates` ran on it.
    """
    library = primitive_transform_of(env).library
    ratios = []
    for i, episode in enumerate(random_actions(library, episodes, calls, seed)):
        # interleaved, so that machine load hits both alike
        time_a, *_ = run_transform(env, episode, seed + i)
        time_b, *_ = run_bare(env, episode, seed + i)
        ratios.append(time_a / time_b)
    return statistics.median(ratios)


def measure(
    name: str, seconds: float, frames: int, episodes: int, calls: int, seed: int, use_buffers: bool
) -> dict:
    suite, task = SUITES[name]
    env = make_env(suite, task, seed=seed)
    try:
        single = rates(env, seconds, seed)
        frame_ms = ms_per_frame(env.base_env, frames)
        ratio = overhead(env, episodes, calls, seed)
    finally:
        env.close()
    start = time.perf_counter()
    penv = ParallelEnv(
        2,
        functools.partial(make_env, suite, task, seed=seed),
        mp_start_method="forkserver",
        use_buffers=use_buffers,
    )
    try:
        penv.reset()
        startup = time.perf_counter() - start
        parallel = rates(penv, seconds, seed)
    finally:
        penv.close()
    return {
        "suite": f"{suite} {task}",
        "prims/s 1": single[0],
        "steps/s 1": single[1],
        "prims/s 2": parallel[0],
        "steps/s 2": parallel[1],
        "ratio": parallel[1] / single[1],
        "ms/frame": frame_ms,
        "A/B": ratio,
        "startup": startup,
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES))
    parser.add_argument("--seconds", type=float, default=4.0, help="timed stepping per env")
    parser.add_argument("--frames", type=int, default=30, help="frames timed per suite")
    parser.add_argument("--episodes", type=int, default=2, help="episodes of the A/B overhead")
    parser.add_argument("--calls", type=int, default=3, help="primitive calls per A/B episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--use-buffers", action="store_true", help="ParallelEnv with shared buffers (spin-polling)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    multiprocessing.set_forkserver_preload(_PRELOAD)

    begin = time.perf_counter()
    rows = []
    for name in args.suites:
        row = measure(
            name, args.seconds, args.frames, args.episodes, args.calls, args.seed, args.use_buffers
        )
        rows.append(row)
        print(f"  {row['suite']}: done (ParallelEnv start-up {row['startup']:.1f} s, "
              f"{time.perf_counter() - begin:.0f} s so far)", flush=True)

    print(
        f"\nRAPS envs, random primitives, seed {args.seed}, {os.cpu_count()} cores, "
        f"{args.seconds:g} s per rate, ParallelEnv use_buffers={args.use_buffers}\n"
        "ratio = 2-env / 1-env low-level steps/s (goal >= 1.8x), "
        "A/B = transform / bare loop (goal <= 1.05)"
    )
    header = (
        f"{'suite':<22} {'prims/s x1':>10} {'steps/s x1':>10} "
        f"{'prims/s x2':>10} {'steps/s x2':>10} "
        f"{'ratio':>6} {'ms/frame':>8} {'A/B':>6}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['suite']:<22} {r['prims/s 1']:>10.2f} {r['steps/s 1']:>10.0f} "
            f"{r['prims/s 2']:>10.2f} "
            f"{r['steps/s 2']:>10.0f} {r['ratio']:>5.2f}x {r['ms/frame']:>8.2f} {r['A/B']:>6.3f}"
        )
    return rows


if __name__ == "__main__":
    main()
