"""Robot envs: the robot contract (:class:`RobotEnv`), the toy robot, the suites, ``make_library``,
``make_env`` and ``EnvFactory``.

The simulators of Metaworld and Kitchen are imported when :func:`make_env` first builds one.
"""

from __future__ import annotations

from torchrl_raps.envs.check import check_robot_env
from torchrl_raps.envs.make import (
    SUITES,
    EnvFactory,
    check_task,
    make_env,
    make_library,
    suite_tasks,
)
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv
from torchrl_raps.envs.robot_env import RobotEnv
from torchrl_raps.envs.stack import episode_horizon, primitive_transform_of
from torchrl_raps.envs.toy import TOY_TASKS, ToyRobotEnv

__all__ = [
    "EnvFactory",
    "MujocoRobotEnv",
    "RobotEnv",
    "SUITES",
    "TOY_TASKS",
    "ToyRobotEnv",
    "check_robot_env",
    "check_task",
    "episode_horizon",
    "make_env",
    "make_library",
    "primitive_transform_of",
    "suite_tasks",
]
