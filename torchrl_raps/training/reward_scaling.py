"""Reward scaling by the running std of the discounted return (the authors' PPO, via
``VecNormalize(norm_obs=False)``)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn

__all__ = ["ReturnScaler"]


class ReturnScaler(nn.Module):
    """Divides rewards by the running std of the discounted return, then clips them.

    Per env and step, as stable-baselines3's ``VecNormalize`` (``norm_obs=False``) does for the
    authors' PPO: ``ret = gamma * ret + r``; the running variance of ``ret`` (over every env and
    step seen) is updated; the reward becomes ``clip(r / sqrt(var + eps), -clip, clip)``; ``ret``
    restarts at 0 where the episode ended. The statistics and each env's ``ret`` are buffers, so
    they go into the run's snapshots.

    Args:
        gamma: the discount of the return.
        num_envs: envs stepped side by side (the batch's leading dim; 1 for a ``(T,)`` batch).
        clip: bound of the scaled reward (10, as the authors').
        eps: added to the variance.

    Examples:
        >>> from tensordict import TensorDict
        >>> scaler = ReturnScaler(gamma=0.5, num_envs=1)
        >>> batch = TensorDict({"next": {"reward": torch.tensor([[1.0], [1.0]]),
        ...     "done": torch.tensor([[False], [True]])}}, batch_size=[2])
        >>> [round(r, 2) for r in scaler(batch)["next", "reward"].flatten().tolist()]
        [10.0, 4.0]
        >>> scaler.returns.tolist()  # the episode ended: its return restarts
        [0.0]
    """

    def __init__(self, gamma: float, num_envs: int = 1, clip: float = 10.0, eps: float = 1e-8):
        super().__init__()
        if not 0.0 <= gamma <= 1.0 or num_envs < 1 or clip <= 0:
            raise ValueError(
                f"ReturnScaler needs gamma in [0, 1], num_envs >= 1 and clip > 0, got {gamma}, "
                f"{num_envs}, {clip}"
            )
        self.gamma, self.clip, self.eps = float(gamma), float(clip), float(eps)
        self.register_buffer("returns", torch.zeros(num_envs, dtype=torch.float64))
        # VecNormalize's RunningMeanStd starts at mean 0, var 1, count eps
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def _update(self, values: torch.Tensor) -> None:
        # Chan et al.'s parallel update of the mean and variance, as RunningMeanStd does
        batch_mean, batch_var, n = values.mean(), values.var(unbiased=False), values.numel()
        delta, total = batch_mean - self.mean, self.count + n
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.mean.copy_(self.mean + delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    @torch.no_grad()
    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        """Scale ``batch["next", "reward"]`` in place, step by step; the time dim is the last
        batch dim (``(T,)`` or ``(num_envs, T)``). The unscaled reward is kept as
        ``("next", "reward_unscaled")``."""
        reward = batch.get(("next", "reward"))
        done = batch.get(("next", "done"))
        unbatched = batch.batch_dims == 1
        rewards = (reward.unsqueeze(0) if unbatched else reward).reshape(self.returns.numel(), -1)
        dones = (done.unsqueeze(0) if unbatched else done).reshape(self.returns.numel(), -1)
        scaled = torch.empty_like(rewards)
        for t in range(rewards.shape[1]):
            r = rewards[:, t].double()
            self.returns.mul_(self.gamma).add_(r)
            self._update(self.returns)
            scaled[:, t] = (r / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)
            self.returns.masked_fill_(dones[:, t], 0.0)
        batch.set(("next", "reward_unscaled"), reward.clone())
        batch.set(("next", "reward"), scaled.reshape(reward.shape).to(reward.dtype))
        return batch
