"""Re-export of the robot contract (:mod:`torchrl_raps.contract`), its old import path."""

from __future__ import annotations

from torchrl_raps.contract import ROBOT_KEYS, FastRobot, LowLevelResult, RobotSpec, RobotState

__all__ = ["RobotState", "RobotSpec", "LowLevelResult", "FastRobot", "ROBOT_KEYS"]
