"""The RAPS composite action's distribution (``{"primitive": one-hot, "args"}``), scoring only
the chosen primitive's arguments when given an ``arg_mask``."""

from __future__ import annotations

import torch
from tensordict.nn import CompositeDistribution, composite_lp_aggregate, set_composite_lp_aggregate
from tensordict.utils import unravel_key

from torchrl_raps.modules.distributions import (
    _check_arg_mask,
    chosen_args_entropy,
    chosen_args_log_prob,
)
from torchrl_raps.modules.tanh_normal import TanhNormalWithEntropy, _tanh_normal_per_arg

__all__ = ["HybridCompositeDistribution"]


class HybridCompositeDistribution(CompositeDistribution):
    """The RAPS **composite** action's distribution, scoring only the chosen primitive's args.

    A tensordict :class:`~tensordict.nn.CompositeDistribution` of a one-hot categorical (the
    ``"primitive"`` leaf) and a :class:`TanhNormalWithEntropy` over all ``A`` args (the ``"args"``
    leaf), whose log-prob and entropy follow ``arg_mask`` as :class:`HybridActionDistribution`'s
    do: the args leaf's log-prob is ``log pi(a_k|s, k)``, ``k`` the sample's primitive, and its
    entropy ``sum_k pi(k|s) H(a_k|s, k)``. Without ``arg_mask`` it is the plain composite (every
    arg scored). Sampling is the plain composite's.

    Args:
        params, distribution_map, name_map, extra_kwargs, log_prob_key, entropy_key: as
            :class:`~tensordict.nn.CompositeDistribution`; ``distribution_map`` has the keys
            ``"primitive"`` and ``"args"``.
        arg_mask: which args each primitive reads, bool ``(K, A)``, or ``None``.
    """

    def __init__(self, params, distribution_map: dict, *, arg_mask=None, **kwargs) -> None:
        super().__init__(params, distribution_map, **kwargs)
        names = {unravel_key(k): unravel_key(v) for k, v in (kwargs.get("name_map") or {}).items()}
        self._primitive = names.get("primitive", "primitive")
        self._args = names.get("args", "args")
        args = self.dists[self._args]
        self.arg_mask = None
        if arg_mask is not None:
            logits = self.dists[self._primitive].logits
            self.arg_mask = _check_arg_mask(arg_mask, logits.shape[-1], args.loc.shape[-1], logits)
            self.dists[self._args] = _ChosenArgs(args, self.dists[self._primitive], self.arg_mask)

    def log_prob_composite(self, sample, *, include_sum: bool | None = None):
        if self.arg_mask is None:
            return super().log_prob_composite(sample, include_sum=include_sum)
        if include_sum is None:
            include_sum = composite_lp_aggregate()
        primitive_lp = self.dists[self._primitive].log_prob(sample.get(self._primitive))
        args_lp = self.dists[self._args].chosen_log_prob(
            sample.get(self._args), sample.get(self._primitive)
        )
        entries = {
            _with_suffix(self._primitive, "_log_prob"): primitive_lp,
            _with_suffix(self._args, "_log_prob"): args_lp,
        }
        if include_sum:
            entries[self.log_prob_key] = primitive_lp + args_lp
        if composite_lp_aggregate():
            return sample.update(entries)
        return sample.empty(recurse=True).update(entries).filter_empty_()

    def log_prob(self, sample):
        if self.arg_mask is None:
            return super().log_prob(sample)
        if not composite_lp_aggregate():
            with set_composite_lp_aggregate(False):
                return self.log_prob_composite(sample)
        return self.dists[self._primitive].log_prob(sample.get(self._primitive)) + self.dists[
            self._args
        ].chosen_log_prob(sample.get(self._args), sample.get(self._primitive))

    def primitive_entropy(self) -> torch.Tensor:
        """Entropy of the primitive choice (exact)."""
        return self.dists[self._primitive].entropy()

    def args_entropy(self) -> torch.Tensor:
        """The args' entropy: all of them, or with ``arg_mask`` the chosen primitive's in
        expectation."""
        return self.dists[self._args].entropy()


class _ChosenArgs(TanhNormalWithEntropy):
    """The args leaf of :class:`HybridCompositeDistribution` with ``arg_mask``: its
    ``entropy()`` counts the args the chosen primitive reads, in expectation over the primitive;
    :meth:`chosen_log_prob` scores a sample's primitive's args. Sampling is the leaf's own."""

    def __init__(self, args: TanhNormalWithEntropy, primitive, arg_mask: torch.Tensor) -> None:
        root = args.root_dist
        super().__init__(
            root.loc,
            root.scale,
            low=args.low,
            high=args.high,
            event_dims=args._event_dims,
            entropy_points=args.entropy_points,
        )
        self._primitive = primitive
        self._arg_mask = arg_mask
        self._per_arg = _tanh_normal_per_arg(self)

    def chosen_log_prob(self, args: torch.Tensor, primitive_onehot: torch.Tensor) -> torch.Tensor:
        per_arg = self._per_arg.log_prob(args)
        return chosen_args_log_prob(per_arg, primitive_onehot.argmax(-1), self._arg_mask)

    def entropy(self) -> torch.Tensor:
        return chosen_args_entropy(self._primitive.probs, self._per_arg, self._arg_mask)


def _with_suffix(key, suffix: str):
    """``key`` with ``suffix`` on its last name (tensordict's log-prob and entropy entries)."""
    if isinstance(key, str):
        return key + suffix
    return (*key[:-1], key[-1] + suffix)
