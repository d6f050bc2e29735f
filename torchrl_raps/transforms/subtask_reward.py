"""``SubtaskReward``: a multitask reward read where each outer step ends, paid once a subtask."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Composite
from torchrl.envs.transforms import Transform

__all__ = ["SubtaskReward"]


class SubtaskReward(Transform):
    """Pays +1 for each subtask achieved in the state an outer step ends in, once per episode.

    The authors' Kitchen multitask (``REMOVE_TASKS_WHEN_COMPLETE`` in
    ``d4rl/kitchen/kitchen_envs.py``) computes the reward once per env step, from the state the
    primitive ended in, and removes a subtask once it was rewarded; a subtask achieved only in the
    middle of a primitive earns nothing. Placed after a
    :class:`~torchrl_raps.transforms.PrimitiveTransform` this does the same: it reads the env's
    per-subtask flags of the final state, pays the ones not yet completed, and keeps the completed
    set in the TensorDict (``completed_key``, in the spec, reset per env), so ``step_mdp``, replay
    buffers and partial resets carry it.

    Args:
        num_subtasks: the number of subtasks (the length of the flags).
        achieved_key: the env's bool ``(num_subtasks,)`` entry, True where a subtask is done now.
        completed_key: where the subtasks already rewarded this episode are kept.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("kitchen", "multitask-1", seed=0)  # "paper" semantics: appended
        >>> env.reset()["subtasks_completed"].tolist()
        [False, False, False, False]
    """

    def __init__(
        self,
        num_subtasks: int,
        *,
        achieved_key: NestedKey = "subtasks_achieved",
        completed_key: NestedKey = "subtasks_completed",
    ) -> None:
        if not isinstance(num_subtasks, int) or num_subtasks < 1:
            raise ValueError(f"num_subtasks must be a positive int, got {num_subtasks!r}")
        super().__init__(in_keys=[achieved_key], out_keys=[completed_key])
        self.num_subtasks = num_subtasks
        self.achieved_key = achieved_key
        self.completed_key = completed_key

    def _flags(self, tensordict: TensorDictBase, key: NestedKey, what: str) -> torch.Tensor:
        flags = tensordict.get(key, None)
        expected = tensordict.batch_size + (self.num_subtasks,)
        if flags is None or flags.shape != expected:
            shape = None if flags is None else tuple(flags.shape)
            raise ValueError(
                f"SubtaskReward needs {what} {key!r} of shape {tuple(expected)}, got {shape}"
            )
        return flags.bool()

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        achieved = self._flags(next_tensordict, self.achieved_key, "the env's flags")
        completed = self._flags(tensordict, self.completed_key, "the completed subtasks")
        new = achieved & ~completed
        reward_key = self.parent.reward_key
        reward = new.sum(-1, keepdim=True).to(next_tensordict.get(reward_key).dtype)
        next_tensordict.set(reward_key, reward)
        next_tensordict.set(self.completed_key, completed | new)
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        fresh = torch.zeros(
            batch + (self.num_subtasks,), dtype=torch.bool, device=tensordict_reset.device
        )
        reset = None if tensordict is None else tensordict.get("_reset", None)
        previous = None if tensordict is None else tensordict.get(self.completed_key, None)
        if reset is not None and previous is not None and batch.numel() > 1:
            keep = ~reset.reshape(batch + (-1,)).any(-1)
            fresh[keep] = previous.bool()[keep]
        tensordict_reset.set(self.completed_key, fresh)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape + (self.num_subtasks,)
        observation_spec[self.completed_key] = Binary(
            n=self.num_subtasks, shape=shape, dtype=torch.bool, device=observation_spec.device
        )
        return observation_spec
