"""Policy heads and actor / critic factories for RAPS (flat or composite hybrid actions) and raw envs."""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from tensordict.nn import CompositeDistribution, InteractionType, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import MLP, OneHotCategorical, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.distributions import HybridActionDistribution, TanhNormalWithEntropy
from torchrl_raps.modules.encoders import ConvEncoder, StateEncoder
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = [
    "HybridHead",
    "TanhNormalHead",
    "make_hybrid_actor",
    "make_composite_actor",
    "make_tanh_normal_actor",
    "make_actor",
    "make_critic",
    "make_qvalue",
    "make_sac_actor",
]


def _gaussian_params(raw_loc, raw_scale, mean_scale: float, min_std: float, std_bias: float):
    loc = mean_scale * torch.tanh(raw_loc / mean_scale)
    scale = F.softplus(raw_scale + std_bias) + min_std
    return loc, scale


class TanhNormalHead(nn.Module):
    """``features -> (loc, scale)`` of a tanh-normal over ``num_args`` values.

    The authors' Dreamer parametrisation: ``loc = mean_scale * tanh(m / mean_scale)``,
    ``scale = softplus(s + std_bias) + min_std`` (pre-tanh; ``std_bias=0`` starts near 0.8).

    Args:
        in_features: size of the features.
        num_args: number of continuous values.
        mean_scale: bound of the pre-tanh mean.
        min_std: lower bound of the pre-tanh std.
        std_bias: added to the raw std before the softplus.

    Examples:
        >>> loc, scale = TanhNormalHead(8, 3)(torch.zeros(2, 8))
        >>> loc.shape, bool((scale > 0.1).all())
        (torch.Size([2, 3]), True)
    """

    def __init__(
        self, in_features: int, num_args: int, *, mean_scale: float = 5.0, min_std: float = 0.1, std_bias: float = 0.0
    ) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, 2 * num_args)
        self.num_args = num_args
        self.mean_scale, self.min_std, self.std_bias = mean_scale, min_std, std_bias

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw_loc, raw_scale = self.linear(features).split([self.num_args, self.num_args], -1)
        return _gaussian_params(raw_loc, raw_scale, self.mean_scale, self.min_std, self.std_bias)


class HybridHead(nn.Module):
    """``features -> (logits, loc, scale)``: ``K`` primitive logits and the tanh-normal of all ``A`` args.

    One linear layer ``[K logits | A means | A stds]`` as in the authors' Dreamer actor (the args do
    not depend on the chosen primitive); ``loc`` and ``scale`` as :class:`TanhNormalHead`.

    Args:
        in_features: size of the features.
        num_primitives: ``K``.
        num_args: ``A``.
        mean_scale, min_std, std_bias: see :class:`TanhNormalHead`.

    Examples:
        >>> logits, loc, scale = HybridHead(8, 4, 6)(torch.zeros(2, 8))
        >>> logits.shape, loc.shape, scale.shape
        (torch.Size([2, 4]), torch.Size([2, 6]), torch.Size([2, 6]))
    """

    def __init__(
        self,
        in_features: int,
        num_primitives: int,
        num_args: int,
        *,
        mean_scale: float = 5.0,
        min_std: float = 0.1,
        std_bias: float = 0.0,
    ) -> None:
        super().__init__()
        self.linear = nn.Linear(in_features, num_primitives + 2 * num_args)
        self.num_primitives, self.num_args = num_primitives, num_args
        self.mean_scale, self.min_std, self.std_bias = mean_scale, min_std, std_bias

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logits, raw_loc, raw_scale = self.linear(features).split(
            [self.num_primitives, self.num_args, self.num_args], -1
        )
        loc, scale = _gaussian_params(raw_loc, raw_scale, self.mean_scale, self.min_std, self.std_bias)
        return logits, loc, scale


# ---------------------------------------------------------------------- actors from a network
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
) -> ProbabilisticActor:
    """A :class:`~torchrl.modules.ProbabilisticActor` over the **flat** layout (:class:`HybridActionDistribution`).

    Args:
        network: maps the ``in_keys`` tensors to ``(logits (K,), loc (A,), scale (A,))``, e.g. an
            encoder followed by :class:`HybridHead`.
        in_keys: the observation entries the network reads.
        num_primitives: ``K``.
        spec: the flat action spec (``env.action_spec``).
        action_key: where the flat action is written.
        return_log_prob: also write ``"action_log_prob"`` (one tensor of batch shape; PPO needs it).
        low, high: bounds of the flat action.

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
        distribution_kwargs={"num_primitives": num_primitives, "low": low, "high": high},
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
) -> ProbabilisticActor:
    """A :class:`~torchrl.modules.ProbabilisticActor` over the **composite** layout.

    A tensordict :class:`~tensordict.nn.CompositeDistribution` of a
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
        out_keys=[("params", "primitive", "logits"), ("params", "args", "loc"), ("params", "args", "scale")],
    )
    return ProbabilisticActor(
        module,
        in_keys=["params"],
        out_keys=[(*action, "primitive"), (*action, "args")],
        spec=spec,
        distribution_class=CompositeDistribution,
        distribution_kwargs={
            "distribution_map": {"primitive": OneHotCategorical, "args": TanhNormalWithEntropy},
            "name_map": {"primitive": (*action, "primitive"), "args": (*action, "args")},
            "extra_kwargs": {"args": {"event_dims": 1}},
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
    """A :class:`~torchrl.modules.ProbabilisticActor` with a :class:`TanhNormalWithEntropy` (raw actions).

    Args:
        network: maps the ``in_keys`` tensors to ``(loc, scale)``, e.g. :class:`TanhNormalHead`.
        in_keys: the observation entries the network reads.
        spec: the action spec.
        low, high: action bounds.
        action_key: where the action is written.
        return_log_prob: also write ``"action_log_prob"``.

    Examples:
        >>> actor = make_tanh_normal_actor(nn.Sequential(nn.Linear(5, 8), TanhNormalHead(8, 2)), ["observation"])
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


# ---------------------------------------------------------------------- env introspection
def _action_layout(env: EnvBase, library: PrimitiveLibrary | None) -> tuple[str, PrimitiveLibrary | None]:
    """``("flat" | "composite", library)`` for a RAPS env, ``("raw", None)`` otherwise."""
    from torchrl_raps.envs import primitive_transform_of  # envs -> modules stays one-way at import time

    spec = _hybrid_spec(env.action_spec)
    if library is None:
        try:
            library = primitive_transform_of(env).library
        except ValueError:
            # a batched RAPS env (SerialEnv/ParallelEnv) hides its transform but still writes the
            # transform's outputs: building a raw actor for it would silently be wrong
            if isinstance(spec, Composite) or "low_level_steps" in env.full_observation_spec.keys(True, True):
                raise ValueError(
                    f"{type(env).__name__} is a RAPS env but no PrimitiveTransform was found in it "
                    "(e.g. a batched env): pass library=... explicitly"
                ) from None
            return "raw", None
    if isinstance(spec, Composite):
        keys = set(spec.keys())
        if keys != {"primitive", "args"}:
            raise ValueError(f"expected a composite action with 'primitive' and 'args', got keys {sorted(keys)}")
        if spec["primitive"].shape[-1] != library.num_primitives or spec["args"].shape[-1] != library.num_args:
            raise ValueError(
                f"composite action spec (primitive {tuple(spec['primitive'].shape)}, args "
                f"{tuple(spec['args'].shape)}) does not match {library}"
            )
        return "composite", library
    if spec.shape[-1] != library.flat_dim:
        raise ValueError(
            f"flat action spec of shape {tuple(spec.shape)} does not match {library} (K + A = {library.flat_dim})"
        )
    return "flat", library


def _hybrid_spec(spec: TensorSpec) -> TensorSpec:
    """The action entry of an env's ``action_spec``.

    With one action key TorchRL returns that leaf spec; the composite layout has two leaves under
    ``"action"`` (``("action", "primitive")``, ``("action", "args")``), so ``env.action_spec`` is the
    whole ``Composite(action=Composite(primitive=..., args=...))`` and the hybrid action is its
    ``"action"`` entry.
    """
    if isinstance(spec, Composite) and set(spec.keys()) == {"action"} and isinstance(spec["action"], Composite):
        return spec["action"]
    return spec


def _observation_key(env: EnvBase, from_pixels: bool | None) -> str:
    keys = set(env.observation_spec.keys())
    if from_pixels is None:
        from_pixels = "pixels" in keys
    key = "pixels" if from_pixels else "observation"
    if key not in keys:
        raise ValueError(
            f"{type(env).__name__} has no {key!r} observation (from_pixels={from_pixels}); "
            f"its observations are {sorted(map(str, keys))}"
        )
    return key


def _encoder(env: EnvBase, obs_key: str, *, depth: int = 32) -> tuple[nn.Module, int]:
    shape = env.observation_spec[obs_key].shape
    if obs_key == "pixels":
        encoder = ConvEncoder(shape[-3], depth, image_size=shape[-1])
        if shape[-2] != shape[-1]:
            raise ValueError(f"ConvEncoder needs square pixels, got shape {tuple(shape)}")
        return encoder, encoder.out_features
    return nn.Identity(), shape[-1]


def _features(env: EnvBase, obs_key: str, hidden: int, depth: int, conv_depth: int) -> nn.Module:
    """Observation -> ``hidden`` activated features: an encoder then ``depth`` ELU layers."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    encoder, embed = _encoder(env, obs_key, depth=conv_depth)
    return nn.Sequential(encoder, StateEncoder(embed, hidden, hidden=hidden, depth=depth - 1))


def _bounds(spec: TensorSpec) -> tuple[float | torch.Tensor, float | torch.Tensor]:
    low, high = spec.space.low, spec.space.high
    if (low == low.flatten()[0]).all() and (high == high.flatten()[0]).all():
        return float(low.flatten()[0]), float(high.flatten()[0])
    return low.clone(), high.clone()


# ---------------------------------------------------------------------- factories from an env
def make_actor(
    env: EnvBase,
    *,
    from_pixels: bool | None = None,
    hidden: int = 256,
    depth: int = 2,
    conv_depth: int = 32,
    library: PrimitiveLibrary | None = None,
    mean_scale: float = 5.0,
    min_std: float = 0.1,
    std_bias: float = 0.0,
    return_log_prob: bool = True,
) -> ProbabilisticActor:
    """The actor for an env: hybrid (flat RAPS), composite (composite RAPS) or tanh-normal (raw).

    The network is ``encoder -> depth x (Linear(hidden), ELU) -> head``: the encoder is a
    :class:`ConvEncoder` on ``"pixels"`` or nothing on ``"observation"``; the head is
    :class:`HybridHead` (RAPS) or :class:`TanhNormalHead` (raw). ``K`` and ``A`` come from the env's
    :class:`~torchrl_raps.transforms.PrimitiveTransform` library, the layout from its action spec.

    Args:
        env: a RAPS env (``make_env(..., action_space="raps")``, flat or composite) or a raw one.
        from_pixels: read ``"pixels"`` (``True``) or ``"observation"`` (``False``); ``None``:
            pixels when the env has them.
        hidden: units of the hidden layers.
        depth: number of hidden layers after the encoder.
        conv_depth: channels of the first conv layer (pixels).
        library: the primitive library, for envs whose transform cannot be found (batched envs).
        mean_scale, min_std, std_bias: the tanh-normal parametrisation (:class:`TanhNormalHead`).
        return_log_prob: also write the log-prob(s) of the action.

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor` reading ``"observation"`` or ``"pixels"`` and
        writing ``"action"`` (and its log-prob).

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> actor = make_actor(env, hidden=32)
        >>> bool(env.action_spec.is_in(actor(env.reset())["action"]))
        True
    """
    layout, library = _action_layout(env, library)
    obs_key = _observation_key(env, from_pixels)
    features = _features(env, obs_key, hidden, depth, conv_depth)
    params = {"mean_scale": mean_scale, "min_std": min_std, "std_bias": std_bias}
    spec = env.action_spec
    if layout == "raw":
        low, high = _bounds(spec)
        network = nn.Sequential(features, TanhNormalHead(hidden, spec.shape[-1], **params))
        return make_tanh_normal_actor(
            network, [obs_key], spec=spec, low=low, high=high, return_log_prob=return_log_prob
        )
    assert library is not None  # narrowed by _action_layout
    network = nn.Sequential(features, HybridHead(hidden, library.num_primitives, library.num_args, **params))
    if layout == "composite":
        return make_composite_actor(network, [obs_key], spec=spec, return_log_prob=return_log_prob)
    low, high = _bounds(spec)
    if not (isinstance(low, float) and isinstance(high, float)):
        raise ValueError(f"the flat hybrid action needs one bound for all dims, got low={low}, high={high}")
    return make_hybrid_actor(
        network,
        [obs_key],
        num_primitives=library.num_primitives,
        spec=spec,
        low=low,
        high=high,
        return_log_prob=return_log_prob,
    )


def make_sac_actor(
    env: EnvBase,
    *,
    from_pixels: bool | None = None,
    hidden: int = 256,
    depth: int = 2,
    conv_depth: int = 32,
    mean_scale: float = 5.0,
    min_std: float = 1e-4,
    std_bias: float = 0.0,
    return_log_prob: bool = False,
) -> ProbabilisticActor:
    """A tanh-normal actor over the env's whole **flat** action vector, for stock :class:`~torchrl.objectives.SACLoss`.

    On a RAPS env with the flat layout this is the paper's continuous relaxation: one tanh-Gaussian
    over the ``K`` primitive scores and the ``A`` args, ``Bounded(-1, 1, (K + A,))``; the env's
    :class:`~torchrl_raps.transforms.PrimitiveTransform` takes the argmax of the scores. On a raw env
    it is a tanh-Gaussian over the raw action, in the action spec's bounds. The network is the one of
    :func:`make_actor` (``encoder -> depth x (Linear(hidden), ELU)``) with a :class:`TanhNormalHead`.

    Args:
        env: a raw env or a RAPS env with ``layout="flat"`` (the composite layout has an int64 one-hot
            that SAC cannot reparameterise: a ``ValueError`` says so).
        from_pixels: read ``"pixels"`` (``True``) or ``"observation"`` (``False``); ``None``:
            pixels when the env has them.
        hidden: units of the hidden layers.
        depth: number of hidden layers after the encoder.
        conv_depth: channels of the first conv layer (pixels).
        mean_scale, min_std, std_bias: the tanh-normal parametrisation (:class:`TanhNormalHead`);
            ``min_std`` is small by default so that SAC's entropy target, not the head, sets the noise.
        return_log_prob: also write ``"action_log_prob"`` (SAC recomputes it; off by default).

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor` reading ``"observation"`` or ``"pixels"`` and
        writing ``"action"``; ``DETERMINISTIC`` exploration gives ``tanh(loc)``.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> actor = make_sac_actor(env, hidden=32)
        >>> td = actor(env.reset())
        >>> td["action"].shape == env.action_spec.shape, bool(env.action_spec.is_in(td["action"]))
        (True, True)
    """
    spec = env.action_spec
    if isinstance(spec, Composite):
        raise ValueError(
            "make_sac_actor needs a flat action vector (make_env(..., layout='flat') or a raw env), got "
            f"a composite action spec with keys {sorted(map(str, spec.keys(True, True)))}"
        )
    obs_key = _observation_key(env, from_pixels)
    features = _features(env, obs_key, hidden, depth, conv_depth)
    params = {"mean_scale": mean_scale, "min_std": min_std, "std_bias": std_bias}
    low, high = _bounds(spec)
    network = nn.Sequential(features, TanhNormalHead(hidden, spec.shape[-1], **params))
    return make_tanh_normal_actor(network, [obs_key], spec=spec, low=low, high=high, return_log_prob=return_log_prob)


def make_critic(
    env: EnvBase, *, from_pixels: bool | None = None, hidden: int = 256, depth: int = 2, conv_depth: int = 32
) -> ValueOperator:
    """A state-value network ``V(s)``: ``"observation"`` or ``"pixels"`` -> ``"state_value"`` (1,).

    Args:
        env: any env with ``"observation"`` (or ``"pixels"``).
        from_pixels, hidden, depth, conv_depth: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach")
        >>> make_critic(env, hidden=32)(env.reset())["state_value"].shape
        torch.Size([1])
    """
    obs_key = _observation_key(env, from_pixels)
    network = nn.Sequential(_features(env, obs_key, hidden, depth, conv_depth), nn.Linear(hidden, 1))
    return ValueOperator(network, in_keys=[obs_key])


class _QValueNetwork(nn.Module):
    def __init__(self, encoder: nn.Module, embed: int, action_dim: int, hidden: int, depth: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.action_dim = action_dim
        self.mlp = MLP(
            in_features=embed + action_dim, out_features=1, num_cells=[hidden] * depth, activation_class=nn.ELU
        )

    def forward(self, observation: torch.Tensor, *actions: torch.Tensor) -> torch.Tensor:
        action = torch.cat([a.to(torch.get_default_dtype()) for a in actions], -1)
        if action.shape[-1] != self.action_dim:
            raise ValueError(f"Q-value network expects actions of size {self.action_dim}, got shape {tuple(action.shape)}")
        return self.mlp(torch.cat([self.encoder(observation), action], -1))


def make_qvalue(
    env: EnvBase,
    *,
    from_pixels: bool | None = None,
    hidden: int = 256,
    depth: int = 2,
    conv_depth: int = 32,
    library: PrimitiveLibrary | None = None,
) -> ValueOperator:
    """A Q-network ``Q(s, a)`` for SAC: (observation, action) -> ``"state_action_value"`` (1,).

    The action is the flat ``K + A`` vector (RAPS flat layout, the paper's continuous relaxation) or
    the raw action; for the composite layout the float one-hot and the args are concatenated.

    Args:
        env: a RAPS or raw env.
        from_pixels, hidden, depth, conv_depth, library: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> td = env.rand_action(env.reset())
        >>> make_qvalue(env, hidden=32)(td)["state_action_value"].shape
        torch.Size([1])
    """
    layout, library = _action_layout(env, library)
    obs_key = _observation_key(env, from_pixels)
    encoder, embed = _encoder(env, obs_key, depth=conv_depth)
    if layout == "composite":
        assert library is not None
        action_keys: list[NestedKey] = [("action", "primitive"), ("action", "args")]
        action_dim = library.flat_dim
    else:
        action_keys = ["action"]
        action_dim = env.action_spec.shape[-1]
    network = _QValueNetwork(encoder, embed, action_dim, hidden, depth)
    return ValueOperator(network, in_keys=[obs_key, *action_keys], out_keys=["state_action_value"])
