"""The robot contract the primitive transform drives, as a small protocol.

A robot env (``torchrl_raps.envs.RobotEnv``) satisfies it; the transform only knows this page.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from torchrl_raps.primitives.robot_state import RobotSpec, RobotState

__all__ = ["RobotState", "RobotSpec", "LowLevelResult", "FastRobot", "ROBOT_KEYS"]

#: TensorDict keys every robot env writes on reset and step.
ROBOT_KEYS = {
    "ee_pos": ("robot", "ee_pos"),
    "ee_quat": ("robot", "ee_quat"),
    "gripper": ("robot", "gripper"),
}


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
