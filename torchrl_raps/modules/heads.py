"""Policy heads: ``features -> (loc, scale)`` (raw), ``features -> (logits, loc, scale)`` (RAPS)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["GaussianHead", "HybridHead", "TanhNormalHead"]


def _gaussian_params(
    raw_loc, raw_scale, mean_scale: float, min_std: float, std_bias: float, fixed_std: float | None
):
    loc = mean_scale * torch.tanh(raw_loc / mean_scale)
    if fixed_std is not None:  # a constant: no gradient reaches the std outputs
        return loc, torch.full_like(loc, fixed_std)
    scale = F.softplus(raw_scale + std_bias) + min_std
    return loc, scale


def _check_fixed_std(fixed_std: float | None) -> float | None:
    if fixed_std is None:
        return None
    if not (isinstance(fixed_std, (int, float)) and 0 < fixed_std < float("inf")):
        raise ValueError(f"fixed_std must be a finite float > 0 or None, got {fixed_std!r}")
    return float(fixed_std)


class TanhNormalHead(nn.Module):
    """``features -> (loc, scale)`` of a tanh-normal over ``num_args`` values.

    The authors' Dreamer parametrisation: ``loc = mean_scale * tanh(m / mean_scale)``,
    ``scale = softplus(s + std_bias) + min_std`` (pre-tanh; ``std_bias=0`` starts near 0.8).

    Args:
        in_features: size of the features.
        num_args: number of continuous values.
        mean_scale: bound of the pre-tanh mean.
        min_std: lower bound of the pre-tanh std.
        std_bias: added to the raw std before the softplus.
        fixed_std: a constant pre-tanh std instead (no gradient): the authors' Dreamer with
            ``init_std=0``, whose ``softplus(s + log(e^0 - 1)) + 0.1`` is 0.1 for every ``s``.

    Examples:
        >>> loc, scale = TanhNormalHead(8, 3)(torch.zeros(2, 8))
        >>> loc.shape, bool((scale > 0.1).all())
        (torch.Size([2, 3]), True)
    """

    def __init__(
        self,
        in_features: int,
        num_args: int,
        *,
        mean_scale: float = 5.0,
        min_std: float = 0.1,
        std_bias: float = 0.0,
        fixed_std: float | None = None,
    ) -> None:
        super().__init__()
        self.fixed_std = _check_fixed_std(fixed_std)
        self.linear = nn.Linear(in_features, 2 * num_args)
        self.num_args = num_args
        self.mean_scale, self.min_std, self.std_bias = mean_scale, min_std, std_bias

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw_loc, raw_scale = self.linear(features).split([self.num_args, self.num_args], -1)
        return _gaussian_params(
            raw_loc, raw_scale, self.mean_scale, self.min_std, self.std_bias, self.fixed_std
        )


class HybridHead(nn.Module):
    """``features -> (logits, loc, scale)``: ``K`` logits and the tanh-normal of all ``A`` args.

    One linear layer ``[K logits | A means | A stds]`` as in the authors' Dreamer actor (the args do
    not depend on the chosen primitive); ``loc`` and ``scale`` as :class:`TanhNormalHead`.

    Args:
        in_features: size of the features.
        num_primitives: ``K``.
        num_args: ``A``.
        mean_scale, min_std, std_bias, fixed_std: see :class:`TanhNormalHead`.

    Examples:
        >>> logits, loc, scale = HybridHead(8, 4, 6)(torch.zeros(2, 8))
        >>> logits.shape, loc.shape, scale.shape
        (torch.Size([2, 4]), torch.Size([2, 6]), torch.Size([2, 6]))
    """

    def __init__(
        self,
        in_features: int,
        num_primitives: int,
        num_args: int,
        *,
        mean_scale: float = 5.0,
        min_std: float = 0.1,
        std_bias: float = 0.0,
        fixed_std: float | None = None,
    ) -> None:
        super().__init__()
        self.fixed_std = _check_fixed_std(fixed_std)
        self.linear = nn.Linear(in_features, num_primitives + 2 * num_args)
        self.num_primitives, self.num_args = num_primitives, num_args
        self.mean_scale, self.min_std, self.std_bias = mean_scale, min_std, std_bias

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logits, raw_loc, raw_scale = self.linear(features).split(
            [self.num_primitives, self.num_args, self.num_args], -1
        )
        loc, scale = _gaussian_params(
            raw_loc, raw_scale, self.mean_scale, self.min_std, self.std_bias, self.fixed_std
        )
        return logits, loc, scale


class GaussianHead(nn.Module):
    """``features -> (loc, scale)`` of an unbounded diagonal Gaussian, its std state-independent.

    The authors' PPO head (pytorch-a2c-ppo-acktr's ``DiagGaussian``): the mean is a linear layer
    (orthogonal weights, zero bias), the log-std one learned parameter per dim starting at 0
    (std 1). Its samples are not bounded: the env clips them.

    Args:
        in_features: size of the features.
        dim: number of values.

    Examples:
        >>> loc, scale = GaussianHead(8, 3)(torch.zeros(2, 8))
        >>> loc.shape, scale[0].tolist()
        (torch.Size([2, 3]), [1.0, 1.0, 1.0])
    """

    def __init__(self, in_features: int, dim: int) -> None:
        super().__init__()
        self.mean = nn.Linear(in_features, dim)
        nn.init.orthogonal_(self.mean.weight)
        nn.init.zeros_(self.mean.bias)
        self.log_std = nn.Parameter(torch.zeros(dim))

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.mean(features)
        return loc, self.log_std.exp().expand_as(loc)
