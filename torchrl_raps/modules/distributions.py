"""Distributions over RAPS hybrid actions: which primitive (one-hot), and all args (tanh-normal)."""

from __future__ import annotations

import math
from functools import lru_cache
from numbers import Number

import numpy as np
import torch
import torch.nn.functional as F
from torch import distributions as D
from torchrl.modules.distributions import TanhNormal

__all__ = ["HybridActionDistribution", "TanhNormalWithEntropy", "tanh_normal_entropy"]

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


class HybridActionDistribution(D.Distribution):
    """Distribution over the RAPS **flat** hybrid action: ``K`` primitive scores, then ``A`` args.

    * Which primitive: a categorical over ``K`` (``logits``). A sample is written into the K scores
      as a signed one-hot: ``high`` (+1) at the chosen primitive, ``low`` (-1) elsewhere, the same
      layout as :meth:`~torchrl_raps.primitives.PrimitiveLibrary.encode`, so the transform's argmax
      picks the sampled primitive and the action stays inside ``Bounded(low, high, (K + A,))``.
    * The args of all primitives: a :class:`TanhNormalWithEntropy` over ``A`` values in
      ``[low, high]`` (pre-tanh mean ``loc``, std ``scale``). It does not depend on the chosen
      primitive (as in the authors' Dreamer actor); only the chosen primitive's slice is executed.

    ``rsample`` is straight-through for the primitive: the scores are
    ``low + (high - low) * (onehot + (probs - probs.detach()))``, so their value is the signed
    one-hot and their gradient flows to ``logits`` through ``softmax(logits)``; the args are
    reparameterised.

    ``log_prob(action)`` is exact and returns one tensor of batch shape, the primitive's
    ``log softmax(logits)[argmax(action[..., :K])]`` plus the args'
    ``TanhNormal(loc, scale).log_prob(action[..., K:])``
    (the args of all ``A`` dims are scored, as in the authors' Dreamer; ``action`` may be any flat
    action, e.g. from a replay buffer or ``library.encode``; args at exactly ``low``/``high`` are
    clamped inside by TorchRL's safe ``atanh``).

    ``entropy()`` = exact categorical entropy + the tanh-normal entropy by Gauss-Hermite quadrature
    (deterministic and differentiable; see :func:`tanh_normal_entropy` for its accuracy).
    ``mode`` / ``deterministic_sample`` = signed one-hot of ``argmax(logits)`` (straight-through
    gradient, like the sample) and ``tanh(loc)`` scaled to ``[low, high]``.

    It plugs into :class:`~torchrl.modules.ProbabilisticActor` with
    ``in_keys=["logits", "loc", "scale"]`` and ``distribution_class=HybridActionDistribution``.

    Args:
        logits: primitive logits, shape ``(*batch, K)``.
        loc: pre-tanh means of the args, shape ``(*batch, A)``.
        scale: pre-tanh standard deviations (> 0), shape ``(*batch, A)``.
        num_primitives: ``K``; checked against ``logits`` when given.
        low, high: bounds of the flat action (``Bounded(-1, 1)`` for :class:`PrimitiveTransform`).
        entropy_points: Gauss-Hermite nodes of the args' entropy.

    Examples:
        >>> logits, loc, scale = torch.zeros(5, 3), torch.zeros(5, 4), torch.ones(5, 4)
        >>> dist = HybridActionDistribution(logits, loc, scale, num_primitives=3)
        >>> action = dist.rsample()
        >>> action.shape, dist.log_prob(action).shape
        (torch.Size([5, 7]), torch.Size([5]))
        >>> ((action[:, :3] == 1).sum(-1) == 1).all().item()
        True
        >>> dist.deterministic_sample[0, :3]
        tensor([ 1., -1., -1.])
    """

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(
        self,
        logits: torch.Tensor,
        loc: torch.Tensor,
        scale: torch.Tensor,
        *,
        num_primitives: int | None = None,
        low: float = -1.0,
        high: float = 1.0,
        entropy_points: int = 32,
    ) -> None:
        for name, value in (("logits", logits), ("loc", loc), ("scale", scale)):
            if not isinstance(value, torch.Tensor) or value.ndim < 1:
                raise ValueError(
                    f"{name} must be a tensor with a feature dim, got {_describe(value)}"
                )
        if num_primitives is not None and logits.shape[-1] != num_primitives:
            raise ValueError(
                f"logits must have num_primitives={num_primitives} entries in the last dim, "
                f"got shape {tuple(logits.shape)}"
            )
        if loc.shape != scale.shape:
            raise ValueError(
                f"loc and scale must have the same shape, got {tuple(loc.shape)} and "
                f"{tuple(scale.shape)}"
            )
        if logits.shape[:-1] != loc.shape[:-1]:
            raise ValueError(
                f"logits (*batch, K) and loc/scale (*batch, A) must share the batch dims, "
                f"got {tuple(logits.shape)} and {tuple(loc.shape)}"
            )
        if not high > low:
            raise ValueError(f"high must be greater than low, got low={low}, high={high}")
        self.logits = logits - logits.logsumexp(-1, keepdim=True)  # normalised log-probs
        self.loc = loc
        self.scale = scale
        self.low = float(low)
        self.high = float(high)
        self.num_primitives = logits.shape[-1]
        self.num_args = loc.shape[-1]
        self.args_dist = TanhNormalWithEntropy(
            loc, scale, low=self.low, high=self.high, event_dims=1, entropy_points=entropy_points
        )
        super().__init__(
            batch_shape=logits.shape[:-1],
            event_shape=torch.Size([self.num_primitives + self.num_args]),
            validate_args=False,
        )

    # ------------------------------------------------------------------ parts
    @property
    def probs(self) -> torch.Tensor:
        """Primitive probabilities, ``softmax(logits)``."""
        return self.logits.exp()

    @property
    def support(self) -> D.constraints.Constraint:
        return D.constraints.independent(D.constraints.interval(self.low, self.high), 1)

    def _scores(self, index: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
        onehot = F.one_hot(index, self.num_primitives).to(probs.dtype)
        straight_through = onehot + (
            probs - probs.detach()
        )  # exactly the one-hot, gradient of probs
        return self.low + (self.high - self.low) * straight_through

    def _sample_index(self, sample_shape: torch.Size) -> torch.Tensor:
        with torch.no_grad():
            probs = self.probs.expand(sample_shape + self.logits.shape)
            flat = torch.multinomial(probs.reshape(-1, self.num_primitives), 1)
            return flat.reshape(sample_shape + self.batch_shape)

    def _categorical_log_prob(self, index: torch.Tensor) -> torch.Tensor:
        log_probs = self.logits.expand(index.shape + (self.num_primitives,))
        return log_probs.gather(-1, index.unsqueeze(-1)).squeeze(-1)

    # ------------------------------------------------------------------ sampling
    def rsample(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> torch.Tensor:
        """A flat action with straight-through primitive scores and reparameterised args."""
        sample_shape = torch.Size(sample_shape)
        scores = self._scores(self._sample_index(sample_shape), self.probs)
        return torch.cat([scores, self.args_dist.rsample(sample_shape)], -1)

    def sample(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def rsample_and_log_prob(
        self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``rsample`` and the log-prob of that very draw (args scored from their pre-tanh value).

        Used by TorchRL's ``rsample_and_log_prob`` helper (SAC, MC entropy); exact even where the
        tanh saturates, unlike ``log_prob(rsample())``.
        """
        sample_shape = torch.Size(sample_shape)
        index = self._sample_index(sample_shape)
        args, args_log_prob = self.args_dist.rsample_and_log_prob(sample_shape)
        action = torch.cat([self._scores(index, self.probs), args], -1)
        return action, self._categorical_log_prob(index) + args_log_prob

    def sample_and_log_prob(
        self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A detached sample and its (differentiable) log-prob, scored from the same draw."""
        sample_shape = torch.Size(sample_shape)
        index = self._sample_index(sample_shape)
        args, args_log_prob = self.args_dist.sample_and_log_prob(sample_shape)
        with torch.no_grad():
            action = torch.cat([self._scores(index, self.probs), args], -1)
        return action, self._categorical_log_prob(index) + args_log_prob

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """Signed one-hot of ``argmax(logits)`` (straight-through) and ``tanh(loc)`` in ``[low,
        high]``.
        """
        scores = self._scores(self.logits.argmax(-1), self.probs)
        return torch.cat([scores, self.args_dist.deterministic_sample], -1)

    @property
    def mode(self) -> torch.Tensor:
        """Same as :attr:`deterministic_sample`."""
        return self.deterministic_sample

    # ------------------------------------------------------------------ scoring
    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Exact log-prob of flat actions ``(*sample, *batch, K + A)``: primitive plus args."""
        expected = self.num_primitives + self.num_args
        if not isinstance(value, torch.Tensor) or value.ndim < 1 or value.shape[-1] != expected:
            raise ValueError(
                f"HybridActionDistribution.log_prob expects flat actions (..., K + A = "
                f"{self.num_primitives} + {self.num_args} = {expected}), got {_describe(value)}"
            )
        if value.shape[-1 - len(self.batch_shape) : -1] != self.batch_shape:
            raise ValueError(
                f"flat actions must end with the batch shape {tuple(self.batch_shape)} + "
                f"({expected},), "
                f"got shape {tuple(value.shape)}"
            )
        index = value[..., : self.num_primitives].argmax(-1)
        return self._categorical_log_prob(index) + self.args_dist.log_prob(
            value[..., self.num_primitives :]
        )

    def primitive_log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Log-prob of the primitive part alone (argmax of the first K values)."""
        return self._categorical_log_prob(value[..., : self.num_primitives].argmax(-1))

    def entropy(self) -> torch.Tensor:
        """Exact categorical entropy + tanh-normal entropy of the args (Gauss-Hermite)."""
        return self.primitive_entropy() + self.args_dist.entropy()

    def primitive_entropy(self) -> torch.Tensor:
        """Entropy of the primitive choice alone (exact)."""
        logits = self.logits.clamp(min=torch.finfo(self.logits.dtype).min)  # 0 * -inf -> 0, not NaN
        return -(self.probs * logits).sum(-1)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_shape={tuple(self.batch_shape)}, "
            f"K={self.num_primitives}, "
            f"A={self.num_args}, low={self.low}, high={self.high})"
        )


def _describe(value) -> str:
    if isinstance(value, torch.Tensor):
        return f"a tensor of shape {tuple(value.shape)} and dtype {value.dtype}"
    return f"{type(value).__name__} {value!r}"
