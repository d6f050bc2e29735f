"""The held grip command lives in the TensorDict ("grip_command"), like StepCounter's step_count."""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_raps.envs import ToyRobotEnv
from torchrl_raps.primitives import full_library
from torchrl_raps.transforms import GRIP_COMMAND_KEY, PrimitiveTransform

from _helpers import Script, toy_raps


def test_grasp_sets_the_entry_and_the_next_move_keeps_it():
    run = Script(toy_raps())
    assert run.td[GRIP_COMMAND_KEY].tolist() == [-1.0]  # open at reset
    grasp = run("grasp", 1.0)
    assert grasp[GRIP_COMMAND_KEY].tolist() == [1.0]
    lift = run("lift", 0.05)
    assert lift[GRIP_COMMAND_KEY].tolist() == [1.0]
    assert lift["robot", "gripper"].item() == pytest.approx(
        grasp["robot", "gripper"].item(), abs=0.02
    )
    assert run("release", 1.0)[GRIP_COMMAND_KEY].tolist() == [-1.0]
    assert not hasattr(run.env.transform, "_grip")  # no state on the transform object


def test_the_grip_is_read_from_the_step_input():
    env = toy_raps()
    td = env.reset()
    td[GRIP_COMMAND_KEY] = torch.ones(1)  # as if a grasp came before
    td["action"] = env.transform.library.encode("lift", 0.05)
    assert env.transform.inv(td.clone())["action"][-1].item() == 1.0
    out = env.step(td)["next"]
    assert out[GRIP_COMMAND_KEY].tolist() == [1.0] and out["robot", "gripper"].item() < 0.1
    # a step input without the entry counts as open
    td = env.reset().exclude(GRIP_COMMAND_KEY)
    td["action"] = env.transform.library.encode("lift", 0.05)
    assert env.transform.inv(td.clone())["action"][-1].item() == -1.0


def test_declared_in_the_observation_and_state_specs():
    env = toy_raps()
    for spec in (env.observation_spec[GRIP_COMMAND_KEY], env.full_state_spec[GRIP_COMMAND_KEY]):
        assert spec.shape == (1,) and spec.dtype == torch.float32
        assert spec.space.low.item() == -1.0 and spec.space.high.item() == 1.0
    check_env_specs(env)
    generic = TransformedEnv(
        ToyRobotEnv("lift"), Compose(StepCounter(), PrimitiveTransform(full_library()))
    )
    check_env_specs(generic)


def _grasp_both_then_reset_the_first(env, lib):
    td = env.reset()
    td["action"] = torch.stack([lib.encode("grasp", 1.0)] * 2)
    td = step_mdp(env.step(td))
    assert td[GRIP_COMMAND_KEY].squeeze(-1).tolist() == [1.0, 1.0]
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    assert td[GRIP_COMMAND_KEY].squeeze(-1).tolist() == [-1.0, 1.0]
    td["action"] = torch.stack([lib.encode("lift", 0.05)] * 2)
    out = env.step(td)["next"]
    assert out[GRIP_COMMAND_KEY].squeeze(-1).tolist() == [-1.0, 1.0]
    opening = out["robot", "gripper"].squeeze(-1)
    assert opening[0] > 0.9 and opening[1] < 0.1  # the reset env lifts open, the other holds


def test_partial_reset_of_a_serial_env_of_raps_envs_resets_only_that_entry():
    env = SerialEnv(2, toy_raps)
    _grasp_both_then_reset_the_first(env, full_library())
    env.close()


def test_partial_reset_of_a_transform_on_a_serial_env_resets_only_that_entry():
    robots = SerialEnv(2, functools.partial(ToyRobotEnv, "lift", randomize=False))
    env = TransformedEnv(robots, PrimitiveTransform(full_library()))
    _grasp_both_then_reset_the_first(env, env.transform.library)
    env.close()


def test_replay_buffer_carries_the_entry():
    env = toy_raps()
    lib = env.transform.library
    td = env.reset()
    steps = []
    for name, args in [("grasp", (1.0,)), ("lift", (0.05,)), ("release", (1.0,))]:
        td["action"] = lib.encode(name, *args)
        stepped = env.step(td)
        steps.append(stepped.clone())
        td = step_mdp(stepped)
    rb = ReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(torch.stack(steps))
    data = rb[:]
    assert data[GRIP_COMMAND_KEY].squeeze(-1).tolist() == [-1.0, 1.0, 1.0]
    assert data["next", GRIP_COMMAND_KEY].squeeze(-1).tolist() == [1.0, 1.0, -1.0]
