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

The machine may be shared: the single env and the ``ParallelEnv`` are both alive and take turns in
``--rounds`` rounds of ``--seconds`` each (x1, x2 / x2, x1 / ...; the idle one's workers block on
a pipe), and so do A and B; each round gives one ratio, printed as median [min-max] over rounds.

    python benchmarks/throughput.py                  # ~3-4 minutes on 2 cores
    python benchmarks/throughput.py --rounds 11 --seconds 4 --suites kitchen
"""

from __future__ import annotations

import argparse
import functools
import multiprocessing
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

# a sibling script: run as ``python benchmarks/throughput.py``, its folder is on the path
from primitive_overhead import (  # noqa: E402
    CLOCKS,
    format_spread,
    interleaved,
    random_actions,
    run_bare,
    run_transform,
    set_clock,
)
from torchrl.envs import ParallelEnv  # noqa: E402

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


class Stepper:
    """Random primitive calls on ``env`` (any batch size), a slice of wall-clock time at a time."""

    def __init__(self, env, seed: int) -> None:
        torch.manual_seed(seed)
        self.env = env
        self.td = env.reset()
        self.td["action"] = env.action_spec.rand()
        _, self.td = env.step_and_maybe_reset(
            self.td
        )  # warm-up: first-call costs are not throughput

    def rates(self, seconds: float) -> tuple[float, float]:
        """Primitives/s and low-level steps/s over ``seconds`` of stepping (resets included)."""
        env, td = self.env, self.td
        primitives = steps = 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            td["action"] = env.action_spec.rand()
            stepped, td = env.step_and_maybe_reset(td)
            primitives += stepped.numel()
            steps += int(stepped["next", "low_level_steps"].sum())
        elapsed = time.perf_counter() - start
        self.td = td
        return primitives / elapsed, steps / elapsed


def ms_per_frame(robot, frames: int) -> float:
    robot.render()  # builds the renderer
    start = time.perf_counter()
    for _ in range(frames):
        robot.render()
    return 1e3 * (time.perf_counter() - start) / frames


def overhead_rounds(env, episodes: int, calls: int, seed: int) -> dict[str, Callable[[], float]]:
    """The A and B paths of primitive_overhead.py (transform / bare closed loop), one round each.

    ``env`` must be warm (first-call costs paid).
    """
    library = primitive_transform_of(env).library
    actions = random_actions(library, episodes, calls, seed)
    return {
        "A": lambda: sum(run_transform(env, ep, seed + i)[0] for i, ep in enumerate(actions)),
        "B": lambda: sum(run_bare(env, ep, seed + i)[0] for i, ep in enumerate(actions)),
    }


def measure(
    name: str, seconds: float, frames: int, episodes: int, calls: int, seed: int, use_buffers: bool,
    rounds: int,
) -> dict:  # fmt: skip
    """One suite: one env and a ParallelEnv of 2, both alive, stepped in interleaved rounds."""
    suite, task = SUITES[name]
    env = make_env(suite, task, seed=seed)
    penv = None
    try:
        start = time.perf_counter()
        penv = ParallelEnv(
            2,
            functools.partial(make_env, suite, task, seed=seed),
            mp_start_method="forkserver",
            use_buffers=use_buffers,
        )
        penv.reset()
        startup = time.perf_counter() - start
        single, parallel = Stepper(env, seed), Stepper(penv, seed)
        # the rates, in rounds: x1, x2 / x2, x1 / ...; one ratio per round
        steppers = {"x1": single, "x2": parallel}
        rates = interleaved(
            {k: functools.partial(v.rates, seconds) for k, v in steppers.items()}, rounds
        )
        frame_ms = [ms_per_frame(env.base_env, max(1, frames // rounds)) for _ in range(rounds)]
        ab = interleaved(overhead_rounds(env, episodes, calls, seed), rounds)
    finally:
        env.close()
        if penv is not None:
            penv.close()
    return {
        "suite": f"{suite} {task}",
        "prims/s 1": statistics.median(r[0] for r in rates["x1"]),
        "steps/s 1": statistics.median(r[1] for r in rates["x1"]),
        "prims/s 2": statistics.median(r[0] for r in rates["x2"]),
        "steps/s 2": statistics.median(r[1] for r in rates["x2"]),
        "ratio": [b[1] / a[1] for a, b in zip(rates["x1"], rates["x2"])],
        "ms/frame": statistics.median(frame_ms),
        "A/B": [a / b for a, b in zip(ab["A"], ab["B"])],
        "startup": startup,
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES))
    parser.add_argument("--seconds", type=float, default=2.0, help="stepping per env per round")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (one ratio each)")
    parser.add_argument("--frames", type=int, default=35, help="frames timed per suite")
    parser.add_argument(
        "--episodes", type=int, default=1, help="episodes of the A/B overhead per round"
    )
    parser.add_argument("--calls", type=int, default=3, help="primitive calls per A/B episode")
    parser.add_argument(
        "--clock",
        default="cpu",
        choices=list(CLOCKS),
        help="clock of the A/B overhead (cpu: this thread's CPU time)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--use-buffers", action="store_true", help="ParallelEnv with shared buffers (spin-polling)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    set_clock(args.clock)
    multiprocessing.set_forkserver_preload(_PRELOAD)

    begin = time.perf_counter()
    rows = []
    for name in args.suites:
        row = measure(
            name, args.seconds, args.frames, args.episodes, args.calls, args.seed, args.use_buffers,
            args.rounds,
        )  # fmt: skip
        rows.append(row)
        print(
            f"  {row['suite']}: done (ParallelEnv start-up {row['startup']:.1f} s, "
            f"{time.perf_counter() - begin:.0f} s so far)",
            flush=True,
        )

    print(
        f"\nRAPS envs, random primitives, seed {args.seed}, {os.cpu_count()} cores, "
        f"{args.rounds} interleaved rounds x {args.seconds:g} s per env, ParallelEnv "
        f"use_buffers={args.use_buffers}\n"
        "rates: median over rounds; ratio = 2-env / 1-env low-level steps/s of the same round "
        "(goal >= 1.8x), "
        f"A/B = transform / bare loop ({args.clock} clock, goal <= 1.05): median [min-max] over "
        "rounds"
    )
    header = (
        f"{'suite':<22} {'prims/s x1':>10} {'steps/s x1':>10} "
        f"{'prims/s x2':>10} {'steps/s x2':>10} "
        f"{'ratio x2/x1':>20} {'ms/frame':>8} {'A/B':>20}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['suite']:<22} {r['prims/s 1']:>10.2f} {r['steps/s 1']:>10.0f} "
            f"{r['prims/s 2']:>10.2f} "
            f"{r['steps/s 2']:>10.0f} {format_spread(r['ratio']):>20} {r['ms/frame']:>8.2f} "
            f"{format_spread(r['A/B']):>20}"
        )
    return rows


if __name__ == "__main__":
    main()
