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

__all__ = ["controller_action", "phase_error"]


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
    """
    # Python floats, one np.array at the end: each numpy call on 3-vectors costs microseconds,
    # and on float64 values (gains and scales made floats) Python's subtract, multiply, divide,
    # abs and max round exactly as numpy's
    command = [0.0] * spec.action_dim
    if phase.position is not None:
        gain = float(spec.position_gain if position_gain is None else position_gain)
        scale = float(spec.metres_per_unit)
        (x, y, z), (x_now, y_now, z_now) = phase.position.tolist(), state.ee_pos.tolist()
        command[:3] = _fit_unit_box(
            [gain * (x - x_now) / scale, gain * (y - y_now) / scale, gain * (z - z_now) / scale]
        )
    if spec.has_rotation and phase.orientation is not None:
        gain = spec.rotation_gain if rotation_gain is None else rotation_gain
        error = quat_to_rotation_vector(
            quat_multiply(phase.orientation, quat_conjugate(state.ee_quat))
        )
        command[3:6] = _fit_unit_box((gain * error / spec.radians_per_unit).tolist())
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
