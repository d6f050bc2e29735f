"""The ``"tuned"`` definitions: this project's first primitives, budgeted in the robot's steps.

Args map linearly onto [0, 0.3] m for one-sided moves, ±0.3 m for ``go_to_pose`` and the grasp
offsets, and θ ±π about world axes; moves keep the grip command in force; grasp and release close
or open the gripper to a degree ``d`` in [0, 1]. A library's horizons are 100 low-level steps a
motion and 50 a gripper command of the robot it drives, so its factory takes that robot's
``control_period`` (``RobotSpec.control_period``); the robot's own controller gains apply.
"""

from __future__ import annotations

import math

import numpy as np

from torchrl_raps.contract import RobotState, positive_finite
from torchrl_raps.primitives.catalog.common import (
    GRIP_OPEN,
    GRIPPER,
    POSE,
    PRIMITIVE_NAMES,
    ROTATING,
    X_AXIS,
    Y_AXIS,
    Z_AXIS,
    apply_overrides,
)
from torchrl_raps.primitives.primitive import Phase, Primitive
from torchrl_raps.primitives.primitive_library import PrimitiveLibrary
from torchrl_raps.primitives.quaternion import quat_from_axis_angle, quat_multiply

__all__ = ["make_primitive", "tuned_library"]

# Budgets in low-level steps of the robot: a motion, a gripper command, and the multi-phase
# primitives' multiples of a motion.
TUNED_MOTION_STEPS = 100
TUNED_GRIP_STEPS = 50
_TUNED_MULTIPLES = {"angled_forward_grasp": 4, "top_grasp": 3, "top_z_grasp": 2}

# The fractions of H_k each phase of a multi-phase primitive gets.
_TUNED_SPLITS = {
    "angled_forward_grasp": (0.25, 0.25, 0.25, 0.25),
    "top_z_grasp": (0.6, 0.4),
    "top_grasp": (0.4, 0.35, 0.25),
}


def _grip_close(d: float) -> float:
    """Raw grip command closing the gripper to degree ``d`` in [0, 1] (1 = fully closed)."""
    return 2.0 * d - 1.0


def _grip_open(d: float) -> float:
    """Raw grip command opening the gripper to degree ``d`` in [0, 1] (1 = fully open)."""
    return 1.0 - 2.0 * d


def _translate(direction: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = state.ee_pos + args[0] * direction
        return (Phase(durations[0], target, state.ee_quat, None, POSE),)

    return plan


def _go_to_pose(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    return (Phase(durations[0], state.ee_pos + args[:3], state.ee_quat, None, POSE),)


def _gripper(command):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], state.ee_pos, state.ee_quat, command(args[0]), GRIPPER),)

    return plan


def _twist(axis: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = quat_multiply(quat_from_axis_angle(axis, args[0]), state.ee_quat)
        return (Phase(durations[0], state.ee_pos, target, None, POSE),)

    return plan


def _angled_forward_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    theta, dx, dy, d = args
    rotate, move_x, move_y, close = durations
    quat = quat_multiply(quat_from_axis_angle(X_AXIS, theta), state.ee_quat)
    at_x = state.ee_pos + dx * X_AXIS
    at_y = at_x + dy * Y_AXIS
    return (
        Phase(rotate, state.ee_pos, quat, GRIP_OPEN, POSE),
        Phase(move_x, at_x, quat, GRIP_OPEN, POSE),
        Phase(move_y, at_y, quat, GRIP_OPEN, POSE),
        Phase(close, at_y, quat, _grip_close(d), GRIPPER),
    )


def _top_z_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    dz, d = args
    descend, close = durations
    below = state.ee_pos - dz * Z_AXIS
    return (
        Phase(descend, below, state.ee_quat, GRIP_OPEN, POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), GRIPPER),
    )


def _top_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    dx, dy, dz, d = args
    move, descend, close = durations
    above = state.ee_pos + dx * X_AXIS + dy * Y_AXIS
    below = above - dz * Z_AXIS
    return (
        Phase(move, above, state.ee_quat, GRIP_OPEN, POSE),
        Phase(descend, below, state.ee_quat, GRIP_OPEN, POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), GRIPPER),
    )


def make_primitive(name: str, horizon: float, max_translation: float = 0.3) -> Primitive:
    """Build one primitive of the paper's table with the ``"tuned"`` definitions.

    Args:
        name: one of :data:`~torchrl_raps.primitives.PRIMITIVE_NAMES`.
        horizon: H_k in simulated seconds (multi-phase primitives split it in fixed fractions).
        max_translation: the largest translation (metres) any argument may ask for.

    Examples:
        >>> make_primitive("lift", 2.0).signature()
        'lift(z∈[0, 0.3]) H=2s'
    """
    t = max_translation
    pose, grip = POSE, GRIPPER
    table = {
        "grasp": (("d",), (0.0,), (1.0,), _gripper(_grip_close), grip),
        "release": (("d",), (0.0,), (1.0,), _gripper(_grip_open), grip),
        "lift": (("z",), (0.0,), (t,), _translate(Z_AXIS), pose),
        "drop": (("z",), (0.0,), (t,), _translate(-Z_AXIS), pose),
        "push": (("y",), (0.0,), (t,), _translate(Y_AXIS), pose),
        "pull": (("y",), (0.0,), (t,), _translate(-Y_AXIS), pose),
        "shift_right": (("x",), (0.0,), (t,), _translate(X_AXIS), pose),
        "shift_left": (("x",), (0.0,), (t,), _translate(-X_AXIS), pose),
        "go_to_pose": (("x", "y", "z"), (-t,) * 3, (t,) * 3, _go_to_pose, pose),
        "x_twist": (("theta",), (-math.pi,), (math.pi,), _twist(X_AXIS), pose),
        "y_twist": (("theta",), (-math.pi,), (math.pi,), _twist(Y_AXIS), pose),
        "angled_forward_grasp": (
            ("theta", "x", "y", "d"),
            (-math.pi, -t, -t, 0.0),
            (math.pi, t, t, 1.0),
            _angled_forward_grasp,
            pose + grip,
        ),
        "top_z_grasp": (("z", "d"), (0.0, 0.0), (t, 1.0), _top_z_grasp, pose + grip),
        "top_grasp": (
            ("x", "y", "z", "d"),
            (-t, -t, 0.0, 0.0),
            (t, t, t, 1.0),
            _top_grasp,
            pose + grip,
        ),
    }
    if name not in table:
        raise ValueError(f"unknown primitive {name!r}; valid names: {list(PRIMITIVE_NAMES)}")
    positive_finite(horizon, f"{name}: horizon", expected="positive simulated seconds")
    positive_finite(max_translation, "max_translation", expected="a finite number > 0 (metres)")
    arg_names, low, high, plan, drives = table[name]
    durations = tuple(horizon * f for f in _TUNED_SPLITS.get(name, (1.0,)))
    return Primitive(name, arg_names, low, high, durations, plan, drives, rotates=name in ROTATING)


def tuned_library(
    names: tuple[str, ...],
    *,
    control_period: float | None,
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The ``"tuned"`` library of ``names``, budgeted in steps of a robot with ``control_period``.

    Args:
        names: the primitives, in order.
        control_period: the robot's simulated seconds per low-level step
            (``RobotSpec.control_period``); a motion gets 100 of its steps, a gripper command 50.
        max_translation: the largest translation (metres) an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.

    Examples:
        >>> lib = tuned_library(("lift", "grasp"), control_period=0.01)
        >>> [lib.primitive(n).steps(0.01) for n in lib.names]
        [100, 50]
    """
    if control_period is None:
        raise ValueError(
            "the 'tuned' horizons are low-level steps of the robot (100 a motion, 50 a gripper "
            "command): pass control_period=robot_spec.control_period (seconds per step), or "
            "build the library with torchrl_raps.envs.make_library"
        )
    positive_finite(control_period, "control_period", expected="a finite number of seconds > 0")
    seconds = {}
    for name in names:
        steps = TUNED_GRIP_STEPS if name in ("grasp", "release") else TUNED_MOTION_STEPS
        seconds[name] = steps * _TUNED_MULTIPLES.get(name, 1) * control_period
    seconds = apply_overrides(seconds, horizons)
    return PrimitiveLibrary(
        [make_primitive(n, h, max_translation) for n, h in seconds.items()], semantics="tuned"
    )
