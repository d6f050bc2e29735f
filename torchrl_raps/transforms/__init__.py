"""The primitive transform, the robot-state adapter, and the robot contract they drive."""

from __future__ import annotations

from torchrl_raps.contract import FastRobot, LowLevelResult, RobotSpec, RobotState
from torchrl_raps.transforms.action_check import HybridActionCheck, decode_hybrid_action
from torchrl_raps.transforms.primitive_transform import GRIP_COMMAND_KEY, PrimitiveTransform
from torchrl_raps.transforms.robot_state_transform import RobotStateTransform
from torchrl_raps.transforms.rollout import PrimitiveRollout, Stall
from torchrl_raps.transforms.subtask_reward import SubtaskReward

__all__ = [
    "FastRobot",
    "GRIP_COMMAND_KEY",
    "HybridActionCheck",
    "LowLevelResult",
    "PrimitiveRollout",
    "PrimitiveTransform",
    "RobotSpec",
    "RobotState",
    "RobotStateTransform",
    "Stall",
    "SubtaskReward",
    "decode_hybrid_action",
]
