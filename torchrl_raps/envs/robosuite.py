"""Robosuite (1.5) Lift and Door as a :class:`RobotEnv`: OSC position control, the paper's settings.

As in RAPS (Dalal et al. 2021): operational-space *position* control of the end effector (delta
``[dx, dy, dz]`` plus a gripper command), 40 Hz and 5 cm per unit for Lift, 20 Hz and 10 cm per
unit for Door, the end effector kept inside the paper's workspace box, a sparse reward from the
suite's own ``_check_success``. Any single-arm robosuite robot can drive the task
(``robot="Panda"`` by default; :data:`ROBOSUITE_ROBOTS`), Jaco's three fingers included.

The simulator is stepped like ``robosuite``'s ``env.step`` (the same ``step1 / controller / step2``
substeps, bit for bit) but without refreshing robosuite's observables or building its observation
dict at every substep; the state vector is built from the observables only when it is asked for.
Frames are rendered by a reused ``mujoco.Renderer`` on robosuite's MuJoCo model, never per
low-level step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from torchrl_raps.contract import RobotSpec, RobotState
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv
from torchrl_raps.envs.rendering import FreeCamera, MujocoFrameRenderer, ensure_mujoco_gl
from torchrl_raps.envs.robosuite_sim import (
    fit_gripper,
    make_robosuite,
    measure_gripper_range,
    step_robosuite,
)

__all__ = ["RobosuiteRobotEnv", "ROBOSUITE_OBSERVATIONS", "ROBOSUITE_TASKS", "ROBOSUITE_ROBOTS"]

#: Tasks, by robosuite's environment name.
ROBOSUITE_TASKS = ("Lift", "Door")

#: What the ``"observation"`` vector holds: ``"arm_agnostic"`` (the default) the end effector's
#: position, the gripper's opening (0 closed, 1 open, calibrated per gripper) and robosuite's
#: ``object-state``, the same size on every arm, so that a policy trained on one arm reads another;
#: ``"robosuite"`` robosuite's ``robot0_proprio-state`` (joint positions, sin/cos, velocities, the
#: end effector, the gripper's joints: its size depends on the arm) and ``object-state``.
ROBOSUITE_OBSERVATIONS = ("arm_agnostic", "robosuite")

#: Single-arm robosuite robots (bimanual and mobile robots have other action layouts).
ROBOSUITE_ROBOTS = ("Panda", "Sawyer", "IIWA", "Kinova3", "UR5e", "XArm7", "Jaco")


@dataclass(frozen=True)
class _TaskConfig:
    control_freq: int  # controller (low-level step) frequency, Hz
    max_action: float  # metres of end-effector delta per unit of raw action
    workspace_low: tuple[float, float, float]
    workspace_high: tuple[float, float, float]
    camera: FreeCamera  # the authors' (rlkit/experiments/.../dreamer_v2_single_task_primitives*)


# mihdalal/raps: rlkit/envs/primitives_make_env.py and the robosuite fork's primitives wrapper
_TASKS = {
    "Lift": _TaskConfig(
        40,
        0.05,
        (0.0, -0.2, 0.6),
        (0.3, 0.2, 1.0),
        FreeCamera(0.26131, (-0.13467, -0.08086, 0.89875), azimuth=30.234, elevation=-34.219),
    ),
    "Door": _TaskConfig(
        20,
        0.1,
        (-0.3, -0.4, 0.8),
        (0.0, 0.2, 1.3),
        FreeCamera(0.95325, (-0.30495, -0.43945, 0.94920), azimuth=-125.859, elevation=-29.0625),
    ),
}

# robosuite's model step (macros.SIMULATION_TIMESTEP), s
_MODEL_TIMESTEP = 0.002

# P-gain (in units of max_action) measured on Panda, Sawyer, UR5e for 10 cm moves on both tasks:
# within 1 cm after 16-30 low-level steps (Door 7-8), overshoot at most 0.8 cm.
_POSITION_GAIN = 1.0

# Gripper open / closed joint positions, measured once per process and gripper model (the joint
# ranges of the XML are not what the fingers reach: a Robotiq 85 closes to 0.52 of its 0.8 range).
_GRIPPER_RANGES: dict[str, tuple[np.ndarray, np.ndarray]] = {}

_HIDDEN_GEOM_GROUP = 3


def _canonical(name: str, valid: tuple[str, ...], what: str, extra: str = "") -> str:
    for candidate in valid:
        if name.lower() == candidate.lower():
            return candidate
    raise ValueError(f"unknown robosuite {what} {name!r}; valid {what}s: {list(valid)}{extra}")


class RobosuiteRobotEnv(MujocoRobotEnv):
    """A robosuite task (Lift or Door) under OSC end-effector position control.

    The raw action is ``[dx, dy, dz, grip]`` in [-1, 1]: a world-frame end-effector delta of
    ``robot_spec.metres_per_unit`` metres per unit (0.05 Lift, 0.1 Door) and ``grip = +1`` to close.
    Its target ``ee + delta`` is clipped to the task's workspace box (:attr:`workspace`), as in the
    authors' code, so an end effector outside the box (robosuite's Lift starts at x < 0, z > 1) is
    pulled in by the first actions and one driven into a face is held there. The observation is
    the same on every arm by default: end-effector position, gripper opening and robosuite's
    ``object-state`` (:data:`ROBOSUITE_OBSERVATIONS`); ``"success"`` and the sparse reward are
    robosuite's ``_check_success()``.

    Resets are robosuite's soft resets (a few ms); :meth:`set_seed` makes the object placement and
    the arm's initial joint noise reproducible. The model's own random parts (Lift's cube size) are
    drawn from the seed the model was loaded with; :meth:`set_seed` with another seed (an env built
    unseeded, e.g. in a ``ParallelEnv``) reloads the model from it (a hard reset, ~1-2 s), so that a
    seed gives the same cube whichever way it is set.

    Args:
        task: ``"Lift"`` or ``"Door"`` (any case).
        robot: a robosuite arm, one of :data:`ROBOSUITE_ROBOTS` (any case).
        seed: seeds the task (object sizes at load, placements at every reset); ``None``: random.
        image_size: side of the square frame :meth:`render` returns.
        camera: ``"paper"`` (the default: the authors' free camera of the task), a robosuite
            camera (``"agentview"``, ``"frontview"``, ...), or a
            :class:`~torchrl_raps.envs.rendering.FreeCamera`.
        workspace: ``(low, high)`` world corners of the box the end-effector target is clipped to;
            default the paper's box of the task.
        observation: ``"arm_agnostic"`` (Lift 14 values, Door 18, whatever the arm) or
            ``"robosuite"`` (robosuite's proprio-state and object-state: Panda Lift 60).
        max_episode_steps, terminate_on_success, device: as in
            :class:`~torchrl_raps.envs.robot_env.RobotEnv`.

    Examples:
        >>> env = RobosuiteRobotEnv("Lift", seed=0)
        >>> td = env.reset()
        >>> td["robot", "ee_pos"].shape, env.action_spec.shape
        (torch.Size([3]), torch.Size([4]))
    """

    def __init__(
        self,
        task: str,
        *,
        robot: str = "Panda",
        seed: int | None = None,
        image_size: int = 64,
        camera: str | FreeCamera = "paper",
        workspace: tuple[Sequence[float], Sequence[float]] | None = None,
        observation: str = "arm_agnostic",
        max_episode_steps: int | None = None,
        terminate_on_success: bool = False,
        device="cpu",
    ) -> None:
        task = _canonical(task, ROBOSUITE_TASKS, "task")
        ensure_mujoco_gl()
        import mujoco
        from robosuite.robots import ROBOT_CLASS_MAPPING

        registered = sorted(ROBOT_CLASS_MAPPING)
        supported = tuple(name for name in ROBOSUITE_ROBOTS if name in registered)
        others = [name for name in registered if name not in supported]
        robot = _canonical(
            robot,
            supported,
            "robot",
            f" (robosuite also registers {others}: not single-arm grippers)",
        )
        self.task = task
        self.robot = robot
        self.observation = _canonical(observation, ROBOSUITE_OBSERVATIONS, "observation")
        self._mj = mujoco
        config = _TASKS[task]
        self.control_freq = config.control_freq
        if workspace is None:
            workspace = (config.workspace_low, config.workspace_high)
        low, high = (np.asarray(bound, dtype=np.float64) for bound in workspace)
        if low.shape != (3,) or high.shape != (3,) or not np.all(low < high):
            raise ValueError(
                f"workspace must be ((3,) low, (3,) high) with low < high, got {workspace}"
            )
        self.workspace = (low, high)

        self.robosuite_env = make_robosuite(
            task, robot, seed=seed, control_freq=config.control_freq, max_action=config.max_action
        )
        if camera == "paper":
            camera = config.camera
        cameras = list(self.robosuite_env.sim.model.camera_names)
        if not isinstance(camera, FreeCamera) and camera not in cameras:
            raise ValueError(
                f"unknown camera {camera!r} in robosuite {task}; cameras: 'paper' (the authors'), "
                f"{cameras}, or a FreeCamera"
            )
        # the seed robosuite drew the model's random parts from (Lift's cube size) at load
        self._model_seed = seed
        self._bind_sim()
        env = self.robosuite_env
        # as robosuite's step (int, not round: Lift at 40 Hz is 12 substeps of 2 ms, not 12.5)
        self._substeps = int(env.control_timestep / env.model_timestep)
        self._camera = camera
        self._image_size = image_size

        self._robosuite_reset()
        self._bind_robot()
        self._gripper_open, self._gripper_closed = self._gripper_range()
        observation_size = self._sim_observation().shape[0]
        spec = RobotSpec(
            metres_per_unit=config.max_action,
            has_rotation=False,
            position_gain=_POSITION_GAIN,
            control_period=self._substeps * float(env.model_timestep),
            # the authors' goto_pose clips its target to the box once (PW:1132), then tracks it
            workspace=self.workspace,
        )
        super().__init__(
            robot_spec=spec,
            observation_size=observation_size,
            max_episode_steps=max_episode_steps,
            terminate_on_success=terminate_on_success,
            device=device,
        )
        if seed is not None:
            self.set_seed(seed)

    @staticmethod
    def control_period_of(task: str) -> float:
        """The ``robot_spec.control_period`` of a ``task`` robot, without building one: whole
        substeps of robosuite's 2 ms model step in its control period (Lift 12, Door 25).

        Examples:
            >>> round(RobosuiteRobotEnv.control_period_of("Lift"), 6)
            0.024
        """
        config = _TASKS[_canonical(task, ROBOSUITE_TASKS, "task")]
        return int((1.0 / config.control_freq) / _MODEL_TIMESTEP) * _MODEL_TIMESTEP

    # ------------------------------------------------------------------ robosuite plumbing
    def _bind_sim(self) -> None:
        """Point at robosuite's current ``MjModel`` / ``MjData`` and robot (again after reload)."""
        self.model = self.robosuite_env.sim.model._model
        self.data = self.robosuite_env.sim.data._data
        self._robot = self.robosuite_env.robots[0]
        self._gripper = self._robot.gripper["right"]

    def _bind_robot(self) -> None:
        """Indices into the current model: the end-effector site, the gripper joints."""
        self._ee_site = self._robot.eef_site_id["right"]
        self._gripper_qpos = np.array(self._robot._ref_gripper_joint_pos_indexes["right"])

    def _reload_model(self, seed: int) -> None:
        """Rebuild robosuite's model as ``robosuite.make(seed=seed)`` would (a hard reset).

        Robosuite draws parts of the model itself from ``env.rng`` when it loads it (Lift: the
        cube's size, 20-22 mm a side); a soft reset keeps them. An env built unseeded and seeded
        later (a ``ParallelEnv``'s workers, seeded by ``set_seed``) must redraw them, or two
        processes with the same seed simulate different cubes. Renderers of the old model close.
        """
        env = self.robosuite_env
        env.rng = np.random.default_rng(seed)
        env.hard_reset = True
        try:
            env.reset()
        finally:
            env.hard_reset = False
        self._close_renderers()
        fit_gripper(env)
        self._bind_sim()
        self._bind_robot()
        self._model_seed = seed

    def _robosuite_reset(self) -> None:
        self.robosuite_env.reset()

    def _robosuite_step(self, action: np.ndarray, *, keep_arm_goal: bool = False) -> None:
        """``robosuite``'s ``env.step(action)`` without observables, observation dict and reward."""
        step_robosuite(self.robosuite_env, self._substeps, action, keep_arm_goal=keep_arm_goal)

    def _gripper_range(self) -> tuple[np.ndarray, np.ndarray]:
        """The gripper joints' positions when fully open and fully closed on nothing.

        Measured once per process and robot on a robosuite Lift of its own, built with seed 0:
        measured on this env, the figures would depend on its task, its initial joint noise and (an
        env built unseeded) its cube, so that two processes would read the gripper apart (by up to
        2e-6 of its range: a ``ParallelEnv``'s workers, built unseeded, did).
        """
        key = f"{self.robot}/{type(self._gripper).__name__}"
        if key not in _GRIPPER_RANGES:
            lift = _TASKS["Lift"]
            _GRIPPER_RANGES[key] = measure_gripper_range(
                self.robot, control_freq=lift.control_freq, max_action=lift.max_action
            )
        return _GRIPPER_RANGES[key]

    # ------------------------------------------------------------------ simulator hooks
    def _sim_seed(self, seed: int) -> None:
        if seed != self._model_seed:
            self._reload_model(seed)
        # robosuite 1.5 draws placements (its placement sampler) and the initial joint noise
        # (robot.reset) from one generator, env.rng
        rng = np.random.default_rng(seed)
        self.robosuite_env.rng = rng
        if getattr(self.robosuite_env, "placement_initializer", None) is not None:
            self.robosuite_env.placement_initializer.rng = rng

    def _sim_reset(self) -> None:
        self._robosuite_reset()

    def _sim_apply(self, action: np.ndarray) -> None:
        if not action[:3].any():
            # no arm command (a primitive's gripper-only phase): the authors step robosuite with
            # policy_step=False there, so the OSC keeps its last goal instead of re-anchoring at
            # the hand (and the box clip pulling a hand outside it inward)
            self._robosuite_step(action, keep_arm_goal=True)
            return
        self._robosuite_step(self._workspace_action(action))

    def _workspace_action(self, action: np.ndarray) -> np.ndarray:
        """The robosuite action of a raw one: its target ``ee + delta`` clipped to the workspace.

        As the authors' code does for raw actions and primitives alike; an end effector outside the
        box (robosuite's Lift start is, at x < 0 and z > 1) is pulled in by any action that moves
        the arm. An action with no arm command keeps the OSC's last goal (:meth:`_sim_apply`).
        """
        low, high = self.workspace
        scale = self.robot_spec.metres_per_unit
        ee = self.data.site_xpos[self._ee_site]
        target = np.clip(ee + action[:3] * scale, low, high)
        return np.append((target - ee) / scale, action[3])

    def _sim_robot_state(self) -> RobotState:
        quat = np.empty(4)
        self._mj.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
        span = self._gripper_open - self._gripper_closed
        qpos = self.data.qpos[self._gripper_qpos]
        opening = float(np.dot(qpos - self._gripper_closed, span) / np.dot(span, span))
        return RobotState(
            ee_pos=self.data.site_xpos[self._ee_site].copy(),
            ee_quat=quat,
            gripper=min(max(opening, 0.0), 1.0),
        )

    def _sim_observation(self) -> np.ndarray:
        observations = self.robosuite_env._get_observations(force_update=True)
        if self.observation == "robosuite":
            robot = [observations["robot0_proprio-state"]]
        else:
            state = self._sim_robot_state()
            robot = [state.ee_pos, [state.gripper]]
        return np.concatenate([*robot, observations["object-state"]]).astype(np.float32)

    def _sim_success(self) -> bool:
        return bool(self.robosuite_env._check_success())

    def _sim_nonfinite(self) -> str | None:
        return self._finite_ee_problem()

    def _make_renderer(self, size: int) -> MujocoFrameRenderer:
        # robosuite puts collision geoms in group 0 (its own renderer hides that group) and visual
        # meshes in group 1; MuJoCo's default scene shows groups 0-2, so move the collision geoms
        # to the hidden group 3 (rendering only: contacts use contype / conaffinity)
        self.model.geom_group[self.model.geom_group == 0] = _HIDDEN_GEOM_GROUP
        return super()._make_renderer(size)

    # ------------------------------------------------------------------ helpers

    @property
    def object_pos(self) -> np.ndarray:
        """World position of the task object (Lift: the cube, Door: the handle), for tests."""
        if self.task == "Lift":
            return self.data.xpos[self.robosuite_env.cube_body_id].copy()
        return self.data.site_xpos[self.robosuite_env.door_handle_site_id].copy()
