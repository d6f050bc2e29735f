"""The end-effector controller C_k shared by every primitive: P-control on position, orientation
(quaternion error) and a held gripper command, emitted as the robot's raw ee-delta action."""

from __future__ import annotations

import math

import numpy as np

from torchrl_raps.contract import RobotSpec, RobotState
from torchrl_raps.primitives.primitive import Phase
from torchrl_raps.primitives.quaternion import (
    quat_angle_between,
    quat_conjugate,
    quat_multiply,
    quat_to_rotation_vector,
)

__all__ = ["PhaseController", "controller_action", "phase_error"]


def controller_action(
    spec: RobotSpec,
    state: RobotState,
    phase: Phase,
    grip_command: float,
    position_gain: float | None = None,
    rotation_gain: float | None = None,
) -> np.ndarray:
    """Raw action ``a_i = C(s*, s_i)`` that moves the robot toward the phase's target.

    Position: ``gain * (p* - p) / metres_per_unit``, i.e. a commanded displacement of ``gain``
    times the error. Orientation (when the robot has rotation): the rotation vector of
    ``q* ⊗ q⁻¹`` (world frame), scaled the same way. Each part is scaled down as a whole to fit
    [-1, 1], so the end effector moves straight at the target (clipping axis by axis would bend the
    path). A component whose target is ``None`` is commanded zero. The gripper component is
    ``grip_command``. Gains default to the robot's own (``spec``).

    A rollout that steps one phase many times builds its :class:`PhaseController` once instead.
    """
    return PhaseController(spec, phase, position_gain, rotation_gain)(state, grip_command)


class PhaseController:
    """:func:`controller_action` for one phase: its target and gains read once, then called per
    low-level step (hundreds of times a phase) with the current state.

    Examples:
        >>> from torchrl_raps.contract import RobotSpec, RobotState
        >>> spec = RobotSpec(metres_per_unit=0.01, radians_per_unit=0.1, has_rotation=False)
        >>> phase = Phase(1.0, np.array([0.0, 0.0, 0.1]), None, None, ("position",))
        >>> control = PhaseController(spec, phase)
        >>> control(RobotState(np.zeros(3), np.array([1.0, 0, 0, 0]), 1.0), -1.0).tolist()
        [0.0, 0.0, 1.0, -1.0]
    """

    __slots__ = ("_size", "_target", "_gain", "_scale", "_rotation", "_rotation_gain", "_rad")

    def __init__(
        self,
        spec: RobotSpec,
        phase: Phase,
        position_gain: float | None = None,
        rotation_gain: float | None = None,
    ) -> None:
        self._size = spec.action_dim
        # Python floats: each numpy call on 3-vectors costs microseconds, and on float64 values
        # Python's subtract, multiply, divide, abs and max round exactly as numpy's
        self._target = None if phase.position is None else tuple(phase.position.tolist())
        self._gain = float(spec.position_gain if position_gain is None else position_gain)
        self._scale = float(spec.metres_per_unit)
        rotates = spec.has_rotation and phase.orientation is not None
        self._rotation = phase.orientation if rotates else None
        self._rotation_gain = spec.rotation_gain if rotation_gain is None else rotation_gain
        self._rad = spec.radians_per_unit

    def __call__(self, state: RobotState, grip_command: float) -> np.ndarray:
        """The raw action from ``state``, with ``grip_command`` as its gripper component."""
        command = [0.0] * self._size
        if self._target is not None:
            (x, y, z), (x_now, y_now, z_now) = self._target, state.ee_pos.tolist()
            gain, scale = self._gain, self._scale
            command[:3] = _fit_unit_box(
                [gain * (x - x_now) / scale, gain * (y - y_now) / scale, gain * (z - z_now) / scale]
            )
        if self._rotation is not None:
            error = quat_to_rotation_vector(
                quat_multiply(self._rotation, quat_conjugate(state.ee_quat))
            )
            command[3:6] = _fit_unit_box((self._rotation_gain * error / self._rad).tolist())
        command[-1] = float(grip_command)
        return np.array(command)


def _fit_unit_box(command: list[float]) -> list[float]:
    """Scale ``command`` down as a whole into [-1, 1], as ``command / np.abs(command).max()``."""
    largest = max(map(abs, command))
    # numpy's max is NaN when an entry is, and a NaN largest scales nothing
    if largest > 1.0 and not any(map(math.isnan, command)):
        return [value / largest for value in command]
    return command


def phase_error(state: RobotState, phase: Phase) -> float | None:
    """Largest remaining error over the driven pose components (metres or radians).

    ``None`` for a gripper-only phase: a closing gripper stops on the object, short of any target,
    so such a phase ends by its budget or by stalling, never by tolerance.
    """
    position = "position" in phase.drives and phase.position is not None
    orientation = "orientation" in phase.drives and phase.orientation is not None
    if not (position or orientation):
        return None
    error = 0.0
    if position:
        error = max(error, float(np.linalg.norm(phase.position - state.ee_pos)))
    if orientation:
        error = max(error, quat_angle_between(phase.orientation, state.ee_quat))
    return error
