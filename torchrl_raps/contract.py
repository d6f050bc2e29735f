"""The robot contract: what an env must offer for primitives to drive it, in one place.

Any TorchRL env can carry :class:`~torchrl_raps.transforms.PrimitiveTransform` if it meets this
contract (``torchrl_raps.envs.check_robot_env`` tests one):

- **Action**: the raw end-effector delta ``[dx, dy, dz, (drx, dry, drz), grip]`` in [-1, 1]
  (:attr:`RobotSpec.action_dim` entries). One unit of ``dx`` moves the end effector
  :attr:`RobotSpec.metres_per_unit` along world +x per low-level step (likewise ``dy``, ``dz``; the
  rotation components turn it :attr:`RobotSpec.radians_per_unit` about the world axes). A grip
  command ``c`` in [-1, 1] targets the opening ``(1 - c) / 2`` on a position-servo gripper:
  ``+1`` closes, ``-1`` opens (:func:`grip_to_opening`, :func:`opening_to_grip`). A gripper
  whose command is not that linear map says which command holds each opening
  (:attr:`RobotSpec.hold_grip`, :func:`hold_grip_command`).
- **Observation**: on every reset and step, the :data:`ROBOT_KEYS` entries
  ``("robot", "ee_pos")`` float32 (3,) in world metres, ``("robot", "ee_quat")`` float32 (4,), a
  unit quaternion in ``wxyz`` order, and ``("robot", "gripper")`` float32 (1,), the opening in
  [0, 1] (0 closed, 1 open: the finger gap over its full range); a ``"done"`` entry, and
  optionally ``"success"`` (bool (1,)). :func:`robot_observation_spec` builds their specs.
- **Spec**: a :class:`RobotSpec` as the env's ``robot_spec`` attribute (or passed to the
  transform), with :attr:`RobotSpec.control_period` set: primitive horizons are seconds.
- **Fast path** (optional): an unbatched env that also implements :class:`FastRobot` (numpy in,
  numpy out, no TensorDict per low-level step) is driven on it when nothing sits between it and the
  transform.

This module is the lowest floor of the package: primitives, transforms and envs import it; it
imports none of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded

__all__ = [
    "FastRobot",
    "LowLevelResult",
    "ROBOT_KEYS",
    "ROBOT_KEY_SHAPES",
    "RobotSpec",
    "RobotState",
    "grip_to_opening",
    "hold_grip_command",
    "opening_to_grip",
    "check_robot_contract",
    "positive_finite",
    "positive_int",
    "robot_key_problems",
    "require_control_period",
    "robot_observation_spec",
    "robot_spec_of",
]

#: TensorDict keys every robot env writes on reset and step.
ROBOT_KEYS = {
    "ee_pos": ("robot", "ee_pos"),
    "ee_quat": ("robot", "ee_quat"),
    "gripper": ("robot", "gripper"),
}

#: The trailing shape of each robot key.
ROBOT_KEY_SHAPES = {"ee_pos": (3,), "ee_quat": (4,), "gripper": (1,)}


def grip_to_opening(command: float) -> float:
    """The opening a grip command targets on a position-servo gripper: ``(1 - c) / 2``."""
    return 0.5 * (1.0 - float(command))


def opening_to_grip(opening: float) -> float:
    """The grip command that targets an opening (``1 - 2 * opening``), clipped to [-1, 1]."""
    return float(np.clip(1.0 - 2.0 * float(opening), -1.0, 1.0))


#: :attr:`RobotSpec.hold_grip` of the linear grip map: the command ``1 - 2 * opening``.
LINEAR_HOLD_GRIP: tuple[tuple[float, float], ...] = ((0.0, 1.0), (1.0, -1.0))


@dataclass(frozen=True)
class RobotState:
    """What a primitive may read: the end effector and the gripper, never an object.

    Attributes:
        ee_pos: (3,) end-effector position, world metres.
        ee_quat: (4,) end-effector orientation, unit quaternion ``wxyz``.
        gripper: opening in [0, 1] (0 closed, 1 open).
    """

    ee_pos: np.ndarray
    ee_quat: np.ndarray
    gripper: float


@dataclass(frozen=True)
class RobotSpec:
    """How a robot env's raw ee-delta action maps to physical motion.

    The raw action is ``[dx, dy, dz, (drx, dry, drz), grip]`` in [-1, 1]; ``grip = +1`` closes
    the gripper and ``-1`` opens it (a command ``c`` targets the opening ``(1 - c) / 2``).

    Attributes:
        metres_per_unit: end-effector translation commanded by one unit of ``dx``/``dy``/``dz``.
        radians_per_unit: rotation commanded by one unit of ``drx``/``dry``/``drz`` (world axes).
        has_rotation: whether the action carries the three rotation components.
        position_gain: P-gain a controller should use on position error (in units of
            ``metres_per_unit``); below 1 where the sim lags the command (mocap welds, OSC).
        rotation_gain: the same for orientation error.
        control_period: simulated seconds one low-level step (one raw action) lasts; primitive
            horizons, given in seconds, become ``round(H / control_period)`` steps.
        hold_grip: ``(opening, command)`` points, openings rising from 0 to 1: the grip command
            whose servo target is that opening, linear between the points. A phase that holds
            the fingers (``GRIP_HOLD``) sends it for the opening they have. The default is the
            linear map, ``1 - 2 * opening``; a gripper whose command is a finger position in
            metres (Metaworld's) gives its own.
        workspace: ``((3,) low, (3,) high)`` world corners of the box a primitive's position
            target is clipped to, once, when its phase starts (the authors' Robosuite and Kitchen
            ``goto_pose``); the target is then tracked. ``None``: targets are not clipped (on
            Metaworld both codes clip the mocap at every step instead).
    """

    metres_per_unit: float
    radians_per_unit: float = 0.0
    has_rotation: bool = False
    position_gain: float = 0.5
    rotation_gain: float = 0.5
    control_period: float | None = None
    hold_grip: tuple[tuple[float, float], ...] = LINEAR_HOLD_GRIP
    workspace: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def __post_init__(self) -> None:
        if self.workspace is not None:
            try:
                low, high = (tuple(float(v) for v in corner) for corner in self.workspace)
            except (TypeError, ValueError):
                low = high = ()
            if not (
                len(low) == len(high) == 3 and all(a < b for a, b in zip(low, high))
            ) or not all(math.isfinite(v) for v in low + high):
                raise ValueError(
                    f"workspace must be ((3,) low, (3,) high) with low < high, got {self.workspace}"
                )
            object.__setattr__(self, "workspace", (low, high))
        points = self.hold_grip
        openings = [float(o) for o, _ in points]
        commands = [float(c) for _, c in points]
        if (
            len(points) < 2
            or openings[0] != 0.0
            or openings[-1] != 1.0
            or any(b <= a for a, b in zip(openings, openings[1:]))
            or not all(math.isfinite(c) and -1.0 <= c <= 1.0 for c in commands)
        ):
            raise ValueError(
                "hold_grip must be (opening, command) points with openings rising strictly from "
                f"0 to 1 and commands in [-1, 1], got {points}"
            )

    @property
    def action_dim(self) -> int:
        return 7 if self.has_rotation else 4

    @property
    def action_layout(self) -> str:
        """The raw action's entries, for messages."""
        return "[dx, dy, dz, drx, dry, drz, grip]" if self.has_rotation else "[dx, dy, dz, grip]"


def hold_grip_command(spec: RobotSpec, opening: float) -> float:
    """The grip command that holds the fingers at ``opening`` (:attr:`RobotSpec.hold_grip`).

    Examples:
        >>> hold_grip_command(RobotSpec(metres_per_unit=0.01), 0.25)
        0.5
    """
    points = spec.hold_grip
    if points is LINEAR_HOLD_GRIP:  # the common case, without numpy's per-call cost
        return opening_to_grip(opening)
    openings, commands = zip(*points)
    return float(np.interp(min(max(float(opening), 0.0), 1.0), openings, commands))


@dataclass(frozen=True)
class LowLevelResult:
    """Outcome of one low-level step on the fast path."""

    reward: float
    success: bool
    terminated: bool
    truncated: bool

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated


@runtime_checkable
class FastRobot(Protocol):
    """The numpy fast path of a robot env: no TensorDict, no render, one call per low-level step."""

    robot_spec: RobotSpec

    def robot_state(self) -> RobotState: ...

    def step_low_level(self, action: np.ndarray) -> LowLevelResult: ...

    def robot_output(self) -> dict:
        """The step output of the current simulator state (observation, robot keys), as tensors."""
        ...


def robot_observation_spec(
    device: str | torch.device | None = None, shape: tuple[int, ...] | torch.Size = ()
) -> Composite:
    """The ``"robot"`` entry of an observation spec: the specs of the :data:`ROBOT_KEYS`.

    Args:
        device: device of the specs.
        shape: batch shape the entries sit under (``()`` for a single env).

    Examples:
        >>> spec = robot_observation_spec()
        >>> spec["ee_quat"].shape, spec["gripper"].space.low.item()
        (torch.Size([4]), 0.0)
    """
    shape = torch.Size(shape)
    return Composite(
        ee_pos=Unbounded(shape + (3,), dtype=torch.float32, device=device),
        ee_quat=Bounded(-1.0, 1.0, shape + (4,), dtype=torch.float32, device=device),
        gripper=Bounded(0.0, 1.0, shape + (1,), dtype=torch.float32, device=device),
        shape=shape,
        device=device,
    )


def robot_key_problems(observation_spec: Composite) -> list[str]:
    """What is missing or misshapen among the robot keys of an observation spec (empty: none).

    Only the trailing dims are compared, so a batched env's specs pass as well.
    """
    problems = []
    keys = set(observation_spec.keys(include_nested=True, leaves_only=True))
    for name, key in ROBOT_KEYS.items():
        shape = ROBOT_KEY_SHAPES[name]
        if key not in keys:
            problems.append(f"{key} {shape} is missing")
            continue
        spec: TensorSpec = observation_spec[key]
        if tuple(spec.shape[-len(shape) :]) != shape:
            problems.append(f"{key} has shape {tuple(spec.shape)}, expected trailing {shape}")
        elif not spec.dtype.is_floating_point:
            problems.append(f"{key} has dtype {spec.dtype}, expected a float dtype")
    return problems


def robot_spec_of(env) -> RobotSpec:
    """The ``robot_spec`` of an env, or of every sub-env of a batched one (they must agree).

    Raises:
        TypeError: the env has no :class:`RobotSpec`.
        ValueError: the sub-envs of a batched env have different ones.
    """
    spec = getattr(env, "robot_spec", None)
    if spec is not None and not isinstance(spec, (RobotSpec, list, tuple)):
        spec = list(spec)  # a ParallelEnv answers attribute reads through its workers
    if isinstance(spec, (list, tuple)):  # batched envs answer once per sub-env
        if any(s != spec[0] for s in spec):
            raise ValueError(f"all sub-envs must share one robot_spec, got {spec}")
        spec = spec[0]
    if not isinstance(spec, RobotSpec):
        raise TypeError(
            "PrimitiveTransform needs the base env's `robot_spec` (a RobotSpec); "
            f"{type(env).__name__} has none: pass robot_spec=..."
        )
    return spec


def check_robot_contract(
    robot_spec: RobotSpec,
    rotating_primitives: Sequence[str],
    raw_action_dim: int,
    observation_spec: Composite,
) -> None:
    """Check that a robot env can carry a primitive library; a ``ValueError`` says what to change.

    The checks, in order: the env's raw action has ``robot_spec.action_dim`` entries; a library
    with primitives that turn the end effector meets a robot whose action carries rotation; the
    spec has a control period; the observation spec carries the :data:`ROBOT_KEYS` with their
    shapes. :class:`~torchrl_raps.transforms.PrimitiveTransform` runs it once, before the first
    simulator step (:func:`torchrl_raps.envs.check_robot_env` checks an env in depth, stepping it).

    Args:
        robot_spec: the robot's action scaling.
        rotating_primitives: the names of the library's primitives that turn the end effector
            (empty: the library needs no rotation).
        raw_action_dim: the number of entries of the env's raw action.
        observation_spec: the observation spec of the env below the transform.

    Examples:
        >>> spec = RobotSpec(metres_per_unit=0.01, control_period=0.02)
        >>> check_robot_contract(spec, [], 4, Composite(robot=robot_observation_spec()))
        >>> check_robot_contract(spec, [], 4, Composite())  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: PrimitiveTransform reads the robot state ... is missing...
    """
    layout = robot_spec.action_layout
    if raw_action_dim != robot_spec.action_dim:
        raise ValueError(
            f"the env's raw action has {raw_action_dim} entries but its RobotSpec "
            f"(has_rotation={robot_spec.has_rotation}) describes {robot_spec.action_dim}: "
            f"{layout}; pass the robot_spec that matches the env's action"
        )
    if rotating_primitives and not robot_spec.has_rotation:
        raise ValueError(
            f"this library's primitives {list(rotating_primitives)} turn the end effector and "
            "need a 7-D raw action [dx, dy, dz, drx, dry, drz, grip]; the env's raw action has "
            f"{raw_action_dim} entries {layout} (a library of another suite?)"
        )
    require_control_period(robot_spec)
    problems = robot_key_problems(observation_spec)
    if problems:
        expected = ", ".join(f"{ROBOT_KEYS[n]} {ROBOT_KEY_SHAPES[n]}" for n in ROBOT_KEYS)
        raise ValueError(
            f"PrimitiveTransform reads the robot state from the observation entries {expected} "
            f"(float32; ee_quat wxyz, gripper opening in [0, 1]); the env below it: "
            f"{'; '.join(problems)}. Write them in the env (torchrl_raps.contract."
            "robot_observation_spec builds their specs), or add "
            "torchrl_raps.transforms.RobotStateTransform before it to write them from the "
            "env's own observation."
        )


def require_control_period(spec: RobotSpec) -> float:
    """The spec's control period, or a ``ValueError`` saying why primitives need it."""
    period = spec.control_period
    if period is None or not period > 0:
        raise ValueError(
            "the robot's RobotSpec needs control_period (simulated seconds per low-level step) "
            f"to turn primitive horizons (seconds) into steps, got {period!r}"
        )
    return period


# ---------------------------------------------------------------------- numeric argument checks
def _or_none(expected: str, optional: bool) -> str:
    return f"{expected} or None" if optional else expected


def positive_int(
    value, name: str, *, minimum: int = 1, optional: bool = False, expected: str | None = None
):
    """``value`` when it is an int (not a bool) of at least ``minimum``, else a ``ValueError``.

    Args:
        value: what to check (a Python or numpy integer).
        name: the argument's name, for the message.
        minimum: the smallest valid value.
        optional: ``None`` is valid too (and returned).
        expected: what the message says is valid; default ``"a positive int"`` (``minimum=1``),
            ``"a non-negative int"`` (0) or ``"an int >= {minimum}"``.

    Examples:
        >>> positive_int(3, "horizon")
        3
        >>> positive_int(True, "horizon", optional=True)
        Traceback (most recent call last):
        ...
        ValueError: horizon must be a positive int or None, got True
    """
    if value is None and optional:
        return None
    is_int = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if is_int and value >= minimum:
        return value
    if expected is None:
        named = {0: "a non-negative int", 1: "a positive int"}
        expected = named.get(minimum, f"an int >= {minimum}")
    raise ValueError(f"{name} must be {_or_none(expected, optional)}, got {value!r}")


def positive_finite(
    value, name: str, *, optional: bool = False, expected: str = "a finite number > 0"
):
    """``value`` when it is a finite real number above 0 (not a bool), else a ``ValueError``.

    Args:
        value: what to check (a Python or numpy number).
        name: the argument's name, for the message.
        optional: ``None`` is valid too (and returned).
        expected: what the message says is valid (say the unit: ``"a finite number > 0
            (metres)"``).

    Examples:
        >>> positive_finite(0.25, "max_translation")
        0.25
        >>> positive_finite(float("nan"), "control_period", expected="finite seconds > 0")
        Traceback (most recent call last):
        ...
        ValueError: control_period must be finite seconds > 0, got nan
    """
    if value is None and optional:
        return None
    is_real = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )
    if is_real and np.isfinite(value) and value > 0:
        return value
    raise ValueError(f"{name} must be {_or_none(expected, optional)}, got {value!r}")
