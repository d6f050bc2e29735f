"""The robot contract: one module, the lowest floor, and the transform checks it when appended."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Composite, Unbounded
from torchrl.envs import SerialEnv, TransformedEnv

import torchrl_raps.contract as contract
from torchrl_raps.contract import (
    ROBOT_KEYS,
    RobotSpec,
    RobotState,
    grip_to_opening,
    opening_to_grip,
    robot_key_problems,
    robot_observation_spec,
)
from torchrl_raps.envs import ToyRobotEnv
from torchrl_raps.primitives import GRIP_HOLD, Phase, full_library, metaworld_library
from torchrl_raps.transforms import PrimitiveTransform
from torchrl_raps.transforms.drivers import states_from as _states_from

from _point_robot import PointRobot


def test_robot_env_builds_its_specs_from_the_contract():
    env = ToyRobotEnv("lift")
    assert env.observation_spec["robot"] == robot_observation_spec(env.device)
    assert robot_key_problems(env.observation_spec) == []
    td = env.reset()
    for name, key in ROBOT_KEYS.items():
        assert td[key].shape == contract.ROBOT_KEY_SHAPES[name] and td[key].dtype == torch.float32


def test_robot_key_problems_name_the_missing_and_misshapen_keys():
    spec = Composite(robot=Composite(ee_pos=Unbounded((3,)), ee_quat=Unbounded((3,))))
    problems = robot_key_problems(spec)
    assert problems == [
        "('robot', 'ee_quat') has shape (3,), expected trailing (4,)",
        "('robot', 'gripper') (1,) is missing",
    ]
    batched = robot_observation_spec(shape=(2,))
    assert batched["ee_pos"].shape == (2, 3)
    assert robot_key_problems(Composite(robot=batched, shape=(2,))) == []


def test_the_grip_map_is_linear_and_grip_hold_uses_it():
    assert grip_to_opening(1.0) == 0.0 and grip_to_opening(-1.0) == 1.0  # +1 closes
    assert grip_to_opening(opening_to_grip(0.3)) == pytest.approx(0.3)
    state = RobotState(np.zeros(3), np.array([1.0, 0, 0, 0]), 0.3)
    held = Phase(1.0, np.zeros(3), None, GRIP_HOLD, ("position",))
    linear = RobotSpec(metres_per_unit=0.01)
    assert held.resolve(state, linear).grip == pytest.approx(opening_to_grip(0.3))
    # a robot whose command is not the linear map says which command holds each opening
    servo = RobotSpec(metres_per_unit=0.01, hold_grip=((0.0, 0.04), (1.0, 0.0)))
    assert held.resolve(state, servo).grip == pytest.approx(0.028)


# ---------------------------------------------------------------- checked when appended
def test_missing_robot_keys_are_named_with_how_to_provide_them():
    with pytest.raises(
        ValueError, match=r"\('robot', 'gripper'\) \(1,\) is missing.*RobotStateTransform before it"
    ):
        TransformedEnv(PointRobot("no_gripper_key"), PrimitiveTransform(full_library()))


def test_misshapen_robot_key_is_named():
    class FlatQuat(PointRobot):
        def __init__(self):
            super().__init__()
            spec = self.observation_spec.clone()
            spec["robot", "ee_quat"] = Unbounded((3,), dtype=torch.float32)
            self.observation_spec = spec

    with pytest.raises(
        ValueError, match=r"\('robot', 'ee_quat'\) has shape \(3,\), expected trailing \(4,\)"
    ):
        TransformedEnv(FlatQuat(), PrimitiveTransform(full_library()))


@pytest.mark.slow
def test_batched_env_without_robot_keys_fails_before_its_first_step():
    env = TransformedEnv(
        SerialEnv(2, lambda: PointRobot("no_gripper_key")), PrimitiveTransform(metaworld_library())
    )
    td = env.reset()  # the specs build without side effects; the contract is checked at the step
    td["action"] = torch.stack([metaworld_library().encode("lift", 0.05)] * 2)
    with pytest.raises(ValueError, match=r"\('robot', 'gripper'\) \(1,\) is missing"):
        env.step(td)
    assert [robot.pos.tolist() for robot in env.base_env._envs] == [[0.0, 0.0, 0.2]] * 2
    env.close(raise_if_closed=False)


@pytest.mark.slow
def test_raw_action_size_must_match_the_robot_spec():
    spec = RobotSpec(metres_per_unit=0.01, control_period=0.02)  # 4-D, the env takes 7
    with pytest.raises(
        ValueError, match=r"raw action has 7 entries but its RobotSpec .* describes 4"
    ):
        TransformedEnv(PointRobot(), PrimitiveTransform(metaworld_library(), robot_spec=spec))


def test_a_users_env_that_meets_the_contract_runs_primitives():
    env = TransformedEnv(PointRobot(), PrimitiveTransform(full_library()))
    td = env.reset()
    td["action"] = env.transform.library.encode("lift", 0.05)
    out = env.step(td)["next"]
    assert out["robot", "ee_pos"][2].item() == pytest.approx(0.25, abs=0.005)


def test_states_from_a_tensordict_without_the_robot_keys_names_them():
    td = TensorDict(
        {"robot": {"ee_pos": torch.zeros(3), "ee_quat": torch.tensor([1.0, 0, 0, 0])}}, []
    )
    with pytest.raises(KeyError, match=r"has no \[\('robot', 'gripper'\)\]"):
        _states_from(td)
    td["robot", "gripper"] = torch.ones(1)
    (state,) = _states_from(td)
    assert state.gripper == 1.0 and state.ee_quat[0] == 1.0


# ---------------------------------------------------------------- numeric argument checks
@pytest.mark.parametrize("value", [3, np.int64(3), 1])
def test_positive_int_returns_a_valid_value(value):
    assert contract.positive_int(value, "n") is value


@pytest.mark.parametrize(
    "value, kwargs, message",
    [
        (0, {}, "n must be a positive int, got 0"),
        (True, {}, "n must be a positive int, got True"),
        (2.0, {}, "n must be a positive int, got 2.0"),
        (None, {}, "n must be a positive int, got None"),
        (-1, {"minimum": 0, "optional": True}, "n must be a non-negative int or None, got -1"),
        (7, {"minimum": 8}, "n must be an int >= 8, got 7"),
        ("5", {"expected": "a positive int (outer steps)"}, r"n must be a positive int \(outer"),
    ],
)
def test_positive_int_names_the_argument_and_the_valid_range(value, kwargs, message):
    with pytest.raises(ValueError, match=message):
        contract.positive_int(value, "n", **kwargs)


def test_positive_finite_takes_python_and_numpy_numbers_and_refuses_the_rest():
    assert contract.positive_finite(np.float32(0.5), "x") == 0.5
    assert contract.positive_finite(None, "x", optional=True) is None
    for bad in (0.0, -1, float("inf"), float("nan"), True, np.bool_(True), "1", None):
        with pytest.raises(ValueError, match=r"x must be a finite number > 0, got "):
            contract.positive_finite(bad, "x")
