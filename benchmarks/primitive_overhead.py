"""What PrimitiveTransform costs over driving the same simulator by hand, side by side in one run.

For the same seeded sequence of random primitive calls on the same simulator, it times:

  A. ``env.step`` of a RAPS env (``make_env(..., action_space="raps")``): the PrimitiveTransform path;
  B. a bare closed loop with no TorchRL: the same primitives' controller on the robot's numpy
     fast path (``PrimitiveRollout`` + ``robot.step_low_level``);
  C. a replay of the raw low-level actions A produced, straight into the simulator (``_sim_apply``).

A and B run the same low-level actions (checked: final qpos equal). It prints A/B (goal <= 1.05),
A/C, renders per primitive with pixels on (goal exactly 1), and low-level steps and ms per
primitive with fixed horizons against the ``tolerance`` and ``stall`` exits.

    python benchmarks/primitive_overhead.py --suite toy --task lift
    python benchmarks/primitive_overhead.py --suite metaworld --task drawer-open
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.transforms import PrimitiveRollout, Stall


def random_actions(library, episodes: int, calls: int, seed: int) -> list[list[torch.Tensor]]:
    rng = np.random.default_rng(seed)
    return [
        [torch.as_tensor(rng.uniform(-1, 1, library.flat_dim), dtype=torch.float32) for _ in range(calls)]
        for _ in range(episodes)
    ]


def run_transform(env, episode, seed):
    """A: through TransformedEnv.step; returns seconds, low-level steps, raw actions, final qpos."""
    env.set_seed(seed)
    td = env.reset()
    robot = env.base_env
    applied: list[np.ndarray] = []
    original_apply = robot._sim_apply
    robot._sim_apply = lambda a: (applied.append(a.copy()), original_apply(a))[1]
    steps = 0
    start = time.perf_counter()
    for action in episode:
        td["action"] = action
        td = env.step(td)
        steps += int(td["next", "low_level_steps"])
        td = td["next"]
    elapsed = time.perf_counter() - start
    robot._sim_apply = original_apply
    return elapsed, steps, applied, robot_qpos(robot)


def run_bare(env, episode, seed):
    """B: the same closed loop with no TorchRL in it."""
    env.set_seed(seed)
    env.reset()
    robot = env.base_env
    transform = primitive_transform_of(env)
    library, spec = transform.library, robot.robot_spec
    grip = -1.0
    steps = 0
    start = time.perf_counter()
    for action in episode:
        state = robot.robot_state()
        rollout = PrimitiveRollout(library.decode(action), state, spec, grip, transform.tolerance, transform.stall)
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
    return time.perf_counter() - start, steps, robot_qpos(robot)


def run_replay(env, actions, seed):
    """C: the raw actions straight into the simulator (no controller, no checks)."""
    env.set_seed(seed)
    env.reset()
    robot = env.base_env
    start = time.perf_counter()
    for a in actions:
        robot._sim_apply(a)
    return time.perf_counter() - start


def robot_qpos(robot) -> np.ndarray:
    data = getattr(robot, "data", None)
    return np.asarray(data.qpos).copy() if data is not None else np.zeros(0)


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", default="toy")
    parser.add_argument("--task", default="lift")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--calls", type=int, default=5, help="primitive calls per episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    exits = {
        "fixed horizons": {},
        "tolerance 5 mm": {"tolerance": 0.005},
        "tolerance + stall": {"tolerance": 0.005, "stall": Stall(window=10, distance=1e-3)},
    }
    print(f"suite={args.suite} task={args.task} episodes={args.episodes} x {args.calls} primitives")
    print(f"{'exits':<20} {'steps/prim':>10} {'ms/prim A':>10} {'ms/prim B':>10} {'ms/prim C':>10} {'A/B':>6} {'A/C':>6} same")
    for label, kwargs in exits.items():
        env = make_env(args.suite, args.task, seed=args.seed, horizon=10_000, **kwargs)
        library = primitive_transform_of(env).library
        episodes = random_actions(library, args.episodes, args.calls, args.seed)
        run_transform(env, episodes[0], args.seed)  # warm-up (first-call costs)
        ratios_ab, ratios_ac, time_a, time_b, time_c, steps_total, same = [], [], 0.0, 0.0, 0.0, 0, True
        for i, episode in enumerate(episodes):
            seed = args.seed + i
            # interleave A and B so machine load hits both alike
            ta, steps_a, applied, qpos_a = run_transform(env, episode, seed)
            tb, steps_b, qpos_b = run_bare(env, episode, seed)
            tc = run_replay(env, applied, seed)
            same &= steps_a == steps_b and np.array_equal(qpos_a, qpos_b)
            ratios_ab.append(ta / tb)
            ratios_ac.append(ta / tc)
            time_a, time_b, time_c, steps_total = time_a + ta, time_b + tb, time_c + tc, steps_total + steps_a
        prims = args.episodes * args.calls
        print(
            f"{label:<20} {steps_total / prims:>10.1f} {1e3 * time_a / prims:>10.2f} {1e3 * time_b / prims:>10.2f} "
            f"{1e3 * time_c / prims:>10.2f} {statistics.median(ratios_ab):>6.3f} {statistics.median(ratios_ac):>6.3f} {same}"
        )
        env.close()
    counts = renders_per_primitive(args.suite, args.task, 2 * args.calls, args.seed)
    print(f"renders per primitive (pixels on): {counts} -> {'exactly 1' if set(counts) == {1} else 'NOT 1'}")
    print("A/B: PrimitiveTransform over the bare closed loop (goal <= 1.05); A/C: over replaying the raw actions.")


if __name__ == "__main__":
    main()
