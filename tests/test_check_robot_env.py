"""check_robot_env: our envs pass, a user's env passes, and each broken contract is named."""

from __future__ import annotations

import numpy as np
import pytest

import torchrl_raps
from torchrl_raps.envs import ToyRobotEnv, check_robot_env

from _point_robot import PointRobot


def test_the_top_level_name_checks_an_env():
    torchrl_raps.check_robot_env(PointRobot())
    with pytest.raises(ValueError, match=r"PointRobot does not meet .*\n  - grip:"):
        torchrl_raps.check_robot_env(PointRobot("grip_opens"))


@pytest.mark.parametrize("has_rotation", [True, False])
def test_toy_robot_passes(has_rotation):
    check_robot_env(ToyRobotEnv("lift", has_rotation=has_rotation))


@pytest.mark.parametrize("has_rotation", [True, False])
def test_a_users_own_env_passes(has_rotation):
    check_robot_env(PointRobot(has_rotation=has_rotation))


@pytest.mark.parametrize(
    "flaw, match",
    [
        ("no_gripper_key", r"observation spec: \('robot', 'gripper'\) \(1,\) is missing"),
        ("quat_xyzw", r"rotation: drz=\+1 .* Is ee_quat in wxyz order"),
        ("quat_unnormalised", r"must be a unit quaternion \(wxyz\).* of norm 2\.0000"),
        (
            "grip_opens",
            r"grip: after \d+ steps of grip=-1 \(open\) the gripper reads .* flip its sign",
        ),
        ("gripper_percent", r"must be the opening in \[0, 1\] .* got 100"),
        ("slow", r"motion: dx=\+1 .* it moved \+0\.001 m per step"),
        ("dx_moves_y", r"motion: dx=\+1 .* it moved \+0 m per step"),
        (
            "no_control_period",
            r"robot_spec.control_period: expected the simulated seconds .* got None",
        ),
        (
            "wrong_action_dim",
            r"action: the raw action 'action' has shape \(7,\), but the RobotSpec",
        ),
    ],
)
def test_each_broken_contract_is_named(flaw, match):
    with pytest.raises(ValueError, match=match) as info:
        check_robot_env(PointRobot(flaw))
    message = str(info.value)
    assert message.startswith("PointRobot does not meet the robot contract")
    assert "RobotStateTransform" in message  # says how to provide what is missing


def test_every_failure_is_listed_at_once():
    with pytest.raises(ValueError, match=r"\(2 failed checks\)") as info:
        check_robot_env(PointRobot("slow", "grip_opens"))
    assert "motion:" in str(info.value) and "grip:" in str(info.value)


def test_a_spec_passed_in_stands_for_a_missing_attribute():
    env = PointRobot()
    spec = env.robot_spec
    del env.robot_spec
    with pytest.raises(ValueError, match="robot_spec: expected a RobotSpec"):
        check_robot_env(env)
    check_robot_env(env, robot_spec=spec)


def test_batched_env_is_refused_with_a_hint():
    from torchrl.envs import SerialEnv

    env = SerialEnv(2, PointRobot)
    with pytest.raises(ValueError, match="one unbatched env"):
        check_robot_env(env)
    env.close(raise_if_closed=False)


# ---------------------------------------------------------------- the real suites
@pytest.mark.slow
def test_metaworld_passes():
    pytest.importorskip("metaworld")
    from torchrl_raps.envs.metaworld import MetaworldRobotEnv

    env = MetaworldRobotEnv("reach", seed=0)
    check_robot_env(env)
    env.close()


@pytest.mark.slow
def test_kitchen_passes():
    pytest.importorskip("gymnasium_robotics")
    from torchrl_raps.envs.kitchen import KitchenRobotEnv

    env = KitchenRobotEnv("microwave")
    check_robot_env(env)
    env.close()


def _kitchen_reach(env, target: np.ndarray, grip: float, steps: int = 150) -> None:
    for _ in range(steps):
        state = env.robot_state()
        action = np.zeros(7)
        action[:3] = np.clip((target - state.ee_pos) / 0.02 * 0.8, -1.0, 1.0)
        action[6] = grip
        env.step_low_level(action)


@pytest.mark.slow
def test_kitchen_gripper_reads_the_finger_gap_on_a_burner_knob():
    """The reading is the finger gap over its range, (q1 + q2) / 0.08: closed on the knob's
    2.8 cm handle it reads ~0.4; wedged open against the knob's 10 cm dial it reads ~0.76 (the
    fingers really are 6 cm apart there, one pushed past its 4 cm joint limit)."""
    pytest.importorskip("gymnasium_robotics")
    from torchrl_raps.envs.kitchen import KitchenRobotEnv

    env = KitchenRobotEnv("top-left-burner")
    env.reset()
    knob = env.data.xpos[env.model.body("knob 4").id].copy()
    readings = {}
    for depth in (0.60, 0.62):  # hand y: the handle between the fingers / fingertips on the dial
        env.reset()
        target = np.array([knob[0], depth, knob[2]])
        _kitchen_reach(env, target - [0.0, 0.1, 0.0], -1.0)
        _kitchen_reach(env, target, -1.0)
        for _ in range(25):
            env.step_low_level(np.array([0, 0, 0, 0, 0, 0, 1.0]))
        fingers = env.data.qpos[7:9].copy()
        reading = env.robot_state().gripper
        assert reading == pytest.approx(fingers.sum() / 0.08, abs=1e-6)
        readings[depth] = reading
        # GRIP_HOLD's command 1 - 2 * opening keeps the fingers where they are
        hold = 1.0 - 2.0 * reading
        for _ in range(25):
            env.step_low_level(np.array([0, 0, 0, 0, 0, 0, hold]))
        assert env.robot_state().gripper == pytest.approx(reading, abs=0.06)
    assert 0.3 < readings[0.60] < 0.5  # closed on the handle: a grasp, far from open
    assert readings[0.62] > 0.7  # the fingers cannot close: the reading says so
    env.close()
