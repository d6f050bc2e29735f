"""The closed loop of one primitive call, on numpy: phases, exits, faults, reward aggregation."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from torchrl._utils import logger as torchrl_logger

from torchrl_raps.contract import RobotSpec, RobotState, require_control_period
from torchrl_raps.primitives import Decision, PhaseController, phase_error
from torchrl_raps.primitives.primitive import phase_steps
from torchrl_raps.primitives.quaternion import quat_angle_between

__all__ = [
    "HeldRollout",
    "PrimitiveRollout",
    "REWARD_MODES",
    "Stall",
    "aggregate_reward",
    "state_problem",
    "warn_unstable",
]

REWARD_MODES = ("sum", "any", "last")


def aggregate_reward(rewards: Sequence[float], mode: str) -> float:
    """A call's reward over its low-level steps: ``sum``, ``any`` (1 if any > 0) or ``last``.

    Examples:
        >>> aggregate_reward([0.0, 1.0, 0.5], "sum"), aggregate_reward([0.0, 1.0, 0.0], "last")
        (1.5, 0.0)
    """
    if mode == "sum":
        return float(sum(rewards))
    if mode == "any":
        return float(any(r > 0 for r in rewards))
    return float(rewards[-1])


def state_problem(state: RobotState) -> str | None:
    """What is not finite in a robot state, or ``None`` when all of it is.

    One sum over every entry (NaN and inf propagate through it) keeps the common case cheap.
    """
    if math.isfinite(sum(state.ee_pos.tolist()) + sum(state.ee_quat.tolist()) + state.gripper):
        return None
    return (
        f"robot state not finite: ee_pos={state.ee_pos}, ee_quat={state.ee_quat}, "
        f"gripper={state.gripper}"
    )


@dataclass(frozen=True)
class Stall:
    """End a phase when the robot moved less than ``distance`` over the last ``window`` steps.

    Motion is measured on what the phase drives: end-effector displacement (metres) and rotation
    (radians) for pose phases, the gripper opening (fraction of full) for gripper phases. A stall
    means the arm is pushing against something or the fingers closed on an object.
    """

    window: int = 10
    distance: float = 1e-3

    def __post_init__(self) -> None:
        window_ok = isinstance(self.window, (int, np.integer)) and not isinstance(self.window, bool)
        distance_ok = (
            isinstance(self.distance, (int, float, np.integer, np.floating))
            and not isinstance(self.distance, bool)
            and 0 < self.distance < float("inf")
        )
        if not (window_ok and self.window >= 1 and distance_ok):
            raise ValueError(
                f"Stall needs an int window >= 1 (steps) and a finite distance > 0, got "
                f"window={self.window!r}, distance={self.distance!r}"
            )


def _motion(a: RobotState, b: RobotState, gripper_phase: bool) -> float:
    if gripper_phase:
        return abs(a.gripper - b.gripper)
    return max(float(np.linalg.norm(a.ee_pos - b.ee_pos)), quat_angle_between(a.ee_quat, b.ee_quat))


class PrimitiveRollout:
    """One primitive call driven step by step: ``next_action(state)``, then ``record(...)``.

    A recorded state that is not finite (the simulator blew up, or the env wrote NaN) ends the call
    there, with :attr:`unstable` saying what was wrong: the controller is never given it.

    Args:
        decision: the decoded primitive and args.
        state: the robot state at the start of the call (targets are computed from it).
        spec: the robot's action scaling and gains.
        grip_command: the gripper command in force before the call.
        tolerance: end a pose phase when its error is below this (metres / radians), or ``None``.
        stall: end a phase when the robot stops moving, or ``None``.
        position_gain, rotation_gain: the library's controller gains (``None``: the robot's).
    """

    def __init__(
        self,
        decision: Decision,
        state: RobotState,
        spec: RobotSpec,
        grip_command: float,
        tolerance: float | None = None,
        stall: Stall | None = None,
        position_gain: float | None = None,
        rotation_gain: float | None = None,
    ) -> None:
        period = require_control_period(spec)
        self.decision = decision
        self.phases = list(decision.primitive.phases(state, decision.physical_args))
        self.phases[0] = self.phases[0].resolve(state, spec)
        self._budgets = [phase_steps(p.duration, period) for p in self.phases]
        self.position_gain = position_gain
        self.rotation_gain = rotation_gain
        self.spec = spec
        self.grip_command = grip_command
        self.tolerance = tolerance
        self.stall = stall
        self.phase_index = 0
        self.phase_steps = 0
        self.steps = 0
        self.rewards: list[float] = []
        self.success = False
        self.finished = False
        #: why the robot state went non-finite during the call (``None``: it did not)
        self.unstable: str | None = None
        self._window: list[RobotState] = [state]
        self._start_phase()

    def _start_phase(self) -> None:
        """The current phase's controller and step budget, read once for all its steps."""
        phase = self.phases[self.phase_index]
        self._control = PhaseController(self.spec, phase, self.position_gain, self.rotation_gain)
        self._budget = self._budgets[self.phase_index]
        self._phase_grip = phase.grip

    def next_action(self, state: RobotState) -> np.ndarray:
        """The raw action for the next low-level step, from the current robot state."""
        if self._phase_grip is not None:
            self.grip_command = self._phase_grip
        return self._control(state, self.grip_command)

    def record(self, state: RobotState, reward: float, success: bool, done: bool) -> None:
        """Account for the step just taken; decide whether the phase / call is over."""
        self.steps += 1
        self.phase_steps += 1
        self.rewards.append(reward)
        self.success = self.success or success
        self.unstable = state_problem(state)
        if done or self.unstable is not None:
            self.finished = True
            return
        phase = self.phases[self.phase_index]
        if self._phase_over(phase, state):
            self.phase_index += 1
            self.phase_steps = 0
            self._window = [state]
            self.finished = self.phase_index >= len(self.phases)
            if not self.finished:  # relative targets and held grips read the state here
                self.phases[self.phase_index] = self.phases[self.phase_index].resolve(
                    state, self.spec
                )
                self._start_phase()

    def _phase_over(self, phase, state: RobotState) -> bool:
        if self.phase_steps >= self._budget:
            return True
        if self.tolerance is not None:
            error = phase_error(state, phase)
            if error is not None and error < self.tolerance:
                return True
        if self.stall is not None:
            self._window.append(state)
            if len(self._window) > self.stall.window:
                oldest = self._window.pop(0)
                if _motion(oldest, state, "gripper" in phase.drives) < self.stall.distance:
                    return True
        return False

    def reward(self, mode: str) -> float:
        """The call's reward over its low-level steps (:func:`aggregate_reward`)."""
        return aggregate_reward(self.rewards, mode)


class HeldRollout:
    """The call of an env whose robot state is not finite at its start: one still step, then over.

    The controller is never given the state (it would compute a NaN action); the env still takes
    the one low-level step the ``TransformedEnv`` makes, with no motion and the grip in force.

    Args:
        decision: the decoded primitive and args (reported, not run).
        grip_command: the gripper command in force, held.
        action_dim: the raw action's size.
        unstable: what is not finite in the state.
    """

    def __init__(
        self, decision: Decision, grip_command: float, action_dim: int, unstable: str
    ) -> None:
        self.decision = decision
        self.grip_command = grip_command
        self.unstable = unstable
        self.steps = 0
        self.rewards: list[float] = []
        self.success = False
        self.finished = False
        self._hold = np.zeros(action_dim)
        self._hold[-1] = grip_command

    def next_action(self, state: RobotState) -> np.ndarray:
        return self._hold.copy()

    def record(self, state: RobotState, reward: float, success: bool, done: bool) -> None:
        self.steps += 1
        self.rewards.append(0.0)  # no reward from a state that is not a state
        self.finished = True

    def reward(self, mode: str) -> float:
        return aggregate_reward(self.rewards, mode)


def warn_unstable(env_name: str, rollouts: Sequence[PrimitiveRollout | HeldRollout]) -> list[bool]:
    """Warn once for each env whose robot state went non-finite in its call; which ones did."""
    for i, rollout in enumerate(rollouts):
        if rollout.unstable is not None:
            where = f" env {i}" if len(rollouts) > 1 else ""
            torchrl_logger.warning(
                f"{env_name}{where}: simulator unstable ({rollout.unstable}); truncating the "
                "episode."
            )
    return [r.unstable is not None for r in rollouts]
