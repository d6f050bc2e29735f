"""The robot contract the primitive transform drives, as a small protocol.

A robot env (``torchrl_raps.envs.RobotEnv``) satisfies it; the transform only knows this page.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["RobotState", "RobotSpec", "LowLevelResult", "FastRobot", "ROBOT_KEYS"]

#: TensorDict keys every robot env writes on reset and step.
ROBOT_KEYS = {
    "ee_pos": ("robot", "ee_pos"),
    "ee_quat": ("robot", "ee_quat"),
    "gripper": ("robot", "gripper"),
}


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
    the gripper and ``-1`` opens it.

    Attributes:
        metres_per_unit: end-effector translation commanded by one unit of ``dx``/``dy``/``dz``.
        radians_per_unit: rotation commanded by one unit of ``drx``/``dry``/``drz`` (world axes).
        has_rotation: whether the action carries the three rotation components.
        position_gain: P-gain a controller should use on position error (in units of
            ``metres_per_unit``); below 1 where the sim lags the command (mocap welds, OSC).
        rotation_gain: the same for orientation error.
    """

    metres_per_unit: float
    radians_per_unit: float = 0.0
    has_rotation: bool = False
    position_gain: float = 0.5
    rotation_gain: float = 0.5

    @property
    def action_dim(self) -> int:
        return 7 if self.has_rotation else 4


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

    def robot_state(self) -> RobotState:
        ...

    def step_low_level(self, action: np.ndarray) -> LowLevelResult:
        ...

    def robot_output(self) -> dict:
        """The step output of the current simulator state (observation, robot keys), as tensors."""
        ...
