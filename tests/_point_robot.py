"""A user's own robot env in ~60 lines: a kinematic point hand, with switchable contract flaws."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_raps.contract import RobotSpec, robot_observation_spec

FLAWS = (
    "no_gripper_key",  # the gripper entry is neither declared nor written
    "quat_xyzw",  # the orientation is written x, y, z, w
    "quat_unnormalised",  # the orientation is not a unit quaternion
    "grip_opens",  # +1 opens the fingers
    "gripper_percent",  # the opening reads 0-100
    "slow",  # dx moves a tenth of metres_per_unit
    "dx_moves_y",  # the action's axes are swapped
    "no_control_period",  # the RobotSpec lacks control_period
    "wrong_action_dim",  # a 7-D action under a 4-D RobotSpec
)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


class PointRobot(EnvBase):
    """Hand position += a[:3] * 1 cm, turned by a[3:6] * 0.05 rad; fingers follow (1 - grip) / 2."""

    def __init__(self, *flaws: str, has_rotation: bool = True) -> None:
        super().__init__(batch_size=torch.Size([]))
        unknown = set(flaws) - set(FLAWS)
        if unknown:
            raise ValueError(f"unknown flaws {unknown}; valid: {FLAWS}")
        self.flaws = frozenset(flaws)
        self.robot_spec = RobotSpec(
            metres_per_unit=0.01,
            radians_per_unit=0.05,
            has_rotation=has_rotation and "wrong_action_dim" not in self.flaws,
            control_period=None if "no_control_period" in self.flaws else 0.02,
        )
        robot = robot_observation_spec()
        if "no_gripper_key" in self.flaws:
            del robot["gripper"]
        if "gripper_percent" in self.flaws:
            robot["gripper"] = Unbounded((1,), dtype=torch.float32)
        self.observation_spec = Composite(
            observation=Unbounded((3,), dtype=torch.float32), robot=robot
        )
        self.action_spec = Bounded(-1.0, 1.0, (7 if has_rotation else 4,), dtype=torch.float32)
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        self.full_done_spec = Composite(
            {k: Binary(n=1, dtype=torch.bool) for k in ("done", "terminated", "truncated")}
        )

    def _output(self) -> TensorDict:
        quat = self.quat
        if "quat_xyzw" in self.flaws:
            quat = np.roll(quat, -1)
        if "quat_unnormalised" in self.flaws:
            quat = 2.0 * quat
        opening = 100.0 * self.opening if "gripper_percent" in self.flaws else self.opening
        robot = {"ee_pos": self.pos, "ee_quat": quat, "gripper": [opening]}
        if "no_gripper_key" in self.flaws:
            del robot["gripper"]
        out = {"observation": self.pos, "robot": robot}
        out = TensorDict(out, []).apply(lambda x: torch.as_tensor(x, dtype=torch.float32))
        for key in ("done", "terminated", "truncated"):
            out[key] = torch.tensor([False])
        return out

    def _reset(self, tensordict=None, **kwargs):
        self.pos = np.array([0.0, 0.0, 0.2])
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.opening = 1.0
        return self._output()

    def _step(self, tensordict):
        a = tensordict["action"].double().numpy()
        move = a[:3] * (0.001 if "slow" in self.flaws else 0.01)
        if "dx_moves_y" in self.flaws:
            move = move[[1, 0, 2]]
        self.pos = self.pos + move
        if a.size == 7:
            rotvec = a[3:6] * 0.05
            angle = np.linalg.norm(rotvec)
            if angle > 0:
                turn = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * rotvec / angle])
                self.quat = _quat_mul(turn, self.quat)
        grip = -a[-1] if "grip_opens" in self.flaws else a[-1]
        self.opening += 0.5 * (0.5 * (1.0 - grip) - self.opening)
        out = self._output()
        out["reward"] = torch.zeros(1)
        return out

    def _set_seed(self, seed):
        return seed
