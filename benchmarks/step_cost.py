"""What one low-level step of a primitive costs against the simulator's own step, per suite.

Per suite (Metaworld drawer-open, Kitchen microwave, Robosuite Lift) it times, in interleaved
rounds (the machine may be shared: every variant of a round runs within seconds of the others,
rotating their order from round to round):

- ``mj_step``: a bare ``mujoco.mj_step`` on the env's model and state (times the physics steps
  one low-level step takes: 1 on the paper path of Metaworld and Kitchen, 5 and 20 on their
  tuned paths, 12 substeps per Robosuite Lift control step);
- ``mj_step visited`` (Metaworld): a bare ``mj_step`` from each state the round's ``paper new``
  calls went through (recorded in an untimed rerun of the same seeded calls, then one step from
  each, timed alone); the last column is the ratio to it. A bare step of the reset state, the
  ``mj_step`` row, is cheaper: the still arm makes fewer constraints than a moving one.
- ``floor``: what one exact low-level step cannot avoid. Metaworld: ``mj_step`` + the
  ``mj_forward`` its step runs (it writes the solver's warm start the next step starts from) +
  the task's success check. Robosuite: its OSC control step (``step1 / controller / step2`` per
  substep, no observables).
- ``paper`` / ``tuned``: our low-level step, as a user's run pays it: random primitive calls
  through ``env.step`` of ``make_env(..., semantics=...)`` (the PrimitiveTransform, its
  controller, the robot env), CPU seconds over low-level steps. On Metaworld both with
  ``fast_step=False`` (``old``: Metaworld's own step at every physics step) and the default.

Each cell is the median [min-max] over the rounds of microseconds per low-level step, and the
ratio to the same round's bare physics (``mj_step`` times the physics steps per low-level step).
Times are this thread's CPU time (``time.thread_time``: other processes barely move it).

``--check`` runs the exactness comparison instead: 200 random primitive calls per task on the
five paper tasks, Metaworld's own step against the fast one, every output, low-level result and
simulator state compared bit for bit (:func:`torchrl_raps.training.exactness.compare_fast_step`).

    python benchmarks/step_cost.py                       # all suites, 5 rounds
    python benchmarks/step_cost.py --suite metaworld --rounds 9
    python benchmarks/step_cost.py --check               # 200 calls x 5 tasks (long: minutes)
    PYTHONPATH=../reference python benchmarks/step_cost.py # an older checkout (no fast_step)
"""

from __future__ import annotations

import argparse
import copy
import inspect
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import torch

from torchrl_raps.envs import make_env, primitive_transform_of

#: (suite, task) timed per suite, and the paper's Metaworld tasks the check runs on.
SUITE_TASKS = {"metaworld": "drawer-open", "kitchen": "microwave", "robosuite": "Lift"}
CHECK_TASKS = ("drawer-open", "drawer-close", "sweep-into", "assembly", "peg-unplug-side")
_BARE_STEPS = 2000  # bare mj_steps timed per round


def _has_fast_step(env) -> bool:
    return "fast_step" in inspect.signature(type(env.base_env).__init__).parameters


def _variants(suite: str, task: str, seed: int) -> dict:
    """Name -> env built by make_env for each timed path of a suite."""
    variants = {}
    for semantics in ("paper", "tuned"):
        env = make_env(suite, task, seed=seed, semantics=semantics)
        if suite == "metaworld" and _has_fast_step(env):
            env.close()
            for name, fast in (("old", False), ("new", True)):
                variants[f"{semantics} {name}"] = make_env(
                    suite, task, seed=seed, semantics=semantics, fast_step=fast
                )
        else:
            variants[semantics] = env
    return variants


def _physics_per_step(env) -> int:
    """Physics steps one low-level step of ``env``'s robot takes."""
    robot = env.base_env
    return max(1, round(robot.robot_spec.control_period / float(robot.model.opt.timestep)))


def time_calls(env, calls: int, seed: int) -> tuple[float, int]:
    """CPU seconds and low-level steps of ``calls`` seeded random primitive calls from a reset."""
    flat_dim = primitive_transform_of(env).library.flat_dim
    rng = np.random.default_rng(seed)
    env.set_seed(seed)
    td = env.reset()
    seconds = steps = 0
    for _ in range(calls):
        td["action"] = torch.as_tensor(rng.uniform(-1, 1, flat_dim), dtype=torch.float32)
        start = time.thread_time()
        td = env.step(td)["next"]
        seconds += time.thread_time() - start
        steps += int(td["low_level_steps"])
        if td["done"].item():
            td = env.reset()
    return seconds, steps


def time_bare_step(robot, steps: int = _BARE_STEPS) -> float:
    """CPU seconds of one bare ``mj_step`` on a copy of the robot's current state."""
    data = copy.deepcopy(robot.data)
    start = time.thread_time()
    for _ in range(steps):
        mujoco.mj_step(robot.model, data)
    return (time.thread_time() - start) / steps


class _RecordingMujoco:
    """``mujoco`` for :class:`~torchrl_raps.envs.metaworld_fast.FastMetaworldStep`, keeping the
    integration state (``mjSTATE_INTEGRATION``: warm start, controls and mocap included) before
    each ``mj_step``."""

    SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    def __init__(self, model) -> None:
        self.size = mujoco.mj_stateSize(model, self.SPEC)
        self.states: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_step(self, model, data, nstep: int = 1) -> None:
        state = np.empty(self.size)
        mujoco.mj_getState(model, data, state, self.SPEC)
        self.states.append(state)
        mujoco.mj_step(model, data, nstep)


def time_visited_step(env, calls: int, seed: int) -> float | None:
    """CPU seconds of one bare ``mj_step`` from the states ``time_calls(env, calls, seed)`` visits.

    The same seeded calls run again, untimed, keeping the state before every physics step; then
    one ``mj_step`` from each of those states is timed on its own. The arm moving, the gripper
    closing on the handle and the drawer sliding make more constraints than the reset state's
    still arm: this is the physics of exactly the steps our path took. Metaworld's fast step only
    (``None`` elsewhere).
    """
    robot = env.base_env
    fast = getattr(robot, "_fast", None)
    if fast is None:
        return None
    recorder = _RecordingMujoco(robot.model)
    fast._mj = recorder
    try:
        time_calls(env, calls, seed)
    finally:
        fast._mj = mujoco
    model, data, spec = robot.model, mujoco.MjData(robot.model), _RecordingMujoco.SPEC
    clock = time.thread_time_ns
    spent = 0
    for state in recorder.states:
        mujoco.mj_setState(model, data, state, spec)
        start = clock()
        mujoco.mj_step(model, data)
        spent += clock() - start
    start = clock()
    for _ in recorder.states:  # the clock's own cost, left out
        clock() - clock()
    spent -= clock() - start
    return spent / len(recorder.states) / 1e9


def time_floor(suite: str, robot, steps: int = _BARE_STEPS // 4) -> float | None:
    """CPU seconds of the suite's floor per low-level step (see the module docstring)."""
    if suite == "metaworld":
        fast = getattr(robot, "_fast", None)
        if fast is None:
            return None
        model, data, success = robot.model, robot.data, fast.success
        start = time.thread_time()
        for _ in range(steps):
            mujoco.mj_step(model, data)
            mujoco.mj_forward(model, data)
            success()
        return (time.thread_time() - start) / steps
    if suite == "robosuite":
        from torchrl_raps.envs.robosuite_sim import step_robosuite

        action = np.zeros(4)
        start = time.thread_time()
        for _ in range(steps // 10):
            step_robosuite(robot.robosuite_env, robot._substeps, action)
        return (time.thread_time() - start) / (steps // 10)
    return None


def breakdown(rounds: int, calls: int, seed: int) -> list[str]:
    """Where a fast Metaworld paper step's time goes, by subtraction over the same actions.

    One pass of random primitive calls records the raw low-level actions; then, from the same
    reset, the same actions are replayed through less and less of the stack: ``step_low_level``
    + ``robot_state`` (the robot env, no primitive), the fast step alone, and its MuJoCo calls
    plus the success check alone. Each row is the median [min-max] over rounds of us per step.
    """
    env = make_env("metaworld", SUITE_TASKS["metaworld"], seed=seed, semantics="paper")
    robot = env.base_env
    fast, model, data = robot._fast, robot.model, robot.data
    actions: list[np.ndarray] = []
    step_low_level = robot.step_low_level

    def recording(action):
        actions.append(np.array(action, copy=True))
        return step_low_level(action)

    def replay(step_fn) -> float:
        env.set_seed(seed)
        env.reset()
        start = time.thread_time()
        for action in actions:
            step_fn(action)
        return (time.thread_time() - start) / len(actions) * 1e6

    def physics(action):
        mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        fast.success()

    def robot_step(action):
        step_low_level(action)
        robot.robot_state()

    rows: dict[str, list[float]] = {
        "whole call (env.step)": [], "robot env (step_low_level + robot_state)": [],
        "fast step (FastMetaworldStep.step)": [], "mj_step + mj_forward + success check": [],
        "mj_step": [],
    }  # fmt: skip
    for round_ in range(rounds):
        actions.clear()
        robot.step_low_level = recording
        seconds, steps = time_calls(env, calls, seed + round_)
        del robot.step_low_level
        whole = seconds / steps * 1e6
        values = [whole, replay(robot_step), replay(fast.step), replay(physics)]
        values.append(replay(lambda action: mujoco.mj_step(model, data)))
        for name, value in zip(rows, values):
            rows[name].append(value)
    env.close()
    return [f"| {name} | {spread(values)} |" for name, values in rows.items()]


def spread(values: list[float], fmt: str = "{:.0f}") -> str:
    """``median [min-max]``."""
    median, low, high = (
        fmt.format(v) for v in (statistics.median(values), min(values), max(values))
    )
    return f"{median} [{low}-{high}]"


def bench_suite(suite: str, rounds: int, calls: int, seed: int) -> list[str]:
    task = SUITE_TASKS[suite]
    variants = _variants(suite, task, seed)
    probe = next(iter(variants.values()))
    probe.reset()
    per_step = {name: _physics_per_step(env) for name, env in variants.items()}
    names = list(variants)
    visited_of = "paper new" if "paper new" in variants else None
    timed = ("mj_step", "mj_step visited", "floor", *variants)
    times: dict[str, list[float]] = {name: [] for name in timed}
    ratios: dict[str, list[float]] = {name: [] for name in times}
    visited_ratios: dict[str, list[float]] = {name: [] for name in times}
    for round_ in range(rounds):
        bare = time_bare_step(probe.base_env)
        times["mj_step"].append(bare * 1e6)
        ratios["mj_step"].append(1.0)
        visited = None
        if visited_of is not None:
            visited = time_visited_step(variants[visited_of], calls, seed + round_)
            times["mj_step visited"].append(visited * 1e6)
            ratios["mj_step visited"].append(visited / bare)
            visited_ratios["mj_step visited"].append(1.0)
        order = names[round_ % len(names) :] + names[: round_ % len(names)]
        for name in order:
            seconds, steps = time_calls(variants[name], calls, seed + round_)
            times[name].append(seconds / steps * 1e6)
            ratios[name].append(seconds / steps / (bare * per_step[name]))
            if name == visited_of:
                visited_ratios[name].append(seconds / steps / visited)
        last = variants[names[-1]]  # on Metaworld a fast one: its success check
        last.reset()
        floor = time_floor(suite, last.base_env)
        if floor is not None:
            times["floor"].append(floor * 1e6)
            per_step["floor"] = per_step[names[0]] if suite == "robosuite" else 1
            ratios["floor"].append(floor / (bare * per_step["floor"]))
    rows = [f"| {suite} {task} | `{name}` | {per_step.get(name, 1)} | {spread(times[name])} | "
            f"{spread(ratios[name], '{:.2f}')}x | "
            f"{spread(visited_ratios[name], '{:.2f}') + 'x' if visited_ratios[name] else '-'} |"
            for name in times if times[name]]  # fmt: skip
    for env in variants.values():
        env.close()
    return rows


def run_check(calls: int, tasks: tuple[str, ...]) -> bool:
    from torchrl_raps.training.exactness import compare_fast_step

    print("| task | calls | low-level steps | successful steps | mismatches | seconds |")
    print("|---|---|---|---|---|---|")
    agree = True
    for task in tasks:
        start = time.perf_counter()
        result = compare_fast_step(task, calls)
        mismatches = result["mismatches"]
        agree = agree and not mismatches
        print(f"| {task} | {calls} | {result['low_level_steps']} | {result['successes']} | "
              f"{len(mismatches)} | {time.perf_counter() - start:.0f} |", flush=True)  # fmt: skip
        for line in mismatches[:10]:
            print(f"    {line}")
    return agree


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", choices=list(SUITE_TASKS), action="append")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=5, help="primitive calls per variant a round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check", action="store_true", help="the exactness comparison instead")
    parser.add_argument(
        "--breakdown", action="store_true", help="where a Metaworld paper step's time goes"
    )
    parser.add_argument("--check_calls", type=int, default=200)
    parser.add_argument("--check_task", action="append", help="default: the five paper tasks")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.check:
        tasks = tuple(args.check_task or CHECK_TASKS)
        raise SystemExit(0 if run_check(args.check_calls, tasks) else 1)
    if args.breakdown:
        print("| replayed through | us per low-level step |\n|---|---|")
        print("\n".join(breakdown(args.rounds, args.calls, args.seed)))
        return
    print(f"{args.rounds} interleaved rounds of {args.calls} random primitive calls per variant; "
          "us per low-level step, median [min-max]; ratio to the round's bare physics")  # fmt: skip
    print("| suite | path | physics steps per low-level step | us per low-level step | ratio | "
          "ratio to `mj_step visited` |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for suite in args.suite or list(SUITE_TASKS):
        for row in bench_suite(suite, args.rounds, args.calls, args.seed):
            print(row, flush=True)


if __name__ == "__main__":
    main()
