"""Distributions over RAPS hybrid actions: which primitive (one-hot), and all args (tanh-normal)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import distributions as D

from torchrl_raps.modules.tanh_normal import (
    TanhNormalWithEntropy,
    _squash,
    _tanh_normal_log_prob,
    _tanh_normal_per_arg,
)

__all__ = ["HybridActionDistribution", "chosen_args_entropy", "chosen_args_log_prob"]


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
    ``log softmax(logits)[argmax(action[..., :K])]`` plus the args' tanh-normal log-prob
    (``action`` may be any flat action, e.g. from a replay buffer or ``library.encode``; args at
    exactly ``low``/``high`` are clamped inside by TorchRL's safe ``atanh``). Which args are
    scored depends on ``arg_mask``:

    * ``arg_mask=None``: all ``A`` of them, whatever the primitive (the authors' Dreamer does);
    * ``arg_mask`` (bool ``(K, A)``, :func:`~torchrl_raps.modules.arg_mask`): only the chosen
      primitive's, ``log pi(k|s) + log pi(a_k|s, k)``, as H-PPO and MP-DQN score a parameterised
      action. The args the env does not execute then add no noise to a PPO ratio.

    ``entropy()`` = :meth:`primitive_entropy` (exact) + :meth:`args_entropy`: the tanh-normal
    entropy of all args, or with ``arg_mask`` the chosen primitive's in expectation,
    ``sum_k pi(k|s) H(a_k|s, k)``; by Gauss-Hermite quadrature (deterministic and differentiable;
    see :func:`tanh_normal_entropy` for its accuracy).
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
        arg_mask: which args each primitive reads, bool ``(K, A)``: score and count the entropy
            of the chosen primitive's args only; ``None``: of all args.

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
        >>> mask = torch.tensor([[True, False, False, False], [False, True, True, False],
        ...                      [False, False, False, True]])
        >>> action = torch.tensor([[1.0, -1.0, -1.0, 0.5, 0.9, -0.9, 0.0]])  # primitive 0, arg 0
        >>> other = action.clone(); other[0, 4:] = 0.2  # args primitive 0 does not read
        >>> one = HybridActionDistribution(logits[:1], loc[:1], scale[:1], arg_mask=mask)
        >>> bool(one.log_prob(action) == one.log_prob(other))
        True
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
        arg_mask: torch.Tensor | None = None,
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
        self.arg_mask = _check_arg_mask(arg_mask, self.num_primitives, self.num_args, loc)
        self._args_per_arg: TanhNormalWithEntropy | None = None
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

    def _args_log_prob(
        self, index: torch.Tensor, args: torch.Tensor, pre_tanh: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The args' log-prob: all ``A`` of them, or (``arg_mask``) primitive ``index``'s, scored
        from ``pre_tanh`` when the caller drew it (exact where the tanh saturates)."""
        if self.arg_mask is None:
            return self.args_dist.log_prob(args)
        per_arg = (
            _tanh_normal_log_prob(self.args_dist, pre_tanh)
            if pre_tanh is not None
            else self._per_arg().log_prob(args)
        )
        return chosen_args_log_prob(per_arg, index, self.arg_mask)

    def _per_arg(self) -> TanhNormalWithEntropy:
        """The args' tanh-normal with no event dim, built once (log-prob and entropy use it)."""
        if self._args_per_arg is None:
            self._args_per_arg = _tanh_normal_per_arg(self.args_dist)
        return self._args_per_arg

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
        if self.arg_mask is None:
            args, args_log_prob = self.args_dist.rsample_and_log_prob(sample_shape)
        else:
            pre_tanh = self.args_dist.base_dist.rsample(sample_shape)
            args = _squash(self.args_dist, pre_tanh)
            args_log_prob = self._args_log_prob(index, args, pre_tanh)
        action = torch.cat([self._scores(index, self.probs), args], -1)
        return action, self._categorical_log_prob(index) + args_log_prob

    def sample_and_log_prob(
        self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A detached sample and its (differentiable) log-prob, scored from the same draw."""
        sample_shape = torch.Size(sample_shape)
        index = self._sample_index(sample_shape)
        if self.arg_mask is None:
            args, args_log_prob = self.args_dist.sample_and_log_prob(sample_shape)
        else:
            with torch.no_grad():
                pre_tanh = self.args_dist.base_dist.sample(sample_shape)
                args = _squash(self.args_dist, pre_tanh)
            args_log_prob = self._args_log_prob(index, args, pre_tanh)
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
        return self._categorical_log_prob(index) + self._args_log_prob(
            index, value[..., self.num_primitives :]
        )

    def primitive_log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Log-prob of the primitive part alone (argmax of the first K values)."""
        return self._categorical_log_prob(value[..., : self.num_primitives].argmax(-1))

    def entropy(self) -> torch.Tensor:
        """:meth:`primitive_entropy` + :meth:`args_entropy`."""
        return self.primitive_entropy() + self.args_entropy()

    def args_entropy(self) -> torch.Tensor:
        """The args' tanh-normal entropy (Gauss-Hermite): of all args, or with ``arg_mask`` of
        the chosen primitive's in expectation, ``sum_k pi(k|s) H(a_k|s, k)``."""
        if self.arg_mask is None:
            return self.args_dist.entropy()
        return chosen_args_entropy(self.probs, self._per_arg(), self.arg_mask)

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


def _check_arg_mask(
    arg_mask: torch.Tensor | None, num_primitives: int, num_args: int, like: torch.Tensor
) -> torch.Tensor | None:
    """``arg_mask`` as a bool ``(K, A)`` tensor on ``like``'s device, or ``None``."""
    if arg_mask is None:
        return None
    if not isinstance(arg_mask, torch.Tensor) or arg_mask.shape != (num_primitives, num_args):
        raise ValueError(
            f"arg_mask must be a bool tensor of shape (K, A) = ({num_primitives}, {num_args}) "
            f"(which args each primitive reads), got {_describe(arg_mask)}"
        )
    return arg_mask.to(device=like.device, dtype=torch.bool)


def chosen_args_log_prob(
    per_arg: torch.Tensor, index: torch.Tensor, arg_mask: torch.Tensor
) -> torch.Tensor:
    """``sum_{j in mask_k} log pi(a_j)``: the log-prob of the args primitive ``index`` reads, from
    the per-arg log-probs ``(..., A)``."""
    return (per_arg * arg_mask[index].to(per_arg.dtype)).sum(-1)


def chosen_args_entropy(
    probs: torch.Tensor, per_arg: TanhNormalWithEntropy, arg_mask: torch.Tensor
) -> torch.Tensor:
    """``sum_k probs_k sum_{j in mask_k} H_j``: the entropy of the args the chosen primitive
    reads, in expectation over the primitive (``per_arg``: a tanh-normal with no event dim)."""
    weights = probs @ arg_mask.to(probs.dtype)  # (..., A): how likely each arg is read
    return (weights * per_arg.entropy()).sum(-1)


def _describe(value) -> str:
    if isinstance(value, torch.Tensor):
        return f"a tensor of shape {tuple(value.shape)} and dtype {value.dtype}"
    return f"{type(value).__name__} {value!r}"
