"""``RobotEnv``: the TorchRL env every suite adapter implements (the robot contract)."""

from __future__ import annotations

import abc

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl._utils import logger as torchrl_logger
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_raps.contract import (
    ROBOT_KEYS,
    LowLevelResult,
    RobotSpec,
    RobotState,
    positive_int,
    robot_observation_spec,
)

__all__ = ["RobotEnv"]

# the robot keys as a nested dict: (group, name) of each of ROBOT_KEYS
(_ROBOT_GROUP, _EE_POS), (_, _EE_QUAT), (_, _GRIPPER) = (
    ROBOT_KEYS["ee_pos"],
    ROBOT_KEYS["ee_quat"],
    ROBOT_KEYS["gripper"],
)


#: The results of the default sparse reward, by (success, terminated, truncated): a frozen
#: ``LowLevelResult`` costs microseconds to build, and one instance serves every such step.
_SPARSE_RESULTS = {
    (success, terminated, truncated): LowLevelResult(float(success), success, terminated, truncated)
    for success in (False, True)
    for terminated in (False, True)
    for truncated in (False, True)
}
_UNSTABLE_RESULT = LowLevelResult(0.0, False, False, True)
_FLOAT64 = np.dtype(np.float64)


def _in_unit_box(values: list[float]) -> bool:
    """Whether every value is in [-1, 1]. A NaN may pass (``min``/``max`` skip it in some
    orders): ``np.clip`` returns a NaN as it is, so the simulator gets the same value."""
    return -1.0 <= min(values) and max(values) <= 1.0


class _StepState:
    """What changes every simulator step, on a plain object: attribute writes on an ``EnvBase``
    go through ``nn.Module.__setattr__`` (~5 us each), five of them a step were 9% of a toy step."""

    __slots__ = ("robot", "episode_steps", "success")

    def __init__(self) -> None:
        self.robot: RobotState | None = None  # the cached robot state of the current step
        self.episode_steps = 0
        self.success = False


class RobotEnv(EnvBase):
    """A single (unbatched) robot env with raw end-effector-delta control and a numpy fast path.

    Every step and reset writes ``("robot", "ee_pos")`` (3,), ``("robot", "ee_quat")`` (4,) in
    ``wxyz`` order, ``("robot", "gripper")`` (1,), the opening in [0, 1], ``"observation"``,
    ``"success"``, a sparse ``"reward"`` (the suite's own success metric) and the done flags. The
    action is the raw ee delta ``[dx, dy, dz, (drx, dry, drz), grip]`` in [-1, 1], scaled by
    :attr:`robot_spec`.

    ``_step`` never renders: pixels come from :meth:`render`, called once per outer step by a
    render transform (``torchrl.record.PixelRenderTransform``) that ``make_env`` appends.

    Subclasses implement the ``_sim_*`` hooks on their simulator and :meth:`render`; the MuJoCo
    suites do through :class:`~torchrl_raps.envs.mujoco_base.MujocoRobotEnv` (renderers, warning
    checks, ``close``).

    Args:
        robot_spec: how the raw action maps to motion.
        observation_size: length of the ``"observation"`` state vector.
        max_episode_steps: low-level steps after which an episode is truncated (``None``: never).
        terminate_on_success: end the episode (terminated) at the first successful step.
        device: torch device of the output.
    """

    batch_locked = True

    def __init__(
        self,
        *,
        robot_spec: RobotSpec,
        observation_size: int,
        max_episode_steps: int | None = None,
        terminate_on_success: bool = False,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        positive_int(max_episode_steps, "max_episode_steps", optional=True, expected="an int >= 1")
        self.robot_spec = robot_spec
        self.max_episode_steps = max_episode_steps
        self.terminate_on_success = terminate_on_success
        self._step_state = _StepState()
        # whether _sim_reward is the default float(success) (step_low_level's shared results)
        self._sparse_reward = type(self)._sim_reward is RobotEnv._sim_reward
        self._make_specs(observation_size)

    # ------------------------------------------------------------------ hooks for suites
    @abc.abstractmethod
    def _sim_reset(self) -> None:
        """Reset the simulator to the start of an episode."""

    @abc.abstractmethod
    def _sim_apply(self, action: np.ndarray) -> None:
        """Apply one raw action (float64, clipped to [-1, 1]) for one low-level step."""

    @abc.abstractmethod
    def _sim_robot_state(self) -> RobotState:
        """Read the end effector and gripper from the simulator."""

    @abc.abstractmethod
    def _sim_observation(self) -> np.ndarray:
        """The state vector (proprio + task state) written as ``"observation"``."""

    @abc.abstractmethod
    def _sim_success(self) -> bool:
        """The suite's own success check on the current state."""

    @abc.abstractmethod
    def _sim_seed(self, seed: int) -> None:
        """Seed the simulator's randomness (task configuration, resets)."""

    def _sim_reward(self, success: bool) -> float:
        """Sparse reward of the step just taken (default: 1 when successful)."""
        return float(success)

    def _sim_instability(self) -> str | None:
        """A description of a simulator blow-up after the last step, or ``None``.

        The default checks that the robot state is finite; suites add MuJoCo warnings.
        """
        state = self.robot_state()
        if not (np.isfinite(state.ee_pos).all() and np.isfinite(state.ee_quat).all()):
            return f"non-finite end-effector state {state.ee_pos}, {state.ee_quat}"
        return None

    @property
    def episode_steps(self) -> int:
        """Low-level steps since the last reset."""
        return self._step_state.episode_steps

    # ------------------------------------------------------------------ fast path
    def robot_state(self) -> RobotState:
        """The current end effector and gripper (the primitives' only input).

        Read once per simulator step and cached (the controller, the instability check and the
        output all ask for it); subclasses' ``_sim_observation`` should use it too.
        """
        step = self._step_state
        if step.robot is None:
            step.robot = self._sim_robot_state()
        return step.robot

    def step_low_level(self, action: np.ndarray) -> LowLevelResult:
        """Apply one raw action on numpy, with no TensorDict and no render.

        The caller is trusted: ``action`` must be a finite ``(action_dim,)`` array; it is clipped.
        """
        step = self._step_state
        step.robot = None
        # np.clip costs microseconds and returns an equal float64 copy of an action already in
        # [-1, 1] (a controller's always is): such an action goes to the simulator as it is.
        # Anything else (another dtype or shape included) is clipped as before.
        if not (action.dtype is _FLOAT64 and action.ndim == 1 and _in_unit_box(action.tolist())):
            action = np.clip(action, -1.0, 1.0)
        self._sim_apply(action)
        step.robot = None
        step.episode_steps += 1
        problem = self._sim_instability()
        if problem is not None:
            torchrl_logger.warning(
                f"{type(self).__name__}: simulator unstable ({problem}); truncating the episode."
            )
            step.success = False
            return _UNSTABLE_RESULT
        success = bool(self._sim_success())
        step.success = success
        terminated = self.terminate_on_success and success
        truncated = (
            self.max_episode_steps is not None and step.episode_steps >= self.max_episode_steps
        )
        truncated = truncated and not terminated
        # the default reward is float(success), and the flags are bools unless a subclass set
        # terminate_on_success to something else
        if self._sparse_reward and (terminated is True or terminated is False):
            return _SPARSE_RESULTS[success, terminated, truncated]
        return LowLevelResult(self._sim_reward(success), success, terminated, truncated)

    def robot_output(self) -> dict:
        """Observation and robot keys of the current state, as a (nested) dict of tensors."""
        state = self.robot_state()
        return {
            "observation": torch.as_tensor(self._sim_observation(), dtype=torch.float32),
            _ROBOT_GROUP: {
                _EE_POS: torch.as_tensor(state.ee_pos, dtype=torch.float32),
                _EE_QUAT: torch.as_tensor(state.ee_quat, dtype=torch.float32),
                _GRIPPER: torch.tensor([state.gripper], dtype=torch.float32),
            },
            "success": torch.tensor([self._step_state.success]),
        }

    def render(self, size: int | None = None) -> np.ndarray:
        """One upright uint8 ``(size, size, 3)`` frame of the current state.

        ``size`` defaults to the env's image size. Simulators implement it
        (:class:`~torchrl_raps.envs.mujoco_base.MujocoRobotEnv` does for MuJoCo).
        """
        raise NotImplementedError(f"{type(self).__name__} does not render")

    def render_video(self) -> np.ndarray:
        """A frame at :attr:`video_size` (for evaluation videos; the policy's frames are apart)."""
        return self.render(self.video_size)

    @property
    def video_size(self) -> int:
        return self.__dict__.get("_video_size", 256)

    @video_size.setter
    def video_size(self, size: int) -> None:
        positive_int(size, "video_size", minimum=8, expected="an int >= 8 (pixels a side)")
        self.__dict__["_video_size"] = size

    # ------------------------------------------------------------------ TorchRL API
    def _make_specs(self, observation_size: int) -> None:
        self.observation_spec = Composite(
            {
                "observation": Unbounded(
                    (observation_size,), dtype=torch.float32, device=self.device
                ),
                _ROBOT_GROUP: robot_observation_spec(self.device),
                "success": Binary(n=1, dtype=torch.bool, device=self.device),
            },
            device=self.device,
        )
        self.action_spec = Bounded(
            -1.0, 1.0, (self.robot_spec.action_dim,), dtype=torch.float32, device=self.device
        )
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=self.device)
        self.full_done_spec = Composite(
            {
                key: Binary(n=1, dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            device=self.device,
        )

    def _check_raw_action(self, action: torch.Tensor) -> np.ndarray:
        expected = self.action_spec
        if not isinstance(action, torch.Tensor) or action.shape != expected.shape:
            raise ValueError(
                f"{type(self).__name__} expects a raw action of shape {tuple(expected.shape)} in "
                f"[-1, 1] ([dx, dy, dz{', drx, dry, drz' if self.robot_spec.has_rotation else ''}, "
                f"grip]), got {getattr(action, 'shape', type(action))}"
            )
        if not action.is_floating_point():
            raise ValueError(f"raw action must be floating point, got dtype {action.dtype}")
        array = action.detach().cpu().numpy().astype(np.float64)
        if not np.isfinite(array).all():
            raise ValueError(f"raw action must be finite, got {array}")
        return array

    def _output(self, reward: float, terminated: bool, truncated: bool) -> TensorDictBase:
        out = self.robot_output()
        out["reward"] = torch.tensor([reward], dtype=torch.float32)
        out["terminated"] = torch.tensor([terminated])
        out["truncated"] = torch.tensor([truncated])
        out["done"] = torch.tensor([terminated or truncated])
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._check_raw_action(tensordict.get(self.action_key))
        result = self.step_low_level(action)
        return self._output(result.reward, result.terminated, result.truncated)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        step = self._step_state
        step.robot = None
        self._sim_reset()
        step.robot = None
        step.episode_steps = 0
        step.success = bool(self._sim_success())
        return self._output(0.0, False, False).exclude("reward")

    def _set_seed(self, seed: int | None) -> int | None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item() % (2**31))
        self._sim_seed(int(seed))
        return seed
