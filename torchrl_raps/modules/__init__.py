"""Policy networks for RAPS: hybrid action distributions, encoders, heads, actors, factories.

Layers, one way: ``tanh_normal``, ``distributions``, ``composite``, ``encoders`` and ``heads`` know
only tensors; ``actors`` wraps a network into a :class:`~torchrl.modules.ProbabilisticActor`;
``factories`` and ``hybrid_sac`` build networks from an env's specs (and, where the specs cannot
say it, a :class:`~torchrl_raps.primitives.PrimitiveLibrary` passed in).
"""

from __future__ import annotations

from torchrl_raps.modules.actors import (
    make_composite_actor,
    make_hybrid_actor,
    make_tanh_normal_actor,
    rescore_actions,
)
from torchrl_raps.modules.composite import HybridCompositeDistribution
from torchrl_raps.modules.disagreement import OneStepEnsemble
from torchrl_raps.modules.distributions import HybridActionDistribution
from torchrl_raps.modules.encoders import CatInputs, ConvEncoder, RADEncoder, RADHead, StateEncoder
from torchrl_raps.modules.exploration import (
    AuthorsRandomPolicy,
    WarmupPolicy,
    authors_random_action,
    explore_hybrid,
)
from torchrl_raps.modules.factories import QValueNetwork, make_actor, make_critic, make_qvalue
from torchrl_raps.modules.heads import GaussianHead, HybridHead, TanhNormalHead
from torchrl_raps.modules.hybrid_sac import (
    HybridQValueNetwork,
    arg_mask,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
)
from torchrl_raps.modules.latent import imagine, make_latent_actor, make_latent_value
from torchrl_raps.modules.rad import RAD_CONV, RAD_EMBEDDING, RADFeatures
from torchrl_raps.modules.tanh_normal import TanhNormalWithEntropy, tanh_normal_entropy
from torchrl_raps.modules.world_model import (
    RSSM,
    DreamerRAPSWorldModel,
    LayerNormGRUCell,
    PixelDecoder,
    StateDecoder,
)

__all__ = [
    "CatInputs",
    "ConvEncoder",
    "DreamerRAPSWorldModel",
    "HybridActionDistribution",
    "HybridCompositeDistribution",
    "GaussianHead",
    "HybridHead",
    "HybridQValueNetwork",
    "LayerNormGRUCell",
    "OneStepEnsemble",
    "PixelDecoder",
    "RAD_CONV",
    "RAD_EMBEDDING",
    "RADEncoder",
    "RADFeatures",
    "RADHead",
    "RSSM",
    "StateDecoder",
    "StateEncoder",
    "TanhNormalHead",
    "TanhNormalWithEntropy",
    "arg_mask",
    "AuthorsRandomPolicy",
    "WarmupPolicy",
    "authors_random_action",
    "explore_hybrid",
    "imagine",
    "make_actor",
    "make_composite_actor",
    "make_critic",
    "make_hybrid_actor",
    "make_hybrid_qvalue",
    "make_hybrid_sac_actor",
    "make_latent_actor",
    "make_latent_value",
    "make_qvalue",
    "make_tanh_normal_actor",
    "QValueNetwork",
    "rescore_actions",
    "tanh_normal_entropy",
]
