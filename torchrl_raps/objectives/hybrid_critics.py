"""The hybrid SAC's twin critics on stored actions and on every discrete choice of a state.

:func:`critic_values_every_choice` scores all ``K`` choices of each state: in one pass that shares
the observation's part when the critic's module has ``every_primitive`` (as
:class:`~torchrl_raps.modules.HybridQValueNetwork` does), on the K-fold expanded batch otherwise.
Both give the same values, up to float rounding. A module whose ``stacks_copies`` holds runs every
critic copy in one batched matmul a layer (``every_primitive_of_copies``, bit for bit vmap's
values), the others are mapped over the copies with ``torch.vmap``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor

__all__ = ["critic_values", "critic_values_every_choice", "observation_keys_of"]


def observation_keys_of(
    qvalue_network: TensorDictModule, primitive_key: NestedKey, args_key: NestedKey
) -> list[NestedKey]:
    """The critic's ``in_keys`` other than the action's two entries."""
    action_keys = {unravel_key(primitive_key), unravel_key(args_key)}
    return [k for k in qvalue_network.in_keys if unravel_key(k) not in action_keys]


def critic_values(
    vmap_qvalue: Callable, td: TensorDictBase, params: TensorDictBase, value_key: NestedKey
) -> Tensor:
    """Every critic copy on ``td`` (``vmap_qvalue`` maps over ``params``): ``(N, *batch, 1)``."""
    value = vmap_qvalue(td, params).get(value_key, None)
    if value is None:
        raise ValueError(
            f"the qvalue network must write {value_key!r}: build it with "
            "out_keys=['state_action_value'] or set_keys(state_action_value=...)"
        )
    return value


def _shared_pass(
    qvalue_network: TensorDictModule, action_keys: list, randomness: str
) -> Callable | None:
    """The critic module's ``every_primitive`` mapped over the copies' params, or ``None``."""
    in_keys = [unravel_key(k) for k in qvalue_network.in_keys]
    module = getattr(qvalue_network, "module", None)
    if not hasattr(module, "every_primitive") or in_keys[-2:] != action_keys:
        return None

    if getattr(module, "stacks_copies", False):  # every copy in one batched matmul a layer

        def of_copies(*inputs_and_params):
            *inputs, params = inputs_and_params
            return module.every_primitive_of_copies(params.get("module"), *inputs)

        return of_copies

    def every_primitive(*inputs_and_params):
        *inputs, params = inputs_and_params
        with params.to_module(qvalue_network, preserve_module_state=False):
            return module.every_primitive(*inputs)

    in_dims = (None,) * (len(in_keys) - 1) + (0,)
    return torch.vmap(every_primitive, in_dims, randomness=randomness)


def critic_values_every_choice(
    qvalue_network: TensorDictModule,
    vmap_qvalue: Callable,
    tensordict: TensorDictBase,
    per_choice_args: Tensor,
    params: TensorDictBase,
    *,
    primitive_key: NestedKey,
    args_key: NestedKey,
    value_key: NestedKey,
    randomness: str = "error",
) -> Tensor:
    """``Q_i(s, k, args_k)`` for every copy ``i`` and choice ``k``: ``(N, *batch, K)``.

    ``per_choice_args`` is ``(*batch, K, A)``, row ``k`` the args scored with choice ``k``.
    """
    keys = observation_keys_of(qvalue_network, primitive_key, args_key)
    action_keys = [unravel_key(primitive_key), unravel_key(args_key)]
    shared = _shared_pass(qvalue_network, action_keys, randomness)
    if shared is not None:
        observations = [tensordict.get(key) for key in keys]
        return shared(*observations, per_choice_args, params).squeeze(-1)
    batch, k = tensordict.batch_size, per_choice_args.shape[-2]
    td = tensordict.select(*keys, strict=False).unsqueeze(-1).expand(*batch, k)
    onehot = torch.eye(k, dtype=torch.int64, device=per_choice_args.device).expand(*batch, k, k)
    td.set(primitive_key, onehot)
    td.set(args_key, per_choice_args)
    return critic_values(vmap_qvalue, td, params, value_key).squeeze(-1)
