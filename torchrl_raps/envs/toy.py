"""A tiny robot on real MuJoCo physics: a mocap-driven two-finger gripper, a table and a block.

Fast enough for unit tests (a low-level step is ~10 physics substeps), real enough that a grasp
picks the block up by friction.
"""

from __future__ import annotations

import numpy as np

from torchrl_raps.contract import RobotSpec, RobotState, positive_int
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv

__all__ = ["ToyRobotEnv", "TOY_TASKS"]

TOY_TASKS = ("reach", "lift")

# MuJoCo's step (s) in the toy's model, and the default physics steps per low-level step.
_TIMESTEP = 0.002
_DEFAULT_SUBSTEPS = 10

# Fingers slide inwards from +-_FINGER_OFFSET; ctrl 0 = open, _FINGER_TRAVEL = closed.
_FINGER_OFFSET = 0.05
_FINGER_TRAVEL = 0.045
_BLOCK_HALF = 0.02
_HAND_START = np.array([0.0, 0.0, 0.20])
_EE_BELOW_HAND = 0.07  # the ee site sits between the fingertips

_TOY_XML = f"""
<mujoco model="torchrl_raps_toy">
  <option timestep="{_TIMESTEP}" cone="elliptic" impratio="10"/>
  <visual><quality offsamples="0" shadowsize="0"/><global offwidth="256" offheight="256"/></visual>
  <default>
    <geom friction="1.5 0.01 0.001" solref="0.01 1" condim="4"/>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" castshadow="false"/>
    <camera name="front" pos="0 -0.75 0.45" xyaxes="1 0 0 0 0.5 0.866"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.4 0.4 0.02" rgba="0.55 0.45 0.35 1"/>
    <body name="mocap" mocap="true" pos="{_HAND_START[0]} {_HAND_START[1]} {_HAND_START[2]}"/>
    <body name="hand" pos="{_HAND_START[0]} {_HAND_START[1]} {_HAND_START[2]}">
      <freejoint name="hand"/>
      <geom name="palm" type="box" size="0.065 0.02 0.01" mass="0.3" rgba="0.2 0.2 0.8 1"/>
      <site name="ee" pos="0 0 -{_EE_BELOW_HAND}" size="0.005" rgba="1 0 0 1"/>
      <body name="left_finger" pos="-{_FINGER_OFFSET} 0 -0.045">
        <joint name="left_finger" type="slide" axis="1 0 0" range="0 {_FINGER_TRAVEL}" damping="5"/>
        <geom type="box" size="0.006 0.015 0.035" mass="0.05" rgba="0.3 0.3 0.3 1"/>
      </body>
      <body name="right_finger" pos="{_FINGER_OFFSET} 0 -0.045">
        <joint name="right_finger" type="slide" axis="-1 0 0" range="0 {_FINGER_TRAVEL}"
               damping="5"/>
        <geom type="box" size="0.006 0.015 0.035" mass="0.05" rgba="0.3 0.3 0.3 1"/>
      </body>
    </body>
    <body name="block" pos="0.1 0.05 {_BLOCK_HALF}">
      <freejoint name="block"/>
      <geom name="block" type="box" size="{_BLOCK_HALF} {_BLOCK_HALF} {_BLOCK_HALF}" mass="0.05"
            rgba="0.9 0.2 0.2 1"/>
    </body>
    <site name="goal" pos="-0.1 0.1 0.15" size="0.01" rgba="0 1 0 0.5"/>
  </worldbody>
  <equality>
    <weld body1="mocap" body2="hand" solref="0.005 1"/>
  </equality>
  <actuator>
    <position joint="left_finger" kp="300" ctrlrange="0 {_FINGER_TRAVEL}" forcerange="-8 8"/>
    <position joint="right_finger" kp="300" ctrlrange="0 {_FINGER_TRAVEL}" forcerange="-8 8"/>
  </actuator>
</mujoco>
"""


class ToyRobotEnv(MujocoRobotEnv):
    """The toy robot: 6-DoF mocap end effector, two fingers, a 4 cm block on a table.

    Tasks: ``"reach"`` (end effector within 2 cm of a goal point) and ``"lift"`` (block 5 cm above
    its start). Block and goal positions are drawn per reset from the seeded generator.

    Args:
        task: ``"reach"`` or ``"lift"``.
        image_size: side of the rendered square frame.
        substeps: physics steps of 2 ms per low-level step.
        has_rotation: whether the raw action carries rotation components (7-D instead of 4-D).
        randomize: draw block and goal positions at each reset (else fixed).
        seed: seeds the block/goal draws.
        **kwargs: ``max_episode_steps``, ``terminate_on_success``, ``device`` of
            :class:`~torchrl_raps.envs.robot_env.RobotEnv`.

    Examples:
        >>> env = ToyRobotEnv("lift")
        >>> td = env.reset()
        >>> td["robot", "ee_pos"].shape
        torch.Size([3])
    """

    def __init__(
        self,
        task: str = "lift",
        *,
        image_size: int = 64,
        substeps: int = _DEFAULT_SUBSTEPS,
        has_rotation: bool = True,
        randomize: bool = True,
        seed: int | None = None,
        **kwargs,
    ) -> None:
        import mujoco

        if task not in TOY_TASKS:
            raise ValueError(f"unknown toy task {task!r}; valid tasks: {list(TOY_TASKS)}")
        self.task = task
        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(_TOY_XML)
        self.data = mujoco.MjData(self.model)
        self._substeps = substeps
        self._randomize = randomize
        self._rng = np.random.default_rng(0)
        self._ee_site = self.model.site("ee").id
        self._goal_site = self.model.site("goal").id
        self._block_qpos = self.model.joint("block").qposadr[0]
        self._hand_qpos = self.model.joint("hand").qposadr[0]
        self._finger_qpos = [
            self.model.joint(n).qposadr[0] for n in ("left_finger", "right_finger")
        ]
        self._image_size = image_size
        self._camera = "front"
        self._block_start_z = _BLOCK_HALF
        spec = RobotSpec(
            metres_per_unit=0.01,
            radians_per_unit=0.05,
            has_rotation=has_rotation,
            position_gain=0.6,
            rotation_gain=0.6,
            control_period=self.control_period_of(substeps),
        )
        super().__init__(robot_spec=spec, observation_size=3 + 4 + 1 + 7 + 3, **kwargs)
        if seed is not None:
            self.set_seed(seed)

    @staticmethod
    def control_period_of(substeps: int = _DEFAULT_SUBSTEPS) -> float:
        """The ``robot_spec.control_period`` of a toy robot of ``substeps``, without building one.

        Examples:
            >>> ToyRobotEnv.control_period_of(5)
            0.01
        """
        positive_int(substeps, "substeps")
        return substeps * _TIMESTEP

    # ------------------------------------------------------------------ simulator hooks
    def _sim_seed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def _sim_reset(self) -> None:
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        if self._randomize:
            block_xy = self._rng.uniform([-0.1, -0.1], [0.12, 0.12])
            goal = self._rng.uniform([-0.15, -0.15, 0.08], [0.15, 0.15, 0.2])
        else:
            block_xy = np.array([0.1, 0.05])
            goal = np.array([-0.1, 0.1, 0.15])
        self.data.qpos[self._block_qpos : self._block_qpos + 3] = [*block_xy, _BLOCK_HALF]
        self.model.site_pos[self._goal_site] = goal
        self.data.mocap_pos[0] = _HAND_START
        self.data.mocap_quat[0] = [1.0, 0.0, 0.0, 0.0]
        mj.mj_forward(self.model, self.data)
        self._block_start_z = float(self.data.qpos[self._block_qpos + 2])

    def _sim_apply(self, action: np.ndarray) -> None:
        mj = self._mj
        spec = self.robot_spec
        data = self.data
        pos = data.mocap_pos[0] + action[:3] * spec.metres_per_unit
        # fingertips stay above the table; the hand stays over it
        data.mocap_pos[0] = np.clip(pos, [-0.35, -0.35, _EE_BELOW_HAND - 0.005], [0.35, 0.35, 0.5])
        if spec.has_rotation:
            rotvec = action[3:6] * spec.radians_per_unit
            angle = float(np.linalg.norm(rotvec))
            if angle > 0.0:
                delta = np.empty(4)
                mj.mju_axisAngle2Quat(delta, rotvec / angle, angle)
                quat = np.empty(4)
                mj.mju_mulQuat(quat, delta, data.mocap_quat[0])
                data.mocap_quat[0] = quat / np.linalg.norm(quat)
        grip = action[-1]
        data.ctrl[:] = _FINGER_TRAVEL * 0.5 * (grip + 1.0)
        mj.mj_step(self.model, data, nstep=self._substeps)

    def _sim_robot_state(self) -> RobotState:
        quat = np.empty(4)
        self._mj.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
        left, right = self._finger_qpos
        closed = 0.5 * (self.data.qpos[left] + self.data.qpos[right]) / _FINGER_TRAVEL
        return RobotState(
            ee_pos=self.data.site_xpos[self._ee_site].copy(),
            ee_quat=quat,
            gripper=min(1.0, max(0.0, 1.0 - float(closed))),
        )

    def _sim_observation(self) -> np.ndarray:
        state = self.robot_state()
        block = self.data.qpos[self._block_qpos : self._block_qpos + 7]
        goal = self.model.site_pos[self._goal_site]
        return np.concatenate([state.ee_pos, state.ee_quat, [state.gripper], block, goal])

    def _sim_success(self) -> bool:
        if self.task == "reach":
            goal = self.model.site_pos[self._goal_site]
            return bool(np.linalg.norm(self.data.site_xpos[self._ee_site] - goal) < 0.02)
        return bool(self.data.qpos[self._block_qpos + 2] - self._block_start_z > 0.05)

    @property
    def block_pos(self) -> np.ndarray:
        """The block's world position (for tests and demos; primitives never read it)."""
        return self.data.qpos[self._block_qpos : self._block_qpos + 3].copy()

    @property
    def goal_pos(self) -> np.ndarray:
        return self.model.site_pos[self._goal_site].copy()
