"""Exactness of the Metaworld fast step: the same random primitive calls on Metaworld's own step
and on :class:`~torchrl_raps.envs.metaworld_fast.FastMetaworldStep`, compared bit for bit.

Harness tooling (used by ``tests/test_step_exactness.py`` and ``benchmarks/step_cost.py --check``):
it assembles RAPS envs with :func:`~torchrl_raps.envs.make_env`, which a suite adapter must not.
"""

from __future__ import annotations

import numpy as np
import torch

from torchrl_raps.envs import make_env, primitive_transform_of

__all__ = ["COMPARED_DATA", "compare_fast_step"]


#: What :func:`compare_fast_step` compares after every call: the simulator state (and its derived
#: poses), bit for bit. Not compared: ``cacc``/``cfrc_*`` (``mj_rnePostConstraint``'s outputs,
#: which the fast step does not compute and nothing reads) and the goal sites Metaworld writes by
#: hand (overwritten by the next ``mj_forward`` in both paths).
COMPARED_DATA = (
    "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "mocap_pos", "mocap_quat", "time", "xpos",
    "xquat", "site_xpos", "qacc",
)  # fmt: skip


def _recorded(robot) -> list:
    """Record every ``step_low_level`` result of ``robot`` (the list they are appended to)."""
    results, step = [], robot.step_low_level

    def recording(action):
        result = step(action)
        results.append(result)
        return result

    robot.step_low_level = recording
    return results


def compare_fast_step(
    task: str, calls: int = 200, *, seed: int = 0, semantics: str = "paper", action_seed: int = 0
) -> dict:
    """Run the same random primitive calls on Metaworld's own step and on the fast one, and list
    every difference.

    Two RAPS envs of ``task`` (``fast_step=False`` and ``True``, the same seed) take the same
    uniformly random flat actions, one episode after another. After every call the outputs
    (observation, robot keys, reward, success, done flags, low-level steps), every low-level
    step's result (reward, success, terminated, truncated), the :data:`COMPARED_DATA` of their
    ``MjData``, Metaworld's ``_prev_obs`` and ``curr_path_length`` must be equal bit for bit.

    Returns:
        ``{"calls", "low_level_steps", "successes", "mismatches"}``, ``mismatches`` a list of
        ``"call i: what"`` strings (empty: the paths agree).
    """
    envs = [
        make_env("metaworld", task, seed=seed, semantics=semantics, fast_step=fast)
        for fast in (False, True)
    ]
    robots = [env.base_env for env in envs]
    if not robots[1].fast_step:
        raise ValueError(f"task {task!r} has no fast step (see SUCCESS_CHECKS)")
    records = [_recorded(robot) for robot in robots]
    flat_dim = primitive_transform_of(envs[0]).library.flat_dim
    rng = np.random.default_rng(action_seed)
    tds = [env.reset() for env in envs]
    mismatches, steps, successes = [], 0, 0
    for call in range(calls):
        action = torch.as_tensor(rng.uniform(-1, 1, flat_dim), dtype=torch.float32)
        for i, env in enumerate(envs):
            tds[i]["action"] = action.clone()
            tds[i] = env.step(tds[i])["next"]
        old, new = tds
        where = f"call {call}"
        mismatches += [
            f"{where}: {key}" for key in old.keys(True, True) if not torch.equal(old[key], new[key])
        ]
        if records[0] != records[1]:
            mismatches.append(f"{where}: low-level results")
        steps += len(records[0])
        successes += sum(result.success for result in records[0])
        for record in records:
            record.clear()
        data = [robot.data for robot in robots]
        mismatches += [
            f"{where}: data.{name}"
            for name in COMPARED_DATA
            if np.asarray(getattr(data[0], name)).tobytes()
            != np.asarray(getattr(data[1], name)).tobytes()
        ]
        sims = [robot.sim for robot in robots]
        if sims[0]._prev_obs.tobytes() != sims[1]._prev_obs.tobytes():
            mismatches.append(f"{where}: _prev_obs")
        if sims[0].curr_path_length != sims[1].curr_path_length:
            mismatches.append(f"{where}: curr_path_length")
        if old["done"].item():
            tds = [env.reset() for env in envs]
    for env in envs:
        env.close()
    return {
        "calls": calls,
        "low_level_steps": steps,
        "successes": successes,
        "mismatches": mismatches,
    }
