"""Actor wrappers: a network's outputs -> a :class:`~torchrl.modules.ProbabilisticActor`.

Each wraps the network for one action layout.

:func:`make_hybrid_actor` (RAPS, flat layout), :func:`make_composite_actor` (RAPS, composite layout)
and :func:`make_tanh_normal_actor` (raw actions). They know nothing of envs; the factories of
:mod:`torchrl_raps.modules.factories` build the network from an env's specs and call them.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    InteractionType,
    TensorDictModule,
    set_composite_lp_aggregate,
)
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import OneHotCategorical, ProbabilisticActor

from torchrl_raps.modules.composite import HybridCompositeDistribution
from torchrl_raps.modules.distributions import HybridActionDistribution
from torchrl_raps.modules.heads import HybridHead, TanhNormalHead  # noqa: F401  (doctests)
from torchrl_raps.modules.tanh_normal import TanhNormalWithEntropy

__all__ = [
    "make_composite_actor",
    "make_hybrid_actor",
    "make_tanh_normal_actor",
    "rescore_actions",
]


def make_hybrid_actor(
    network: nn.Module,
    in_keys: Sequence[NestedKey],
    *,
    num_primitives: int,
    spec: TensorSpec | None = None,
    action_key: NestedKey = "action",
    return_log_prob: bool = True,
    low: float = -1.0,
    high: float = 1.0,
    arg_mask: torch.Tensor | None = None,
) -> ProbabilisticActor:
    """A :class:`~torchrl.modules.ProbabilisticActor` over the **flat** layout
    (:class:`HybridActionDistribution`).

    Args:
        network: maps the ``in_keys`` tensors to ``(logits (K,), loc (A,), scale (A,))``, e.g. an
            encoder followed by :class:`HybridHead`.
        in_keys: the observation entries the network reads.
        num_primitives: ``K``.
        spec: the flat action spec (``env.action_spec``).
        action_key: where the flat action is written.
        return_log_prob: also write ``"action_log_prob"`` (one tensor of batch shape; PPO needs it).
        low, high: bounds of the flat action.
        arg_mask: which args each primitive reads, bool ``(K, A)``
            (:func:`~torchrl_raps.modules.arg_mask`): log-probs and entropy count only the chosen
            primitive's args (what PPO should score); ``None``: every arg.

    The intermediate ``"logits"``, ``"loc"`` and ``"scale"`` entries are written too. Sampling
    follows the exploration type: ``RANDOM`` (the default, and what collectors set) draws a sample,
    ``DETERMINISTIC`` takes :attr:`HybridActionDistribution.deterministic_sample`.

    Examples:
        >>> net = nn.Sequential(nn.Linear(5, 16), nn.ELU(), HybridHead(16, 3, 4))
        >>> actor = make_hybrid_actor(net, ["observation"], num_primitives=3)
        >>> from tensordict import TensorDict
        >>> td = actor(TensorDict(observation=torch.zeros(2, 5), batch_size=[2]))
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([2, 7]), torch.Size([2]))
    """
    module = TensorDictModule(network, in_keys=list(in_keys), out_keys=["logits", "loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["logits", "loc", "scale"],
        out_keys=[action_key],
        spec=spec,
        distribution_class=HybridActionDistribution,
        distribution_kwargs={
            "num_primitives": num_primitives,
            "low": low,
            "high": high,
            "arg_mask": arg_mask,
        },
        return_log_prob=return_log_prob,
        default_interaction_type=InteractionType.RANDOM,
    )


def make_composite_actor(
    network: nn.Module,
    in_keys: Sequence[NestedKey],
    *,
    spec: TensorSpec | None = None,
    action_key: NestedKey = "action",
    return_log_prob: bool = True,
    arg_mask: torch.Tensor | None = None,
) -> ProbabilisticActor:
    """A :class:`~torchrl.modules.ProbabilisticActor` over the **composite** layout.

    A tensordict :class:`~tensordict.nn.CompositeDistribution`
    (:class:`~torchrl_raps.modules.HybridCompositeDistribution`) of a
    :class:`~torchrl.modules.OneHotCategorical` for ``(action_key, "primitive")`` (int64 one-hot)
    and a :class:`TanhNormalWithEntropy` in ``[-1, 1]`` for ``(action_key, "args")``. The network
    is the same as for :func:`make_hybrid_actor` (``(logits, loc, scale)``); its outputs are
    written under ``("params", "primitive", "logits")``, ``("params", "args", "loc" | "scale")``.

    Log-probs follow tensordict's ``composite_lp_aggregate()`` (``False`` by default): one entry per
    leaf, ``(action_key, "primitive_log_prob")`` and ``(action_key, "args_log_prob")``; their sum
    equals :meth:`HybridActionDistribution.log_prob` of the same choice in the flat layout.
    :class:`~torchrl.objectives.ClipPPOLoss` accepts this; losses that need one log-prob tensor
    (DreamerV3's actor loss, SAC) need the flat layout. The one-hot is not reparameterisable
    (int64), so this actor has no ``rsample`` path.

    Args:
        network: maps the ``in_keys`` tensors to ``(logits (K,), loc (A,), scale (A,))``.
        in_keys: the observation entries the network reads.
        spec: the composite action spec (``env.action_spec``).
        action_key: the composite action entry.
        return_log_prob: also write the per-leaf log-probs.
        arg_mask: which args each primitive reads, bool ``(K, A)``: the args leaf's log-prob and
            entropy count only the chosen primitive's args
            (:class:`~torchrl_raps.modules.HybridCompositeDistribution`); ``None``:
            every arg, as tensordict's plain ``CompositeDistribution``.

    Examples:
        >>> net = nn.Sequential(nn.Linear(5, 16), nn.ELU(), HybridHead(16, 3, 4))
        >>> actor = make_composite_actor(net, ["observation"])
        >>> from tensordict import TensorDict
        >>> td = actor(TensorDict(observation=torch.zeros(2, 5), batch_size=[2]))
        >>> td["action", "primitive"].dtype, td["action", "args"].shape
        (torch.int64, torch.Size([2, 4]))
    """
    action = (action_key,) if isinstance(action_key, str) else tuple(action_key)
    module = TensorDictModule(
        network,
        in_keys=list(in_keys),
        out_keys=[
            ("params", "primitive", "logits"),
            ("params", "args", "loc"),
            ("params", "args", "scale"),
        ],
    )
    return ProbabilisticActor(
        module,
        in_keys=["params"],
        out_keys=[(*action, "primitive"), (*action, "args")],
        spec=spec,
        distribution_class=HybridCompositeDistribution,
        distribution_kwargs={
            "distribution_map": {"primitive": OneHotCategorical, "args": TanhNormalWithEntropy},
            "name_map": {"primitive": (*action, "primitive"), "args": (*action, "args")},
            "extra_kwargs": {"args": {"event_dims": 1}},
            **({} if arg_mask is None else {"arg_mask": arg_mask}),
        },
        return_log_prob=return_log_prob,
        default_interaction_type=InteractionType.RANDOM,
    )


def make_tanh_normal_actor(
    network: nn.Module,
    in_keys: Sequence[NestedKey],
    *,
    spec: TensorSpec | None = None,
    low: float | torch.Tensor = -1.0,
    high: float | torch.Tensor = 1.0,
    action_key: NestedKey = "action",
    return_log_prob: bool = True,
) -> ProbabilisticActor:
    """A :class:`~torchrl.modules.ProbabilisticActor` for raw actions: a tanh-normal.

    The distribution is :class:`TanhNormalWithEntropy`.

    Args:
        network: maps the ``in_keys`` tensors to ``(loc, scale)``, e.g. :class:`TanhNormalHead`.
        in_keys: the observation entries the network reads.
        spec: the action spec.
        low, high: action bounds.
        action_key: where the action is written.
        return_log_prob: also write ``"action_log_prob"``.

    Examples:
        >>> net = nn.Sequential(nn.Linear(5, 8), TanhNormalHead(8, 2))
        >>> actor = make_tanh_normal_actor(net, ["observation"])
        >>> from tensordict import TensorDict
        >>> actor(TensorDict(observation=torch.zeros(5))).get("action").shape
        torch.Size([2])
    """
    module = TensorDictModule(network, in_keys=list(in_keys), out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=spec,
        distribution_class=TanhNormalWithEntropy,
        distribution_kwargs={"low": low, "high": high, "event_dims": 1},
        return_log_prob=return_log_prob,
        default_interaction_type=InteractionType.RANDOM,
    )


def rescore_actions(actor: ProbabilisticActor, tensordict: TensorDictBase) -> TensorDictBase:
    """Write the actor's log-probs of the actions ``tensordict`` holds, as its loss scores them.

    TorchRL's ``ProbabilisticActor`` scores a :class:`~tensordict.nn.CompositeDistribution`'s
    sample leaf by leaf (``torchrl.modules.distributions.sample_and_log_prob``), so a composite
    actor with ``arg_mask`` writes the args' log-prob of **every** arg at collection, while its
    distribution's ``log_prob`` (what :class:`~torchrl.objectives.ClipPPOLoss` computes) counts
    only the chosen primitive's. Rescoring the batch with the weights that collected it makes the
    stored behaviour log-probs the same measure; a flat actor needs none of this.

    Args:
        actor: the composite actor (:func:`make_composite_actor`) with the collection's weights.
        tensordict: a collected batch, with the composite ``"action"``.

    Returns:
        ``tensordict``, its per-leaf ``*_log_prob`` entries replaced (without autograd).
    """
    with torch.no_grad():
        dist = actor.get_dist(tensordict)
        with set_composite_lp_aggregate(False):
            scored = dist.log_prob(tensordict.select(*actor.out_keys, strict=False))
    return tensordict.update(scored)
