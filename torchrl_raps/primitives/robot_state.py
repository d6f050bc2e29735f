"""What a primitive reads of a robot (its state) and how its raw action scales (its spec)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RobotState", "RobotSpec"]


@dataclass(frozen=True)
class RobotState:
    """What a primitive may read: the end effector and the gripper, never an object.

    Attributes:
        ee_pos: (3,) end-effector position, world metres.
        ee_quat: (4,) end-effector orientation, unit quaternion ``wxyz``.
        gripper: opening in [0, 1] (0 closed, 1 open).
    """

    ee_pos: np.ndarray
    ee_quat: np.ndarray
    gripper: float


@dataclass(frozen=True)
class RobotSpec:
    """How a robot env's raw ee-delta action maps to physical motion.

    The raw action is ``[dx, dy, dz, (drx, dry, drz), grip]`` in [-1, 1]; ``grip = +1`` closes
    the gripper and ``-1`` opens it.

    Attributes:
        metres_per_unit: end-effector translation commanded by one unit of ``dx``/``dy``/``dz``.
        radians_per_unit: rotation commanded by one unit of ``drx``/``dry``/``drz`` (world axes).
        has_rotation: whether the action carries the three rotation components.
        position_gain: P-gain a controller should use on position error (in units of
            ``metres_per_unit``); below 1 where the sim lags the command (mocap welds, OSC).
        rotation_gain: the same for orientation error.
        control_period: simulated seconds one low-level step (one raw action) lasts; primitive
            horizons, given in seconds, become ``round(H / control_period)`` steps.
    """

    metres_per_unit: float
    radians_per_unit: float = 0.0
    has_rotation: bool = False
    position_gain: float = 0.5
    rotation_gain: float = 0.5
    control_period: float | None = None

    @property
    def action_dim(self) -> int:
        return 7 if self.has_rotation else 4
