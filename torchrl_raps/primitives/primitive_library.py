"""``PrimitiveLibrary``: an ordered set of primitives and the hybrid action layouts over it."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Real

import numpy as np
import torch

from torchrl_raps.contract import positive_finite
from torchrl_raps.primitives.primitive import Primitive

__all__ = ["PrimitiveLibrary", "Decision"]


@dataclass(frozen=True)
class Decision:
    """A decoded hybrid action: which primitive, with which arguments."""

    index: int
    primitive: Primitive
    normalised_args: np.ndarray
    physical_args: np.ndarray

    @property
    def name(self) -> str:
        return self.primitive.name


class PrimitiveLibrary:
    """K primitives and the layout of their hybrid action.

    The **flat** layout is a vector of ``K + A`` values in [-1, 1]: K primitive scores (the argmax
    picks one), then every primitive's normalised args concatenated (A in total, primitive by
    primitive in library order, or in ``arg_order``). The **composite** layout splits it into a
    one-hot ``primitive`` (K,) and ``args`` (A,). Only the chosen primitive's args are read; args
    outside [-1, 1] are clipped.

    Args:
        primitives: the primitives, in the order of their scores / one-hot positions.
        semantics: which definitions they follow (``"paper"``, ``"tuned"``, or a user's name).
        position_gain: the controller's P-gain on position error, as the fraction of the error
            commanded per low-level step; ``None``: the robot's own ``RobotSpec.position_gain``.
        rotation_gain: the same for orientation error.
        score_scale: the flat layout's scores are multiplied by this, then clipped to
            ``[0, 1]`` before the argmax, ties going to the lowest index, as the authors decode
            them (their ``"paper"`` libraries: 1, Kitchen 1.4). ``None`` (the default): a plain
            argmax of the scores. A signed one-hot (``encode``, a hybrid actor's sample) decodes
            to the same primitive either way; a continuous relaxation's scores do not.
        arg_order: the primitives' names in the order their args are laid out in the A args;
            ``None`` (the default): the primitives' order. The authors' Kitchen lays its args
            out in another order than its one-hot (:data:`~torchrl_raps.primitives.catalog.
            common.KITCHEN_ARG_ORDER`).

    Examples:
        >>> from torchrl_raps.primitives import metaworld_library
        >>> lib = metaworld_library()
        >>> lib.names[:3]
        ('go_to_pose', 'top_grasp', 'lift')
        >>> action = lib.encode("lift", 0.1)
        >>> decision = lib.decode(action)
        >>> decision.name, round(float(decision.physical_args[0]), 4)
        ('lift', 0.1)
    """

    def __init__(
        self,
        primitives: Sequence[Primitive],
        *,
        semantics: str = "custom",
        position_gain: float | None = None,
        rotation_gain: float | None = None,
        score_scale: float | None = None,
        arg_order: Sequence[str] | None = None,
    ) -> None:
        primitives = tuple(primitives)
        for p in primitives:
            if not isinstance(p, Primitive):
                raise TypeError(
                    f"a PrimitiveLibrary takes Primitive objects, got {type(p).__name__}: {p!r}"
                )
        for name, gain in (("position_gain", position_gain), ("rotation_gain", rotation_gain)):
            if gain is not None and not (_is_real(gain) and 0 < gain <= 10):
                raise ValueError(f"{name} must be in (0, 10] or None, got {gain!r}")
        if score_scale is not None and not (_is_real(score_scale) and 0 < score_scale < 1e6):
            raise ValueError(f"score_scale must be a finite float > 0 or None, got {score_scale!r}")
        self.score_scale = None if score_scale is None else float(score_scale)
        self.semantics = semantics
        self.position_gain = position_gain
        self.rotation_gain = rotation_gain
        if not primitives:
            raise ValueError("a PrimitiveLibrary needs at least one primitive")
        names = [p.name for p in primitives]
        if len(set(names)) != len(names):
            twice = [n for n, count in Counter(names).items() if count > 1]
            raise ValueError(f"primitive names must be unique, got {names} (twice: {twice})")
        self.primitives = primitives
        self.names: tuple[str, ...] = tuple(names)
        self._index = {name: i for i, name in enumerate(names)}
        laid_out = tuple(names if arg_order is None else arg_order)
        if sorted(laid_out) != sorted(names):
            raise ValueError(
                f"arg_order must name each primitive once, {sorted(names)}; got {list(laid_out)}"
            )
        self.arg_order: tuple[str, ...] = laid_out
        slices, start = {}, 0
        for name in laid_out:
            width = primitives[self._index[name]].num_args
            slices[name] = slice(start, start + width)
            start += width
        self._arg_slices = tuple(slices[name] for name in names)

    # ------------------------------------------------------------------ layout
    @property
    def num_primitives(self) -> int:
        """K."""
        return len(self.primitives)

    @property
    def num_args(self) -> int:
        """A, all primitives' arguments together."""
        return max(sl.stop for sl in self._arg_slices)

    @property
    def flat_dim(self) -> int:
        """K + A, the size of the flat action."""
        return self.num_primitives + self.num_args

    @property
    def max_horizon(self) -> float:
        """The longest H_k, in simulated seconds."""
        return max(p.horizon for p in self.primitives)

    def max_steps(self, control_period: float) -> int:
        """The longest fixed-horizon call, in low-level steps of a robot with this period."""
        positive_finite(control_period, "control_period", expected="a finite number of seconds > 0")
        return max(p.steps(control_period) for p in self.primitives)

    @property
    def requires_rotation(self) -> bool:
        """Whether some primitive turns the end effector (the robot action must carry rotation)."""
        return any(p.rotates for p in self.primitives)

    def without(self, names: Sequence[str]) -> PrimitiveLibrary:
        """This library less the named primitives (the paper's ablation drops ``go_to_pose``).

        The rest keep their order, their args' layout order, the gains, the score scale and the
        semantics, so the smaller library decodes its actions as this one would.

        Examples:
            >>> from torchrl_raps.primitives import metaworld_library
            >>> lib = metaworld_library()
            >>> no_dummy = lib.without(["go_to_pose"])
            >>> no_dummy.names[:2], lib.num_args - no_dummy.num_args
            (('top_grasp', 'lift'), 3)
        """
        names = (names,) if isinstance(names, str) else tuple(names)
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise ValueError(f"cannot drop {unknown}: this library has {list(self.names)}")
        kept = [p for p in self.primitives if p.name not in names]
        if not kept:
            raise ValueError(f"dropping {list(names)} would leave no primitive in {self.names}")
        return PrimitiveLibrary(
            kept,
            semantics=self.semantics,
            position_gain=self.position_gain,
            rotation_gain=self.rotation_gain,
            score_scale=self.score_scale,
            arg_order=[n for n in self.arg_order if n not in names],
        )

    def index(self, name: str) -> int:
        """Position of a primitive by name."""
        try:
            return self._index[name]
        except KeyError:
            raise ValueError(
                f"unknown primitive {name!r}; this library has {list(self.names)}"
            ) from None

    def primitive(self, name_or_index: str | int) -> Primitive:
        """A primitive by name or by position (``0`` to ``K - 1``)."""
        if isinstance(name_or_index, str):
            return self.primitives[self.index(name_or_index)]
        return self.primitives[self._position(name_or_index)]

    def _position(self, index: int) -> int:
        k = self.num_primitives
        if not (
            isinstance(index, (int, np.integer)) and not isinstance(index, bool) and 0 <= index < k
        ):
            raise ValueError(
                f"primitive index {index!r} out of range: this library has {k} primitives (0 to "
                f"{k - 1})"
            )
        return int(index)

    def arg_slice(self, name_or_index: str | int) -> slice:
        """Where a primitive's args sit inside the A args (add K for the flat layout)."""
        index = (
            self.index(name_or_index)
            if isinstance(name_or_index, str)
            else self._position(name_or_index)
        )
        return self._arg_slices[index]

    # ------------------------------------------------------------------ encode / decode
    def encode(self, name: str, *physical_args: float) -> torch.Tensor:
        """The flat action (float32, ``K + A``) calling ``name`` with physical args.

        Args are in physical units (metres, radians, gripper degree in [0, 1]); a value outside the
        primitive's range raises ``ValueError`` (scripts should not be clipped silently).
        """
        index = self.index(name)
        primitive = self.primitives[index]
        if not all(_is_arg(a) for a in physical_args):
            raise TypeError(
                f"{primitive.name} takes real numbers {primitive.arg_names}, got "
                f"{list(physical_args)}"
            )
        if len(physical_args) != primitive.num_args:
            raise ValueError(
                f"{primitive.signature()} takes {primitive.num_args} args "
                f"{primitive.arg_names}, got {len(physical_args)}"
            )
        action = torch.zeros(self.flat_dim)
        action[: self.num_primitives] = -1.0
        action[index] = 1.0
        sl = self.arg_slice(index)
        normalised = primitive.to_normalised(np.asarray(physical_args, dtype=np.float64))
        action[self.num_primitives + sl.start : self.num_primitives + sl.stop] = torch.as_tensor(
            normalised, dtype=torch.float32
        )
        return action

    def encode_composite(self, name: str, *physical_args: float) -> dict[str, torch.Tensor]:
        """The composite action ``{"primitive": one-hot int64 (K,), "args": float32 (A,)}``."""
        flat = self.encode(name, *physical_args)
        return self.split_flat(flat)

    def split_flat(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Composite view of a flat action: the argmax as a one-hot, and the args."""
        k = self.num_primitives
        onehot = torch.zeros(flat.shape[:-1] + (k,), dtype=torch.int64)
        onehot.scatter_(-1, flat[..., :k].argmax(-1, keepdim=True), 1)
        return {"primitive": onehot, "args": flat[..., k:].clone()}

    def decode(self, action: np.ndarray | torch.Tensor) -> Decision:
        """Decode one flat action (``K + A``): argmax of the scores (:meth:`choose`), that
        primitive's args."""
        action = _as_float_array(
            action, (self.flat_dim,), f"flat action (K + A = {self.flat_dim},)"
        )
        k = self.num_primitives
        return self._decision(self.choose(action[:k]), action[k:])

    def choose(self, scores: np.ndarray) -> int:
        """The primitive K scores pick: the argmax, of ``clip(score_scale * scores, 0, 1)`` when
        the library has a ``score_scale``; ties go to the lowest index (numpy's argmax).

        Examples:
            >>> from torchrl_raps.primitives import metaworld_library
            >>> lib = metaworld_library()  # the authors' decode: clip to [0, 1], then argmax
            >>> lib.choose(np.array([0.2, 1.5, 3.0, *[-1.0] * 7]))  # 1.5 and 3.0 tie at 1
            1
        """
        return int(self.choose_each(scores))

    def choose_each(self, scores: np.ndarray) -> np.ndarray:
        """:meth:`choose` along the last dim of ``(..., K)`` scores: an int array ``(...)``."""
        if self.score_scale is not None:
            scores = np.clip(self.score_scale * scores, 0.0, 1.0)
        return np.argmax(scores, axis=-1)

    def decode_composite(
        self, primitive: np.ndarray | torch.Tensor, args: np.ndarray | torch.Tensor
    ) -> Decision:
        """Decode a one-hot ``primitive`` (K,) and ``args`` (A,)."""
        k = self.num_primitives
        onehot = np.asarray(
            primitive.detach().cpu() if isinstance(primitive, torch.Tensor) else primitive
        )
        if onehot.shape != (k,):
            raise ValueError(
                f"'primitive' must be a one-hot of shape ({k},), got shape {onehot.shape}"
            )
        if not ((onehot == 0) | (onehot == 1)).all() or onehot.sum() != 1:
            raise ValueError(
                f"'primitive' must be a one-hot of shape ({k},) (one 1, zeros), got {onehot}"
            )
        args = _as_float_array(args, (self.num_args,), f"'args' ({self.num_args},)")
        return self._decision(int(np.argmax(onehot)), args)

    def _decision(self, index: int, all_args: np.ndarray) -> Decision:
        primitive = self.primitives[index]
        normalised = np.clip(all_args[self.arg_slice(index)], -1.0, 1.0)
        return Decision(index, primitive, normalised, primitive.to_physical(normalised))

    def describe(self) -> str:
        return "\n".join(p.signature() for p in self.primitives)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(K={self.num_primitives}, A={self.num_args}, "
            f"semantics={self.semantics!r}, names={self.names})"
        )


def _is_real(value) -> bool:
    """A real number that is not a bool (``True`` is an int to Python, never a gain or a metre)."""
    return isinstance(value, Real) and not isinstance(value, (bool, np.bool_))


def _is_arg(value) -> bool:
    """A physical arg: a real number, or a 0-d real array/tensor (not a bool, not a string)."""
    if isinstance(value, torch.Tensor):
        return value.ndim == 0 and not value.is_complex() and value.dtype != torch.bool
    if isinstance(value, np.ndarray):
        return (
            value.ndim == 0 and np.issubdtype(value.dtype, np.number) and not np.iscomplexobj(value)
        )
    return _is_real(value)


def _as_float_array(
    value: np.ndarray | torch.Tensor, shape: tuple[int, ...], what: str
) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        if not value.is_floating_point():
            raise ValueError(f"{what} must be floating point, got dtype {value.dtype}")
        value = value.detach().cpu().numpy()
    array = np.asarray(value)
    if array.shape != shape:
        raise ValueError(f"expected {what}, got shape {array.shape}")
    if not np.issubdtype(array.dtype, np.floating):
        raise ValueError(f"{what} must be floating point, got dtype {array.dtype}")
    if not np.isfinite(array).all():
        raise ValueError(f"{what} must be finite (no NaN/inf), got {array}")
    return array.astype(np.float64)
