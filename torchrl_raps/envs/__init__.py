"""Robot envs: the robot contract (:class:`RobotEnv`), the toy robot and the suites."""
from __future__ import annotations

from torchrl_raps.envs.robot_env import RobotEnv
from torchrl_raps.envs.toy import ToyRobotEnv

__all__ = ["RobotEnv", "ToyRobotEnv"]
