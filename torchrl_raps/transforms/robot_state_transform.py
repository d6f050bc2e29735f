"""``RobotStateTransform``: writes the robot keys from a stock env's observation (an adapter)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from torchrl_raps.contract import ROBOT_KEY_SHAPES, ROBOT_KEYS, robot_observation_spec

__all__ = ["RobotStateTransform"]

#: Where a robot key is read from: ``(observation key, slice)`` of an entry, or a callable that
#: takes the tensordict and returns the value (trailing shape (3,), (4,) or (1,)).
Source = tuple[NestedKey, slice] | Callable[[TensorDictBase], torch.Tensor]

_IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)


class RobotStateTransform(Transform):
    """Writes ``("robot", "ee_pos" | "ee_quat" | "gripper")`` from entries the env already has.

    Put it before :class:`~torchrl_raps.transforms.PrimitiveTransform` on an env that does not
    write the robot keys itself (TorchRL's ``GymEnv``/``GymWrapper`` of a stock robot env, say):
    on every reset and step it reads the end-effector position, orientation and gripper opening
    from the sources you name and writes them as the contract asks (float32; see
    :mod:`torchrl_raps.contract`). Being before the primitive transform, it runs at every
    low-level step (the primitive transform runs on its TensorDict driver).

    The gripper reading is mapped linearly from ``gripper_range = (closed, open)`` onto [0, 1]
    and clipped. ``grip_sign=-1`` is for robots whose grip command ``+1`` opens: the grip entry of
    the raw action is negated on its way to the env, so ``+1`` closes as the contract says.

    Args:
        ee_pos: source of the (3,) end-effector position, world metres.
        gripper: source of the (1,) gripper reading.
        ee_quat: source of the (4,) orientation, ``wxyz``; ``None`` writes the identity (for
            position-only robots, whose primitives never read it).
        gripper_range: the reading when closed and when fully open.
        grip_sign: ``+1`` (the robot's ``+1`` closes) or ``-1`` (its ``+1`` opens).
        grip_index: the grip entry of the raw action (the last by default).
        action_key: the raw action entry.

    Examples:
        >>> import gymnasium, metaworld
        >>> from torchrl.envs import Compose, GymWrapper, TransformedEnv
        >>> from torchrl_raps.contract import RobotSpec
        >>> from torchrl_raps.primitives import metaworld_library
        >>> from torchrl_raps.transforms import PrimitiveTransform, RobotStateTransform
        >>> base = GymWrapper(gymnasium.make("Meta-World/MT1", env_name="drawer-close-v3", seed=0))
        >>> adapter = RobotStateTransform(
        ...     ee_pos=("observation", slice(0, 3)),
        ...     gripper=("observation", slice(3, 4)),  # Metaworld: finger distance / 0.1
        ...     gripper_range=(0.297, 1.0),
        ... )
        >>> spec = RobotSpec(metres_per_unit=0.01, position_gain=0.1, control_period=0.0125)
        >>> library = metaworld_library(semantics="tuned", control_period=spec.control_period)
        >>> primitives = PrimitiveTransform(library, robot_spec=spec)
        >>> env = TransformedEnv(base, Compose(adapter, primitives))
    """

    def __init__(
        self,
        *,
        ee_pos: Source,
        gripper: Source,
        ee_quat: Source | None = None,
        gripper_range: tuple[float, float] = (0.0, 1.0),
        grip_sign: float = 1.0,
        grip_index: int = -1,
        action_key: NestedKey = "action",
    ) -> None:
        closed, opened = (float(v) for v in gripper_range)
        if closed == opened:
            raise ValueError(f"gripper_range needs two different readings, got {gripper_range}")
        if grip_sign not in (1, -1):
            raise ValueError(f"grip_sign must be +1 or -1, got {grip_sign}")
        sources = {"ee_pos": ee_pos, "ee_quat": ee_quat, "gripper": gripper}
        for name, source in sources.items():
            if source is None and name == "ee_quat":
                continue
            if not callable(source) and not (
                isinstance(source, tuple) and len(source) == 2 and isinstance(source[1], slice)
            ):
                raise TypeError(
                    f"{name}: expected (key, slice) of an observation entry, or a callable "
                    f"taking the tensordict, got {source!r}"
                )
        in_keys = [s[0] for s in sources.values() if isinstance(s, tuple)]
        super().__init__(
            in_keys=list(dict.fromkeys(in_keys)),
            out_keys=list(ROBOT_KEYS.values()),
            in_keys_inv=[action_key] if grip_sign == -1 else [],
            out_keys_inv=[action_key] if grip_sign == -1 else [],
        )
        self.sources = sources
        self.gripper_range = (closed, opened)
        self.grip_sign = float(grip_sign)
        self.grip_index = grip_index
        self.action_key = action_key

    # ------------------------------------------------------------------ forward: write the keys
    def _read(self, name: str, tensordict: TensorDictBase) -> torch.Tensor:
        source = self.sources[name]
        shape = ROBOT_KEY_SHAPES[name]
        batch = tensordict.batch_size
        if source is None:  # position-only robot: identity orientation
            value = torch.tensor(_IDENTITY_QUAT, device=tensordict.device).expand(batch + shape)
        elif callable(source):
            value = torch.as_tensor(source(tensordict), device=tensordict.device)
        else:
            key, where = source
            entry = tensordict.get(key, None)
            if entry is None:
                raise KeyError(
                    f"RobotStateTransform reads {name} from {key!r}, which the tensordict lacks "
                    f"(keys: {list(tensordict.keys(True, True))})"
                )
            value = entry[..., where]
        if tuple(value.shape[len(batch) :]) != shape:
            raise ValueError(
                f"RobotStateTransform: {name} read from {source!r} has shape {tuple(value.shape)}, "
                f"expected batch {tuple(batch)} + {shape}"
            )
        return value.to(torch.float32)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        pos = self._read("ee_pos", next_tensordict)
        quat = self._read("ee_quat", next_tensordict)
        raw = self._read("gripper", next_tensordict)
        closed, opened = self.gripper_range
        gripper = ((raw - closed) / (opened - closed)).clamp(0.0, 1.0)
        next_tensordict.set(ROBOT_KEYS["ee_pos"], pos)
        next_tensordict.set(ROBOT_KEYS["ee_quat"], quat)
        next_tensordict.set(ROBOT_KEYS["gripper"], gripper)
        return next_tensordict

    forward = _call

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    # ------------------------------------------------------------------ inverse: the grip sign
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.grip_sign == 1.0:
            return tensordict
        action = tensordict.get(self.action_key).clone()
        action[..., self.grip_index] = -action[..., self.grip_index]
        tensordict = tensordict.exclude(self.action_key)
        tensordict.set(self.action_key, action)
        return tensordict

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        group = ROBOT_KEYS["ee_pos"][0]
        observation_spec[group] = robot_observation_spec(
            observation_spec.device, observation_spec.shape
        )
        return observation_spec
