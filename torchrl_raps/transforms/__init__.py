"""The primitive transform and the robot contract it drives."""
from __future__ import annotations

from torchrl_raps.transforms.primitive_transform import PrimitiveTransform
from torchrl_raps.transforms.robot import FastRobot, LowLevelResult, RobotSpec, RobotState
from torchrl_raps.transforms.rollout import PrimitiveRollout, Stall

__all__ = [
    "FastRobot",
    "LowLevelResult",
    "PrimitiveRollout",
    "PrimitiveTransform",
    "RobotSpec",
    "RobotState",
    "Stall",
]
