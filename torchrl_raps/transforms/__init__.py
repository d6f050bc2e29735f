"""The primitive transform and the robot contract it drives."""
from __future__ import annotations

from torchrl_raps.transforms.robot import FastRobot, LowLevelResult, RobotSpec, RobotState

__all__ = ["FastRobot", "LowLevelResult", "RobotSpec", "RobotState"]
