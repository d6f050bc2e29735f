"""Record every low-level step of seeded random primitive calls, to compare two checkouts.

For each (suite, task, semantics) it runs ``--calls`` uniformly random flat RAPS actions from a
seeded reset (resetting when an episode ends) and records, per call: every raw action the
simulator was given (``_sim_apply``'s argument), every low-level result (reward, success,
terminated, truncated), the call's outputs (observation, robot keys, reward, done flags,
``low_level_steps``) and the final ``qpos``/``qvel``. ``--out`` saves them to an ``.npz``;
``--compare A B`` says whether two recordings are bit-identical, and where they differ first.

This checks a speed change of the per-step Python (robot env, controller, rollout, driver)
against the code before it, which ``step_cost.py --check`` cannot (its two paths share that code):

    PYTHONPATH=../reference python benchmarks/trajectory_record.py --out /tmp/before.npz
    PYTHONPATH=$PWD python benchmarks/trajectory_record.py --out /tmp/after.npz
    python benchmarks/trajectory_record.py --compare /tmp/before.npz /tmp/after.npz
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch

#: (suite, task, semantics) recorded by default: the toy's tuned path has tolerance and stall
#: exits, the paper paths have fixed horizons; Kitchen has the 6-DoF controller.
CASES = (
    ("toy", "lift", "tuned"),
    ("toy", "lift", "paper"),
    ("metaworld", "drawer-open", "paper"),
    ("metaworld", "drawer-open", "tuned"),
    ("kitchen", "microwave", "paper"),
)


def record(suite: str, task: str, semantics: str, calls: int, seed: int = 0) -> dict:
    """Name -> array of everything one case's calls did (see the module docstring)."""
    from torchrl_raps.envs import make_env, primitive_transform_of

    env = make_env(suite, task, seed=seed, semantics=semantics)
    robot = env.base_env
    actions, results = [], []
    apply, step_low_level = robot._sim_apply, robot.step_low_level

    def recording_apply(action):
        actions.append(np.array(action, dtype=np.float64, copy=True))
        return apply(action)

    def recording_step(action):
        result = step_low_level(action)
        results.append(
            (result.reward, result.success, result.terminated, result.truncated, result.done)
        )
        return result

    robot.__dict__["_sim_apply"] = recording_apply
    robot.__dict__["step_low_level"] = recording_step
    flat_dim = primitive_transform_of(env).library.flat_dim
    rng = np.random.default_rng(seed)
    env.set_seed(seed)
    td = env.reset()
    out: dict[str, list] = {"qpos": [], "qvel": [], "steps_per_call": []}
    for _ in range(calls):
        td["action"] = torch.as_tensor(rng.uniform(-1, 1, flat_dim), dtype=torch.float32)
        td = env.step(td)["next"]
        for key, value in td.items(True, True):
            name = "out/" + "/".join((key,) if isinstance(key, str) else key)
            out.setdefault(name, []).append(value.numpy().copy())
        out["qpos"].append(robot.data.qpos.copy())
        out["qvel"].append(robot.data.qvel.copy())
        out["steps_per_call"].append(len(actions))
        if td["done"].item():
            td = env.reset()
    env.close()
    arrays = {name: np.stack(values) for name, values in out.items()}
    arrays["actions"] = np.stack(actions)
    arrays["results"] = np.array(results, dtype=np.float64)
    return arrays


def compare(a: dict, b: dict) -> list[str]:
    """Where two recordings differ (``[]``: bit-identical, the same keys, shapes and dtypes)."""
    problems = [f"only in one: {sorted(set(a) ^ set(b))}"] if set(a) != set(b) else []
    for name in sorted(set(a) & set(b)):
        x, y = a[name], b[name]
        if x.shape != y.shape or x.dtype != y.dtype:
            problems.append(f"{name}: {x.shape} {x.dtype} vs {y.shape} {y.dtype}")
        elif not np.array_equal(x.view(np.uint8), y.view(np.uint8)):
            first = np.argwhere(x != y)[:1].tolist()
            problems.append(f"{name}: differs first at {first}")
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", help="save the recording here (.npz)")
    parser.add_argument("--calls", type=int, default=50)
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.compare:
        a, b = (dict(np.load(path)) for path in args.compare)
        problems = compare(a, b)
        print("\n".join(problems) or f"bit-identical: {len(a)} arrays")
        raise SystemExit(1 if problems else 0)
    arrays = {}
    for suite, task, semantics in CASES:
        case = record(suite, task, semantics, args.calls)
        print(f"{suite} {task} {semantics}: {len(case['actions'])} low-level steps")
        arrays.update({f"{suite}/{task}/{semantics}/{k}": v for k, v in case.items()})
    np.savez(args.out, **arrays)


if __name__ == "__main__":
    main()
