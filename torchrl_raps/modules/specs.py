"""Reading an env's specs for the factories: the action layout and the observation entries.

These look only at specs (``env.action_spec``, ``env.observation_spec``), never inside an env's
transforms; :mod:`~torchrl_raps.modules.factories` and :mod:`~torchrl_raps.modules.hybrid_sac`
build networks with them.
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase

from torchrl_raps.modules.encoders import CatInputs, ConvEncoder, StateEncoder
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = [
    "action_layout",
    "hybrid_action_spec",
    "observation_encoder",
    "observation_features",
    "observation_keys",
]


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

    The composite layout (``primitive`` one-hot and ``args``) gives ``K`` and ``A`` by itself; a
    flat vector is RAPS only with a ``library`` (``K`` and ``A`` are not in a flat spec). A flat
    env that writes ``"low_level_steps"`` (what a
    :class:`~torchrl_raps.transforms.PrimitiveTransform` adds) but gets no library is an error,
    not silently a raw action.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> action_layout(make_env("toy", "reach", layout="composite"))
        ('composite', 14, 23)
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
            f"{type(env).__name__} has no {', '.join(map(repr, missing or keys))} observation to "
            f"read; its observations are {sorted(map(str, available))}"
        )
    return keys


def network_inputs(
    env: EnvBase,
    in_keys: Sequence[NestedKey] | None,
    from_pixels: bool | None,
    encoder: tuple[nn.Module, int] | None,
) -> list[NestedKey]:
    """The entries a network reads: :func:`observation_keys`, or with a given ``encoder`` the
    ``in_keys`` as they are (entries some other module writes, not the env's observations)."""
    if encoder is None:
        return observation_keys(env, in_keys, from_pixels)
    if not in_keys:
        raise ValueError("encoder= reads entries that are not the env's: name them in in_keys=")
    return list(in_keys)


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
    batch_dims = len(env.batch_size)  # a batched env's specs lead with its batch dims
    shapes = [env.observation_spec[key].shape[batch_dims:] for key in keys]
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
    activation: type[nn.Module] = nn.ELU,
    encoder: tuple[nn.Module, int] | None = None,
) -> nn.Module:
    """Observation entries -> ``hidden`` features: an encoder then ``num_layers`` layers activated
    by ``activation`` (ELU by default), then ``head`` when given. The module takes one tensor per
    key. ``encoder=(module, embedding size)`` replaces :func:`observation_encoder`'s (a learned
    encoder run outside, whose output the ``keys`` hold, say).

    Examples:
        >>> import torch
        >>> from torchrl_raps.envs import make_env
        >>> net = observation_features(make_env("toy", "reach"), ["observation"], 8, 1, 32)
        >>> net(torch.zeros(2, 18)).shape
        torch.Size([2, 8])
    """
    if num_layers < 1:
        raise ValueError(f"num_layers must be >= 1, got {num_layers}")
    encoder, embed = encoder or observation_encoder(env, keys, channels=conv_channels)
    trunk = StateEncoder(
        embed, hidden, hidden=hidden, num_layers=num_layers - 1, activation=activation
    )
    if isinstance(encoder, CatInputs):  # the concatenation first, so that one module takes *keys
        return CatInputs(trunk if head is None else nn.Sequential(trunk, head))
    features = nn.Sequential(encoder, trunk)
    return features if head is None else nn.Sequential(features, head)
