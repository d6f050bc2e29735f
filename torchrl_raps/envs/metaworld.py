"""Metaworld (3.x, v3 tasks) as a :class:`RobotEnv`: the Sawyer arm's mocap hand, one fixed task
each.

The adapter drives the unwrapped ``SawyerXYZEnv`` directly (no gymnasium wrappers: no
``TimeLimit``, no ``RandomTaskSelectWrapper``), so a low-level step costs one bare Metaworld step.
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import torch

from torchrl_raps.contract import RobotSpec, RobotState
from torchrl_raps.envs.metaworld_fast import FastMetaworldStep, norm3, supports_fast_step
from torchrl_raps.envs.mujoco_base import MujocoRobotEnv
from torchrl_raps.envs.rendering import FreeCamera

__all__ = ["MetaworldRobotEnv", "METAWORLD_TASKS", "CONTROL_MODES"]

#: The 50 MT50 tasks of Metaworld 3.x, without the ``-v3`` suffix (either spelling is accepted).
METAWORLD_TASKS = (
    "assembly", "basketball", "bin-picking", "box-close", "button-press-topdown",
    "button-press-topdown-wall", "button-press", "button-press-wall", "coffee-button",
    "coffee-pull", "coffee-push", "dial-turn", "disassemble", "door-close", "door-lock",
    "door-open", "door-unlock",
    "hand-insert", "drawer-close", "drawer-open", "faucet-open", "faucet-close", "hammer",
    "handle-press-side", "handle-press", "handle-pull-side", "handle-pull", "lever-pull",
    "pick-place-wall", "pick-out-of-hole", "pick-place", "plate-slide", "plate-slide-side",
    "plate-slide-back", "plate-slide-back-side", "peg-insert-side", "peg-unplug-side", "soccer",
    "stick-push", "stick-pull", "push", "push-wall", "push-back", "reach", "reach-wall",
    "shelf-place", "sweep-into", "sweep", "window-open", "window-close",
)  # fmt: skip

# Metaworld's mocap action scale (SawyerXYZEnv.action_scale = 1 / 100: mocap_pos += a[:3] * 0.01).
_METRES_PER_UNIT = 0.01
# P-gain on the hand-position error, in action units per metres_per_unit. The hand lags the mocap
# by ~3.4 cm at full speed (weld solref 0.02), so gains >= 0.15 overshoot a 10 cm move by > 1 cm
# (0.3: 14-24 mm, 1.0: oscillates); 0.1 reaches 1 cm in 16-19 steps, overshoot <= 3.5 mm.
_POSITION_GAIN = 0.1
# control="sim_step": the authors' primitives set the mocap to hand + 0.05 * error at every 2.5 ms
# simulator step (primitives_wrappers.py, SawyerXYZEnvMetaworldPrimitives.goto_pose); a unit of raw
# action is 10 cm from the hand, so the 0.05 * error of any target in the mocap box fits in [-1, 1]
_SIM_STEP_METRES_PER_UNIT = 0.1
_SIM_STEP_GAIN = 0.05
#: The control modes a Metaworld robot env offers.
CONTROL_MODES = ("native", "sim_step")
# Distance between the two claw bodies (rightclaw, leftclaw): fully open, and closed on nothing.
_CLAW_OPEN = 0.1003
_CLAW_CLOSED = 0.0297
# The grip command c is the fingers' servo targets, (c, -c) in metres (kp 400, joint ranges
# [0, 0.04] and [-0.03, 0]): not the contract's linear map. Holding an opening means commanding
# the fingers where they are. The claw distance is 0.1 - 2c until the left finger stops at
# -0.03 (opening 0.146), then 0.07 - c (measured on the model by kinematics).
_HOLD_GRIP = ((0.0, 0.0403), (0.146, 0.03), (1.0, 0.0))
# Larger than any episode: Metaworld raises past max_path_length (500); our own
# max_episode_steps truncates instead.
_UNLIMITED_PATH = 2**62
#: The authors' Metaworld camera (rlkit/experiments/.../dreamer_v2_single_task_primitives.py):
#: ``camera="paper"``, the default. Their lookat fits Metaworld v3's scene (checked on a saved
#: frame: the hand and the drawer in view, README "Cameras").
PAPER_CAMERA = FreeCamera(
    distance=0.38227,
    lookat=(0.21052547, 0.32329237, 0.587819),
    azimuth=141.328125,
    elevation=-53.2031,
)
# Cameras whose raw image is not upright, and how to flip them (checked by eye on saved frames).
_CAMERA_FLIP = {"corner": "both", "corner2": "both", "corner3": "both", "corner4": "both"}


class _StepCache:
    """The last step's observation and success (a plain object: ``EnvBase`` attribute writes go
    through ``nn.Module.__setattr__``, a few microseconds each on the per-step path)."""

    __slots__ = ("obs", "success")

    def __init__(self) -> None:
        self.obs = np.zeros(39)
        self.success = False


def _canonical_task(task: str) -> str:
    """The short task name (no ``-v3``), or ``ValueError`` listing the valid names."""
    short = task[: -len("-v3")] if isinstance(task, str) and task.endswith("-v3") else task
    if short not in METAWORLD_TASKS:
        raise ValueError(
            f"unknown Metaworld task {task!r}; valid tasks (with or without '-v3'): "
            f"{list(METAWORLD_TASKS)}"
        )
    return short


def _first_mt1_task(env: Any, env_name: str, seed: int) -> Any:
    """``metaworld.MT1(env_name, seed=seed).train_tasks[0]``, built on ``env`` in one reset.

    ``MT1`` builds a fresh env and resets it 50 times (~1 s) to draw 50 configurations; the first
    one is the configuration of the first reset after ``np.random.seed(seed)``. This repeats
    exactly that (same kwargs, same MT override ``partially_observable=False``, global numpy
    state saved and restored) on the env we already have.
    """
    from metaworld import _MT_OVERRIDE
    from metaworld.env_dict import ML1_ARGS_KWARGS
    from metaworld.types import Task

    kwargs = dict(ML1_ARGS_KWARGS[env_name]["kwargs"])
    del kwargs["task_id"]
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        env._freeze_rand_vec = False
        env._set_task_called = True
        env._set_task_inner(**kwargs)
        env.reset()
        rand_vec = np.array(env._last_rand_vec, copy=True)
    finally:
        np.random.set_state(state)
    kwargs.update(rand_vec=rand_vec, env_cls=type(env))
    kwargs.update(_MT_OVERRIDE)
    return Task(env_name=env_name, data=pickle.dumps(kwargs))


class MetaworldRobotEnv(MujocoRobotEnv):
    """One Metaworld v3 task with one fixed configuration per seed, as a robot env.

    Raw action ``[dx, dy, dz, grip]`` in [-1, 1]. With ``control="native"`` (the raw baseline) it
    is Metaworld's own action: the mocap moves ``0.01 m`` per unit, clipped to the task's mocap box,
    for 5 simulator steps (12.5 ms). With ``control="sim_step"`` (how the authors' primitives drive
    the arm) one low-level step is one 2.5 ms simulator step and the mocap is set to
    ``hand + 0.1 m * a`` (clipped to the mocap box), success evaluated at every simulator step.
    ``grip = +1`` closes in both. The end effector is the ``hand`` body, the point the mocap weld
    drives and Metaworld's own ``get_endeff_pos()`` (``observation[:3]``); the fingertip centre
    ``tcp_center`` is 4.5 cm below it. The gripper opening is the claw distance normalised
    between closed-on-nothing (0) and fully open (1).
    ``"observation"`` is Metaworld's 39-D MT observation (goal visible), ``"success"`` its
    ``info["success"]`` of each step; the reward is sparse success. At reset success is ``False``
    (Metaworld only evaluates success after a step).

    The task configuration (object and goal positions) is
    ``metaworld.MT1(task, seed).train_tasks[0]`` and stays fixed across resets until
    :meth:`set_seed` picks another.

    Args:
        task: an MT50 task name, with or without ``-v3`` (see :data:`METAWORLD_TASKS`).
        seed: seed of the task configuration (``None``: drawn from torch's global generator).
        image_size: side of the square frame :meth:`render` returns.
        camera: ``"paper"`` (the default: the authors' free camera, :data:`PAPER_CAMERA`), a
            camera of the Metaworld scene (``"corner"``, ``"corner2"``, ``"topview"``, ...), or a
            :class:`~torchrl_raps.envs.rendering.FreeCamera`.
        max_episode_steps: low-level steps after which an episode is truncated (``None``: never).
        terminate_on_success: end the episode (terminated) at the first successful step.
        control: ``"native"`` or ``"sim_step"`` (see above).
        fast_step: step the physics without Metaworld's per-step observation and dense reward
            (:class:`~torchrl_raps.envs.metaworld_fast.FastMetaworldStep`: the same states,
            success flags and observations, bit for bit), on the tasks it covers
            (:data:`~torchrl_raps.envs.metaworld_fast.SUCCESS_CHECKS`); ``False``, or another
            task: Metaworld's own ``step`` at every low-level step.
        device: torch device of the output.

    Examples:
        >>> env = MetaworldRobotEnv("drawer-close", seed=0)
        >>> td = env.reset()
        >>> td["observation"].shape, td["robot", "ee_pos"].shape
        (torch.Size([39]), torch.Size([3]))
    """

    def __init__(
        self,
        task: str,
        *,
        seed: int | None = None,
        image_size: int = 64,
        camera: str | FreeCamera = "paper",
        max_episode_steps: int | None = None,
        terminate_on_success: bool = False,
        control: str = "native",
        fast_step: bool = True,
        device: str | torch.device = "cpu",
    ) -> None:
        short = _canonical_task(task)
        if control not in CONTROL_MODES:
            raise ValueError(f"unknown control {control!r}; valid: {list(CONTROL_MODES)}")
        self.control = control
        import mujoco
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        self.task = short
        self.env_name = f"{short}-v3"
        self._mj = mujoco
        self.sim = ALL_V3_ENVIRONMENTS[self.env_name]()
        self.sim.max_path_length = _UNLIMITED_PATH
        self.model = self.sim.model
        self.data = self.sim.data
        if camera == "paper":
            camera = PAPER_CAMERA
        if not isinstance(camera, FreeCamera):
            cameras = [self.model.camera(i).name for i in range(self.model.ncam)]
            if camera not in cameras:
                raise ValueError(
                    f"unknown Metaworld camera {camera!r}; cameras: 'paper' (the authors'), "
                    f"{cameras}, or a FreeCamera"
                )
        self._camera = camera
        self._camera_flip = _CAMERA_FLIP.get(camera, "none") if isinstance(camera, str) else "none"
        self._image_size = image_size
        self._hand = self.model.body("hand").id
        self._claws = (self.model.body("rightclaw").id, self.model.body("leftclaw").id)
        # views into MjData's buffers (stable for its lifetime; mj_resetData does not reallocate):
        # the hand's and the claws' rows, read at every step (a numpy call costs microseconds)
        self._xpos = self.data.xpos
        self._hand_pos = self.data.xpos[self._hand]
        self._hand_quat = self.data.xquat[self._hand]
        self._claw_pos = tuple(self.data.xpos[claw] for claw in self._claws)
        # MuJoCo checks qpos/qvel/qacc for NaN or huge values at every step and, when one is bad,
        # resets the data itself (a finite but meaningless state: Metaworld may then report a
        # spurious success). Its warning counters are the signal; a NaN or huge ctrl (zeroed by
        # MuJoCo) counts too. reset() -> mj_resetData clears them.
        self._set_bad_warnings(
            ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC", "mjWARN_BADCTRL")
        )
        self._last = _StepCache()
        self._fast = (
            FastMetaworldStep(short, self.sim, relative=control == "sim_step")
            if fast_step and supports_fast_step(short, self.sim)
            else None
        )
        self.task_seed: int | None = None
        timestep = float(self.model.opt.timestep)
        self._native_frame_skip = self.sim.frame_skip
        if control == "sim_step":
            self.sim.frame_skip = 1
            self.sim.action_scale = _SIM_STEP_METRES_PER_UNIT
            spec = RobotSpec(
                metres_per_unit=_SIM_STEP_METRES_PER_UNIT,
                has_rotation=False,
                position_gain=_SIM_STEP_GAIN,
                control_period=timestep,
                hold_grip=_HOLD_GRIP,
            )
        else:
            spec = RobotSpec(
                metres_per_unit=_METRES_PER_UNIT,
                has_rotation=False,
                position_gain=_POSITION_GAIN,
                control_period=timestep * self.sim.frame_skip,
                hold_grip=_HOLD_GRIP,
            )
        super().__init__(
            robot_spec=spec,
            observation_size=39,
            max_episode_steps=max_episode_steps,
            terminate_on_success=terminate_on_success,
            device=device,
        )
        self.set_seed(seed)

    # ------------------------------------------------------------------ simulator hooks
    def _sim_seed(self, seed: int) -> None:
        self.sim.seed(seed)
        self.sim.set_task(_first_mt1_task(self.sim, self.env_name, seed))
        self.task_seed = seed

    def _sim_reset(self) -> None:
        # Metaworld's reset settles the hand for 50 env steps of frame_skip simulator steps; with
        # frame_skip 1 the arm would start unsettled and tilted (and drift ~8 cm in the first call)
        self.sim.frame_skip = self._native_frame_skip
        try:
            obs, _ = self.sim.reset()
        finally:
            if self.control == "sim_step":
                self.sim.frame_skip = 1
        self._last.obs = obs
        self._last.success = False
        if self._fast is not None:
            self._fast.reset(obs)

    @property
    def fast_step(self) -> bool:
        """Whether low-level steps skip Metaworld's per-step observation and dense reward."""
        return self._fast is not None

    def _sim_apply(self, action: np.ndarray) -> None:
        last = self._last
        if self._fast is not None:
            last.success = self._fast.step(action)
            return
        # one bare Metaworld step: physics, obs (computed once), evaluate_state
        if self.control == "sim_step":  # reset_mocap2body_xpos: the command is relative to the hand
            self.data.mocap_pos[0] = self._xpos[self._hand]
        last.obs, _, _, _, info = self.sim.step(action)
        last.success = info["success"] > 0.0

    def _sim_robot_state(self) -> RobotState:
        (rx, ry, rz), (lx, ly, lz) = (claw.tolist() for claw in self._claw_pos)
        # numpy's norm of the claws' difference, bit for bit, on floats
        distance = norm3(rx - lx, ry - ly, rz - lz)
        opening = (distance - _CLAW_CLOSED) / (_CLAW_OPEN - _CLAW_CLOSED)
        return RobotState(
            ee_pos=self._hand_pos.copy(),
            ee_quat=self._hand_quat.copy(),
            gripper=min(max(opening, 0.0), 1.0),
        )

    def _sim_observation(self) -> np.ndarray:
        if self._fast is not None:
            return self._fast.observation()
        return self._last.obs

    def _sim_success(self) -> bool:
        return self._last.success

    # ------------------------------------------------------------------ extras
    @property
    def tcp_center(self) -> np.ndarray:
        """Metaworld's fingertip centre, 4.5 cm below the hand (tests read it, primitives never)."""
        return np.array(self.sim.tcp_center, copy=True)

    def close(self, *, raise_if_closed: bool = True) -> None:
        super().close(raise_if_closed=raise_if_closed)
        self.sim.close()
