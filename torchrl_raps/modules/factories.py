"""Actor / critic factories from an env's specs: the network (encoder + MLP + head) and its wrapper.

The factories read only specs: the observation spec (``"pixels"`` or ``"observation"``), the action
spec (raw, RAPS flat or RAPS composite layout) and, for RAPS, the :class:`PrimitiveLibrary` (passed
in, or found on the env's transforms). They import no env module.
"""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import (
    make_composite_actor,
    make_hybrid_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.modules.encoders import ConvEncoder, StateEncoder
from torchrl_raps.modules.heads import HybridHead, TanhNormalHead
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["library_of", "make_actor", "make_critic", "make_qvalue"]


# ---------------------------------------------------------------------- env introspection
def library_of(env: EnvBase) -> PrimitiveLibrary | None:
    """The :class:`PrimitiveLibrary` of the first transform of ``env`` that carries one, or
    ``None``.

    Duck-typed on a ``library`` attribute (what :class:`~torchrl_raps.transforms.PrimitiveTransform`
    has), so this module needs no env or transform import. Batched envs hide their sub-envs'
    transforms: pass ``library=`` to the factories there.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> library_of(make_env("toy", "lift")).num_primitives
        14
    """
    while isinstance(env, TransformedEnv):
        transform = env.transform
        for t in transform if isinstance(transform, Compose) else [transform]:
            library = getattr(t, "library", None)
            if isinstance(library, PrimitiveLibrary):
                return library
        env = env.base_env
    return None


def _action_layout(
    env: EnvBase, library: PrimitiveLibrary | None
) -> tuple[str, PrimitiveLibrary | None]:
    """``("flat" | "composite", library)`` for a RAPS env, ``("raw", None)`` otherwise."""
    spec = _hybrid_spec(env.action_spec)
    if library is None:
        library = library_of(env)
    if library is None:
        # a batched RAPS env (SerialEnv/ParallelEnv) hides its transform but still writes the
        # transform's outputs: building a raw actor for it would silently be wrong
        if isinstance(spec, Composite) or "low_level_steps" in env.full_observation_spec.keys(
            True, True
        ):
            raise ValueError(
                f"{type(env).__name__} is a RAPS env but no PrimitiveTransform was found in it "
                "(e.g. a batched env): pass library=... explicitly"
            )
        return "raw", None
    if isinstance(spec, Composite):
        keys = set(spec.keys())
        if keys != {"primitive", "args"}:
            raise ValueError(
                f"expected a composite action with 'primitive' and 'args', got keys {sorted(keys)}"
            )
        if (
            spec["primitive"].shape[-1] != library.num_primitives
            or spec["args"].shape[-1] != library.num_args
        ):
            raise ValueError(
                f"composite action spec (primitive {tuple(spec['primitive'].shape)}, args "
                f"{tuple(spec['args'].shape)}) does not match {library}"
            )
        return "composite", library
    if spec.shape[-1] != library.flat_dim:
        raise ValueError(
            f"flat action spec of shape {tuple(spec.shape)} does not match {library} (K + A = "
            f"{library.flat_dim})"
        )
    return "flat", library


def _hybrid_spec(spec: TensorSpec) -> TensorSpec:
    """The action entry of an env's ``action_spec``.

    With one action key TorchRL returns that leaf spec; the composite layout has two leaves under
    ``"action"`` (``("action", "primitive")``, ``("action", "args")``), so ``env.action_spec`` is
    the
    whole ``Composite(action=Composite(primitive=..., args=...))`` and the hybrid action is its
    ``"action"`` entry.
    """
    if (
        isinstance(spec, Composite)
        and set(spec.keys()) == {"action"}
        and isinstance(spec["action"], Composite)
    ):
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


def _encoder(env: EnvBase, obs_key: str, *, channels: int = 32) -> tuple[nn.Module, int]:
    shape = env.observation_spec[obs_key].shape
    if obs_key == "pixels":
        encoder = ConvEncoder(shape[-3], channels, image_size=shape[-1])
        if shape[-2] != shape[-1]:
            raise ValueError(f"ConvEncoder needs square pixels, got shape {tuple(shape)}")
        return encoder, encoder.out_features
    return nn.Identity(), shape[-1]


def _features(
    env: EnvBase, obs_key: str, hidden: int, num_layers: int, conv_channels: int
) -> nn.Module:
    """Observation -> ``hidden`` activated features: an encoder then ``num_layers`` ELU layers."""
    if num_layers < 1:
        raise ValueError(f"num_layers must be >= 1, got {num_layers}")
    encoder, embed = _encoder(env, obs_key, channels=conv_channels)
    return nn.Sequential(
        encoder, StateEncoder(embed, hidden, hidden=hidden, num_layers=num_layers - 1)
    )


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
    :class:`ConvEncoder` on ``"pixels"`` or nothing on ``"observation"``; the head is
    :class:`HybridHead` (RAPS) or :class:`TanhNormalHead` (raw, and ``relaxed``). ``K`` and ``A``
    come from the library (passed in, or the env's
    :class:`~torchrl_raps.transforms.PrimitiveTransform`
    one, see :func:`library_of`), the layout from the env's action spec.

    With ``relaxed=True`` the actor is one tanh-normal over the env's whole **flat** action vector,
    for stock :class:`~torchrl.objectives.SACLoss`: on a RAPS env with the flat layout this is the
    paper's continuous relaxation over the ``K`` primitive scores and the ``A`` args (the env's
    transform takes the argmax of the scores); on a raw env it is the raw-action actor.

    Args:
        env: a RAPS env (``make_env(..., action_space="raps")``, flat or composite) or a raw one.
        from_pixels: read ``"pixels"`` (``True``) or ``"observation"`` (``False``); ``None``:
            pixels when the env has them.
        hidden: units of the hidden layers.
        num_layers: number of hidden layers after the encoder (at least 1).
        conv_channels: channels of the first conv layer (pixels), doubled at each of the next three.
        library: the primitive library, for envs whose transform cannot be found (batched envs).
        relaxed: a tanh-normal over the whole flat action (SAC's continuous relaxation). The
            composite layout has an int64 one-hot that cannot be reparameterised: a ``ValueError``
            says so.
        mean_scale, min_std, std_bias: the tanh-normal parametrisation (:class:`TanhNormalHead`);
            ``min_std`` defaults to ``1e-4`` when ``relaxed`` (SAC's entropy target, not the head,
            sets the noise) and ``0.1`` otherwise.
        return_log_prob: also write the log-prob(s) of the action; default ``not relaxed`` (PPO
            needs it, SAC recomputes it).

    Returns:
        A :class:`~torchrl.modules.ProbabilisticActor` reading ``"observation"`` or ``"pixels"`` and
        writing ``"action"`` (and its log-prob).

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> actor = make_actor(env, hidden=32)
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
                "or a "
                "raw env), got a composite action spec with keys "
                f"{sorted(map(str, spec.keys(True, True)))}"
            )
        layout = "raw"
    else:
        layout, library = _action_layout(env, library)
    obs_key = _observation_key(env, from_pixels)
    features = _features(env, obs_key, hidden, num_layers, conv_channels)
    params = {"mean_scale": mean_scale, "min_std": min_std, "std_bias": std_bias}
    if layout == "raw":
        low, high = _bounds(spec)
        network = nn.Sequential(features, TanhNormalHead(hidden, spec.shape[-1], **params))
        return make_tanh_normal_actor(
            network, [obs_key], spec=spec, low=low, high=high, return_log_prob=return_log_prob
        )
    assert library is not None  # narrowed by _action_layout
    network = nn.Sequential(
        features, HybridHead(hidden, library.num_primitives, library.num_args, **params)
    )
    if layout == "composite":
        return make_composite_actor(network, [obs_key], spec=spec, return_log_prob=return_log_prob)
    low, high = _bounds(spec)
    if not (isinstance(low, float) and isinstance(high, float)):
        raise ValueError(
            f"the flat hybrid action needs one bound for all dims, got low={low}, high={high}"
        )
    return make_hybrid_actor(
        network,
        [obs_key],
        num_primitives=library.num_primitives,
        spec=spec,
        low=low,
        high=high,
        return_log_prob=return_log_prob,
    )


def make_critic(
    env: EnvBase,
    *,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
) -> ValueOperator:
    """A state-value network ``V(s)``: ``"observation"`` or ``"pixels"`` -> ``"state_value"`` (1,).

    Args:
        env: any env with ``"observation"`` (or ``"pixels"``).
        from_pixels, hidden, num_layers, conv_channels: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach")
        >>> make_critic(env, hidden=32)(env.reset())["state_value"].shape
        torch.Size([1])
    """
    obs_key = _observation_key(env, from_pixels)
    network = nn.Sequential(
        _features(env, obs_key, hidden, num_layers, conv_channels), nn.Linear(hidden, 1)
    )
    return ValueOperator(network, in_keys=[obs_key])


class _QValueNetwork(nn.Module):
    def __init__(
        self, encoder: nn.Module, embed: int, action_dim: int, hidden: int, num_layers: int
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.action_dim = action_dim
        self.mlp = MLP(
            in_features=embed + action_dim,
            out_features=1,
            num_cells=[hidden] * num_layers,
            activation_class=nn.ELU,
        )

    def forward(self, observation: torch.Tensor, *actions: torch.Tensor) -> torch.Tensor:
        action = torch.cat([a.to(torch.get_default_dtype()) for a in actions], -1)
        if action.shape[-1] != self.action_dim:
            raise ValueError(
                f"Q-value network expects actions of size {self.action_dim}, got shape "
                f"{tuple(action.shape)}"
            )
        return self.mlp(torch.cat([self.encoder(observation), action], -1))


def make_qvalue(
    env: EnvBase,
    *,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    library: PrimitiveLibrary | None = None,
) -> ValueOperator:
    """A Q-network ``Q(s, a)`` for SAC: (observation, action) -> ``"state_action_value"`` (1,).

    The action is the flat ``K + A`` vector (RAPS flat layout, the paper's continuous relaxation) or
    the raw action; for the composite layout the float one-hot and the args are concatenated.

    Args:
        env: a RAPS or raw env.
        from_pixels, hidden, num_layers, conv_channels, library: as :func:`make_actor`.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift")
        >>> td = env.rand_action(env.reset())
        >>> make_qvalue(env, hidden=32)(td)["state_action_value"].shape
        torch.Size([1])
    """
    layout, library = _action_layout(env, library)
    obs_key = _observation_key(env, from_pixels)
    encoder, embed = _encoder(env, obs_key, channels=conv_channels)
    if layout == "composite":
        assert library is not None
        action_keys: list[NestedKey] = [("action", "primitive"), ("action", "args")]
        action_dim = library.flat_dim
    else:
        action_keys = ["action"]
        action_dim = env.action_spec.shape[-1]
    network = _QValueNetwork(encoder, embed, action_dim, hidden, num_layers)
    return ValueOperator(network, in_keys=[obs_key, *action_keys], out_keys=["state_action_value"])
