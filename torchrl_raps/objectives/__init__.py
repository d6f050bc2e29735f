"""Dreamer-RAPS losses (world model, REINFORCE actor, value) and :class:`HybridSACLoss`, SAC on
the composite hybrid action (:mod:`~torchrl_raps.objectives.hybrid_sac`), and
:class:`Plan2ExploreLoss`, the ensemble of reward-free exploration
(:mod:`~torchrl_raps.objectives.exploration`).

Pure loss math lives in :mod:`torchrl_raps.objectives.functional` (Dreamer) and
:mod:`~torchrl_raps.objectives.hybrid_functional` (hybrid SAC); the Dreamer losses are in
:mod:`~torchrl_raps.objectives.world_model` and :mod:`~torchrl_raps.objectives.behaviour`.
The networks they train (RSSM, decoder, latent actor and value) are in :mod:`torchrl_raps.modules`.
"""

from __future__ import annotations

from torchrl_raps.objectives.behaviour import DreamerRAPSActorLoss, DreamerRAPSValueLoss
from torchrl_raps.objectives.exploration import Plan2ExploreLoss
from torchrl_raps.objectives.functional import (
    continuation_weights,
    kl_balance_loss,
    lambda_return,
    raps_discount,
    reinforce_actor_loss,
    weighted_value_loss,
)
from torchrl_raps.objectives.hybrid_functional import (
    hybrid_arg_mask,
    hybrid_policy_sample,
    hybrid_soft_value,
    hybrid_target_entropies,
    temperature_loss,
)
from torchrl_raps.objectives.hybrid_sac import HybridSACLoss
from torchrl_raps.objectives.world_model import DreamerRAPSModelLoss

__all__ = [
    "DreamerRAPSActorLoss",
    "DreamerRAPSModelLoss",
    "DreamerRAPSValueLoss",
    "HybridSACLoss",
    "Plan2ExploreLoss",
    "continuation_weights",
    "hybrid_arg_mask",
    "hybrid_policy_sample",
    "hybrid_soft_value",
    "hybrid_target_entropies",
    "kl_balance_loss",
    "lambda_return",
    "raps_discount",
    "reinforce_actor_loss",
    "temperature_loss",
    "weighted_value_loss",
]
