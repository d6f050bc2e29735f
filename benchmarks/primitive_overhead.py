"""What PrimitiveTransform costs over driving the same simulator by hand, in interleaved rounds.

For the same seeded sequence of random primitive calls on the same simulator, it times:

  A. ``env.step`` of a RAPS env (``make_env(..., action_space="raps")``): the PrimitiveTransform path;
  B. a bare closed loop with no TorchRL: the same primitives' controller on the robot's numpy
     fast path (``PrimitiveRollout`` + ``robot.step_low_level``);
  D. the floor: B, with the first low-level step of each call taken by a bare ``TransformedEnv.step``
     (an identity transform + the same ``StepCounter``) on the same robot: what TorchRL's machinery
     costs for one TensorDict step per primitive, with nothing of ours in it;
  C. a replay of the raw low-level actions A produced, straight into the simulator (``_sim_apply``).

A, B and D run the same low-level actions (checked every round: same steps, final qpos equal). The
machine may be busy (it is shared), so the paths run interleaved in ``--rounds`` rounds (the order
alternates ABDC / CDBA ...); each round gives one ratio per pair, and the table prints the median
over rounds with the spread (min-max). Goal: A/B <= 1.05; D/B is the floor a TorchRL step sets
(A/B cannot go below it), A/D is what ``PrimitiveTransform`` adds on top of that floor. It also
prints renders per primitive with pixels on (goal exactly 1) and low-level steps and ms per
primitive with fixed horizons against the ``tolerance`` and ``stall`` exits.

    python benchmarks/primitive_overhead.py --suite toy --task lift
    python benchmarks/primitive_overhead.py --suite metaworld --task drawer-open
    python benchmarks/primitive_overhead.py --suite toy --task lift --rounds 21   # a busy machine
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Callable, Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from torchrl.envs import Compose, EnvBase, StepCounter, TransformedEnv
from torchrl.envs.transforms import Transform

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.transforms import PrimitiveRollout, Stall

#: the clock every path is timed with: ``time.thread_time`` (CPU seconds of this thread, the
#: default: other processes on a shared machine barely move it) or ``time.perf_counter`` (wall)
CLOCKS: dict[str, Callable[[], float]] = {"cpu": time.thread_time, "wall": time.perf_counter}
_clock: Callable[[], float] = time.thread_time


def set_clock(name: str) -> None:
    """Time the paths with ``"cpu"`` (``time.thread_time``) or ``"wall"`` (``time.perf_counter``)."""
    global _clock
    _clock = CLOCKS[name]


__all__ = [
    "random_actions", "run_transform", "run_bare", "run_floor", "run_replay", "floor_env",
    "interleaved", "spread", "format_spread", "set_clock",
]  # fmt: skip


def random_actions(library, episodes: int, calls: int, seed: int) -> list[list[torch.Tensor]]:
    rng = np.random.default_rng(seed)
    return [
        [torch.as_tensor(rng.uniform(-1, 1, library.flat_dim), dtype=torch.float32) for _ in range(calls)]
        for _ in range(episodes)
    ]


def run_transform(env: EnvBase, episode, seed: int, record: bool = False):
    """A: through TransformedEnv.step; returns seconds, low-level steps, raw actions, final qpos.

    ``record=True`` also returns the raw low-level actions applied (for the replay C); recording
    costs a copy per low-level step, so the timed runs leave it off.
    """
    env.set_seed(seed)
    td = env.reset()
    robot = env.base_env
    applied: list[np.ndarray] = []
    original_apply = robot._sim_apply
    if record:
        robot._sim_apply = lambda a: (applied.append(a.copy()), original_apply(a))[1]
    steps = 0
    try:
        start = _clock()
        for action in episode:
            td["action"] = action
            td = env.step(td)
            steps += int(td["next", "low_level_steps"])
            td = td["next"]
        elapsed = _clock() - start
    finally:
        if record:
            del robot._sim_apply
    return elapsed, steps, applied, robot_qpos(robot)


def _rollout(transform, library, decision, state, spec, grip) -> PrimitiveRollout:
    return PrimitiveRollout(
        decision, state, spec, grip, transform.tolerance, transform.stall,
        library.position_gain, library.rotation_gain,
    )  # fmt: skip


def run_bare(env: EnvBase, episode, seed: int):
    """B: the same closed loop with no TorchRL in it."""
    env.set_seed(seed)
    env.reset()
    robot = env.base_env
    transform = primitive_transform_of(env)
    library, spec = transform.library, robot.robot_spec
    grip = -1.0
    steps = 0
    start = _clock()
    for action in episode:
        state = robot.robot_state()
        rollout = _rollout(transform, library, library.decode(action), state, spec, grip)
        # A's first low-level action of a call travels in the float32 action tensor; match it
        raw = rollout.next_action(state).astype(np.float32).astype(np.float64)
        while not rollout.finished:
            result = robot.step_low_level(raw)
            state = robot.robot_state()
            rollout.record(state, result.reward, result.success, result.done)
            if not rollout.finished:
                raw = rollout.next_action(state)
        grip = rollout.grip_command
        steps += rollout.steps
    return _clock() - start, steps, robot_qpos(robot)


class _Identity(Transform):
    """Does nothing: a transform slot in the floor env, where the PrimitiveTransform sits in A."""

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[])


def floor_env(env: EnvBase) -> TransformedEnv:
    """A bare ``TransformedEnv`` over the same robot as ``env``: identity + the same StepCounter."""
    counters = [t for t in env.transform if isinstance(t, StepCounter)]
    max_steps = counters[0].max_steps if counters else None
    return TransformedEnv(env.base_env, Compose(_Identity(), StepCounter(max_steps=max_steps)))


def run_floor(env: EnvBase, bare_env: TransformedEnv, episode, seed: int):
    """D: B, with the first low-level step of each call through ``bare_env.step`` (TensorDict in/out)."""
    bare_env.set_seed(seed)
    td = bare_env.reset()
    robot = env.base_env
    transform = primitive_transform_of(env)
    library, spec = transform.library, robot.robot_spec
    grip = -1.0
    steps = 0
    start = _clock()
    for action in episode:
        state = robot.robot_state()
        rollout = _rollout(transform, library, library.decode(action), state, spec, grip)
        td["action"] = torch.as_tensor(rollout.next_action(state), dtype=torch.float32)
        td = bare_env.step(td)["next"]
        state = robot.robot_state()
        rollout.record(state, td["reward"].item(), td["success"].item(), td["done"].item())
        while not rollout.finished:
            result = robot.step_low_level(rollout.next_action(state))
            state = robot.robot_state()
            rollout.record(state, result.reward, result.success, result.done)
        grip = rollout.grip_command
        steps += rollout.steps
    return _clock() - start, steps, robot_qpos(robot)


def run_replay(env: EnvBase, actions, seed: int) -> float:
    """C: the raw actions straight into the simulator (no controller, no checks)."""
    env.set_seed(seed)
    env.reset()
    robot = env.base_env
    start = _clock()
    for a in actions:
        robot._sim_apply(a)
    return _clock() - start


def robot_qpos(robot) -> np.ndarray:
    data = getattr(robot, "data", None)
    return np.asarray(data.qpos).copy() if data is not None else np.zeros(0)


def interleaved(paths: dict[str, Callable[[], float]], rounds: int) -> dict[str, list[float]]:
    """Run every path once per round, the order reversed every other round (ABC, CBA, ...).

    Returns each path's seconds per round; ratios of the same round share the machine's load.
    """
    names = list(paths)
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            times[name].append(paths[name]())
    return times


def spread(values: Sequence[float]) -> tuple[float, float, float, float, float]:
    """``(median, min, max, q1, q3)`` of per-round values."""
    values = sorted(values)
    if len(values) >= 2:
        q1, _, q3 = statistics.quantiles(values, n=4, method="inclusive")
    else:
        q1 = q3 = values[0]
    return statistics.median(values), values[0], values[-1], q1, q3


def format_spread(values: Sequence[float]) -> str:
    """``median [min-max]`` of per-round ratios."""
    median, lo, hi, _, _ = spread(values)
    return f"{median:.3f} [{lo:.3f}-{hi:.3f}]"


def renders_per_primitive(suite, task, calls, seed) -> list[int]:
    env = make_env(suite, task, from_pixels=True, seed=seed)
    robot = env.base_env
    library = primitive_transform_of(env).library
    env.observation_spec  # spec building renders a probe frame
    td = env.reset()
    counts = []
    for action in random_actions(library, 1, calls, seed + 1)[0]:
        before = robot.frames_rendered
        td["action"] = action
        td = env.step(td)["next"]
        counts.append(robot.frames_rendered - before)
    env.close()
    return counts


EXITS = {
    "fixed horizons": {},
    "tolerance 5 mm": {"tolerance": 0.005},
    "tolerance + stall": {"tolerance": 0.005, "stall": Stall(window=10, distance=1e-3)},
}


def measure(suite: str, task: str, label: str, episodes: int, calls: int, rounds: int, seed: int) -> dict:
    """One row: per-round A/B, D/B, A/D, A/C ratios of one exit configuration."""
    env = make_env(suite, task, seed=seed, horizon=10_000, **EXITS[label])
    bare_env = floor_env(env)
    library = primitive_transform_of(env).library
    actions = random_actions(library, episodes, calls, seed)
    seeds = [seed + i for i in range(episodes)]
    # untimed: the raw actions for C, the reference steps and qpos, and every first-call cost
    reference = [run_transform(env, ep, s, record=True) for ep, s in zip(actions, seeds)]
    applied = [ref[2] for ref in reference]
    steps_total = sum(ref[1] for ref in reference)
    same = True

    def path(run):
        def timed() -> float:
            nonlocal same
            total = 0.0
            for ep, s, ref in zip(actions, seeds, reference):
                elapsed, steps, *_, qpos = run(ep, s)
                same &= steps == ref[1] and np.array_equal(qpos, ref[3])
                total += elapsed
            return total

        return timed

    for run in (lambda ep, s: run_bare(env, ep, s), lambda ep, s: run_floor(env, bare_env, ep, s)):
        run(actions[0], seeds[0])  # warm-up
    times = interleaved(
        {
            "A": path(lambda ep, s: run_transform(env, ep, s)),
            "B": path(lambda ep, s: run_bare(env, ep, s)),
            "D": path(lambda ep, s: run_floor(env, bare_env, ep, s)),
            "C": lambda: sum(run_replay(env, app, s) for app, s in zip(applied, seeds)),
        },
        rounds,
    )
    env.close()
    prims = episodes * calls
    ratio = lambda x, y: [a / b for a, b in zip(times[x], times[y])]  # noqa: E731
    ms = {k: 1e3 * statistics.median(v) / prims for k, v in times.items()}
    return {
        "exits": label,
        "steps/prim": steps_total / prims,
        **{f"ms {k}": v for k, v in ms.items()},
        "A/B": ratio("A", "B"),
        "D/B": ratio("D", "B"),
        "A/D": ratio("A", "D"),
        "A/C": ratio("A", "C"),
        "us over floor": 1e6 * statistics.median(a - d for a, d in zip(times["A"], times["D"])) / prims,
        "same": same,
    }


def print_table(rows: list[dict], header: str) -> None:
    print(header)
    cols = (
        f"{'exits':<18} {'steps/prim':>10} {'ms A':>6} {'ms B':>6} {'ms D':>6} "
        f"{'A/B median [min-max]':>22} {'D/B floor':>22} {'A/D ours':>22} {'A-D us':>7} {'A/C':>6} same"
    )
    print(cols)
    print("-" * len(cols))
    for r in rows:
        print(
            f"{r['exits']:<18} {r['steps/prim']:>10.1f} {r['ms A']:>6.2f} {r['ms B']:>6.2f} {r['ms D']:>6.2f} "
            f"{format_spread(r['A/B']):>22} {format_spread(r['D/B']):>22} {format_spread(r['A/D']):>22} "
            f"{r['us over floor']:>7.0f} {statistics.median(r['A/C']):>6.3f} {r['same']}"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", default="toy")
    parser.add_argument("--task", default="lift")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per path per round")
    parser.add_argument("--calls", type=int, default=5, help="primitive calls per episode")
    parser.add_argument("--rounds", type=int, default=15, help="interleaved rounds (ratios per round)")
    parser.add_argument(
        "--clock", default="cpu", choices=list(CLOCKS),
        help="cpu: this thread's CPU time (steady on a shared machine); wall: wall-clock time",
    )  # fmt: skip
    parser.add_argument("--exits", nargs="+", default=list(EXITS), choices=list(EXITS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-renders", action="store_true", help="skip the renders-per-primitive check")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    set_clock(args.clock)

    rows = []
    for label in args.exits:
        rows.append(measure(args.suite, args.task, label, args.episodes, args.calls, args.rounds, args.seed))
        print(f"  {label}: done", flush=True)
    print_table(
        rows,
        f"\nsuite={args.suite} task={args.task}: {args.rounds} interleaved rounds x {args.episodes} episodes "
        f"x {args.calls} primitives, {os.cpu_count()} cores, {args.clock} clock; ratios: median [min-max] over rounds",
    )
    print(
        "A/B: PrimitiveTransform over the bare closed loop (goal <= 1.05); D/B: the floor, one bare "
        "TransformedEnv.step\n(identity + StepCounter) per primitive; A/D: ours over the floor; "
        "A-D: microseconds per primitive over the floor; A/C: over replaying the raw actions."
    )
    if not args.no_renders:
        counts = renders_per_primitive(args.suite, args.task, 2 * args.calls, args.seed)
        print(f"renders per primitive (pixels on): {counts} -> {'exactly 1' if set(counts) == {1} else 'NOT 1'}")
    return rows


if __name__ == "__main__":
    main()
