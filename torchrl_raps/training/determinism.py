"""Reproducibility check: hash a seeded RAPS trajectory, in a fresh process, and compare.

:func:`trajectory` runs ``episodes`` RAPS episodes of ``make_env(suite, task)`` (alone, or in a
``ParallelEnv`` of ``workers`` seeded through ``set_seed``) under a random policy whose flat hybrid
actions come from a numpy generator seeded apart from the env (``policy_seed``), and returns the
arrays that define the trajectory: observations, robot state (``("robot", ...)``), rewards,
low-level-step counts, success and done flags, at every reset and step. :func:`digest` hashes
them; :func:`digest_in_subprocess` does so in a fresh interpreter (what reproducibility means: two
processes, same seed, same bits). ``python -m torchrl_raps.training.determinism RUNS_JSON`` prints
the digests as JSON.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import ParallelEnv

from torchrl_raps.envs import make_env
from torchrl_raps.envs.make import RAPS_HORIZON, RAPS_MULTITASK_HORIZON

__all__ = ["TRAJECTORY_KEYS", "trajectory", "digest", "digest_in_subprocess", "max_drift"]

#: What is hashed, each from the reset and every step of the rollout.
TRAJECTORY_KEYS = {
    "observation": ("next", "observation"),
    "ee_pos": ("next", "robot", "ee_pos"),
    "ee_quat": ("next", "robot", "ee_quat"),
    "gripper": ("next", "robot", "gripper"),
    "reward": ("next", "reward"),
    "low_level_steps": ("next", "low_level_steps"),
    "success": ("next", "success"),
    "done": ("next", "done"),
    "reset_observation": ("observation",),
    "reset_ee_pos": ("robot", "ee_pos"),
    "reset_ee_quat": ("robot", "ee_quat"),
    "reset_gripper": ("robot", "gripper"),
}
PIXEL_KEYS = {"pixels": ("next", "pixels"), "reset_pixels": ("pixels",)}


class _NumpyPolicy:
    """Uniform flat hybrid actions in [-1, 1] from a seeded numpy generator (not the env's)."""

    def __init__(self, action_shape: torch.Size, seed: int) -> None:
        self._shape = tuple(action_shape)
        self._rng = np.random.default_rng(seed)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        action = self._rng.uniform(-1.0, 1.0, self._shape).astype(np.float32)
        td["action"] = torch.from_numpy(action)
        return td


def trajectory(
    suite: str,
    task: str,
    *,
    episodes: int,
    seed: int,
    policy_seed: int = 0,
    workers: int = 0,
    from_pixels: bool = False,
    **make_env_kwargs,
) -> dict[str, np.ndarray]:
    """The arrays of ``episodes`` seeded RAPS episodes (per env of a batch, when ``workers``).

    Args:
        suite, task: as :func:`~torchrl_raps.envs.make_env`.
        episodes: episodes per env.
        seed: the env seed: ``make_env(seed=seed)`` alone; with ``workers``, sub-envs are built
            unseeded and the ``ParallelEnv`` is seeded by ``set_seed(seed)`` (worker ``i`` gets
            TorchRL's ``i``-th seed of the chain).
        policy_seed: seed of the action generator.
        workers: 0: one env; ``n >= 1``: a ``ParallelEnv(n)``.
        from_pixels: render (and hash) ``"pixels"`` too.
        **make_env_kwargs: more arguments of ``make_env`` (the horizon, semantics, ...).
    """
    torch.set_num_threads(1)
    horizon = make_env_kwargs.get("horizon") or (
        RAPS_MULTITASK_HORIZON if task.startswith("multitask") else RAPS_HORIZON
    )
    if workers:
        make = functools.partial(make_env, suite, task, from_pixels=from_pixels, **make_env_kwargs)
        env = ParallelEnv(workers, make, mp_start_method="spawn")
        env.set_seed(seed)
    else:
        env = make_env(suite, task, from_pixels=from_pixels, seed=seed, **make_env_kwargs)
    try:
        policy = _NumpyPolicy(env.action_spec.shape, policy_seed)
        rollout = env.rollout(
            max_steps=horizon * episodes,
            policy=policy,
            break_when_any_done=False,
            auto_cast_to_device=False,
        )
    finally:
        env.close()
    keys = dict(TRAJECTORY_KEYS, **(PIXEL_KEYS if from_pixels else {}))
    # (workers, steps, ...) for a batch, (steps, ...) alone
    return {name: rollout.get(key).numpy().copy() for name, key in keys.items()}


def _hash(array: np.ndarray) -> str:
    array = np.ascontiguousarray(array)
    head = f"{array.dtype.str}{array.shape}".encode()
    return hashlib.sha256(head + array.tobytes()).hexdigest()[:16]


def digest(arrays: dict[str, np.ndarray], workers: int = 0) -> dict[str, str]:
    """One short sha256 per array (dtype and shape included) and ``"all"`` over all of them.

    With ``workers`` (the arrays of a batch, workers first), also ``"worker<i>"``: the hash of
    worker ``i``'s part of every array.
    """
    hashes = {name: _hash(array) for name, array in sorted(arrays.items())}
    hashes["all"] = hashlib.sha256("".join(hashes.values()).encode()).hexdigest()[:16]
    for i in range(workers):
        parts = "".join(_hash(array[i]) for _, array in sorted(arrays.items()))
        hashes[f"worker{i}"] = hashlib.sha256(parts.encode()).hexdigest()[:16]
    return hashes


def max_drift(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, float]:
    """The largest absolute difference of each array of two trajectories (``inf``: other shape)."""
    drift = {}
    for name in sorted(set(a) & set(b)):
        x, y = a[name], b[name]
        if x.shape != y.shape:
            drift[name] = float("inf")
        else:
            drift[name] = float(
                np.abs(x.astype(np.float64) - y.astype(np.float64)).max(initial=0.0)
            )
    return drift


def digest_in_subprocess(runs: list[dict], *, timeout: float | None = None) -> list[dict[str, str]]:
    """:func:`digest` of :func:`trajectory` for each of ``runs``, in one fresh Python process.

    Args:
        runs: keyword arguments of :func:`trajectory` per run (``suite``, ``task``, ``episodes``,
            ``seed``, ...), plus an optional ``save``: write that run's arrays to this ``.npz``
            file (to measure a drift with :func:`max_drift`).
        timeout: seconds before the child is killed.
    """
    command = [sys.executable, "-m", "torchrl_raps.training.determinism", json.dumps(runs)]
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("RL_WARNINGS", "0")
    done = subprocess.run(
        command, capture_output=True, text=True, env=env, timeout=timeout, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(
            f"determinism child failed ({done.returncode}) on {runs}:\n{done.stderr[-4000:]}"
        )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Print the digests of seeded RAPS trajectories (JSON)."
    )
    parser.add_argument("runs", help="a JSON list of trajectory() keyword arguments (and 'save')")
    args = parser.parse_args(argv)
    digests = []
    for run in json.loads(args.runs):
        run = dict(run)
        save = run.pop("save", None)
        arrays = trajectory(**run)
        if save:
            np.savez(save, **arrays)
        digests.append(digest(arrays, run.get("workers", 0)))
    sys.stdout.write(json.dumps(digests) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    os.environ.setdefault("MUJOCO_GL", "egl")
    main()
