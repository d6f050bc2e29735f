"""The hybrid SAC's loss math as pure functions on tensors: the soft value of a hybrid policy, its
reparameterised draw, the temperature loss, and the argument mask and target entropies read from
the arguments :class:`~torchrl_raps.objectives.HybridSACLoss` is given.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torchrl.data import Composite, TensorSpec
from torchrl.modules.distributions import TanhNormal

__all__ = [
    "hybrid_arg_mask",
    "hybrid_policy_sample",
    "hybrid_soft_value",
    "hybrid_target_entropies",
    "temperature_loss",
]


def hybrid_soft_value(
    log_probs: Tensor,
    args_log_prob: Tensor,
    q: Tensor,
    *,
    alpha_discrete: Tensor | float,
    alpha_continuous: Tensor | float,
) -> Tensor:
    """``V(s) = sum_k pi(k|s) [Q(s, k, a_k) - alpha_c log pi(a_k|s, k) - alpha_d log pi(k|s)]``.

    The soft value of a hybrid policy with the expectation over the discrete choice ``k`` exact and
    its args ``a_k ~ pi(.|s, k)`` one reparameterised draw per ``k``. SAC's actor loss is ``-V(s)``
    (with the critic held fixed); its value target is ``V(s')`` (with the target critic). A choice
    of probability 0 (a ``-inf`` logit) contributes 0, whatever the temperatures.

    Args:
        log_probs: ``log pi(k|s)``, ``(*batch, K)`` (normalised).
        args_log_prob: ``log pi(a_k|s, k)`` of choice ``k``'s args only, ``(*batch, K)``.
        q: ``Q(s, k, a_k)``, ``(*batch, K)``.
        alpha_discrete: the temperature of the discrete choice.
        alpha_continuous: the temperature of the args.

    Returns:
        ``(*batch,)``.

    Examples:
        >>> log_probs = torch.tensor([0.25, 0.75]).log()
        >>> v = hybrid_soft_value(log_probs, torch.tensor([1.0, -2.0]), torch.tensor([4.0, 8.0]),
        ...                       alpha_discrete=0.0, alpha_continuous=0.5)
        >>> float(v)  # 0.25 (4 - 0.5) + 0.75 (8 + 1)
        7.625
    """
    # log pi = -inf would give 0 * inf = NaN (and a NaN gradient): 0 there, and exp(-inf) = 0
    # weighs the finite term away
    finite_log_probs = torch.where(log_probs == -torch.inf, 0.0, log_probs)
    terms = q - alpha_continuous * args_log_prob - alpha_discrete * finite_log_probs
    return (log_probs.exp() * terms).sum(-1)


def hybrid_policy_sample(
    logits: Tensor, loc: Tensor, scale: Tensor, arg_mask: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """``log pi(k|s)`` ``(*B, K)``, one draw of all args ``a = tanh(u)``, ``u ~ N(loc, scale)``
    ``(*B, A)``, and ``log pi(a_k|s, k)`` ``(*B, K)``, the per-arg log-probs summed over each
    choice's args (``arg_mask``, ``(K, A)`` bool).

    The draw is pathwise (``rsample``): gradients reach ``loc`` and ``scale`` through ``a``.

    Examples:
        >>> mask = torch.tensor([[True, False], [False, True]])
        >>> log_probs, args, args_lp = hybrid_policy_sample(
        ...     torch.zeros(3, 2), torch.zeros(3, 2), torch.ones(3, 2), mask
        ... )
        >>> log_probs.shape, args.shape, args_lp.shape
        (torch.Size([3, 2]), torch.Size([3, 2]), torch.Size([3, 2]))
    """
    if logits.shape[-1] != arg_mask.shape[0] or loc.shape[-1] != arg_mask.shape[1]:
        raise ValueError(
            f"expected {arg_mask.shape[0]} logits and {arg_mask.shape[1]} args (the arg mask's "
            f"(K, A)), got shapes {tuple(logits.shape)} and {tuple(loc.shape)}"
        )
    # event_dims=0: per-arg log-probs; a masked sum, not a matmul, so that a non-finite log-prob
    # stays in its own choice's sum
    args, per_arg_log_prob = TanhNormal(loc, scale, event_dims=0).rsample_and_log_prob()
    args_log_prob = torch.where(arg_mask, per_arg_log_prob.unsqueeze(-2), 0.0).sum(-1)
    return logits.log_softmax(-1), args, args_log_prob


def temperature_loss(
    log_alpha: Tensor, entropy: Tensor, target: Tensor | float, *, reduction: str = "mean"
) -> Tensor:
    """``log_alpha * (entropy - target)``, averaged: descending it lowers alpha while the entropy is
    above target.

    The same as SAC's ``-log_alpha * (log_prob + target_entropy)`` with ``entropy = -log_prob``.
    The entropy is detached: this loss moves only the temperature.

    Args:
        log_alpha: the temperature's log.
        entropy: the policy's entropy, per sample.
        target: the target entropy (per sample, or one for all).
        reduction: ``"mean"``, ``"sum"`` or ``"none"`` (per sample).

    Examples:
        >>> log_alpha = torch.zeros((), requires_grad=True)
        >>> temperature_loss(log_alpha, torch.tensor([2.0, 1.0]), 0.5).backward()
        >>> float(log_alpha.grad)  # > 0: a gradient step decreases alpha
        1.0
    """
    loss = log_alpha * (entropy.detach() - target)
    if reduction == "none":
        return loss
    if reduction == "sum":
        return loss.sum()
    if reduction == "mean":
        return loss.mean()
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


def hybrid_arg_mask(
    arg_mask: Tensor | None = None, action_spec: TensorSpec | None = None
) -> Tensor:
    """Which args each discrete choice reads: ``(K, A)`` bool, from a mask or an action spec.

    ``arg_mask`` is checked (a 0/1 or bool ``(K, A)`` tensor, matching the spec's sizes when both
    are given). A spec alone (``Composite(primitive=OneHot(K), args=Bounded(A))``, or an env's
    action spec holding one under ``"action"``) says nothing about which args a choice reads, so
    every choice reads every arg.

    Examples:
        >>> from torchrl.data import Bounded, Composite, OneHot
        >>> hybrid_arg_mask(action_spec=Composite(primitive=OneHot(2), args=Bounded(-1, 1, (3,))))
        tensor([[True, True, True],
                [True, True, True]])
    """
    if arg_mask is None and action_spec is None:
        raise TypeError("HybridSACLoss needs arg_mask= (bool (K, A)) or action_spec=")
    sizes = None
    if action_spec is not None:
        spec = action_spec
        if isinstance(spec, Composite) and set(spec.keys()) == {"action"}:
            spec = spec["action"]
        if not isinstance(spec, Composite) or not {"primitive", "args"} <= set(spec.keys()):
            raise ValueError(
                "action_spec must be Composite(primitive=OneHot(K), args=Bounded(A)) (or an env's "
                f"action_spec holding one under 'action'), got {type(spec).__name__}"
            )
        sizes = (spec["primitive"].shape[-1], spec["args"].shape[-1])
    if arg_mask is None:
        return torch.ones(sizes, dtype=torch.bool)
    mask = torch.as_tensor(arg_mask)
    if mask.ndim != 2 or not ((mask == 0) | (mask == 1)).all():
        raise ValueError(
            f"arg_mask must be a (K, A) bool mask, got {mask.dtype} of shape {tuple(mask.shape)}"
        )
    if sizes is not None and tuple(mask.shape) != sizes:
        raise ValueError(
            f"arg_mask {tuple(mask.shape)} does not match the action spec's (K, A) {sizes}"
        )
    return mask.bool()


def hybrid_target_entropies(
    arg_mask: Tensor, discrete: float | str = "auto", continuous: float | str = "auto"
) -> tuple[Tensor, Tensor]:
    """The hybrid SAC's target entropies: the discrete one ``()`` and one per choice ``(K,)``.

    ``discrete="auto"`` is ``0.5 log K``; a float must be ``<= log K`` (no policy has more, and a
    target no policy reaches would grow the temperature without bound). ``continuous="auto"`` is
    SAC's ``-dim`` rule per choice, minus the number of args the choice reads; a float is one
    target for every choice.

    Examples:
        >>> discrete, continuous = hybrid_target_entropies(torch.tensor([[1, 0], [1, 1]]).bool())
        >>> round(float(discrete), 4), continuous
        (0.3466, tensor([-1., -2.]))
    """
    max_entropy = math.log(arg_mask.shape[0])
    if discrete == "auto":
        discrete = 0.5 * max_entropy
    elif not isinstance(discrete, (int, float)) or discrete > max_entropy + 1e-6:
        raise ValueError(
            f"target_entropy_discrete must be 'auto' or a float <= log K = {max_entropy:.3f} "
            f"(the uniform policy's entropy), got {discrete!r}"
        )
    dtype = torch.get_default_dtype()
    if continuous == "auto":
        per_choice = -arg_mask.sum(-1).to(dtype)
    elif isinstance(continuous, (int, float)):
        per_choice = torch.full((arg_mask.shape[0],), float(continuous), dtype=dtype)
    else:
        raise ValueError(f"target_entropy_continuous must be 'auto' or a float, got {continuous!r}")
    return torch.tensor(float(discrete), dtype=dtype), per_choice
