"""torchrl_raps: RAPS (Robot Action Primitives, Dalal et al. 2021) for TorchRL."""

from __future__ import annotations

from torchrl_raps.collectors import EnvFactory, make_collector
from torchrl_raps.envs import (
    RobotEnv,
    ToyRobotEnv,
    check_robot_env,
    episode_horizon,
    make_env,
    primitive_transform_of,
)
from torchrl_raps.primitives import (
    PRIMITIVE_NAMES,
    SEMANTICS,
    Primitive,
    PrimitiveLibrary,
    full_library,
    kitchen_library,
    make_primitive,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.transforms import (
    PrimitiveTransform,
    RobotSpec,
    RobotState,
    RobotStateTransform,
    Stall,
    SubtaskReward,
)

__version__ = "0.1.0"

__all__ = [
    "PRIMITIVE_NAMES",
    "SEMANTICS",
    "EnvFactory",
    "make_collector",
    "Primitive",
    "PrimitiveLibrary",
    "PrimitiveTransform",
    "RobotEnv",
    "RobotSpec",
    "RobotState",
    "RobotStateTransform",
    "Stall",
    "SubtaskReward",
    "ToyRobotEnv",
    "check_robot_env",
    "episode_horizon",
    "full_library",
    "kitchen_library",
    "make_env",
    "make_primitive",
    "metaworld_library",
    "primitive_transform_of",
    "robosuite_library",
]
