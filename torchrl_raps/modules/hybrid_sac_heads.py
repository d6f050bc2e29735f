"""Actor and twin-critic factories for :class:`~torchrl_raps.objectives.HybridSACLoss` (composite
layout).

The actor writes the composite action a stock :class:`~torchrl.collectors.Collector` hands to a
``make_env(..., layout="composite")`` env: ``("action", "primitive")`` (one-hot int64, K) and
``("action", "args")`` (float, A). The critic scores ``Q(s, onehot k, args masked to k's slice)``.
"""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import make_composite_actor
from torchrl_raps.modules.factories import _action_layout, _encoder, _features, _observation_key
from torchrl_raps.modules.heads import HybridHead
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["HybridQValueNetwork", "arg_mask", "make_hybrid_qvalue", "make_hybrid_sac_actor"]


def arg_mask(library: PrimitiveLibrary) -> torch.Tensor:
    """``(K, A)`` float mask: row ``k`` is 1 on ``library.arg_slice(k)``, 0 elsewhere.

    ``onehot @ arg_mask(library)`` is the mask of the chosen primitive's args (one-hots of any
    batch shape), and ``per_arg @ arg_mask(library).T`` sums per-arg values primitive by primitive.

    Examples:
        >>> from torchrl_raps.primitives import full_library
        >>> lib = PrimitiveLibrary([full_library().primitive(n) for n in ("lift", "go_to_pose")])
        >>> arg_mask(lib)
        tensor([[1., 0., 0., 0.],
                [0., 1., 1., 1.]])
    """
    mask = torch.zeros(library.num_primitives, library.num_args)
    for k in range(library.num_primitives):
        mask[k, library.arg_slice(k)] = 1.0
    return mask


class HybridQValueNetwork(nn.Module):
    """``Q(s, k, args)`` on ``[encoder(s), onehot k, args * mask_k]`` -> ``(*batch, 1)``.

    The args of primitives other than ``k`` are zeroed before the MLP: the env never reads them,
    so a critic that could see them would fit noise (and give the actor a gradient on them).

    Args:
        encoder: observation encoder (``nn.Identity`` for state vectors).
        embed: size of the encoder's output.
        mask: :func:`arg_mask` of the library, ``(K, A)``.
        hidden: units of the hidden layers.
        num_layers: number of hidden layers.

    Examples:
        >>> from torchrl_raps.primitives import full_library
        >>> lib = PrimitiveLibrary([full_library().primitive(n) for n in ("lift", "go_to_pose")])
        >>> net = HybridQValueNetwork(nn.Identity(), 5, arg_mask(lib), hidden=8, num_layers=1)
        >>> onehot = torch.tensor([[1, 0]])
        >>> q1 = net(torch.zeros(1, 5), onehot, torch.tensor([[0.3, 0.0, 0.0, 0.0]]))
        >>> q2 = net(torch.zeros(1, 5), onehot, torch.tensor([[0.3, 0.9, -0.9, 0.5]]))
        >>> bool(torch.equal(q1, q2))  # go_to_pose's args do not reach Q(s, lift, .)
        True
    """

    def __init__(
        self, encoder: nn.Module, embed: int, mask: torch.Tensor, *, hidden: int, num_layers: int
    ) -> None:
        super().__init__()
        if mask.ndim != 2:
            raise ValueError(f"mask must be (K, A), got shape {tuple(mask.shape)}")
        self.encoder = encoder
        self.register_buffer("mask", mask.clone())
        num_primitives, num_args = mask.shape
        self.mlp = MLP(
            in_features=embed + num_primitives + num_args,
            out_features=1,
            num_cells=[hidden] * num_layers,
            activation_class=nn.ELU,
        )

    def forward(
        self, observation: torch.Tensor, primitive: torch.Tensor, args: torch.Tensor
    ) -> torch.Tensor:
        if primitive.shape[-1] != self.mask.shape[0] or args.shape[-1] != self.mask.shape[1]:
            raise ValueError(
                f"expected primitive (..., {self.mask.shape[0]}) and args (..., "
                f"{self.mask.shape[1]}), "
                f"got shapes {tuple(primitive.shape)} and {tuple(args.shape)}"
            )
        onehot = primitive.to(args.dtype)
        masked = args * (onehot @ self.mask)
        return self.mlp(torch.cat([self.encoder(observation), onehot, masked], -1))


def _composite_library(
    env: EnvBase, library: PrimitiveLibrary | None, what: str
) -> PrimitiveLibrary:
    layout, library = _action_layout(env, library)
    if layout != "composite" or library is None:
        raise ValueError(
            f"{what} needs a RAPS env with the composite layout (make_env(..., "
            "layout='composite')), "
            f"got the {layout!r} layout"
        )
    return library


def make_hybrid_sac_actor(
    env: EnvBase,
    *,
    library: PrimitiveLibrary | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    mean_scale: float = 5.0,
    min_std: float = 1e-4,
    std_bias: float = 0.0,
) -> ProbabilisticActor:
    """The actor of :class:`~torchrl_raps.objectives.HybridSACLoss`: ``pi(k|s) pi(args|s, k)``.

    One network ``encoder -> num_layers x (Linear(hidden), ELU) ->``
    :class:`~torchrl_raps.modules.HybridHead`
    gives ``K`` logits and the tanh-normal ``(loc, scale)`` of all ``A`` args; the args of primitive
    ``k`` are its slice ``library.arg_slice(k)``. The slices are disjoint, so every primitive has
    its own output units (per-primitive argument heads on a shared trunk) and one forward pass
    gives the args of every ``k``, which the loss needs for its exact expectation over ``k``.
    Built with :func:`~torchrl_raps.modules.make_composite_actor`: it writes
    ``("action", "primitive")`` (one-hot int64) and ``("action", "args")``, and the head's outputs
    under ``("params", ...)``, which the loss reads.

    Args:
        env: a RAPS env with ``layout="composite"``.
        library: the primitive library, for envs whose transform cannot be found (batched envs).
        from_pixels: read ``"pixels"`` (``True``) or ``"observation"`` (``False``); ``None``:
            pixels when the env has them.
        hidden, num_layers, conv_channels: network sizes, as
        :func:`~torchrl_raps.modules.make_actor`.
        mean_scale, min_std, std_bias: the tanh-normal parametrisation; ``min_std`` is small so that
            the continuous temperature, not the head, sets the noise (as
            :func:`~torchrl_raps.modules.make_actor` with ``relaxed=True``).

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach", layout="composite")
        >>> td = make_hybrid_sac_actor(env, hidden=32)(env.reset())
        >>> td["action", "primitive"].dtype, bool(env.action_spec.is_in(td.select("action")))
        (torch.int64, True)
    """
    library = _composite_library(env, library, "make_hybrid_sac_actor")
    obs_key = _observation_key(env, from_pixels)
    head = HybridHead(
        hidden,
        library.num_primitives,
        library.num_args,
        mean_scale=mean_scale,
        min_std=min_std,
        std_bias=std_bias,
    )
    network = nn.Sequential(_features(env, obs_key, hidden, num_layers, conv_channels), head)
    return make_composite_actor(network, [obs_key], spec=env.action_spec, return_log_prob=False)


def make_hybrid_qvalue(
    env: EnvBase,
    *,
    library: PrimitiveLibrary | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    action_key: NestedKey = "action",
) -> ValueOperator:
    """The critic of :class:`~torchrl_raps.objectives.HybridSACLoss`: a
    :class:`HybridQValueNetwork`.

    Reads the observation, ``(action_key, "primitive")`` and ``(action_key, "args")``; writes
    ``"state_action_value"`` (1,). The loss makes the twin copies and their targets.

    Args:
        env: a RAPS env with ``layout="composite"``.
        library, from_pixels, hidden, num_layers, conv_channels: as :func:`make_hybrid_sac_actor`.
        action_key: the composite action entry.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach", layout="composite")
        >>> qvalue = make_hybrid_qvalue(env, hidden=32)
        >>> qvalue(env.rand_action(env.reset()))["state_action_value"].shape
        torch.Size([1])
    """
    library = _composite_library(env, library, "make_hybrid_qvalue")
    obs_key = _observation_key(env, from_pixels)
    encoder, embed = _encoder(env, obs_key, channels=conv_channels)
    network = HybridQValueNetwork(
        encoder, embed, arg_mask(library), hidden=hidden, num_layers=num_layers
    )
    action = (action_key,) if isinstance(action_key, str) else tuple(action_key)
    return ValueOperator(
        network,
        in_keys=[obs_key, (*action, "primitive"), (*action, "args")],
        out_keys=["state_action_value"],
    )
