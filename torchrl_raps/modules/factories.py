"""Actor / critic factories from an env's specs: the network (encoder + MLP + head) and its wrapper.

The factories read only specs: the observation spec (the ``in_keys`` entries, by default
``"pixels"`` or ``"observation"``), the action spec (raw, RAPS flat or RAPS composite layout) and,
for the RAPS flat layout, the :class:`~torchrl_raps.primitives.PrimitiveLibrary` passed in as
``library=`` (``torchrl_raps.envs.primitive_transform_of(env).library`` finds it on a RAPS env).
They never look inside an env's transforms.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import (
    make_composite_actor,
    make_hybrid_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.modules.heads import GaussianHead, HybridHead, TanhNormalHead
from torchrl_raps.modules.specs import (
    action_layout,
    hybrid_action_spec,
    network_inputs,
    observation_encoder,
    observation_features,
)
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["QValueNetwork", "make_actor", "make_critic", "make_qvalue"]


def _bounds(spec: TensorSpec) -> tuple[float | torch.Tensor, float | torch.Tensor]:
    low, high = spec.space.low, spec.space.high
    if (low == low.flatten()[0]).all() and (high == high.flatten()[0]).all():
        return float(low.flatten()[0]), float(high.flatten()[0])
    return low.clone(), high.clone()


# ---------------------------------------------------------------------- factories from an env
def make_actor(
    env: EnvBase,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    library: PrimitiveLibrary | None = None,
    relaxed: bool = False,
    gaussian: bool = False,
    mean_scale: float = 5.0,
    min_std: float | None = None,
    std_bias: float = 0.0,
    return_log_prob: bool | None = None,
    arg_mask: torch.Tensor | None = None,
    activation: type[nn.Module] = nn.ELU,
    encoder: tuple[nn.Module, int] | None = None,
) -> ProbabilisticActor:
    """The actor for an env: hybrid (flat RAPS), composite (composite RAPS) or tanh-normal (raw).

    The network is ``encoder -> num_layers x (Linear(hidden), ELU) -> head``: the encoder is a
    :class:`ConvEncoder` on an image entry, or the concatenation of the vector entries; the head is
    :class:`HybridHead` (RAPS) or :class:`TanhNormalHead` (raw, and ``relaxed``). The layout and,
    for the composite layout, ``K`` and ``A`` come from the env's action spec (see
    :func:`action_layout`); the flat RAPS layout needs ``library``.

    With ``relaxed=True`` the actor is one tanh-normal over the env's whole **flat** action vector,
    for stock :class:`~torchrl.objectives.SACLoss`: on a RAPS env with the flat layout this is the
    paper's continuous relaxation over the ``K`` primitive scores and the ``A`` args (the env's
    transform takes the argmax of the scores); on a raw env it is the raw-action actor.

    Args:
        env: a RAPS env (``make_env(..., action_space="raps")``, flat or composite) or a raw one.
        in_keys: the observation entries to read, concatenated (e.g. ``["observation",
            "desired_goal"]``); default ``["pixels"]`` or ``["observation"]`` (see ``from_pixels``).
        from_pixels: without ``in_keys``, read ``"pixels"`` (``True``) or ``"observation"``
            (``False``); ``None``: pixels when the env has them.
        hidden: units of the hidden layers.
        num_layers: number of hidden layers after the encoder (at least 1).
        conv_channels: channels of the first conv layer (pixels), doubled at each of the next three.
        library: the primitive library of a flat-layout RAPS env.
        relaxed: a tanh-normal over the whole flat action (SAC's continuous relaxation). The
            composite layout has an int64 one-hot that cannot be reparameterised: a ``ValueError``
            says so.
        gaussian: an unbounded diagonal Gaussian over the whole flat action
            (:class:`GaussianHead`: the authors' PPO relaxation, a state-independent std starting
            at 1); the env clips what leaves the action's bounds (a RAPS env clips the args and
            decodes the scores). Flat actions only, like ``relaxed``.
        mean_scale, min_std, std_bias: the tanh-normal parametrisation (:class:`TanhNormalHead`).
            ``min_std`` defaults to ``1e-4`` when ``relaxed`` (SAC's entropy target, not the head,
            sets the noise) and to ``0.1`` otherwise.
        return_log_prob: also write the log-prob(s) of the action; default ``not relaxed`` (PPO
            needs it, SAC recomputes it).
        arg_mask: RAPS only: which args each primitive reads, bool ``(K, A)``
            (:func:`~torchrl_raps.modules.arg_mask`); log-probs and entropy then count only the
            chosen primitive's args. ``None``: every arg (the authors' Dreamer actor).
        activation: the hidden layers' activation class (the authors' RAD SAC: ``nn.ReLU``).
        encoder: ``(module, embedding size)`` in place of the encoder the env's specs give:
            a learned encoder run outside the network (RAD's, say), the ``in_keys`` (required)
            holding what it feeds this network.

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor` reading ``in_keys`` and writing ``"action"``
        (and its log-prob).

    Examples:
        >>> from torchrl_raps.envs import make_env, primitive_transform_of
        >>> env = make_env("toy", "lift")
        >>> actor = make_actor(env, hidden=32, library=primitive_transform_of(env).library)
        >>> bool(env.action_spec.is_in(actor(env.reset())["action"]))
        True
        >>> sac_actor = make_actor(env, hidden=32, relaxed=True)
        >>> sac_actor(env.reset())["action"].shape == env.action_spec.shape
        True
    """
    if min_std is None:
        min_std = 1e-4 if relaxed else 0.1
    if return_log_prob is None:
        return_log_prob = not relaxed
    spec = env.action_spec
    keys = network_inputs(env, in_keys, from_pixels, encoder)
    if relaxed and gaussian:
        raise ValueError(
            "make_actor: relaxed (tanh-normal) and gaussian (unbounded) exclude each other"
        )
    if relaxed or gaussian:
        if isinstance(spec, Composite):
            option = "relaxed" if relaxed else "gaussian"
            raise ValueError(
                f"make_actor({option}=True) needs a flat action vector (make_env(..., "
                "layout='flat') or a raw env), got a composite action spec with keys "
                f"{sorted(map(str, spec.keys(True, True)))}"
            )
        layout, num_primitives, num_args = "raw", None, None
    else:
        layout, num_primitives, num_args = action_layout(env, library)
    params = {"mean_scale": mean_scale, "min_std": min_std, "std_bias": std_bias}
    if arg_mask is not None and layout == "raw":
        raise ValueError(
            "arg_mask says which args each primitive reads: it needs a RAPS env with the flat or "
            "composite layout, not raw actions or relaxed=True"
        )
    if gaussian:
        network = observation_features(
            env,
            keys,
            hidden,
            num_layers,
            conv_channels,
            GaussianHead(hidden, spec.shape[-1]),
            activation,
            encoder,
        )
        module = TensorDictModule(network, in_keys=list(keys), out_keys=["loc", "scale"])
        return ProbabilisticActor(
            module,
            in_keys=["loc", "scale"],
            spec=spec,
            distribution_class=IndependentNormal,
            return_log_prob=return_log_prob,
            default_interaction_type=InteractionType.RANDOM,
        )
    if layout == "raw":
        low, high = _bounds(spec)
        head = TanhNormalHead(hidden, spec.shape[-1], **params)
        network = observation_features(
            env, keys, hidden, num_layers, conv_channels, head, activation, encoder
        )
        return make_tanh_normal_actor(
            network, keys, spec=spec, low=low, high=high, return_log_prob=return_log_prob
        )
    head = HybridHead(hidden, num_primitives, num_args, **params)
    network = observation_features(
        env, keys, hidden, num_layers, conv_channels, head, activation, encoder
    )
    if layout == "composite":
        return make_composite_actor(
            network, keys, spec=spec, return_log_prob=return_log_prob, arg_mask=arg_mask
        )
    low, high = _bounds(spec)
    if not (isinstance(low, float) and isinstance(high, float)):
        raise ValueError(
            f"the flat hybrid action needs one bound for all dims, got low={low}, high={high}"
        )
    return make_hybrid_actor(
        network,
        keys,
        num_primitives=num_primitives,
        spec=spec,
        low=low,
        high=high,
        return_log_prob=return_log_prob,
        arg_mask=arg_mask,
    )


def make_critic(
    env: EnvBase,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
) -> ValueOperator:
    """A state-value network ``V(s)``: the observation entries -> ``"state_value"`` (1,).

    Args:
        env: any env with the ``in_keys`` observations.
        in_keys, from_pixels, hidden, num_layers, conv_channels: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach")
        >>> make_critic(env, hidden=32)(env.reset())["state_value"].shape
        torch.Size([1])
    """
    keys = network_inputs(env, in_keys, from_pixels, None)
    head = nn.Linear(hidden, 1)
    network = observation_features(env, keys, hidden, num_layers, conv_channels, head)
    return ValueOperator(network, in_keys=keys, out_keys=["state_value"])


class QValueNetwork(nn.Module):
    """``Q(s, a)`` on ``[encoder(observations), actions]`` -> ``(*batch, 1)``.

    ``forward(*observations, *actions)``: the first ``num_observations`` inputs are encoded (see
    :func:`observation_encoder`), the rest are the action tensors, concatenated as floats.

    Args:
        encoder: the observation encoder (``nn.Identity`` for one state vector).
        embed: size of the encoder's output.
        action_dim: total size of the action tensors.
        hidden: units of the hidden layers.
        num_layers: number of hidden layers.
        num_observations: how many of the inputs are observations.

    Examples:
        >>> net = QValueNetwork(nn.Identity(), 3, 2, hidden=8, num_layers=1)
        >>> net(torch.zeros(4, 3), torch.zeros(4, 2)).shape
        torch.Size([4, 1])
    """

    def __init__(
        self,
        encoder: nn.Module,
        embed: int,
        action_dim: int,
        *,
        hidden: int,
        num_layers: int,
        num_observations: int = 1,
        activation: type[nn.Module] = nn.ELU,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.action_dim = action_dim
        self.num_observations = num_observations
        self.mlp = MLP(
            in_features=embed + action_dim,
            out_features=1,
            num_cells=[hidden] * num_layers,
            activation_class=activation,
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        observations, actions = inputs[: self.num_observations], inputs[self.num_observations :]
        action = torch.cat([a.to(torch.get_default_dtype()) for a in actions], -1)
        if action.shape[-1] != self.action_dim:
            raise ValueError(
                f"Q-value network expects actions of size {self.action_dim}, got shape "
                f"{tuple(action.shape)}"
            )
        return self.mlp(torch.cat([self.encoder(*observations), action], -1))


def make_qvalue(
    env: EnvBase,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    library: PrimitiveLibrary | None = None,
    activation: type[nn.Module] = nn.ELU,
    encoder: tuple[nn.Module, int] | None = None,
) -> ValueOperator:
    """A Q-network ``Q(s, a)`` for SAC: (observation entries, action) -> ``"state_action_value"``.

    The action is the flat ``K + A`` vector (RAPS flat layout, the paper's continuous relaxation) or
    the raw action; for the composite layout the float one-hot and the args are concatenated.

    Args:
        env: a RAPS or raw env.
        in_keys, from_pixels, hidden, num_layers, conv_channels: as :func:`make_actor`.
        library: checked against the action spec when given (``Q`` needs only the action's size).
        activation: the hidden layers' activation class (the authors' RAD SAC: ``nn.ReLU``).
        encoder: ``(module, embedding size)`` in place of the encoder the env's specs give:
            a learned encoder run outside the network (RAD's, say), the ``in_keys`` (required)
            holding what it feeds this network.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> td = env.rand_action(env.reset())
        >>> make_qvalue(env, hidden=32)(td)["state_action_value"].shape
        torch.Size([1])
    """
    keys = network_inputs(env, in_keys, from_pixels, encoder)
    encoder, embed = encoder or observation_encoder(env, keys, channels=conv_channels)
    if isinstance(hybrid_action_spec(env.action_spec), Composite):
        _, num_primitives, num_args = action_layout(env, library)
        action_keys: list[NestedKey] = [("action", "primitive"), ("action", "args")]
        action_dim = num_primitives + num_args
    else:  # a flat vector, RAPS or raw: Q needs only its size
        if library is not None:
            action_layout(env, library)
        action_keys = ["action"]
        action_dim = env.action_spec.shape[-1]
    network = QValueNetwork(
        encoder,
        embed,
        action_dim,
        hidden=hidden,
        num_layers=num_layers,
        num_observations=len(keys),
        activation=activation,
    )
    return ValueOperator(network, in_keys=[*keys, *action_keys], out_keys=["state_action_value"])
