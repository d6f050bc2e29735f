"""Policy heads for RAPS: the hybrid action distribution, encoders, and actor / critic factories."""
from __future__ import annotations

from torchrl_raps.modules.actors import (
    HybridHead,
    TanhNormalHead,
    make_actor,
    make_composite_actor,
    make_critic,
    make_hybrid_actor,
    make_qvalue,
    make_sac_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.modules.distributions import (
    HybridActionDistribution,
    TanhNormalWithEntropy,
    tanh_normal_entropy,
)
from torchrl_raps.modules.encoders import ConvEncoder, StateEncoder

__all__ = [
    "ConvEncoder",
    "HybridActionDistribution",
    "HybridHead",
    "StateEncoder",
    "TanhNormalHead",
    "TanhNormalWithEntropy",
    "make_actor",
    "make_composite_actor",
    "make_critic",
    "make_hybrid_actor",
    "make_qvalue",
    "make_sac_actor",
    "make_tanh_normal_actor",
    "tanh_normal_entropy",
]

# HybridSACLoss's actor and critic (composite layout)
from torchrl_raps.modules.hybrid_sac_heads import (  # noqa: E402
    HybridQValueNetwork,
    arg_mask,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
)

__all__ += ["HybridQValueNetwork", "arg_mask", "make_hybrid_qvalue", "make_hybrid_sac_actor"]
