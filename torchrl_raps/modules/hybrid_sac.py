"""The networks of :class:`~torchrl_raps.objectives.HybridSACLoss`: its critic, and factories.

The factories build the actor and the twin critics' template for the composite layout.

The actor writes the composite action a stock :class:`~torchrl.collectors.Collector` hands to a
``make_env(..., layout="composite")`` env (or any env with a
``Composite(primitive=OneHot(K), args=Bounded(A))`` action): ``("action", "primitive")`` (one-hot
int64, K) and ``("action", "args")`` (float, A). The critic scores ``Q(s, onehot k, args masked to
k's args)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import make_composite_actor
from torchrl_raps.modules.heads import HybridHead
from torchrl_raps.modules.specs import (
    action_layout,
    hybrid_action_spec,
    network_inputs,
    observation_encoder,
    observation_features,
)
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["HybridQValueNetwork", "arg_mask", "make_hybrid_qvalue", "make_hybrid_sac_actor"]


def arg_mask(library: PrimitiveLibrary) -> torch.Tensor:
    """``(K, A)`` bool mask: row ``k`` is ``True`` on ``library.arg_slice(k)``, ``False`` elsewhere.

    The ``arg_mask=`` of :class:`~torchrl_raps.objectives.HybridSACLoss` and
    :func:`make_hybrid_qvalue`: which args each primitive reads.

    Examples:
        >>> from torchrl_raps.primitives import full_library
        >>> lib = PrimitiveLibrary([full_library().primitive(n) for n in ("lift", "go_to_pose")])
        >>> arg_mask(lib)
        tensor([[ True, False, False, False],
                [False,  True,  True,  True]])
    """
    mask = torch.zeros(library.num_primitives, library.num_args, dtype=torch.bool)
    for k in range(library.num_primitives):
        mask[k, library.arg_slice(k)] = True
    return mask


class HybridQValueNetwork(nn.Module):
    """``Q(s, k, args)`` on ``[encoder(s), onehot k, args * mask_k]`` -> ``(*batch, 1)``.

    ``forward(*observations, primitive, args)``. The args of primitives other than ``k`` are zeroed
    before the MLP: the env never reads them, so a critic that could see them would fit noise (and
    give the actor a gradient on them). :meth:`every_primitive` scores every primitive of a state
    at once for the loss's exact expectation over ``k``, sharing what does not depend on ``k``.

    Args:
        encoder: observation encoder (``nn.Identity`` for one state vector, :class:`CatInputs` for
            several).
        embed: size of the encoder's output.
        mask: which args each primitive reads, ``(K, A)`` (:func:`arg_mask`).
        hidden: units of the hidden layers.
        num_layers: number of hidden layers.
        activation: their activation class.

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
        self,
        encoder: nn.Module,
        embed: int,
        mask: torch.Tensor,
        *,
        hidden: int,
        num_layers: int,
        activation: type[nn.Module] = nn.ELU,
    ) -> None:
        super().__init__()
        if mask.ndim != 2:
            raise ValueError(f"mask must be (K, A), got shape {tuple(mask.shape)}")
        self.encoder = encoder
        self.embed = embed
        # a float mask: multiplying by it is how the args outside k's are zeroed
        self.register_buffer("mask", mask.to(torch.get_default_dtype()))
        num_primitives, num_args = mask.shape
        self.mlp = MLP(
            in_features=embed + num_primitives + num_args,
            out_features=1,
            num_cells=[hidden] * num_layers,
            activation_class=activation,
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *observations, primitive, args = inputs
        if primitive.shape[-1] != self.mask.shape[0] or args.shape[-1] != self.mask.shape[1]:
            raise ValueError(
                f"expected primitive (..., {self.mask.shape[0]}) and args (..., "
                f"{self.mask.shape[1]}), got shapes {tuple(primitive.shape)} and "
                f"{tuple(args.shape)}"
            )
        onehot = primitive.to(args.dtype)
        masked = args * (onehot @ self.mask)
        return self.mlp(torch.cat([self.encoder(*observations), onehot, masked], -1))

    def every_primitive(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``Q(s, k, args_k)`` for every ``k``: ``(*batch, K, 1)``.

        ``every_primitive(*observations, args)`` with ``args`` of shape ``(*batch, K, A)``, row
        ``k`` the args scored with primitive ``k``. The same values as :meth:`forward` on the
        K-fold expanded batch, up to float rounding, at a fraction of its cost: the observation is
        encoded, and its part of the first layer computed, once per state; the one-hot's part of
        the first layer is a column of its weight.

        Examples:
            >>> net = HybridQValueNetwork(nn.Identity(), 5, torch.eye(2), hidden=8, num_layers=1)
            >>> obs, args = torch.randn(3, 5), torch.randn(3, 2, 2)
            >>> q = net.every_primitive(obs, args)
            >>> q_1 = net(obs, torch.tensor([[0, 1]] * 3), args[:, 1])
            >>> q.shape, bool(torch.allclose(q[:, 1], q_1, atol=1e-6))
            (torch.Size([3, 2, 1]), True)
        """
        *observations, args = inputs
        self._check_per_choice_args(args)
        num_primitives = self.mask.shape[0]
        first, *rest = self.mlp
        weight_obs = first.weight[:, : self.embed]
        weight_onehot = first.weight[:, self.embed : self.embed + num_primitives]
        weight_args = first.weight[:, self.embed + num_primitives :]
        per_state = F.linear(self.encoder(*observations), weight_obs, first.bias).unsqueeze(-2)
        batch = per_state.shape[:-2]
        # one add over the (row, k) grid (each k's one-hot column joined to the row's part
        # first), and the next layers on 2-D rows, whose bias addmm fuses: measured ~15% cheaper
        # than two grid-sized adds and 3-D layers (a baddbmm of the args' part was slower still)
        hidden = F.linear(args * self.mask, weight_args) + (per_state + weight_onehot.T)
        hidden = hidden.reshape(-1, first.out_features)
        for layer in rest:
            hidden = layer(hidden)
        return hidden.reshape(*batch, num_primitives, hidden.shape[-1])

    def _check_per_choice_args(self, args: torch.Tensor) -> None:
        """``args`` of the per-choice passes must be ``(..., K, A)``, row ``k`` choice ``k``'s."""
        if args.shape[-2:] != self.mask.shape:
            raise ValueError(
                f"expected args (..., {self.mask.shape[0]}, {self.mask.shape[1]}), got shape "
                f"{tuple(args.shape)}"
            )

    @property
    def stacks_copies(self) -> bool:
        """Whether :meth:`every_primitive_of_copies` can run: a parameter-free encoder, and an
        MLP of ``nn.Linear`` layers with biases and parameter-free activations."""
        encoder_state = [*self.encoder.parameters(), *self.encoder.buffers()]
        return not encoder_state and all(
            (isinstance(layer, nn.Linear) and layer.bias is not None)
            or not [*layer.parameters(), *layer.buffers()]
            for layer in self.mlp
        )

    def every_primitive_of_copies(
        self, params: TensorDictBase, *inputs: torch.Tensor
    ) -> torch.Tensor:
        """:meth:`every_primitive` of ``N`` copies of this network at once: ``(N, *batch, K, 1)``.

        ``params`` holds the copies' parameters and buffers stacked on a leading dim (as
        :meth:`~tensordict.TensorDict.from_modules` stacks them, keys as this module's
        ``state_dict``); the inputs are shared by the copies. Bit for bit what ``torch.vmap`` of
        :meth:`every_primitive` over ``params`` gives, values and gradients: each layer is the
        same batched matmul on every copy's rows as vmap's, but its bias joins the matmul
        (``baddbmm``) where vmap adds it in a pass of its own over the ``B x K`` rows. Without
        autograd (the value target's pass) the first layer's args part is added in place and the
        ReLUs run in place too: grid-sized tensors the less. Needs :attr:`stacks_copies`.

        Examples:
            >>> from tensordict import TensorDict
            >>> nets = [HybridQValueNetwork(nn.Identity(), 5, torch.eye(2), hidden=8, num_layers=1)
            ...         for _ in range(2)]
            >>> params = TensorDict.from_modules(*nets)
            >>> obs, args = torch.randn(3, 5), torch.randn(3, 2, 2)
            >>> q = nets[0].every_primitive_of_copies(params, obs, args)
            >>> q.shape, bool(torch.allclose(q[1], nets[1].every_primitive(obs, args), atol=1e-6))
            (torch.Size([2, 3, 2, 1]), True)
        """
        *observations, args = inputs
        self._check_per_choice_args(args)
        num_primitives, num_args = self.mask.shape
        first, *rest = (params.get(("mlp", str(i)), None) for i in range(len(self.mlp)))
        weight = first.get("weight")
        copies, width = weight.shape[:2]
        embedding = self.encoder(*observations)
        batch = embedding.shape[:-1]
        states = embedding.reshape(1, -1, self.embed).expand(copies, -1, -1)
        weight_obs = weight[..., : self.embed]
        weight_args = weight[..., self.embed + num_primitives :]
        # (made contiguous, the one-hot's columns give a contiguous sum, whose reshape is a view)
        onehot_rows = weight[..., self.embed : self.embed + num_primitives].mT.contiguous()
        per_state = torch.baddbmm(first.get("bias").unsqueeze(-2), states, weight_obs.mT)
        masks = params.get("mask").reshape(copies, *(1,) * len(batch), num_primitives, num_args)
        rows = (args.unsqueeze(0) * masks).reshape(copies, -1, num_args)
        joined = (per_state.unsqueeze(-2) + onehot_rows.unsqueeze(1)).reshape(copies, -1, width)
        in_place = not torch.is_grad_enabled()  # in-place ops made autograd's backward slower
        if in_place:
            hidden = joined.baddbmm_(rows, weight_args.mT)
        else:
            hidden = torch.bmm(rows, weight_args.mT) + joined
        for layer, layer_params in zip(list(self.mlp)[1:], rest):
            if layer_params is None:
                in_place_relu = in_place and type(layer) is nn.ReLU
                hidden = hidden.relu_() if in_place_relu else layer(hidden)
            else:
                bias = layer_params.get("bias").unsqueeze(-2)
                hidden = torch.baddbmm(bias, hidden, layer_params.get("weight").mT)
        return hidden.reshape(copies, *batch, num_primitives, hidden.shape[-1])


def _arg_mask_of(
    library: PrimitiveLibrary | None, mask: torch.Tensor | None, k: int, a: int, what: str
) -> torch.Tensor:
    if library is not None and mask is not None:
        raise ValueError(f"{what}: pass library or arg_mask, not both")
    if library is not None:
        mask = arg_mask(library)
    elif mask is None:  # nothing says which args a primitive reads: every one reads every arg
        mask = torch.ones(k, a, dtype=torch.bool)
    if tuple(mask.shape) != (k, a):
        raise ValueError(f"{what}: arg_mask must be (K, A) = ({k}, {a}), got {tuple(mask.shape)}")
    return mask


def _composite_sizes(env: EnvBase, library: PrimitiveLibrary | None, what: str) -> tuple[int, int]:
    if not isinstance(hybrid_action_spec(env.action_spec), Composite):
        raise ValueError(
            f"{what} needs an env with the composite layout (make_env(..., layout='composite'), "
            "or a Composite(primitive=OneHot(K), args=Bounded(A)) action), got the action spec "
            f"{type(env.action_spec).__name__}{tuple(env.action_spec.shape)}"
        )
    _, k, a = action_layout(env, library)
    return k, a


def make_hybrid_sac_actor(
    env: EnvBase,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    library: PrimitiveLibrary | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    mean_scale: float = 5.0,
    min_std: float = 1e-4,
    std_bias: float = 0.0,
    activation: type[nn.Module] = nn.ELU,
    encoder: tuple[nn.Module, int] | None = None,
) -> ProbabilisticActor:
    """The actor of :class:`~torchrl_raps.objectives.HybridSACLoss`: ``pi(k|s) pi(args|s, k)``.

    One network ``encoder -> num_layers x (Linear(hidden), ELU) ->`` :class:`HybridHead` gives
    ``K`` logits and the tanh-normal ``(loc, scale)`` of all ``A`` args (``K`` and ``A`` from the
    env's composite action spec); the args of primitive ``k`` are those its mask row selects. With
    disjoint rows every primitive has its own output units (per-primitive argument heads on a
    shared trunk), and one forward pass gives the args of every ``k``, which the loss needs for its
    exact expectation over ``k``. Built with :func:`make_composite_actor`: it writes
    ``("action", "primitive")`` (one-hot int64) and ``("action", "args")``, and the head's outputs
    under ``("params", ...)``, which the loss reads.

    Args:
        env: an env with the composite action (a RAPS env with ``layout="composite"``, say).
        in_keys, from_pixels, hidden, num_layers, conv_channels: as
            :func:`~torchrl_raps.modules.make_actor`.
        library: checked against the action spec when given (the actor itself needs only ``K``
            and ``A``).
        mean_scale, min_std, std_bias: the tanh-normal parametrisation. ``min_std`` is small so that
            the continuous temperature, not the head, sets the noise (as
            :func:`~torchrl_raps.modules.make_actor` with ``relaxed=True``).
        activation: the hidden layers' activation class (the authors' RAD SAC: ``nn.ReLU``).
        encoder: ``(module, embedding size)`` in place of the encoder the env's specs give:
            a learned encoder run outside the network (RAD's, say), the ``in_keys`` (required)
            holding what it feeds this network.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "reach", layout="composite")
        >>> td = make_hybrid_sac_actor(env, hidden=32)(env.reset())
        >>> td["action", "primitive"].dtype, bool(env.action_spec.is_in(td.select("action")))
        (torch.int64, True)
    """
    k, a = _composite_sizes(env, library, "make_hybrid_sac_actor")
    keys = network_inputs(env, in_keys, from_pixels, encoder)
    head = HybridHead(hidden, k, a, mean_scale=mean_scale, min_std=min_std, std_bias=std_bias)
    network = observation_features(
        env, keys, hidden, num_layers, conv_channels, head, activation, encoder
    )
    return make_composite_actor(network, keys, spec=env.action_spec, return_log_prob=False)


def make_hybrid_qvalue(
    env: EnvBase,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    library: PrimitiveLibrary | None = None,
    arg_mask: torch.Tensor | None = None,
    from_pixels: bool | None = None,
    hidden: int = 256,
    num_layers: int = 2,
    conv_channels: int = 32,
    action_key: NestedKey = "action",
    activation: type[nn.Module] = nn.ELU,
    encoder: tuple[nn.Module, int] | None = None,
) -> ValueOperator:
    """The critic of :class:`~torchrl_raps.objectives.HybridSACLoss`: a HybridQValueNetwork.

    Reads the observation entries, ``(action_key, "primitive")`` and ``(action_key, "args")``;
    writes ``"state_action_value"`` (1,). The loss makes the twin copies and their targets.

    Args:
        env: an env with the composite action.
        in_keys, from_pixels, hidden, num_layers, conv_channels: as :func:`make_hybrid_sac_actor`.
        library: the RAPS library, whose :func:`arg_mask` says which args each primitive reads.
        arg_mask: that mask given directly, ``(K, A)`` bool. With neither, every primitive reads
            every arg.
        action_key: the composite action entry.
        activation: the hidden layers' activation class (the authors' RAD SAC: ``nn.ReLU``).
        encoder: ``(module, embedding size)`` in place of the encoder the env's specs give:
            a learned encoder run outside the network (RAD's, say), the ``in_keys`` (required)
            holding what it feeds this network.

    Examples:
        >>> from torchrl_raps.envs import make_env, primitive_transform_of
        >>> env = make_env("toy", "reach", layout="composite")
        >>> library = primitive_transform_of(env).library
        >>> qvalue = make_hybrid_qvalue(env, hidden=32, library=library)
        >>> qvalue(env.rand_action(env.reset()))["state_action_value"].shape
        torch.Size([1])
    """
    k, a = _composite_sizes(env, library, "make_hybrid_qvalue")
    mask = _arg_mask_of(library, arg_mask, k, a, "make_hybrid_qvalue")
    keys = network_inputs(env, in_keys, from_pixels, encoder)
    encoder, embed = encoder or observation_encoder(env, keys, channels=conv_channels)
    network = HybridQValueNetwork(
        encoder, embed, mask, hidden=hidden, num_layers=num_layers, activation=activation
    )
    action = (action_key,) if isinstance(action_key, str) else tuple(action_key)
    return ValueOperator(
        network,
        in_keys=[*keys, (*action, "primitive"), (*action, "args")],
        out_keys=["state_action_value"],
    )
