"""The 14 primitives of the paper's appendix table and the three per-suite libraries.

Each primitive computes its targets as ``s* = s_args + args`` from the robot state at its start
(paper, appendix B). Directions are world axes: ``push`` is +y, ``pull`` −y, ``shift_right`` +x,
``shift_left`` −x, ``lift`` +z, ``drop`` −z. Components a primitive does not drive are held where
they were when it started; a motion primitive keeps the gripper command in force (``grip=None``),
so a lift carries what a grasp closed on.
"""
from __future__ import annotations

import math

import numpy as np

from torchrl_raps.primitives.primitive import Phase, Primitive
from torchrl_raps.primitives.primitive_library import PrimitiveLibrary
from torchrl_raps.primitives.quaternion import quat_from_axis_angle, quat_multiply
from torchrl_raps.primitives.robot_state import RobotState

__all__ = [
    "PRIMITIVE_NAMES",
    "make_primitive",
    "full_library",
    "metaworld_library",
    "robosuite_library",
    "kitchen_library",
]

_X, _Y, _Z = np.eye(3)
_POSE = ("position", "orientation")
GRIP_OPEN = -1.0


def _grip_close(d: float) -> float:
    """Raw grip command closing the gripper to degree ``d`` in [0, 1] (1 = fully closed)."""
    return 2.0 * d - 1.0


def _grip_open(d: float) -> float:
    """Raw grip command opening the gripper to degree ``d`` in [0, 1] (1 = fully open)."""
    return 1.0 - 2.0 * d


def _split(horizon: int, fractions: tuple[float, ...]) -> list[int]:
    """Split a step budget by fractions, every phase getting at least one step."""
    steps = [max(1, int(round(horizon * f))) for f in fractions[:-1]]
    steps.append(max(1, horizon - sum(steps)))
    return steps


# --------------------------------------------------------------------- plans (s*, phases)
def _translate(direction: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
        target = state.ee_pos + args[0] * direction
        return (Phase(horizon, target, state.ee_quat, None, _POSE),)

    return plan


def _go_to_pose(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
    return (Phase(horizon, state.ee_pos + args[:3], state.ee_quat, None, _POSE),)


def _gripper(command):
    def plan(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
        return (Phase(horizon, state.ee_pos, state.ee_quat, command(args[0]), ("gripper",)),)

    return plan


def _twist(axis: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
        target = quat_multiply(quat_from_axis_angle(axis, args[0]), state.ee_quat)
        return (Phase(horizon, state.ee_pos, target, None, _POSE),)

    return plan


def _angled_forward_grasp(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
    theta, dx, dy, d = args
    rotate, move_x, move_y, close = _split(horizon, (0.25, 0.25, 0.25, 0.25))
    quat = quat_multiply(quat_from_axis_angle(_X, theta), state.ee_quat)
    at_x = state.ee_pos + dx * _X
    at_y = at_x + dy * _Y
    return (
        Phase(rotate, state.ee_pos, quat, GRIP_OPEN, _POSE),
        Phase(move_x, at_x, quat, GRIP_OPEN, _POSE),
        Phase(move_y, at_y, quat, GRIP_OPEN, _POSE),
        Phase(close, at_y, quat, _grip_close(d), ("gripper",)),
    )


def _top_z_grasp(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
    dz, d = args
    descend, close = _split(horizon, (0.6, 0.4))
    below = state.ee_pos - dz * _Z
    return (
        Phase(descend, below, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), ("gripper",)),
    )


def _top_grasp(state: RobotState, args: np.ndarray, horizon: int) -> tuple[Phase, ...]:
    dx, dy, dz, d = args
    move, descend, close = _split(horizon, (0.4, 0.35, 0.25))
    above = state.ee_pos + dx * _X + dy * _Y
    below = above - dz * _Z
    return (
        Phase(move, above, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(descend, below, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), ("gripper",)),
    )


# --------------------------------------------------------------------- the table
PRIMITIVE_NAMES = (
    "grasp",
    "release",
    "lift",
    "drop",
    "push",
    "pull",
    "shift_right",
    "shift_left",
    "go_to_pose",
    "x_twist",
    "y_twist",
    "angled_forward_grasp",
    "top_z_grasp",
    "top_grasp",
)


def make_primitive(name: str, horizon: int, max_translation: float = 0.3) -> Primitive:
    """Build one primitive of the paper's table.

    Args:
        name: one of :data:`PRIMITIVE_NAMES`.
        horizon: H_k, its low-level step budget.
        max_translation: the largest translation (metres) any argument may ask for.
    """
    t = max_translation
    pose, grip = ("position", "orientation"), ("gripper",)
    table = {
        "grasp": (("d",), (0.0,), (1.0,), _gripper(_grip_close), grip),
        "release": (("d",), (0.0,), (1.0,), _gripper(_grip_open), grip),
        "lift": (("z",), (0.0,), (t,), _translate(_Z), pose),
        "drop": (("z",), (0.0,), (t,), _translate(-_Z), pose),
        "push": (("y",), (0.0,), (t,), _translate(_Y), pose),
        "pull": (("y",), (0.0,), (t,), _translate(-_Y), pose),
        "shift_right": (("x",), (0.0,), (t,), _translate(_X), pose),
        "shift_left": (("x",), (0.0,), (t,), _translate(-_X), pose),
        "go_to_pose": (("x", "y", "z"), (-t,) * 3, (t,) * 3, _go_to_pose, pose),
        "x_twist": (("theta",), (-math.pi,), (math.pi,), _twist(_X), pose),
        "y_twist": (("theta",), (-math.pi,), (math.pi,), _twist(_Y), pose),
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
    arg_names, low, high, plan, drives = table[name]
    return Primitive(name, arg_names, low, high, horizon, plan, drives)


def _library(
    base: dict[str, int], max_translation: float, overrides: dict[str, int] | None
) -> PrimitiveLibrary:
    unknown = set(overrides or {}) - set(base)
    if unknown:
        raise ValueError(
            f"horizons given for primitives not in this library: {sorted(unknown)}; "
            f"its primitives: {list(base)}"
        )
    horizons = {**base, **(overrides or {})}
    return PrimitiveLibrary([make_primitive(n, h, max_translation) for n, h in horizons.items()])


# Low-level step budgets: the paper's table gives 40-300 per motion (in its sims' substeps); ours
# count one raw action each, and tolerance/stall exits can cut them further.
_MOTION = 100
_GRIP = 50


def metaworld_library(
    *, max_translation: float = 0.3, horizons: dict[str, int] | None = None
) -> PrimitiveLibrary:
    """The paper's Metaworld library: no rotations, adds ``top_grasp`` (K=10)."""
    base = {
        "go_to_pose": _MOTION,
        "top_grasp": 3 * _MOTION,
        "lift": _MOTION,
        "drop": _MOTION,
        "shift_left": _MOTION,
        "shift_right": _MOTION,
        "push": _MOTION,
        "pull": _MOTION,
        "release": _GRIP,
        "grasp": _GRIP,
    }
    return _library(base, max_translation, horizons)


def robosuite_library(
    *, max_translation: float = 0.3, horizons: dict[str, int] | None = None
) -> PrimitiveLibrary:
    """The paper's Robosuite library: no rotations, adds ``top_z_grasp`` (K=10)."""
    base = {
        "go_to_pose": _MOTION,
        "top_z_grasp": 2 * _MOTION,
        "lift": _MOTION,
        "drop": _MOTION,
        "shift_left": _MOTION,
        "shift_right": _MOTION,
        "push": _MOTION,
        "pull": _MOTION,
        "release": _GRIP,
        "grasp": _GRIP,
    }
    return _library(base, max_translation, horizons)


def kitchen_library(
    *, max_translation: float = 0.3, horizons: dict[str, int] | None = None
) -> PrimitiveLibrary:
    """The paper's Kitchen library: rotations and ``angled_forward_grasp`` (K=12)."""
    base = {
        "angled_forward_grasp": 4 * _MOTION,
        "go_to_pose": _MOTION,
        "y_twist": _MOTION,
        "lift": _MOTION,
        "drop": _MOTION,
        "shift_left": _MOTION,
        "shift_right": _MOTION,
        "push": _MOTION,
        "pull": _MOTION,
        "x_twist": _MOTION,
        "release": _GRIP,
        "grasp": _GRIP,
    }
    return _library(base, max_translation, horizons)


def full_library(
    *, max_translation: float = 0.3, horizons: dict[str, int] | None = None
) -> PrimitiveLibrary:
    """All 14 primitives (the toy robot's library; it has 6-DoF control)."""
    base = {name: _MOTION for name in PRIMITIVE_NAMES}
    base.update(grasp=_GRIP, release=_GRIP, angled_forward_grasp=4 * _MOTION)
    base.update(top_z_grasp=2 * _MOTION, top_grasp=3 * _MOTION)
    return _library(base, max_translation, horizons)
