"""Dreamer-RAPS world model (:class:`DreamerRAPSWorldModel`): an RSSM with a layer-normed GRU, a
pixel decoder, and reward and continuation heads, trained by
:class:`~torchrl_raps.objectives.DreamerRAPSModelLoss`.

TorchRL's :class:`~torchrl.modules.models.model_based.RSSMPrior` uses a plain ``GRUCell`` (no layer
norm), so the RSSM here is a compact one at RAPS' sizes (``rlkit/.../world_models.py``): Gaussian
stochastic state 50, deterministic state 200, RSSM hidden 200 (the paper's table), heads 400 wide
("model hidden size"), embedding 1024. The encoder is TorchRL's
:class:`~torchrl.modules.models.model_based.ObsEncoder` (run channels-last, ~1.4x faster on CPU).
The decoder is the same network as TorchRL's
:class:`~torchrl.modules.models.model_based.ObsDecoder`, with its first transposed convolution
(1x1 -> 5x5) written as a ``Linear`` (forward + backward ~1.45x faster on CPU, 300 frames, one
thread). TorchRL's own RSSM lives in ``torchrl/modules/models/model_based.py``, beside this one's
place in :mod:`torchrl_raps.modules`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchrl.modules import MLP
from torchrl.modules.models.model_based import ObsEncoder

__all__ = [
    "DreamerRAPSWorldModel",
    "LayerNormGRUCell",
    "PixelDecoder",
    "RSSM",
    "StateDecoder",
]

IMAGE_SHAPE = (3, 64, 64)


def _std(raw: Tensor, min_std: float = 0.1) -> Tensor:
    # RAPS' "sigmoid2": 2 * sigmoid(x / 2) + min_std, in (min_std, 2 + min_std).
    return 2.0 * torch.sigmoid(raw / 2.0) + min_std


def _scalar_head(in_features: int, hidden: int, depth: int) -> MLP:
    # A head on the features [state, belief]: depth hidden ELU layers, one output.
    return MLP(
        in_features=in_features,
        out_features=1,
        depth=depth,
        num_cells=hidden,
        activation_class=nn.ELU,
    )


class LayerNormGRUCell(nn.Module):
    """DreamerV2's GRU cell: one linear map of ``[x, h]``, layer norm, update-gate bias -1.

    Args:
        input_size: size of ``x``.
        hidden_size: size of ``h``.
    """

    def __init__(self, input_size: int, hidden_size: int) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.linear = nn.Linear(input_size + hidden_size, 3 * hidden_size)
        self.norm = nn.LayerNorm(3 * hidden_size)

    def forward(self, x: Tensor, h: Tensor) -> Tensor:
        parts = self.norm(self.linear(torch.cat([x, h], -1)))
        reset, cand, update = parts.split(self.hidden_size, -1)
        cand = torch.tanh(torch.sigmoid(reset) * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * h


class RSSM(nn.Module):
    """Recurrent state-space model with Gaussian stochastic state (DreamerV2 layout, RAPS sizes).

    ``belief`` is the deterministic GRU state ``h``, ``state`` the stochastic ``z`` (TorchRL's
    names). The prior is ``p(z_t | h_t)`` with ``h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}])``, the
    posterior ``q(z_t | h_t, e_t)`` with ``e_t`` the image embedding. Standard deviations are
    ``2 sigmoid(x/2) + 0.1``.

    Args:
        action_dim: size of the flat action.
        embedding_dim: size of the observation embedding.
        stoch: stochastic state size.
        deter: deterministic state size.
        hidden: width of the RSSM's MLPs.
    """

    def __init__(
        self,
        action_dim: int,
        embedding_dim: int,
        *,
        stoch: int = 50,
        deter: int = 200,
        hidden: int = 200,
    ) -> None:
        super().__init__()
        self.stoch, self.deter = stoch, deter
        # Linear([z, a]) and Linear([h, e]) split by input so the action / embedding parts run
        # once for the whole sequence (same function as one Linear over the concatenation).
        self.img_in_state = nn.Linear(stoch, hidden)
        self.img_in_action = nn.Linear(action_dim, hidden, bias=False)
        self.gru = LayerNormGRUCell(hidden, deter)
        self.prior_head = nn.Sequential(
            nn.Linear(deter, hidden), nn.ELU(), nn.Linear(hidden, 2 * stoch)
        )
        self.post_in_belief = nn.Linear(deter, hidden, bias=False)
        self.post_in_embed = nn.Linear(embedding_dim, hidden)
        self.post_out = nn.Linear(hidden, 2 * stoch)

    def initial(self, batch: int, *, device=None, dtype=None) -> tuple[Tensor, Tensor]:
        """Zero ``(state, belief)`` for ``batch`` sequences."""
        z = torch.zeros(batch, self.stoch, device=device, dtype=dtype)
        return z, torch.zeros(batch, self.deter, device=device, dtype=dtype)

    def prior(self, belief: Tensor) -> tuple[Tensor, Tensor]:
        """``(mean, std)`` of ``p(z | h)``."""
        mean, raw = self.prior_head(belief).chunk(2, -1)
        return mean, _std(raw)

    def img_step(self, state: Tensor, belief: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        """One imagined step: ``(z, h, a) -> (z' ~ p(. | h'), h')``."""
        x = F.elu(self.img_in_state(state) + self.img_in_action(action.to(state.dtype)))
        belief = self.gru(x, belief)
        mean, std = self.prior(belief)
        return mean + std * torch.randn_like(std), belief

    def obs_step(
        self, state: Tensor, belief: Tensor, action: Tensor, embedding: Tensor
    ) -> tuple[Tensor, Tensor]:
        """One filtering step (acting): ``(z, h, a, e') -> (z' ~ q(. | h', e'), h')``."""
        x = F.elu(self.img_in_state(state) + self.img_in_action(action.to(state.dtype)))
        belief = self.gru(x, belief)
        mean, raw = self.post_out(
            F.elu(self.post_in_belief(belief) + self.post_in_embed(embedding))
        ).chunk(2, -1)
        std = _std(raw)
        return mean + std * torch.randn_like(std), belief

    def observe(self, embedding: Tensor, action: Tensor) -> dict[str, Tensor]:
        """Filters ``[B, T]`` embeddings; ``action[:, t]`` is the action that led to frame ``t``.

        Starts from the zero state. Returns ``[B, T, .]`` tensors: ``state`` (posterior sample),
        ``belief``, ``post_mean``, ``post_std``, ``prior_mean``, ``prior_std``.
        """
        batch, steps = embedding.shape[:2]
        state, belief = self.initial(batch, device=embedding.device, dtype=embedding.dtype)
        embed_in = self.post_in_embed(embedding)
        action_in = self.img_in_action(action.to(embedding.dtype))
        beliefs, states, means, stds = [], [], [], []
        for t in range(steps):
            belief = self.gru(F.elu(self.img_in_state(state) + action_in[:, t]), belief)
            hidden = F.elu(self.post_in_belief(belief) + embed_in[:, t])
            mean, raw = self.post_out(hidden).chunk(2, -1)
            std = _std(raw)
            state = mean + std * torch.randn_like(std)
            beliefs.append(belief), states.append(state), means.append(mean), stds.append(std)
        belief_seq = torch.stack(beliefs, 1)
        # The prior is off the recurrent path, so it runs once on the whole sequence.
        prior_mean, prior_std = self.prior(belief_seq)
        return {
            "state": torch.stack(states, 1),
            "belief": belief_seq,
            "post_mean": torch.stack(means, 1),
            "post_std": torch.stack(stds, 1),
            "prior_mean": prior_mean,
            "prior_std": prior_std,
        }


class PixelDecoder(nn.Module):
    """64x64 RGB decoder: TorchRL's ``ObsDecoder`` network (Dreamer's), first layer as a ``Linear``.

    ``Linear(feature -> 32 c) -> ReLU -> ConvT(32 c -> 4 c, 5) -> ReLU -> ConvT(-> 2 c, 5) -> ReLU
    -> ConvT(-> c, 6) -> ReLU -> ConvT(-> 3, 6)`` with ``c = channels``, stride 2. The first
    transposed convolution sees a 1x1 input, so it is written as a matrix product (``to_grid``)
    plus a per-channel bias.

    Args:
        feature_dim: input size (``stoch + deter``).
        channels: channel multiplier (32 in the paper).
    """

    def __init__(self, feature_dim: int, channels: int = 32) -> None:
        super().__init__()
        self.channels = channels
        self.fc = nn.Linear(feature_dim, 32 * channels)
        self.to_grid = nn.Linear(32 * channels, 4 * channels * 25, bias=False)
        self.grid_bias = nn.Parameter(torch.zeros(4 * channels, 1, 1))
        # In-place ReLUs: a transposed convolution's backward needs its input, not its output, so
        # each activation is stored once (less memory and one copy fewer per layer).
        self.deconv = nn.Sequential(
            nn.ReLU(inplace=True),
            nn.ConvTranspose2d(4 * channels, 2 * channels, 5, stride=2),
            nn.ReLU(inplace=True),
            nn.ConvTranspose2d(2 * channels, channels, 6, stride=2),
            nn.ReLU(inplace=True),
            nn.ConvTranspose2d(channels, 3, 6, stride=2),
        )

    def forward(self, features: Tensor) -> Tensor:
        batch = features.shape[:-1]
        grid = self.to_grid(F.relu(self.fc(features.reshape(-1, features.shape[-1]))))
        grid = grid.view(-1, 4 * self.channels, 5, 5) + self.grid_bias
        return self.deconv(grid).view(*batch, *IMAGE_SHAPE)


class StateDecoder(nn.Module):
    """``[state, belief] -> observation vector``: an MLP of ``num_layers`` ELU layers (the mean of a
    unit Gaussian, as :class:`PixelDecoder`'s pixels are), for a world model of state input.

    Examples:
        >>> StateDecoder(20, 39, hidden=32)(torch.zeros(4, 7, 20)).shape
        torch.Size([4, 7, 39])
    """

    def __init__(
        self, feature_dim: int, observation_dim: int, *, hidden: int = 400, num_layers: int = 2
    ) -> None:
        super().__init__()
        self.net = MLP(
            in_features=feature_dim,
            out_features=observation_dim,
            depth=num_layers,
            num_cells=hidden,
            activation_class=nn.ELU,
        )

    def forward(self, features: Tensor) -> Tensor:
        return self.net(features)


class DreamerRAPSWorldModel(nn.Module):
    """Encoder + :class:`RSSM` + decoder + reward head + continuation head (RAPS' ``WorldModel``).

    Features are ``[state, belief]``. The reward head is an MLP with 2 hidden layers, the
    continuation head (Bernoulli logits) one with 3, both ``hidden`` wide with ELU.

    From 64x64 pixels (the paper's) by default; with ``observation_dim`` from a state vector
    instead, through an MLP encoder (2 ELU layers of ``hidden``, embedding ``hidden``) and a
    :class:`StateDecoder`: what a CPU run can afford (no convolutions).

    Args:
        action_dim: size of the flat action (``K + A`` for RAPS).
        stoch, deter, rssm_hidden, hidden: sizes (paper: 50, 200, 200, 400).
        channels: conv channel multiplier (32: embedding 1024); pixels only.
        observation_dim: the state vector's size; ``None``: pixels.

    Examples:
        >>> wm = DreamerRAPSWorldModel(action_dim=29)
        >>> wm.encode(torch.zeros(2, 3, 64, 64, dtype=torch.uint8)).shape
        torch.Size([2, 1024])
    """

    def __init__(
        self,
        action_dim: int,
        *,
        stoch: int = 50,
        deter: int = 200,
        rssm_hidden: int = 200,
        hidden: int = 400,
        channels: int = 32,
        observation_dim: int | None = None,
    ) -> None:
        super().__init__()
        self.action_dim = action_dim
        self.from_pixels = observation_dim is None
        if self.from_pixels:
            self.observation_shape = IMAGE_SHAPE
            # Four stride-2 convolutions take 64x64 to 2x2 with 8 c channels: 32 c features.
            self.embedding_dim = 32 * channels
            # Channels-last convolutions: ~1.4x faster encoder forward + backward on CPU (oneDNN).
            self.encoder = ObsEncoder(channels=channels, num_layers=4, in_channels=3).to(
                memory_format=torch.channels_last
            )
        else:
            self.observation_shape = (observation_dim,)
            self.embedding_dim = hidden
            self.encoder = MLP(
                in_features=observation_dim,
                out_features=hidden,
                depth=1,
                num_cells=hidden,
                activation_class=nn.ELU,
                activate_last_layer=True,
            )
        # built in this order (encoder, RSSM, decoder): the pixel model's init draws as before
        self.rssm = RSSM(
            action_dim, self.embedding_dim, stoch=stoch, deter=deter, hidden=rssm_hidden
        )
        if self.from_pixels:
            self.decoder = PixelDecoder(stoch + deter, channels)
        else:
            self.decoder = StateDecoder(stoch + deter, observation_dim, hidden=hidden)
        self.reward_head = _scalar_head(stoch + deter, hidden, depth=2)
        self.continuation_head = _scalar_head(stoch + deter, hidden, depth=3)

    def preprocess(self, observation: Tensor) -> Tensor:
        """What the encoder reads and the decoder reconstructs: uint8 ``[0, 255]`` or float
        ``[0, 1]`` pixels -> float in ``[-0.5, 0.5]``; a state vector -> float, as it is."""
        shape = self.observation_shape
        if tuple(observation.shape[-len(shape) :]) != shape:
            raise ValueError(
                f"observations must be [..., {', '.join(map(str, shape))}], got shape "
                f"{tuple(observation.shape)}"
            )
        if not self.from_pixels:
            return observation.float()
        if observation.dtype == torch.uint8:
            return observation.float().div_(255.0).sub_(0.5)
        if not observation.is_floating_point():
            raise TypeError(f"pixels must be uint8 or floating point, got {observation.dtype}")
        return observation - 0.5

    def embed(self, observation: Tensor) -> Tensor:
        """Embeds preprocessed observations ``[..., *observation_shape]`` ->
        ``[..., embedding_dim]``."""
        if not self.from_pixels:
            return self.encoder(observation)
        flat = observation.reshape(-1, *IMAGE_SHAPE).contiguous(memory_format=torch.channels_last)
        return self.encoder(flat).reshape(*observation.shape[:-3], self.embedding_dim)

    def encode(self, observation: Tensor) -> Tensor:
        """Embeds raw observations (pixels ``[..., 3, 64, 64]`` or state vectors) ->
        ``[..., embedding_dim]``."""
        return self.embed(self.preprocess(observation))

    def reward(self, state: Tensor, belief: Tensor) -> Tensor:
        """Predicted reward ``[..., 1]`` at the latent ``(state, belief)``."""
        return self.reward_head(state, belief)

    def continuation(self, state: Tensor, belief: Tensor) -> Tensor:
        """Predicted discount ``P(continue) * gamma`` (the probability of the Bernoulli head)."""
        return torch.sigmoid(self.continuation_head(state, belief))
