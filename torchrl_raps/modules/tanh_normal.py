"""The tanh-normal of the primitives' arguments: TorchRL's ``TanhNormal`` with an exact,
differentiable entropy, and its per-argument log-probs and entropies."""

from __future__ import annotations

import math
from functools import lru_cache
from numbers import Number

import numpy as np
import torch
import torch.nn.functional as F
from torch import distributions as D
from torchrl.modules.distributions import TanhNormal

__all__ = ["TanhNormalWithEntropy", "tanh_normal_entropy"]

_LOG2 = math.log(2.0)


@lru_cache(maxsize=8)
def _hermite_gauss(points: int) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.hermite.hermgauss(points)
    # E_{z ~ N(0, 1)}[f(z)] ~= sum_i w_i f(sqrt(2) x_i) / sqrt(pi)
    return nodes * math.sqrt(2.0), weights / math.sqrt(math.pi)


def _log_abs_dtanh(x: torch.Tensor) -> torch.Tensor:
    """``log(1 - tanh(x)^2)``, computed stably as ``2 (log 2 - x - softplus(-2x))``."""
    return 2.0 * (_LOG2 - x - F.softplus(-2.0 * x))


def tanh_normal_entropy(
    loc: torch.Tensor,
    scale: torch.Tensor,
    *,
    low: torch.Tensor | float = -1.0,
    high: torch.Tensor | float = 1.0,
    points: int = 32,
) -> torch.Tensor:
    """Element-wise entropy of ``low + (high - low) (tanh(X) + 1) / 2`` with ``X ~ N(loc, scale)``.

    ``H = H(N(loc, scale)) + E[log(1 - tanh(X)^2)] + log((high - low) / 2)``. The expectation has no
    closed form; it is computed by Gauss-Hermite quadrature with ``points`` nodes: deterministic and
    differentiable in ``loc`` and ``scale``. With 32 nodes the absolute error is below 1e-7 for
    ``scale <= 1``, about 3e-3 at ``scale = 3`` and 3e-2 at ``scale = 5`` (where the entropy is
    about -6 nats per dimension), growing with ``scale`` because ``log cosh`` is analytic only in a
    strip.

    Args:
        loc: pre-tanh mean.
        scale: pre-tanh standard deviation (same shape as ``loc`` or broadcastable).
        low, high: the bounds of the affine map after the tanh.
        points: number of Gauss-Hermite nodes.

    Returns:
        The entropy per element, shape ``broadcast(loc, scale)``.

    Examples:
        >>> h = tanh_normal_entropy(torch.zeros(2), torch.full((2,), 0.01))
        >>> torch.allclose(h, torch.distributions.Normal(0.0, 0.01).entropy().expand(2), atol=1e-4)
        True
    """
    nodes, weights = _hermite_gauss(points)
    nodes_t = torch.as_tensor(nodes, dtype=loc.dtype, device=loc.device)
    weights_t = torch.as_tensor(weights, dtype=loc.dtype, device=loc.device)
    x = loc.unsqueeze(-1) + scale.unsqueeze(-1) * nodes_t
    expected_log_jacobian = (_log_abs_dtanh(x) * weights_t).sum(-1)
    normal_entropy = 0.5 + 0.5 * math.log(2 * math.pi) + torch.log(scale)
    half_range = torch.as_tensor((high - low) / 2.0, dtype=loc.dtype, device=loc.device)
    return normal_entropy + expected_log_jacobian + torch.log(half_range)


class TanhNormalWithEntropy(TanhNormal):
    """:class:`torchrl.modules.TanhNormal` with a deterministic, differentiable ``entropy()``.

    TorchRL's ``TanhNormal`` has no ``entropy``, so losses fall back to a one-sample Monte-Carlo
    estimate; this subclass computes it by Gauss-Hermite quadrature (:func:`tanh_normal_entropy`).
    Everything else (sampling, ``log_prob``, ``deterministic_sample = tanh(loc)``) is TorchRL's.

    Args:
        loc, scale, low, high, event_dims: as :class:`~torchrl.modules.TanhNormal`.
        entropy_points: Gauss-Hermite nodes of the entropy.
        upscale, tanh_loc: as :class:`~torchrl.modules.TanhNormal` (``tanh_loc`` off by default:
            ``loc`` is the pre-tanh mean; the entropy is computed from the root Normal either way).

    Examples:
        >>> dist = TanhNormalWithEntropy(torch.zeros(4, 3), torch.ones(4, 3))
        >>> dist.entropy().shape
        torch.Size([4])
    """

    def __init__(
        self,
        loc: torch.Tensor,
        scale: torch.Tensor,
        low: torch.Tensor | Number = -1.0,
        high: torch.Tensor | Number = 1.0,
        event_dims: int | None = None,
        *,
        entropy_points: int = 32,
        upscale: torch.Tensor | Number = 5.0,
        tanh_loc: bool = False,
    ) -> None:
        # upscale / tanh_loc keep TanhNormal's keywords working (its get_mode rebuilds
        # type(self)(...))
        super().__init__(
            loc,
            scale,
            upscale=upscale,
            low=low,
            high=high,
            event_dims=event_dims,
            tanh_loc=tanh_loc,
        )
        self.entropy_points = entropy_points

    def entropy(self) -> torch.Tensor:
        root = self.root_dist
        per_element = tanh_normal_entropy(
            root.loc, root.scale, low=self.low, high=self.high, points=self.entropy_points
        )
        if self._event_dims > 0:
            per_element = per_element.flatten(-self._event_dims).sum(-1)
        return per_element


def _tanh_normal_per_arg(dist: TanhNormalWithEntropy) -> TanhNormalWithEntropy:
    """The same tanh-normal with no event dim: log-probs and entropies per arg."""
    root = dist.root_dist
    return TanhNormalWithEntropy(
        root.loc,
        root.scale,
        low=dist.low,
        high=dist.high,
        event_dims=0,
        entropy_points=dist.entropy_points,
    )


def _squash(dist: TanhNormal, pre_tanh: torch.Tensor) -> torch.Tensor:
    """``pre_tanh`` through the tanh-normal's transform: the action in ``[low, high]``."""
    return dist.transforms[0](pre_tanh)


def _tanh_normal_log_prob(dist: TanhNormal, pre_tanh: torch.Tensor) -> torch.Tensor:
    """Per-arg log-prob of the action ``pre_tanh`` maps to, scored from ``pre_tanh`` (exact where
    the tanh saturates, as TorchRL's ``rsample_and_log_prob``), with no sum over the args."""
    normal = dist.base_dist
    while isinstance(normal, D.Independent):
        normal = normal.base_dist
    transform = dist.transforms[0]
    return normal.log_prob(pre_tanh) - transform.log_abs_det_jacobian(pre_tanh, transform(pre_tanh))
