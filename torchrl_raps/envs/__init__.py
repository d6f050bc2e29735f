"""Robot envs: the robot contract (:class:`RobotEnv`), the toy robot, the suites and ``make_env``.

Suite adapters are imported lazily by :func:`make_env` (each pulls in a heavy simulator).
"""

from __future__ import annotations

from torchrl_raps.envs.batched import CheckedParallelEnv, WorkerFailedError, make_batched_env
from torchrl_raps.envs.check import check_robot_env
from torchrl_raps.envs.make import (
    SUITES,
    episode_horizon,
    make_env,
    primitive_transform_of,
    suite_tasks,
)
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv
from torchrl_raps.envs.robot_env import RobotEnv
from torchrl_raps.envs.toy import TOY_TASKS, ToyRobotEnv

__all__ = [
    "CheckedParallelEnv",
    "WorkerFailedError",
    "make_batched_env",
    "MujocoRobotEnv",
    "RobotEnv",
    "SUITES",
    "TOY_TASKS",
    "ToyRobotEnv",
    "check_robot_env",
    "make_env",
    "episode_horizon",
    "primitive_transform_of",
    "suite_tasks",
]
