"""What PrimitiveTransform costs over driving the same simulator by hand, in interleaved rounds.

For the same seeded sequence of random primitive calls on the same simulator, it times:

  A. ``env.step`` of a RAPS env (``make_env(..., action_space="raps")``): the PrimitiveTransform
     path;
  B. a bare closed loop with no TorchRL: the same primitives' controller on the robot's numpy
     fast path (``PrimitiveRollout`` + ``robot.step_low_level``);
  D. the floor: B, with the first low-level step of each call taken by a bare
     ``TransformedEnv.step`` (an identity transform + the same ``StepCounter``) on the same robot:
     what TorchRL's machinery costs for one TensorDict step per primitive, with nothing of ours;
  C. a replay of the raw low-level actions A produced, straight into the simulator (``_sim_apply``).

A, B and D run the same low-level actions (checked every round: same steps, final qpos equal). The
machine may be busy (it is shared), so A, B and D each get an env of their own (same seed, same
actions) and run interleaved call by call (A, B, D, then D, B, A, ...): one primitive of each path
within milliseconds of the others, so a change of load hits them alike. A round is one episode of
``--calls`` calls and gives one ratio per pair; the table prints the median over ``--rounds``
rounds with the spread (min-max). Times are this thread's CPU time by default (``--clock cpu``:
other processes barely move it), or wall-clock time (``--clock wall``). Goal: A/B <= 1.05; D/B is
the floor a TorchRL step sets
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
from collections.abc import Callable, Sequence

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
    """Time the paths by ``"cpu"`` (``time.thread_time``) or ``"wall"`` (``time.perf_counter``)."""
    global _clock
    _clock = CLOCKS[name]


__all__ = [
    "random_actions", "run_transform", "run_bare", "run_floor", "run_replay", "floor_env",
    "iter_transform", "iter_bare", "iter_floor", "paired", "interleaved", "spread", "format_spread",
    "set_clock",
]  # fmt: skip


def random_actions(library, episodes: int, calls: int, seed: int) -> list[list[torch.Tensor]]:
    rng = np.random.default_rng(seed)
    return [
        [
            torch.as_tensor(rng.uniform(-1, 1, library.flat_dim), dtype=torch.float32)
            for _ in range(calls)
        ]
        for _ in range(episodes)
    ]


def iter_transform(env: EnvBase, episode, seed: int, applied: list | None = None):
    """A, one call at a time: yields (seconds, low-level steps) per ``env.step``; returns the final
    qpos.

    ``applied`` (a list) also records the raw low-level actions (for the replay C); recording
    costs a copy per low-level step, so the timed runs leave it off.
    """
    env.set_seed(seed)
    td = env.reset()
    robot = env.base_env
    if applied is not None:
        original_apply = robot._sim_apply
        robot._sim_apply = lambda a: (applied.append(a.copy()), original_apply(a))[1]
    try:
        for action in episode:
            start = _clock()
            td["action"] = action
            td = env.step(td)["next"]
            elapsed = _clock() - start
            yield elapsed, int(td["low_level_steps"])
    finally:
        if applied is not None:
            del robot._sim_apply
    return robot_qpos(robot)


def _rollout(transform, library, decision, state, spec, grip) -> PrimitiveRollout:
    return PrimitiveRollout(
        decision, state, spec, grip, transform.tolerance, transform.stall,
        library.position_gain, library.rotation_gain,
    )  # fmt: skip


def iter_bare(env: EnvBase, episode, seed: int):
    """B, one call at a time: the same closed loop with no TorchRL in it."""
    env.set_seed(seed)
    env.reset()
    robot = env.base_env
    transform = primitive_transform_of(env)
    library, spec = transform.library, robot.robot_spec
    grip = -1.0
    for action in episode:
        start = _clock()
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
        elapsed = _clock() - start
        yield elapsed, rollout.steps
    return robot_qpos(robot)


class _Identity(Transform):
    """Does nothing: a transform slot in the floor env, where the PrimitiveTransform sits in A."""

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[])


def floor_env(env: EnvBase) -> TransformedEnv:
    """A bare ``TransformedEnv`` over the same robot as ``env``: identity + the same StepCounter."""
    counters = [t for t in env.transform if isinstance(t, StepCounter)]
    max_steps = counters[0].max_steps if counters else None
    return TransformedEnv(env.base_env, Compose(_Identity(), StepCounter(max_steps=max_steps)))


def iter_floor(env: EnvBase, bare_env: TransformedEnv, episode, seed: int):
    """D, one call at a time: B, with the first low-level step of each call through
    ``bare_env.step``.
    """
    bare_env.set_seed(seed)
    td = bare_env.reset()
    robot = env.base_env
    transform = primitive_transform_of(env)
    library, spec = transform.library, robot.robot_spec
    grip = -1.0
    for action in episode:
        start = _clock()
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
        elapsed = _clock() - start
        yield elapsed, rollout.steps
    return robot_qpos(robot)


def _consume(calls) -> tuple[float, int, np.ndarray]:
    """Run a generator of calls to its end: total seconds, total steps, final qpos."""
    seconds = steps = 0
    while True:
        try:
            elapsed, n = next(calls)
        except StopIteration as stop:
            return seconds, steps, stop.value
        seconds, steps = seconds + elapsed, steps + n


def run_transform(env: EnvBase, episode, seed: int, record: bool = False):
    """A over a whole episode: seconds, low-level steps, raw actions (``record=True``), qpos."""
    applied: list[np.ndarray] = []
    seconds, steps, qpos = _consume(iter_transform(env, episode, seed, applied if record else None))
    return seconds, steps, applied, qpos


def run_bare(env: EnvBase, episode, seed: int):
    """B over a whole episode: seconds, low-level steps, final qpos."""
    return _consume(iter_bare(env, episode, seed))


def run_floor(env: EnvBase, bare_env: TransformedEnv, episode, seed: int):
    """D over a whole episode: seconds, low-level steps, final qpos."""
    return _consume(iter_floor(env, bare_env, episode, seed))


def paired(calls: dict[str, object]) -> dict[str, tuple[float, int, np.ndarray]]:
    """Step generators of calls side by side, one call of each in turn (ABD, DBA, ...).

    Each path gets its own env (same seed, same actions), so the calls of a round interleave at
    the scale of one primitive (milliseconds): a change of machine load hits them alike.
    """
    names = list(calls)
    totals = {name: [0.0, 0] for name in names}
    results: dict[str, tuple[float, int, np.ndarray]] = {}
    turn = 0
    while len(results) < len(names):
        for name in names if turn % 2 == 0 else names[::-1]:
            if name in results:
                continue
            try:
                elapsed, n = next(calls[name])
                totals[name][0] += elapsed
                totals[name][1] += n
            except StopIteration as stop:
                results[name] = (totals[name][0], totals[name][1], stop.value)
        turn += 1
    return results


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
    _ = env.observation_spec  # spec building renders a probe frame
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


def measure(
    suite: str, task: str, label: str, episodes: int, calls: int, rounds: int, seed: int
) -> dict:
    """One row: per-round A/B, D/B, A/D, A/C ratios of one exit configuration.

    A, B and D each get an env of their own (same seed and actions) and run one primitive call
    each in turn; a round is one episode of ``calls`` calls (episodes cycle over ``episodes``
    seeded action sequences). C replays A's raw actions after each round.
    """
    make = lambda: make_env(suite, task, seed=seed, horizon=10_000, **EXITS[label])  # noqa: E731
    env_a, env_b, env_d = make(), make(), make()
    bare_env = floor_env(env_d)
    library = primitive_transform_of(env_a).library
    actions = random_actions(library, episodes, calls, seed)
    seeds = [seed + i for i in range(episodes)]
    # untimed: the raw actions for C, the reference steps and qpos, and every first-call cost
    reference = [run_transform(env_a, ep, s, record=True) for ep, s in zip(actions, seeds)]
    run_bare(env_b, actions[0], seeds[0])
    run_floor(env_d, bare_env, actions[0], seeds[0])
    times: dict[str, list[float]] = {"A": [], "B": [], "D": [], "C": []}
    steps_total, same = 0, True
    for r in range(rounds):
        i = r % episodes
        ep, s, ref = actions[i], seeds[i], reference[i]
        out = paired(
            {
                "A": iter_transform(env_a, ep, s),
                "B": iter_bare(env_b, ep, s),
                "D": iter_floor(env_d, bare_env, ep, s),
            }
        )
        for name, (seconds, steps, qpos) in out.items():
            times[name].append(seconds)
            same &= steps == ref[1] and np.array_equal(qpos, ref[3])
        times["C"].append(run_replay(env_b, ref[2], s))
        steps_total += ref[1]
    for env in (env_a, env_b, env_d):
        env.close()
    prims = rounds * calls
    ratio = lambda x, y: [a / b for a, b in zip(times[x], times[y])]  # noqa: E731
    ms = {k: 1e3 * sum(v) / prims for k, v in times.items()}
    return {
        "exits": label,
        "steps/prim": steps_total / prims,
        **{f"ms {k}": v for k, v in ms.items()},
        "A/B": ratio("A", "B"),
        "D/B": ratio("D", "B"),
        "A/D": ratio("A", "D"),
        "A/C": ratio("A", "C"),
        "us over floor": 1e6
        * statistics.median((a - d) / calls for a, d in zip(times["A"], times["D"])),
        "us over bare": 1e6
        * statistics.median((a - b) / calls for a, b in zip(times["A"], times["B"])),
        "same": same,
    }


def print_table(rows: list[dict], header: str) -> None:
    print(header)
    cols = (
        f"{'exits':<18} {'steps/prim':>10} {'ms A':>6} {'ms B':>6} {'ms D':>6} "
        f"{'A/B median [min-max]':>22} {'D/B floor':>22} {'A/D ours':>22} {'A-B us':>7} "
        f"{'A-D us':>7} {'A/C':>6} same"
    )
    print(cols)
    print("-" * len(cols))
    for r in rows:
        print(
            f"{r['exits']:<18} {r['steps/prim']:>10.1f} {r['ms A']:>6.2f} {r['ms B']:>6.2f} "
            f"{r['ms D']:>6.2f} "
            f"{format_spread(r['A/B']):>22} {format_spread(r['D/B']):>22} "
            f"{format_spread(r['A/D']):>22} "
            f"{r['us over bare']:>7.0f} {r['us over floor']:>7.0f} "
            f"{statistics.median(r['A/C']):>6.3f} {r['same']}"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--suite", default="toy")
    parser.add_argument("--task", default="lift")
    parser.add_argument(
        "--episodes", type=int, default=4, help="seeded action sequences (rounds cycle over them)"
    )
    parser.add_argument("--calls", type=int, default=5, help="primitive calls per episode")
    parser.add_argument(
        "--rounds", type=int, default=21, help="rounds, one episode each (one ratio each)"
    )
    parser.add_argument(
        "--clock", default="cpu", choices=list(CLOCKS),
        help="cpu: this thread's CPU time (steady on a shared machine); wall: wall-clock time",
    )  # fmt: skip
    parser.add_argument("--exits", nargs="+", default=list(EXITS), choices=list(EXITS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--no-renders", action="store_true", help="skip the renders-per-primitive check"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    set_clock(args.clock)

    rows = []
    for label in args.exits:
        rows.append(
            measure(args.suite, args.task, label, args.episodes, args.calls, args.rounds, args.seed)
        )
        print(f"  {label}: done", flush=True)
    print_table(
        rows,
        f"\nsuite={args.suite} task={args.task}: {args.rounds} rounds x {args.calls} primitives "
        "(A, B, D interleaved "
        f"call by call), {os.cpu_count()} cores, {args.clock} clock; ratios: median [min-max] over "
        "rounds",
    )
    print(
        "A/B: PrimitiveTransform over the bare closed loop (goal <= 1.05); D/B: the floor, one "
        "bare "
        "TransformedEnv.step\n(identity + StepCounter) per primitive; A/D: ours over the floor; "
        "A-B, A-D: microseconds per primitive over the bare loop, over the floor (medians of "
        "per-round "
        "differences);\nA/C: over replaying the raw actions."
    )
    if not args.no_renders:
        counts = renders_per_primitive(args.suite, args.task, 2 * args.calls, args.seed)
        print(
            f"renders per primitive (pixels on): {counts} -> "
            f"{'exactly 1' if set(counts) == {1} else 'NOT 1'}"
        )
    return rows


if __name__ == "__main__":
    main()
