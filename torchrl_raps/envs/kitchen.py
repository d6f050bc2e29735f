"""Franka Kitchen (gymnasium-robotics ``FrankaKitchen-v1``) with 6-DoF end-effector control.

The kitchen's MuJoCo model is loaded from gymnasium-robotics and driven directly (``MjModel`` /
``MjData`` on numpy; no gymnasium env, no gymnasium renderer). The arm's joint position servos are
switched off and a mocap body is welded to the ``end_effector`` site at load time
(``mujoco.MjSpec``), as in RAPS' ``franka_kitchen_ee_ctrl.xml``; the finger servos stay.
"""

from __future__ import annotations

import copy
import functools
import os
from types import MappingProxyType

import numpy as np
import torch
from torchrl.data import Binary

from torchrl_raps.contract import RobotSpec, RobotState
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv
from torchrl_raps.envs.rendering import FreeCamera

__all__ = ["KitchenRobotEnv", "KITCHEN_TASKS", "CONTROL_MODES"]

#: The control modes a Kitchen robot env offers.
CONTROL_MODES = ("native", "sim_step")

#: Task name -> the gymnasium-robotics task elements it asks for (RAPS' tasks and multitasks).
KITCHEN_TASKS = MappingProxyType(
    {
        "microwave": ("microwave",),
        "kettle": ("kettle",),
        "light-switch": ("light switch",),
        "slide-cabinet": ("slide cabinet",),
        "hinge-cabinet": ("hinge cabinet",),
        "top-left-burner": ("top burner",),
        "bottom-left-burner": ("bottom burner",),
        "multitask-1": ("microwave", "kettle", "light switch", "top burner"),
        "multitask-2": ("hinge cabinet", "slide cabinet", "bottom burner", "light switch"),
    }
)

# KitchenEnv.__init__ (gymnasium-robotics 1.4.2) sets this as the reset state; it is not exported.
_INIT_QPOS = np.array([
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01,
    7.12533105e-01, 1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04,
    -5.18043486e-05, 3.12877220e-05, -4.51199853e-05, -3.90842156e-06, -4.22629655e-05,
    6.28065475e-05, 4.04984708e-05, 4.62730939e-04, -2.26906415e-04, -4.65501369e-04,
    -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01, 3.50383255e-01,
    1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
])  # fmt: skip
_N_ARM = 7  # arm joints (and their actuators, switched off) come first
_N_ROBOT = 9  # arm + two finger joints; object joints follow in qpos[9:]
_FINGER_TRAVEL = 0.04  # finger joint range [0, 0.04]: 0 closed, 0.04 open
_WORKSPACE_LOW = np.array([-0.9, 0.0, 1.5])  # RAPS' mocap clip, world frame (robot base at z=1.8)
_WORKSPACE_HIGH = np.array([0.7, 1.5, 3.25])
_WELD_SOLREF = (0.01, 1.0)
_WELD_TORQUESCALE = 5.0
#: ``KitchenRobotEnv(physics=)``: "project" (arm servos off, gravity compensation, the stiffer weld
#: above) or "authors" (their franka_kitchen_ee_ctrl.xml: the arm's position servos kept, ctrl 0,
#: so saturated torques pull each joint toward 0 against the weld; no gravity compensation; the
#: default weld, solref 0.02, torquescale 1). benchmarks/kitchen_physics.py compares the two.
PHYSICS = ("project", "authors")
_SETTLE_SUBSTEPS = 50  # at reset, let the fingers and the kettle settle (0.1 s, arm held)
# The paper's camera (RAPS kitchen, also gymnasium-robotics' default camera config).
PAPER_CAMERA = FreeCamera(distance=2.2, lookat=(-0.2, 0.5, 2.0), azimuth=70.0, elevation=-35.0)


def _kitchen_xml_path() -> str:
    import gymnasium_robotics.envs.franka_kitchen.franka_env as franka_env

    return os.path.normpath(
        os.path.join(
            os.path.dirname(franka_env.__file__),
            "../assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml",
        )
    )


@functools.lru_cache(maxsize=len(PHYSICS))
def _base_model(physics: str = "project"):
    """The kitchen with a mocap body welded (site to site) to the end effector, arm servos off
    (``physics="project"``) or as the authors' model had them (``"authors"``, see :data:`PHYSICS`).

    Compiling the kitchen's meshes takes about a second; each env gets a copy of this one.
    """
    authors = physics == "authors"
    import mujoco

    spec = mujoco.MjSpec.from_file(_kitchen_xml_path())
    mocap = spec.worldbody.add_body(name="raps_mocap", mocap=True)
    mocap.add_site(name="raps_mocap_site", size=[0.01, 0.0, 0.0], rgba=[1, 0, 0, 0], group=5)
    # the authors weld the mocap to panda0_link7's own frame: a site there, in that frame
    spec.body("panda0_link7").add_site(name="raps_link7_site", size=[0.01, 0.0, 0.0], group=5)
    weld = spec.add_equality(
        name="raps_ee_weld",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        name1="raps_mocap_site",
        name2="raps_link7_site" if authors else "end_effector",
    )
    weld.solref = [0.02, 1.0] if authors else list(_WELD_SOLREF)
    # site welds align the two frames (anchor/relpose unused); torquescale stiffens the rotation,
    # which is otherwise far weaker than the arm's joint damping (30 deg took > 1 s to follow)
    torquescale = 1.0 if authors else _WELD_TORQUESCALE
    weld.data = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, torquescale]
    for body in spec.bodies:
        if body.name.startswith("panda0_") and not authors:
            body.gravcomp = 1.0  # no sag under the soft weld; a still action holds the pose
    model = spec.compile()
    if not authors:
        model.actuator_gainprm[:_N_ARM] = 0.0
        model.actuator_biasprm[:_N_ARM] = 0.0
    # GL buffers: the renderer raises these to its image size; the model asks for a 2560x1920
    # offscreen buffer and a 4096^2 shadow map (~100 MB per env) that 64x64 frames never use
    model.vis.global_.offwidth = 64
    model.vis.global_.offheight = 64
    model.vis.quality.shadowsize = 0
    return model


class KitchenRobotEnv(MujocoRobotEnv):
    """Franka Kitchen with RAPS' 6-DoF end-effector control, sparse task rewards and its camera.

    Raw action ``[dx, dy, dz, drx, dry, drz, grip]`` in [-1, 1]: the mocap target moves by
    ``dx * metres_per_unit`` (world frame, clipped to RAPS' workspace) and turns by
    ``drx * radians_per_unit`` about the world axes; ``grip = +1`` closes the fingers, ``-1`` opens
    them. The target is kept within ``max_lead`` of the end effector so that pushing against the
    kitchen cannot wind it up. One low-level step is 20 physics steps of 2 ms (40 ms).

    ``control="sim_step"`` drives the arm as the authors' primitives do
    (``kitchen_multitask_v0.py``: ``goto_pose``, ``rotate_ee``): one low-level step is one 2 ms
    physics step; the mocap is placed *relative to the hand*, ``0.1 m`` per unit of translation,
    and turned ``pi`` rad per unit of rotation (so a unit-box action reaches any target quaternion
    in one step, as ``rotate_ee`` writes it), the turn pivoting about ``panda0_link7`` as the
    authors' link7 weld does; no lead limit.

    Tasks are :data:`KITCHEN_TASKS`; an element is achieved when its object joints are within 0.3
    (norm) of gymnasium-robotics' goal. ``"success"``: every element of the task is achieved now.
    Reward: single tasks 1 when successful; multitasks +1 the first time each element is achieved in
    an episode (so the return counts the subtasks done, as with gymnasium's
    ``remove_task_when_completed``).

    Args:
        task: a key of :data:`KITCHEN_TASKS`.
        seed: seed of the env (the kitchen itself is deterministic: it resets to one state).
        image_size: side of the rendered square frame.
        max_episode_steps: low-level steps after which an episode is truncated (``None``: never).
        terminate_on_success: end the episode at the first successful step.
        control: ``"native"`` (the raw baseline) or ``"sim_step"`` (see above).
        physics: ``"project"`` (the default) or ``"authors"`` (their arm servos, weld and no
            gravity compensation: :data:`PHYSICS`).
        device: torch device of the output.

    Examples:
        >>> env = KitchenRobotEnv("microwave")
        >>> td = env.reset()
        >>> td["robot", "ee_quat"].shape, td["observation"].shape
        (torch.Size([4]), torch.Size([39]))
    """

    substeps = 20
    max_lead = 0.05  # metres the mocap target may lead the end effector
    max_lead_angle = 0.25  # radians

    def __init__(
        self,
        task: str,
        *,
        seed: int | None = None,
        image_size: int = 64,
        max_episode_steps: int | None = None,
        terminate_on_success: bool = False,
        control: str = "native",
        physics: str = "project",
        device="cpu",
    ) -> None:
        if physics not in PHYSICS:
            raise ValueError(f"unknown physics {physics!r}; valid: {list(PHYSICS)}")
        if physics == "authors" and control != "sim_step":
            raise ValueError(
                'physics="authors" is the authors\' primitive control: it needs control="sim_step"'
            )
        self.physics = physics
        if control not in CONTROL_MODES:
            raise ValueError(f"unknown control {control!r}; valid: {list(CONTROL_MODES)}")
        self.control = control
        if task not in KITCHEN_TASKS:
            raise ValueError(f"unknown kitchen task {task!r}; valid tasks: {list(KITCHEN_TASKS)}")
        import mujoco
        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
            BONUS_THRESH,
            OBS_ELEMENT_GOALS,
            OBS_ELEMENT_INDICES,
        )

        self._mj = mujoco
        self.task = task
        self.task_elements = KITCHEN_TASKS[task]
        self._element_index = {e: np.asarray(i) for e, i in OBS_ELEMENT_INDICES.items()}
        self._element_goal = {e: np.asarray(g, float) for e, g in OBS_ELEMENT_GOALS.items()}
        self._threshold = float(BONUS_THRESH)
        self._completed: set[str] = set()
        self.model = copy.deepcopy(_base_model(physics))
        self.data = mujoco.MjData(self.model)
        if self.model.nq != _INIT_QPOS.size:
            raise RuntimeError(
                f"FrankaKitchen model has nq={self.model.nq}, expected {_INIT_QPOS.size}; "
                "this adapter is written for gymnasium-robotics 1.4.x"
            )
        self._ee_site = self.model.site("end_effector").id
        self._link7 = self.model.body("panda0_link7").id
        # the frame the mocap is welded to, and placed at
        weld = "raps_link7_site" if physics == "authors" else "end_effector"
        self._weld_site = self.model.site(weld).id
        self._image_size = image_size
        self._quat = np.empty(4)
        self._rng = np.random.default_rng(seed)
        timestep = float(self.model.opt.timestep)
        if control == "sim_step":
            spec = RobotSpec(
                metres_per_unit=0.1,
                radians_per_unit=np.pi,
                has_rotation=True,
                position_gain=0.05,
                rotation_gain=1.0,
                control_period=timestep,
                # goto_pose clips its target (the end effector's) to the box once (KMT:488)
                workspace=(_WORKSPACE_LOW, _WORKSPACE_HIGH),
            )
        else:
            spec = RobotSpec(
                metres_per_unit=0.02,
                radians_per_unit=0.05,
                has_rotation=True,
                position_gain=0.8,
                rotation_gain=0.8,
                control_period=self.substeps * timestep,
            )
        n_obs = 2 * _N_ROBOT + self.model.nq - _N_ROBOT
        super().__init__(
            robot_spec=spec,
            observation_size=n_obs,
            max_episode_steps=max_episode_steps,
            terminate_on_success=terminate_on_success,
            device=device,
        )
        # per-subtask flags of the current state, for SubtaskReward (the authors' multitask reward)
        self.observation_spec["subtasks_achieved"] = Binary(
            n=len(self.task_elements), dtype=torch.bool, device=self.device
        )
        if seed is not None:
            self.set_seed(seed)

    def robot_output(self) -> dict:
        out = super().robot_output()
        out["subtasks_achieved"] = torch.tensor([self._achieved(e) for e in self.task_elements])
        return out

    # ------------------------------------------------------------------ simulator hooks
    def _sim_seed(self, seed: int) -> None:
        # Kitchen resets to one fixed state and adds no noise; kept for any future reset noise.
        self._rng = np.random.default_rng(seed)

    def _sim_reset(self) -> None:
        mj, model, data = self._mj, self.model, self.data
        mj.mj_resetData(model, data)
        data.qpos[:] = _INIT_QPOS
        data.ctrl[:] = 0.0
        data.ctrl[_N_ARM:_N_ROBOT] = _FINGER_TRAVEL  # open, as the fingers start
        mj.mj_forward(model, data)
        self._snap_mocap()
        mj.mj_step(model, data, nstep=_SETTLE_SUBSTEPS)
        data.qvel[:_N_ROBOT] = 0.0
        mj.mj_forward(model, data)
        self._snap_mocap()
        self._completed = set()

    def _snap_mocap(self) -> None:
        self.data.mocap_pos[0] = self.data.site_xpos[self._weld_site]
        self._mj.mju_mat2Quat(self._quat, self.data.site_xmat[self._weld_site])
        self.data.mocap_quat[0] = self._quat

    def _sim_apply(self, action: np.ndarray) -> None:
        if self.control == "sim_step":
            self._sim_apply_one_physics_step(action)
            return
        mj, data, spec = self._mj, self.data, self.robot_spec
        ee = data.site_xpos[self._ee_site]
        target = np.clip(
            data.mocap_pos[0] + action[:3] * spec.metres_per_unit, _WORKSPACE_LOW, _WORKSPACE_HIGH
        )
        lead = target - ee
        distance = float(np.linalg.norm(lead))
        if distance > self.max_lead:
            target = np.clip(
                ee + lead * (self.max_lead / distance), _WORKSPACE_LOW, _WORKSPACE_HIGH
            )
        data.mocap_pos[0] = target
        data.mocap_quat[0] = self._rotated_target(action[3:6] * spec.radians_per_unit)
        data.ctrl[_N_ARM:_N_ROBOT] = 0.5 * _FINGER_TRAVEL * (1.0 - action[6])
        mj.mj_step(self.model, data, nstep=self.substeps)
        mj.mj_kinematics(self.model, data)  # poses of the state just reached (read and rendered)

    def _sim_apply_one_physics_step(self, action: np.ndarray) -> None:
        """The authors' primitive control: mocap = hand pose + command, one 2 ms physics step."""
        mj, data, spec = self._mj, self.data, self.robot_spec
        ee = data.site_xpos[self._weld_site]  # the welded frame: the end effector, or link7
        wrist = data.xpos[self._link7]
        mj.mju_mat2Quat(self._quat, data.site_xmat[self._weld_site])
        rotvec = action[3:6] * spec.radians_per_unit
        angle = float(np.linalg.norm(rotvec))
        offset = ee - wrist
        quat = self._quat.copy()
        if angle > 0.0:
            turn = np.empty(4)
            mj.mju_axisAngle2Quat(turn, rotvec / angle, angle)
            mj.mju_mulQuat(quat, turn, self._quat)
            turned = np.empty(3)
            mj.mju_rotVecQuat(turned, offset, turn)
            offset = turned
        target = wrist + action[:3] * spec.metres_per_unit + offset
        data.mocap_pos[0] = np.clip(target, _WORKSPACE_LOW, _WORKSPACE_HIGH)
        data.mocap_quat[0] = quat / np.linalg.norm(quat)
        data.ctrl[_N_ARM:_N_ROBOT] = 0.5 * _FINGER_TRAVEL * (1.0 - action[6])
        mj.mj_step(self.model, data)
        mj.mj_kinematics(self.model, data)

    def _rotated_target(self, rotvec: np.ndarray) -> np.ndarray:
        """The mocap quaternion turned by a world-frame rotation vector, kept near the hand."""
        mj = self._mj
        quat = self.data.mocap_quat[0].copy()
        angle = float(np.linalg.norm(rotvec))
        if angle > 0.0:
            delta = np.empty(4)
            mj.mju_axisAngle2Quat(delta, rotvec / angle, angle)
            mj.mju_mulQuat(quat, delta, self.data.mocap_quat[0])
        # lead = quat * conj(ee), as a rotation vector; shorten it past max_lead_angle
        ee = np.empty(4)
        mj.mju_mat2Quat(ee, self.data.site_xmat[self._ee_site])
        ee_conj = np.empty(4)
        mj.mju_negQuat(ee_conj, ee)
        lead = np.empty(4)
        mj.mju_mulQuat(lead, quat, ee_conj)
        lead_vec = np.empty(3)
        mj.mju_quat2Vel(lead_vec, lead, 1.0)
        lead_angle = float(np.linalg.norm(lead_vec))
        if lead_angle > self.max_lead_angle:
            mj.mju_axisAngle2Quat(lead, lead_vec / lead_angle, self.max_lead_angle)
            mj.mju_mulQuat(quat, lead, ee)
        return quat / np.linalg.norm(quat)

    def _sim_robot_state(self) -> RobotState:
        quat = np.empty(4)
        self._mj.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
        opening = self.data.qpos[_N_ARM:_N_ROBOT].mean() / _FINGER_TRAVEL
        return RobotState(
            ee_pos=self.data.site_xpos[self._ee_site].copy(),
            ee_quat=quat,
            gripper=float(np.clip(opening, 0.0, 1.0)),
        )

    def _sim_observation(self) -> np.ndarray:
        """Robot qpos (9), robot qvel (9), then every object joint's qpos (21)."""
        qpos, qvel = self.data.qpos, self.data.qvel
        state = np.concatenate([qpos[:_N_ROBOT], qvel[:_N_ROBOT], qpos[_N_ROBOT:]])
        return state.astype(np.float32)

    def _achieved(self, element: str) -> bool:
        return self.element_distance(element) < self._threshold

    def _sim_success(self) -> bool:
        return all(self._achieved(e) for e in self.task_elements)

    def _sim_reward(self, success: bool) -> float:
        if len(self.task_elements) == 1:
            return float(success)
        new = [e for e in self.task_elements if e not in self._completed and self._achieved(e)]
        self._completed.update(new)
        return float(len(new))

    def _sim_nonfinite(self) -> str | None:
        data = self.data
        if not (np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()):
            return "non-finite qpos/qvel"
        if not np.isfinite(data.site_xpos[self._ee_site]).all():
            return f"non-finite end-effector position {data.site_xpos[self._ee_site]}"
        return None

    def _render_camera(self):
        """The paper's free camera (the kitchen model's own cameras are not the paper's view)."""
        return PAPER_CAMERA

    # ------------------------------------------------------------------ extras for tests and demos

    @property
    def completed_subtasks(self) -> frozenset[str]:
        """Task elements already rewarded in this episode (multitask only)."""
        return frozenset(self._completed)

    def element_distance(self, element: str) -> float:
        """Distance of an element's object joints to its goal (tests, demos; never the primitives).

        Args:
            element: a gymnasium-robotics task element, e.g. ``"microwave"`` or ``"top burner"``.
        """
        if element not in self._element_index:
            raise ValueError(
                f"unknown kitchen element {element!r}; valid: {list(self._element_index)}"
            )
        qpos = self.data.qpos[self._element_index[element]]
        return float(np.linalg.norm(qpos - self._element_goal[element]))
