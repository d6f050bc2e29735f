"""SubtaskReward: each subtask paid once, from the state an outer step ends in (as in Kitchen)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_raps.transforms import SubtaskReward


class _Flags(EnvBase):
    """Reports as achieved the subtasks its action marks (> 0.5); pays 7 a step of its own."""

    def __init__(self, n: int = 3):
        super().__init__(batch_size=torch.Size([]))
        self.n = n
        self.observation_spec = Composite(subtasks_achieved=Binary(n=n, dtype=torch.bool))
        self.action_spec = Bounded(0.0, 1.0, (n,))
        self.reward_spec = Unbounded((1,))

    def _reset(self, tensordict=None):
        return TensorDict({"subtasks_achieved": torch.zeros(self.n, dtype=torch.bool)}, [])

    def _step(self, tensordict):
        achieved = tensordict["action"] > 0.5
        return TensorDict(
            {
                "subtasks_achieved": achieved,
                "reward": torch.tensor([7.0]),
                "done": torch.tensor([False]),
                "terminated": torch.tensor([False]),
            },
            [],
        )

    def _set_seed(self, seed):
        return seed


def _step(env, td, marks):
    td["action"] = torch.tensor(marks, dtype=torch.float32)
    out = env.step(td)
    return out["next", "reward"].item(), step_mdp(out)


def test_each_subtask_is_paid_once_at_the_state_the_step_ends_in():
    env = TransformedEnv(_Flags(), SubtaskReward(3))
    check_env_specs(env)
    td = env.reset()
    assert td["subtasks_completed"].tolist() == [False, False, False]
    rewards = []
    for marks in ([1, 0, 0], [1, 0, 0], [0, 0, 0], [1, 1, 0], [1, 1, 1]):
        reward, td = _step(env, td, marks)
        rewards.append(reward)
    # the env's own 7 is replaced; a subtask undone and redone is not paid again
    assert rewards == [1.0, 0.0, 0.0, 1.0, 1.0]
    assert td["subtasks_completed"].tolist() == [True, True, True]
    td = env.reset()
    assert _step(env, td, [1, 1, 0])[0] == 2.0  # a new episode pays again


def test_bad_flags_name_the_expected_shape():
    env = TransformedEnv(_Flags(2), SubtaskReward(3))
    td = env.reset()
    td["action"] = torch.ones(2)
    with pytest.raises(ValueError, match=r"subtasks_achieved.*\(3,\)"):
        env.step(td)
    with pytest.raises(ValueError, match="positive int"):
        SubtaskReward(0)
