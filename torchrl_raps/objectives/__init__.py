"""Dreamer-RAPS losses: world model (RSSM + decoder + reward + continuation), REINFORCE actor,
value;
and :class:`HybridSACLoss`, SAC on the composite hybrid action
(:mod:`~torchrl_raps.objectives.hybrid_sac`).

Pure loss math lives in :mod:`torchrl_raps.objectives.functional`; TorchRL ``LossModule`` s in
:mod:`~torchrl_raps.objectives.world_model` and :mod:`~torchrl_raps.objectives.behaviour`.
"""

from __future__ import annotations

from torchrl_raps.objectives.behaviour import (
    DreamerRAPSActorLoss,
    DreamerRAPSValueLoss,
    imagine,
    make_latent_actor,
    make_latent_value,
)
from torchrl_raps.objectives.functional import (
    continuation_weights,
    kl_balance_loss,
    lambda_return,
    raps_discount,
    reinforce_actor_loss,
    weighted_value_loss,
)
from torchrl_raps.objectives.hybrid_sac import (
    HybridSACLoss,
    hybrid_arg_mask,
    hybrid_policy_sample,
    hybrid_soft_value,
    hybrid_target_entropies,
    temperature_loss,
)
from torchrl_raps.objectives.world_model import (
    RSSM,
    DreamerRAPSModelLoss,
    DreamerRAPSWorldModel,
    LayerNormGRUCell,
    PixelDecoder,
)

__all__ = [
    "DreamerRAPSActorLoss",
    "DreamerRAPSModelLoss",
    "DreamerRAPSValueLoss",
    "DreamerRAPSWorldModel",
    "HybridSACLoss",
    "LayerNormGRUCell",
    "PixelDecoder",
    "RSSM",
    "continuation_weights",
    "hybrid_arg_mask",
    "hybrid_policy_sample",
    "hybrid_soft_value",
    "hybrid_target_entropies",
    "imagine",
    "kl_balance_loss",
    "lambda_return",
    "make_latent_actor",
    "make_latent_value",
    "raps_discount",
    "reinforce_actor_loss",
    "temperature_loss",
    "weighted_value_loss",
]
