"""Exploration on the policy side: RAPS' primitive resampling and argument noise (flat layout)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["explore_hybrid"]


def explore_hybrid(
    action: Tensor, num_primitives: int, *, random_prob: float = 0.3, noise: float = 0.3
) -> Tensor:
    """RAPS exploration on flat hybrid actions ``[..., K + A]`` in ``[-1, 1]``.

    With probability ``random_prob`` per action the primitive is replaced by a uniformly random one
    (signed one-hot, the layout of :class:`~torchrl_raps.modules.HybridActionDistribution`); every
    argument gets ``N(0, noise)`` added, clamped to ``[-1, 1]``.

    Examples:
        >>> a = explore_hybrid(torch.tensor([[1.0, -1.0, 0.0, 0.0]]), 2, random_prob=1.0, noise=0.0)
        >>> sorted(a[0, :2].tolist())
        [-1.0, 1.0]
    """
    if not 0.0 <= random_prob <= 1.0 or noise < 0:
        raise ValueError(
            f"random_prob must be in [0, 1] and noise >= 0, got {random_prob}, {noise}"
        )
    scores, args = action[..., :num_primitives], action[..., num_primitives:]
    random_index = torch.randint(num_primitives, scores.shape[:-1], device=action.device)
    random_scores = 2.0 * nn.functional.one_hot(random_index, num_primitives).to(scores.dtype) - 1.0
    replace = torch.rand(scores.shape[:-1] + (1,), device=action.device) < random_prob
    scores = torch.where(replace, random_scores, scores)
    args = (args + noise * torch.randn_like(args)).clamp(-1.0, 1.0)
    return torch.cat([scores, args], -1)
