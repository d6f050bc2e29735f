"""RAD's shared pixel encoder for SAC, as the authors' RAPS SAC ran it (``rad/rad/curl_sac.py``).

The critic's :class:`~torchrl_raps.modules.RADEncoder` (convs, then a 50-d LayerNorm + tanh head)
is trained by the critic loss alone. The actor reads the same convs' features **detached**, under
a head of its own (LayerNorm, no tanh), so the actor loss never moves the convs. The twin critics
share the one encoder, whose target copy follows it with its own Polyak weight (0.05 where the
critics' heads use 0.01). A stock TorchRL SAC loss copies every parameter of its critic per twin
(and could not tell the actor's share from the critic's), so the encoder runs outside the loss:
:class:`RADFeatures` writes the two inputs into the batch, and the loss's actor and critics read
them (``encoder=`` of :func:`~torchrl_raps.modules.make_actor`,
:func:`~torchrl_raps.modules.make_qvalue` and their hybrid twins).
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from torchrl_raps.modules.encoders import RADEncoder, RADHead, rad_weight_init

__all__ = ["RAD_CONV", "RAD_EMBEDDING", "RADFeatures"]

#: The convs' flattened features, detached: what the actor reads.
RAD_CONV = "rad_conv"
#: The critic encoder's output (with autograd into the encoder at ``s``): what the critics read.
RAD_EMBEDDING = "rad_embedding"


class RADFeatures(nn.Module):
    """The RAD encoder of a SAC agent, its target copy, and the entries they write.

    Called on a replayed batch, it writes at ``s``: :data:`RAD_EMBEDDING` (the critic encoder's
    output, with autograd into it) and :data:`RAD_CONV` (the conv features, detached); at ``s'``
    (``"next"``): :data:`RAD_EMBEDDING` from the target encoder and :data:`RAD_CONV` from the
    online convs, both without autograd (the value target's critics and actor).

    Args:
        in_channels: channels of the pixel entry (12 for 4 stacked RGB frames).
        image_size: side of the square pixels.
        pixels_key: the pixel entry.
        feature_dim, num_layers, num_filters: the :class:`~torchrl_raps.modules.RADEncoder`'s.

    Examples:
        >>> from tensordict import TensorDict
        >>> rad = RADFeatures(3, 64)
        >>> pixels = torch.zeros(4, 3, 64, 64, dtype=torch.uint8)
        >>> batch = TensorDict(pixels=pixels, next=TensorDict(pixels=pixels, batch_size=[4]),
        ...                    batch_size=[4])
        >>> out = rad(batch)
        >>> out[RAD_EMBEDDING].shape, out["next", RAD_CONV].shape, out[RAD_CONV].requires_grad
        (torch.Size([4, 50]), torch.Size([4, 20000]), False)
    """

    def __init__(
        self,
        in_channels: int,
        image_size: int = 64,
        *,
        pixels_key: NestedKey = "pixels",
        feature_dim: int = 50,
        num_layers: int = 4,
        num_filters: int = 32,
    ) -> None:
        super().__init__()
        self.encoder = RADEncoder(
            in_channels,
            image_size,
            feature_dim=feature_dim,
            num_layers=num_layers,
            num_filters=num_filters,
        )
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.pixels_key = pixels_key

    @property
    def conv_features(self) -> int:
        return self.encoder.conv_features

    @property
    def feature_dim(self) -> int:
        return self.encoder.out_features

    def actor_encoder(self) -> tuple[nn.Module, int]:
        """A new actor head on :data:`RAD_CONV` (RAD's: LayerNorm, no tanh), and its size: the
        ``encoder=`` of the actor's factory."""
        head = RADHead(self.conv_features, self.feature_dim, tanh=False)
        head.apply(rad_weight_init)
        return head, self.feature_dim

    def critic_encoder(self) -> tuple[nn.Module, int]:
        """The ``encoder=`` of the critic's factory: :data:`RAD_EMBEDDING` as it is."""
        return nn.Identity(), self.feature_dim

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        conv = self.encoder.features(tensordict.get(self.pixels_key))
        tensordict.set(RAD_EMBEDDING, self.encoder.head(conv))
        tensordict.set(RAD_CONV, conv.detach())
        with torch.no_grad():
            next_pixels = tensordict.get(("next", self.pixels_key))
            tensordict.set(("next", RAD_EMBEDDING), self.target_encoder(next_pixels))
            tensordict.set(("next", RAD_CONV), self.encoder.features(next_pixels))
        return tensordict

    @staticmethod
    def detached(tensordict: TensorDictBase) -> TensorDictBase:
        """A shallow copy whose :data:`RAD_EMBEDDING` is detached: the actor and temperature
        losses computed on it do not reach the encoder (RAD's ``detach_encoder=True``)."""
        out = tensordict.clone(False)
        out.set(RAD_EMBEDDING, tensordict.get(RAD_EMBEDDING).detach())
        return out

    def policy_features(self) -> TensorDictModule:
        """``pixels -> RAD_CONV``: the module before the actor when it acts (collection,
        evaluation)."""
        return TensorDictModule(self.encoder.features, [self.pixels_key], [RAD_CONV])

    @torch.no_grad()
    def update_target(self, tau: float) -> None:
        """``target <- (1 - tau) target + tau online``."""
        target = list(self.target_encoder.parameters())
        online = list(self.encoder.parameters())
        torch._foreach_lerp_(target, online, tau)
