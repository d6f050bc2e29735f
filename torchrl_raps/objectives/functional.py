"""Dreamer-RAPS' loss math as pure functions on tensors (no modules, no TensorDicts); the hybrid
SAC's is in :mod:`torchrl_raps.objectives.hybrid_functional`.

Dreamer conventions: time is dimension ``-2`` and every per-step quantity carries a trailing
singleton feature dimension, ``[*batch, T, 1]`` (the TorchRL value-estimator layout). Step ``t`` of
an imagined trajectory goes from state ``s_t`` with action ``a_t`` to ``s_{t+1}``; ``reward[t]`` and
``discount[t]`` are the world model's predictions at ``s_{t+1}``, and ``next_value[t]`` is
``V(s_{t+1})``. The predicted ``discount`` is the continuation head's probability, trained on
``gamma * (1 - terminal)`` as in RAPS, so it already contains ``gamma``.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torchrl.objectives.value.functional import td_lambda_return_estimate

__all__ = [
    "continuation_weights",
    "gaussian_kl",
    "kl_balance_loss",
    "lambda_return",
    "raps_discount",
    "reinforce_actor_loss",
    "weighted_value_loss",
]


def raps_discount(horizon: int) -> float:
    """The paper's discount for a primitive horizon ``H``: ``1 - 1/H`` (0.8 for 5, 0.933 for 15)."""
    if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
        raise ValueError(f"horizon must be a positive int, got {horizon!r}")
    return 1.0 - 1.0 / horizon


def _check_steps(**tensors: Tensor) -> torch.Size:
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    first = next(iter(tensors.values()))
    if first.ndim < 2 or first.shape[-1] != 1:
        raise ValueError(f"expected [*batch, T, 1] tensors, got shapes {shapes}")
    if any(t.shape != first.shape for t in tensors.values()):
        raise ValueError(f"all inputs must have the same [*batch, T, 1] shape, got {shapes}")
    return first.shape


def lambda_return(reward: Tensor, next_value: Tensor, discount: Tensor, lmbda: float) -> Tensor:
    r"""TD(:math:`\lambda`) returns of an imagined trajectory with per-step discounts.

    .. math::
        G_t = r_t + d_t \left((1 - \lambda) V(s_{t+1}) + \lambda G_{t+1}\right),
        \qquad G_{T} = V(s_{T}),

    so the last step bootstraps fully from ``next_value[..., -1, :]``. This is the recursion of
    RAPS' ``lambda_return`` (and DreamerV2's); it is computed with TorchRL's
    :func:`~torchrl.objectives.value.functional.td_lambda_return_estimate` with a per-step gamma
    tensor and no done flags (termination lives in ``discount``).

    Args:
        reward: ``[*batch, T, 1]`` predicted rewards ``r_t`` (at ``s_{t+1}``).
        next_value: ``[*batch, T, 1]`` values ``V(s_{t+1})`` (the target network's in Dreamer-RAPS).
        discount: ``[*batch, T, 1]`` per-step discounts ``d_t`` (predicted continuation).
        lmbda: the :math:`\lambda` of the returns, in ``[0, 1]``.

    Returns:
        ``[*batch, T, 1]`` returns ``G_t``.

    Examples:
        >>> r = torch.tensor([[1.0], [0.0]]); v = torch.tensor([[2.0], [4.0]])
        >>> # G1 = 0 + .5*4; G0 = 1 + .5*(.5*2 + .5*2)
        >>> lambda_return(r, v, torch.full_like(r, 0.5), lmbda=0.5)
        tensor([[2.],
                [2.]])
    """
    _check_steps(reward=reward, next_value=next_value, discount=discount)
    if not 0.0 <= float(lmbda) <= 1.0:
        raise ValueError(f"lmbda must be in [0, 1], got {lmbda!r}")
    no_done = torch.zeros(reward.shape, dtype=torch.bool, device=reward.device)
    return td_lambda_return_estimate(
        gamma=discount.to(reward.dtype),
        lmbda=float(lmbda),
        next_state_value=next_value.to(reward.dtype),
        reward=reward,
        done=no_done,
        terminated=no_done,
        rolling_gamma=True,
    )


def continuation_weights(discount: Tensor) -> Tensor:
    r"""Weights of imagined steps: the cumulative product of the earlier predicted discounts.

    :math:`w_0 = 1`, :math:`w_t = \prod_{k<t} d_k`: step ``t`` counts as much as the probability
    (times :math:`\gamma^t`) that the imagined episode is still running at ``s_t``. A predicted
    terminal at step ``t`` (``d_t = 0``) zeroes the weights of steps ``t+1, ...``. Detached.

    Args:
        discount: ``[*batch, T, 1]`` predicted discounts ``d_t``.

    Returns:
        ``[*batch, T, 1]`` weights, detached.

    Examples:
        >>> continuation_weights(torch.tensor([[0.5], [0.0], [0.5]])).flatten()
        tensor([1.0000, 0.5000, 0.0000])
    """
    _check_steps(discount=discount)
    discount = discount.detach()
    shifted = torch.cat([torch.ones_like(discount[..., :1, :]), discount[..., :-1, :]], dim=-2)
    return shifted.cumprod(dim=-2)


def reinforce_actor_loss(
    log_prob: Tensor,
    advantage: Tensor,
    weight: Tensor,
    entropy: Tensor,
    entropy_coeff: float,
    *,
    reduction: str = "mean",
) -> Tensor:
    r"""REINFORCE actor loss with an entropy bonus, weighted per imagined step.

    .. math::
        L = -\operatorname{mean}_{n,t}\; w_t \left(\log\pi(a_t|s_t)\,\mathrm{sg}(A_t)
            + \eta\,\mathcal{H}[\pi(\cdot|s_t)]\right)

    with :math:`A_t = G_t - V(s_t)`. ``advantage`` and ``weight`` are detached here, so the only
    gradient is the score function (and the entropy's).

    Args:
        log_prob: ``[*batch, T]`` or ``[*batch, T, 1]`` log-probability of the taken actions.
        advantage: same shape, :math:`G_t - V(s_t)`.
        weight: same shape, the continuation weights.
        entropy: same shape, the policy entropy at ``s_t``.
        entropy_coeff: :math:`\eta` (RAPS: 1e-4).
        reduction: ``"mean"`` (the loss above), ``"sum"``, or ``"none"`` for the per-step terms.

    Returns:
        The scalar loss, or the per-step terms (the shape of ``log_prob``) for ``"none"``.
    """
    shapes = {
        "log_prob": tuple(log_prob.shape),
        "advantage": tuple(advantage.shape),
        "weight": tuple(weight.shape),
        "entropy": tuple(entropy.shape),
    }
    if not (log_prob.shape == advantage.shape == weight.shape == entropy.shape):
        raise ValueError(f"reinforce_actor_loss needs equal shapes, got {shapes}")
    objective = log_prob * advantage.detach() + entropy_coeff * entropy
    return _reduce_steps(-(weight.detach() * objective), reduction)


def weighted_value_loss(
    value: Tensor, target: Tensor, weight: Tensor, *, reduction: str = "mean"
) -> Tensor:
    r"""Value regression: :math:`\operatorname{mean}\; w_t\,\tfrac12 (V(s_t) - \mathrm{sg}(G_t))^2`.

    This is RAPS' ``-w * Normal(V, 1).log_prob(G)`` without its constant. ``reduction`` is
    ``"mean"`` (the loss above), ``"sum"``, or ``"none"`` for the ``[*batch, T, 1]`` per-step terms.
    """
    _check_steps(value=value, target=target, weight=weight)
    return _reduce_steps(weight.detach() * 0.5 * (value - target.detach()).pow(2), reduction)


def _reduce_steps(per_step: Tensor, reduction: str) -> Tensor:
    if reduction == "mean":
        return per_step.mean()
    if reduction == "sum":
        return per_step.sum()
    if reduction == "none":
        return per_step
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


def gaussian_kl(mean_q: Tensor, std_q: Tensor, mean_p: Tensor, std_p: Tensor) -> Tensor:
    r""":math:`\mathrm{KL}(q \| p)` of diagonal Gaussians, summed over the last dimension."""
    var_ratio = (std_q / std_p).pow(2)
    mahalanobis = ((mean_q - mean_p) / std_p).pow(2)
    return 0.5 * (var_ratio + mahalanobis - 1.0 - var_ratio.log()).sum(-1)


def kl_balance_loss(
    post_mean: Tensor,
    post_std: Tensor,
    prior_mean: Tensor,
    prior_std: Tensor,
    *,
    balance: float = 0.8,
    free_nats: float = 1.0,
) -> tuple[Tensor, Tensor]:
    r"""DreamerV2 KL balancing with free nats on the batch mean.

    .. math::
        L = \alpha \max(\overline{\mathrm{KL}}(\mathrm{sg}(q) \| p), f)
          + (1 - \alpha) \max(\overline{\mathrm{KL}}(q \| \mathrm{sg}(p)), f)

    :math:`\alpha` (``balance``) trains the prior toward the posterior faster than the posterior is
    regularised toward the prior. The bar is the mean over batch and time *before* the free-nats
    clamp (as in RAPS' code and DreamerV2's ``free_avg``). The direction is DreamerV2's
    :math:`\mathrm{KL}(q\|p)`; RAPS' code evaluates :math:`\mathrm{KL}(p\|q)` under the same name.

    Args:
        post_mean, post_std: posterior :math:`q`, ``[..., stoch]``.
        prior_mean, prior_std: prior :math:`p`, ``[..., stoch]``.
        balance: :math:`\alpha`.
        free_nats: :math:`f`.

    Returns:
        ``(loss, kl)``: the balanced loss and the (detached) mean :math:`\mathrm{KL}(q\|p)`.
    """
    if not 0.0 <= balance <= 1.0:
        raise ValueError(f"balance must be in [0, 1], got {balance!r}")
    kl_prior = gaussian_kl(post_mean.detach(), post_std.detach(), prior_mean, prior_std).mean()
    kl_post = gaussian_kl(post_mean, post_std, prior_mean.detach(), prior_std.detach()).mean()
    loss = balance * kl_prior.clamp_min(free_nats) + (1.0 - balance) * kl_post.clamp_min(free_nats)
    return loss, kl_prior.detach()


# ---------------------------------------------------------------------- hybrid SAC
