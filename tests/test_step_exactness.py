"""Metaworld's fast step is Metaworld's own step, bit for bit (issue 17).

The fast step (``MetaworldRobotEnv(fast_step=True)``, the default on the tasks of
``SUCCESS_CHECKS``) skips Metaworld's per-step observation and dense reward. These tests hold it
to the old path (``fast_step=False``: ``SawyerXYZEnv.step`` at every low-level step): the success
checks against ``evaluate_state`` along expert episodes that succeed, raw-action episodes output
by output, and random primitive calls state by state. ``benchmarks/step_cost.py --check`` runs
the primitive comparison on 200 calls per task.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("metaworld")

from torchrl_raps.envs.metaworld import MetaworldRobotEnv  # noqa: E402
from torchrl_raps.envs.metaworld_fast import SUCCESS_CHECKS  # noqa: E402
from torchrl_raps.training.exactness import COMPARED_DATA, compare_fast_step  # noqa: E402

TASKS = ("drawer-open", "drawer-close", "sweep-into", "assembly", "peg-unplug-side")


def _expert(task: str):
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[f"{task}-v3"]()


@pytest.mark.parametrize("task", TASKS)
def test_success_check_is_evaluate_states_success(task):
    """Along an expert episode that succeeds, the check says what ``evaluate_state`` says."""
    robot = MetaworldRobotEnv(task, seed=0, fast_step=False)
    robot.reset()
    sim, policy = robot.sim, _expert(task)
    check = SUCCESS_CHECKS[task](sim)
    obs = robot._last.obs
    flags = []
    for _ in range(150):
        obs, _, _, _, info = sim.step(np.clip(policy.get_action(obs), -1.0, 1.0))
        flags.append(info["success"] > 0.0)
        assert check() == flags[-1]
    robot.close()
    assert any(flags), "the expert never succeeded: the check's True branch went untested"
    assert not flags[0], "successful from the first step: the check's False branch went untested"


@pytest.mark.parametrize("task", ["drawer-open", "assembly"])
def test_raw_action_episode_is_identical(task):
    """Native control, every step an outer step (the raw baseline): the same outputs each step."""
    robots = [MetaworldRobotEnv(task, seed=0, fast_step=fast) for fast in (False, True)]
    assert [robot.fast_step for robot in robots] == [False, True]
    tds = [robot.reset() for robot in robots]
    policy, successes = _expert(task), 0
    for _ in range(120):
        action = torch.as_tensor(np.clip(policy.get_action(tds[0]["observation"].numpy()), -1, 1))
        for i, robot in enumerate(robots):
            tds[i] = robot.step(tds[i].set("action", action.float()))["next"]
        for key in tds[0].keys(True, True):
            assert torch.equal(tds[0][key], tds[1][key]), key
        successes += int(tds[0]["success"].item())
    for name in COMPARED_DATA:
        assert np.array_equal(getattr(robots[0].data, name), getattr(robots[1].data, name)), name
    assert successes > 0
    for robot in robots:
        robot.close()


def test_primitive_calls_are_identical():
    """Random primitive calls on the paper path (the default job's task): outputs, every
    low-level result and the final simulator state agree bit for bit."""
    result = compare_fast_step("drawer-open", calls=4)
    assert result["mismatches"] == []
    assert result["low_level_steps"] > 4 * 100  # primitives of hundreds of physics steps


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_primitive_calls_are_identical_on_every_paper_task(task):
    result = compare_fast_step(task, calls=10, action_seed=1)
    assert result["mismatches"] == []


def test_fast_step_is_the_default_where_it_is_exact():
    assert MetaworldRobotEnv("drawer-open", seed=0).fast_step
    assert not MetaworldRobotEnv("drawer-open", seed=0, fast_step=False).fast_step
    # no success check for this task: Metaworld's own step
    assert not MetaworldRobotEnv("reach", seed=0).fast_step


def test_compare_fast_step_reports_a_difference():
    """The comparison is not vacuous: a success check that lies shows up as mismatches."""
    original = SUCCESS_CHECKS["drawer-close"]
    SUCCESS_CHECKS["drawer-close"] = lambda sim: lambda: True
    try:
        result = compare_fast_step("drawer-close", calls=1)
    finally:
        SUCCESS_CHECKS["drawer-close"] = original
    assert any("success" in line or "reward" in line for line in result["mismatches"])
