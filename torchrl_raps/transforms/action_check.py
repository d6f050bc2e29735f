"""Hybrid-action validation: one function for every check, and a transform that runs it early.

:func:`decode_hybrid_action` is the single place where a hybrid (primitive, args) action is
checked: shape, dtype, device, NaN/inf, one-hot-ness. :class:`PrimitiveTransform` decodes with
it, and :class:`HybridActionCheck` runs it on a *batched* env (``SerialEnv``/``ParallelEnv`` of
RAPS envs) before any sub-env is stepped, so that a bad action in one env leaves every other
env's simulator untouched (without it, env 0 runs its whole primitive before env 1 raises).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, OneHot, TensorSpec
from torchrl.envs.transforms import Transform

from torchrl_raps.primitives import Decision, PrimitiveLibrary

__all__ = ["LAYOUTS", "HybridActionCheck", "decode_hybrid_action", "hybrid_action_spec"]

#: The hybrid action layouts (see :class:`~torchrl_raps.transforms.PrimitiveTransform`).
LAYOUTS = ("flat", "composite")


def hybrid_action_spec(
    library: PrimitiveLibrary,
    layout: str,
    batch: torch.Size = torch.Size([]),
    device: torch.device | str | None = None,
) -> TensorSpec:
    """The spec of the hybrid action in either layout.

    Examples:
        >>> from torchrl_raps.primitives import full_library
        >>> hybrid_action_spec(full_library(), "flat").shape
        torch.Size([37])
        >>> hybrid_action_spec(full_library(), "composite")["primitive"].shape
        torch.Size([14])
    """
    k, a = library.num_primitives, library.num_args
    if layout == "flat":
        return Bounded(-1.0, 1.0, batch + (k + a,), dtype=torch.float32, device=device)
    return Composite(
        primitive=OneHot(k, shape=batch + (k,), dtype=torch.int64, device=device),
        args=Bounded(-1.0, 1.0, batch + (a,), dtype=torch.float32, device=device),
        shape=batch,
        device=device,
    )


def decode_hybrid_action(
    library: PrimitiveLibrary,
    layout: str,
    tensordict: TensorDictBase,
    action_key: NestedKey = "action",
    device: torch.device | str | None = None,
) -> list[Decision]:
    """Validate and decode the hybrid action of every env in ``tensordict``'s batch.

    Nothing is stepped and nothing is changed: either every env's action is valid and one
    :class:`~torchrl_raps.primitives.Decision` per env comes back (in row-major batch order), or a
    ``ValueError`` names the expected layout and what was found instead.

    Args:
        library: the primitives the action selects from.
        layout: ``"flat"`` (``K + A`` floats) or ``"composite"`` (``primitive`` one-hot ``K``,
            ``args`` ``A`` floats).
        tensordict: carries the action at ``action_key``, with the env's batch size.
        action_key: where the action is.
        device: the device the action must be on (the env's); ``None``: any device.

    Raises:
        ValueError: wrong shape, dtype or device, NaN/inf, or a ``primitive`` that is not one-hot.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    batch = tensordict.batch_size
    if layout == "flat":
        action = tensordict.get(action_key, None)
        expected = f"flat action Bounded(-1, 1, {tuple(batch) + (library.flat_dim,)}) float"
        if not isinstance(action, torch.Tensor) or action.shape != batch + (library.flat_dim,):
            raise ValueError(f"expected {expected}, got {_describe(action)}")
        _check_device(action, device, expected)
        flat = action.reshape(-1, library.flat_dim)
        return [library.decode(a) for a in flat]
    k, a = library.num_primitives, library.num_args
    expected = (
        f"composite action {{primitive: OneHot {tuple(batch) + (k,)} int64, "
        f"args: Bounded(-1, 1, {tuple(batch) + (a,)}) float}}"
    )
    action = tensordict.get(action_key, None)
    # A flat action given to a composite env: a ValueError, as the other layout errors.
    if not isinstance(action, TensorDictBase):
        raise ValueError(f"expected {expected}, got {_describe(action)}")
    primitive = action.get("primitive", None)
    args = action.get("args", None)
    if not isinstance(primitive, torch.Tensor) or primitive.shape != batch + (k,):
        raise ValueError(f"expected {expected}; 'primitive' is {_describe(primitive)}")
    if not isinstance(args, torch.Tensor) or args.shape != batch + (a,):
        raise ValueError(f"expected {expected}; 'args' is {_describe(args)}")
    _check_device(primitive, device, expected)
    _check_device(args, device, expected)
    if primitive.is_floating_point() and not torch.isfinite(primitive).all():
        raise ValueError(f"expected {expected}; 'primitive' has NaN/inf: {primitive}")
    return [
        library.decode_composite(p, q)
        for p, q in zip(primitive.reshape(-1, k), args.reshape(-1, a))
    ]


class HybridActionCheck(Transform):
    """Checks the hybrid action of every env of a batch before any of them is stepped.

    Append it to a ``TransformedEnv`` around a ``SerialEnv``/``ParallelEnv`` of RAPS envs: its
    inverse pass runs :func:`decode_hybrid_action` (the checks the sub-envs'
    :class:`~torchrl_raps.transforms.PrimitiveTransform` runs, on the whole batch at once) and
    passes the action through unchanged. A bad action anywhere raises ``ValueError`` here, in this
    process, with no sub-env stepped. :func:`torchrl_raps.training.make_batched_env` adds it.

    Args:
        library: the sub-envs' primitive library.
        layout: their action layout, ``"flat"`` or ``"composite"``.
        action_key: the action entry.

    Examples:
        >>> import functools
        >>> from torchrl.envs import SerialEnv, TransformedEnv
        >>> from torchrl_raps.envs import make_env
        >>> from torchrl_raps.primitives import full_library
        >>> batched = SerialEnv(2, functools.partial(make_env, "toy", "lift"))
        >>> env = TransformedEnv(batched, HybridActionCheck(full_library()))
        >>> td = env.reset()
        >>> td["action"] = torch.stack([full_library().encode("lift", 0.1)] * 2)
        >>> td["action"][1, 0] = float("nan")
        >>> env.step(td)  # doctest: +IGNORE_EXCEPTION_DETAIL
        Traceback (most recent call last):
        ValueError: flat action (K + A = 37,) must be finite (no NaN/inf), ...
    """

    def __init__(
        self, library: PrimitiveLibrary, *, layout: str = "flat", action_key: NestedKey = "action"
    ) -> None:
        if not isinstance(library, PrimitiveLibrary):
            raise TypeError(f"library must be a PrimitiveLibrary, got {type(library).__name__}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        super().__init__(in_keys=[], out_keys=[])
        self.library = library
        self.layout = layout
        self.action_key = action_key

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        device = None if self.parent is None else self.parent.device
        decode_hybrid_action(self.library, self.layout, tensordict, self.action_key, device)
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return tensordict_reset


def _check_device(value: torch.Tensor, device: torch.device | str | None, expected: str) -> None:
    if device is not None and value.device != torch.device(device):
        raise ValueError(
            f"expected {expected} on device {torch.device(device)}, got it on {value.device}"
        )


def _describe(value) -> str:
    if isinstance(value, torch.Tensor):
        return f"tensor of shape {tuple(value.shape)} dtype {value.dtype}"
    if value is None:
        return "nothing"
    return type(value).__name__
