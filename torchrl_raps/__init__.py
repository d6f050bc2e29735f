"""torchrl_raps: RAPS (Robot Action Primitives, Dalal et al. 2021) for TorchRL.

The extension (contract, primitives, transforms, envs, modules, objectives) is importable on its
own; the experiment harness beside it, :mod:`torchrl_raps.training` (collectors, run logs,
checkpoints, worker plumbing), imports the extension and never the other way round.
"""

from __future__ import annotations

from torchrl_raps.envs import (
    EnvFactory,
    RobotEnv,
    ToyRobotEnv,
    check_robot_env,
    episode_horizon,
    make_env,
    make_library,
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
    "make_library",
    "make_primitive",
    "metaworld_library",
    "primitive_transform_of",
    "robosuite_library",
]
