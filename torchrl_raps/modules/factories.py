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
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import (
    make_composite_actor,
    make_hybrid_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.modules.encoders import CatInputs, ConvEncoder, StateEncoder
from torchrl_raps.modules.heads import HybridHead, TanhNormalHead
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = [
    "action_layout",
    "hybrid_action_spec",
    "make_actor",
    "make_critic",
    "make_qvalue",
    "observation_encoder",
    "observation_features",
    "observation_keys",
]


# ---------------------------------------------------------------------- reading the specs
def hybrid_action_spec(spec: TensorSpec) -> TensorSpec:
    """The action entry of an env's ``action_spec``.

    With one action key TorchRL returns that leaf spec. The composite layout has two leaves under
    ``"action"`` (``("action", "primitive")`` and ``("action", "args")``), so ``env.action_spec``
    is the whole ``Composite(action=Composite(primitive=..., args=...))`` and the hybrid action is
    its ``"action"`` entry.

    Examples:
        >>> from torchrl.data import Bounded, OneHot
        >>> action = Composite(primitive=OneHot(3), args=Bounded(-1, 1, (2,)))
        >>> sorted(hybrid_action_spec(Composite(action=action)).keys())
        ['args', 'primitive']
    """
    if (
        isinstance(spec, Composite)
        and set(spec.keys()) == {"action"}
        and isinstance(spec["action"], Composite)
    ):
        return spec["action"]
    return spec


def action_layout(
    env: EnvBase, library: PrimitiveLibrary | None = None
) -> tuple[str, int | None, int | None]:
    """``(layout, K, A)`` of an env's action: ``"composite"``, ``"flat"`` (RAPS) or ``"raw"``.

    The composite layout (``primitive`` one-hot and ``args``) gives ``K`` and ``A`` by itself; a flat
    vector is RAPS only with a ``library`` (``K`` and ``A`` are not in a flat spec). A flat env that
    writes ``"low_level_steps"`` (what :class:`~torchrl_raps.transforms.PrimitiveTransform` adds)
    without a library is an error rather than silently a raw action.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> action_layout(make_env("toy", "reach", layout="composite"))
        ('composite', 14, 17)
        >>> action_layout(make_env("toy", "reach", action_space="raw"))
        ('raw', None, None)
    """
    spec = hybrid_action_spec(env.action_spec)
    if isinstance(spec, Composite):
        keys = set(spec.keys())
        if keys != {"primitive", "args"}:
            raise ValueError(
                f"expected a composite action with 'primitive' and 'args', got keys {sorted(keys)}"
            )
        k, a = spec["primitive"].shape[-1], spec["args"].shape[-1]
        if library is not None and (k, a) != (library.num_primitives, library.num_args):
            raise ValueError(
                f"composite action spec (primitive {tuple(spec['primitive'].shape)}, args "
                f"{tuple(spec['args'].shape)}) does not match {library}"
            )
        return "composite", k, a
    if library is None:
        if "low_level_steps" in env.full_observation_spec.keys(True, True):
            raise ValueError(
                f"{type(env).__name__} is a RAPS env with the flat layout: pass library=... "
                "(torchrl_raps.envs.primitive_transform_of(env).library)"
            )
        return "raw", None, None
    if spec.shape[-1] != library.flat_dim:
        raise ValueError(
            f"flat action spec of shape {tuple(spec.shape)} does not match {library} (K + A = "
            f"{library.flat_dim})"
        )
    return "flat", library.num_primitives, library.num_args


def observation_keys(
    env: EnvBase, in_keys: Sequence[NestedKey] | None = None, from_pixels: bool | None = None
) -> list[NestedKey]:
    """The observation entries a network reads: ``in_keys``, else ``["pixels"]`` or
    ``["observation"]``.

    ``from_pixels=None`` picks ``"pixels"`` when the env has them. Every key must be in the env's
    observation spec.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> observation_keys(make_env("toy", "reach"))
        ['observation']
    """
    spec = env.observation_spec
    available = set(spec.keys(True, True))
    if in_keys is None:
        if from_pixels is None:
            from_pixels = "pixels" in available
        in_keys = ["pixels" if from_pixels else "observation"]
    elif from_pixels is not None:
        raise ValueError("pass in_keys or from_pixels, not both")
    keys = list(in_keys)
    missing = [key for key in keys if key not in available]
    if not keys or missing:
        raise ValueError(
            f"{type(env).__name__} has no observation {missing or keys} to read; its observations "
            f"are {sorted(map(str, available))}"
        )
    return keys


def observation_encoder(
    env: EnvBase, keys: Sequence[NestedKey], *, channels: int = 32
) -> tuple[nn.Module, int]:
    """``(encoder, embedding size)`` for the entries ``keys``, fed as one tensor each.

    One image entry (``(C, H, W)``, square) gets a :class:`ConvEncoder`; vector entries are
    concatenated on their last dim (:class:`CatInputs` when there are several).

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> encoder, size = observation_encoder(make_env("toy", "reach"), ["observation"])
        >>> type(encoder).__name__, size
        ('Identity', 18)
    """
    shapes = [env.observation_spec[key].shape for key in keys]
    if len(shapes) == 1 and len(shapes[0]) >= 3:
        shape = shapes[0]
        if shape[-2] != shape[-1]:
            raise ValueError(f"ConvEncoder needs square pixels, got shape {tuple(shape)}")
        encoder = ConvEncoder(shape[-3], channels, image_size=shape[-1])
        return encoder, encoder.out_features
    if any(len(shape) != 1 for shape in shapes):
        raise ValueError(
            "several observation entries are concatenated, so each must be a vector; got shapes "
            f"{dict(zip(map(str, keys), map(tuple, shapes)))}"
        )
    embed = sum(shape[-1] for shape in shapes)
    return (nn.Identity() if len(keys) == 1 else CatInputs(nn.Identity())), embed


def observation_features(
    env: EnvBase,
    keys: Sequence[NestedKey],
    hidden: int,
    num_layers: int,
    conv_channels: int,
    head: nn.Module | None = None,
) -> nn.Module:
    """Observation entries -> ``hidden`` features: an encoder then ``num_layers`` ELU layers, then
    ``head`` when given. The module takes one tensor per key.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> net = observation_features(make_env("toy", "reach"), ["observation"], 8, 1, 32)
        >>> net(torch.zeros(2, 18)).shape
        torch.Size([2, 8])
    """
    if num_layers < 1:
        raise ValueError(f"num_layers must be >= 1, got {num_layers}")
    encoder, embed = observation_encoder(env, keys, channels=conv_channels)
    trunk = StateEncoder(embed, hidden, hidden=hidden, num_layers=num_layers - 1)
    if isinstance(encoder, CatInputs):  # the concatenation first, so that one module takes *keys
        return CatInputs(trunk if head is None else nn.Sequential(trunk, head))
    features = nn.Sequential(encoder, trunk)
    return features if head is None else nn.Sequential(features, head)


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
    mean_scale: float = 5.0,
    min_std: float | None = None,
    std_bias: float = 0.0,
    return_log_prob: bool | None = None,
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
        mean_scale, min_std, std_bias: the tanh-normal parametrisation (:class:`TanhNormalHead`).
            ``min_std`` defaults to ``1e-4`` when ``relaxed`` (SAC's entropy target, not the head,
            sets the noise) and to ``0.1`` otherwise.
        return_log_prob: also write the log-prob(s) of the action; default ``not relaxed`` (PPO
            needs it, SAC recomputes it).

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
    if relaxed:
        if isinstance(spec, Composite):
            raise ValueError(
                "make_actor(relaxed=True) needs a flat action vector (make_env(..., layout='flat') "
                "or a raw env), got a composite action spec with keys "
                f"{sorted(map(str, spec.keys(True, True)))}"
            )
        layout, num_primitives, num_args = "raw", None, None
    else:
        layout, num_primitives, num_args = action_layout(env, library)
    keys = observation_keys(env, in_keys, from_pixels)
    params = {"mean_scale": mean_scale, "min_std": min_std, "std_bias": std_bias}
    if layout == "raw":
        low, high = _bounds(spec)
        head = TanhNormalHead(hidden, spec.shape[-1], **params)
        network = observation_features(env, keys, hidden, num_layers, conv_channels, head)
        return make_tanh_normal_actor(
            network, keys, spec=spec, low=low, high=high, return_log_prob=return_log_prob
        )
    head = HybridHead(hidden, num_primitives, num_args, **params)
    network = observation_features(env, keys, hidden, num_layers, conv_channels, head)
    if layout == "composite":
        return make_composite_actor(network, keys, spec=spec, return_log_prob=return_log_prob)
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
    keys = observation_keys(env, in_keys, from_pixels)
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
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.action_dim = action_dim
        self.num_observations = num_observations
        self.mlp = MLP(
            in_features=embed + action_dim,
            out_features=1,
            num_cells=[hidden] * num_layers,
            activation_class=nn.ELU,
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
) -> ValueOperator:
    """A Q-network ``Q(s, a)`` for SAC: (observation entries, action) -> ``"state_action_value"``.

    The action is the flat ``K + A`` vector (RAPS flat layout, the paper's continuous relaxation) or
    the raw action; for the composite layout the float one-hot and the args are concatenated.

    Args:
        env: a RAPS or raw env.
        in_keys, from_pixels, hidden, num_layers, conv_channels, library: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift", action_space="raw")
        >>> td = env.rand_action(env.reset())
        >>> make_qvalue(env, hidden=32)(td)["state_action_value"].shape
        torch.Size([1])
    """
    layout, num_primitives, num_args = action_layout(env, library)
    keys = observation_keys(env, in_keys, from_pixels)
    encoder, embed = observation_encoder(env, keys, channels=conv_channels)
    if layout == "composite":
        action_keys: list[NestedKey] = [("action", "primitive"), ("action", "args")]
        action_dim = num_primitives + num_args
    else:
        action_keys = ["action"]
        action_dim = env.action_spec.shape[-1]
    network = QValueNetwork(
        encoder,
        embed,
        action_dim,
        hidden=hidden,
        num_layers=num_layers,
        num_observations=len(keys),
    )
    return ValueOperator(network, in_keys=[*keys, *action_keys], out_keys=["state_action_value"])
