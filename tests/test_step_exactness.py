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


# ---------------------------------------------------------------- the per-step Python's fast forms
# The robot env, the controller and the driver use Python floats, shared results and cached views
# on the per-step path; these tests hold each to the numpy form it replaced.


def _numpy_controller_action(spec, state, phase, grip_command, position_gain, rotation_gain):
    """The controller as it was on numpy (commit c6eeea4), the reference for the float form."""
    from torchrl_raps.primitives.quaternion import (
        quat_conjugate,
        quat_multiply,
        quat_to_rotation_vector,
    )

    def fit(command):
        largest = np.abs(command).max()
        return command / largest if largest > 1.0 else command

    action = np.zeros(spec.action_dim)
    if phase.position is not None:
        gain = spec.position_gain if position_gain is None else position_gain
        action[:3] = fit(gain * (phase.position - state.ee_pos) / spec.metres_per_unit)
    if spec.has_rotation and phase.orientation is not None:
        gain = spec.rotation_gain if rotation_gain is None else rotation_gain
        error = quat_to_rotation_vector(
            quat_multiply(phase.orientation, quat_conjugate(state.ee_quat))
        )
        action[3:6] = fit(gain * error / spec.radians_per_unit)
    action[-1] = grip_command
    return action


@pytest.mark.parametrize("has_rotation", [False, True])
def test_controller_action_is_the_numpy_formula_bit_for_bit(has_rotation):
    from torchrl_raps.contract import RobotSpec, RobotState
    from torchrl_raps.primitives import controller_action
    from torchrl_raps.primitives.primitive import Phase

    rng = np.random.default_rng(0)
    spec = RobotSpec(
        metres_per_unit=0.01,
        radians_per_unit=0.05,
        has_rotation=has_rotation,
        position_gain=0.7,
        rotation_gain=0.9,
        control_period=0.01,
    )
    scaled = 0
    for i in range(500):
        # errors from sub-millimetre (unscaled commands) to decimetres (scaled into the box)
        size = 10.0 ** rng.uniform(-5, -0.5)
        quat = rng.normal(size=4)
        state = RobotState(rng.normal(size=3), quat / np.linalg.norm(quat), float(rng.uniform()))
        target = rng.normal(size=4)
        phase = Phase(
            1.0,
            None if i % 7 == 0 else state.ee_pos + size * rng.normal(size=3),
            None if i % 5 == 0 else target / np.linalg.norm(target),
            None,
            ("position",),
        )
        gains = (None, None) if i % 2 else (float(rng.uniform(0.1, 2)), float(rng.uniform(0.1, 2)))
        grip = float(rng.uniform(-1, 1))
        fast = controller_action(spec, state, phase, grip, *gains)
        reference = _numpy_controller_action(spec, state, phase, grip, *gains)
        assert fast.dtype == reference.dtype == np.float64
        assert fast.tobytes() == reference.tobytes(), (i, fast, reference)
        scaled += int(np.abs(fast[:3]).max() == 1.0)
    assert 50 < scaled < 450, "both the scaled and the unscaled branch must be exercised"


def test_step_low_level_gives_the_simulator_the_clipped_action():
    """An action in [-1, 1] reaches ``_sim_apply`` as it is, any other as ``np.clip`` makes it;
    the results are the shared ones only where their values are the step's."""
    from torchrl_raps.envs.toy import ToyRobotEnv

    robot = ToyRobotEnv("lift", seed=0, has_rotation=False, max_episode_steps=3)
    robot.reset()
    applied = []
    apply = robot._sim_apply
    robot.__dict__["_sim_apply"] = lambda action: (applied.append(action), apply(action))
    inside = np.array([0.5, -1.0, 1.0, 0.0])
    outside = np.array([1.5, -3.0, 0.25, np.inf])
    low_precision = np.array([0.5, 2.0, 0.0, -0.5], dtype=np.float32)
    results = [robot.step_low_level(a) for a in (inside, outside, low_precision)]
    assert applied[0] is inside
    for given, expected in zip(applied[1:], (outside, low_precision)):
        reference = np.clip(expected, -1.0, 1.0)
        assert given.dtype == reference.dtype and given.tobytes() == reference.tobytes()
    assert [(r.reward, r.success, r.terminated, r.truncated) for r in results] == [
        (0.0, False, False, False),
        (0.0, False, False, False),
        (0.0, False, False, True),
    ]
    assert type(results[0].reward) is float and results[2].done
    robot.close()
