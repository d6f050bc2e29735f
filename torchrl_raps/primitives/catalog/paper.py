"""The ``"paper"`` definitions: the authors' primitives, read from mihdalal/raps.

Sources: ``rlkit/envs/primitives_wrappers.py`` for Metaworld and Robosuite,
``d4rl/kitchen/adept_envs/franka/kitchen_multitask_v0.py`` for Kitchen. Args are metres (radians)
times the library's action scale (1, Kitchen 1.4), so a normalised arg ``a`` in [-1, 1] means
``a * scale``; one-sided moves take ``max(arg, 0)`` (half the arg space is no motion); Metaworld
and Robosuite moves run with the gripper closed, Kitchen moves hold the fingers where they are;
Metaworld and Robosuite grasp and release take no argument; Kitchen twists are the authors'
ZYZ-Euler edits; multi-phase primitives re-read the pose before each sub-move. Horizons are the
authors' simulated seconds (their step counts times the simulator step they ran at), and the
controller gain is the authors' (5% of the error per simulator step; Robosuite: the OSC's max
action times the error).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from torchrl_raps.contract import RobotState
from torchrl_raps.primitives.catalog.common import (
    GRIP_CLOSED,
    GRIP_OPEN,
    GRIPPER,
    KITCHEN_ARG_ORDER,
    KITCHEN_ORDER,
    METAWORLD_ORDER,
    ORIENTATION,
    POSE,
    POSITION,
    PRIMITIVE_NAMES,
    ROBOSUITE_ORDER,
    ROTATING,
    X_AXIS,
    Y_AXIS,
    Z_AXIS,
    apply_overrides,
)
from torchrl_raps.primitives.primitive import GRIP_HOLD, Phase, Primitive
from torchrl_raps.primitives.primitive_library import PrimitiveLibrary
from torchrl_raps.primitives.quaternion import quat_from_axis_angle, quat_multiply

__all__ = [
    "ROBOSUITE_PAPER_TASKS",
    "full_paper_library",
    "kitchen_paper_library",
    "metaworld_paper_library",
    "robosuite_paper_library",
]


def _paper_move(direction: np.ndarray, grip, one_sided: bool = True) -> Callable:
    """The authors' ``goto_pose(ee + max(arg, 0) * direction)``: position only."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        distance = max(float(args[0]), 0.0) if one_sided else float(args[0])
        return (Phase(durations[0], state.ee_pos + distance * direction, None, grip, POSITION),)

    return plan


def _paper_go_to_pose(grip) -> Callable:
    """``move_delta_ee_pose``: ``goto_pose(ee + (x, y, z))``."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], state.ee_pos + args[:3], None, grip, POSITION),)

    return plan


def _paper_gripper(command: Callable[[np.ndarray], float]) -> Callable:
    """``open_gripper`` / ``close_gripper``: the arm is not commanded, the fingers are."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], None, None, command(args), GRIPPER),)

    return plan


def _kitchen_turn(state_quat: np.ndarray, theta: float, about: str) -> np.ndarray:
    """The authors' Kitchen twists, ``rotate_about_{x,y}_axis``, on ``wxyz`` quaternions.

    They subtract θ (clipped to ±π) from one ZYZ Euler angle of the hand's quaternion
    (numpy-quaternion ``as_euler_angles``: ``q = Rz(α) Ry(β) Rz(γ)``): ``"x"`` edits α, a turn by
    −θ about world Z applied on the left; ``"y"`` edits γ, a turn by −θ about the hand's own z
    (approach) axis, applied on the right.
    """
    turn = quat_from_axis_angle(Z_AXIS, -float(np.clip(theta, -math.pi, math.pi)))
    if about == "x":
        return quat_multiply(turn, state_quat)
    return quat_multiply(state_quat, turn)


def _paper_kitchen_twist(about: str) -> Callable:
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = _kitchen_turn(state.ee_quat, args[0], about)
        return (Phase(durations[0], None, target, GRIP_HOLD, ORIENTATION),)

    return plan


def _paper_angled_x_y_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """``angled_x_y_grasp``: x-twist, ``goto(ee + x)``, ``goto(ee + y)`` (re-read), full close."""
    # close_gripper(d) clips -|d| * 0.04 to the closed end: the close is always a full one
    theta, dx, dy, _ = args
    rotate, move_x, move_y, close = durations
    target = _kitchen_turn(state.ee_quat, theta, "x")
    return (
        Phase(rotate, None, target, GRIP_HOLD, ORIENTATION),
        Phase(move_x, np.array([dx, 0.0, 0.0]), None, GRIP_HOLD, POSITION, relative=True),
        Phase(move_y, np.array([0.0, dy, 0.0]), None, GRIP_HOLD, POSITION, relative=True),
        Phase(close, None, None, GRIP_CLOSED, GRIPPER),
    )


def _paper_top_x_y_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """Metaworld ``top_x_y_grasp``: open, +y, +x, signed +z (each re-read), full close."""
    dx, dy, dz = args
    open_, move_y, move_x, move_z, close = durations
    return (
        Phase(open_, None, None, GRIP_OPEN, GRIPPER),
        Phase(move_y, np.array([0.0, dy, 0.0]), None, GRIP_HOLD, POSITION, relative=True),
        Phase(move_x, np.array([dx, 0.0, 0.0]), None, GRIP_HOLD, POSITION, relative=True),
        Phase(move_z, np.array([0.0, 0.0, dz]), None, GRIP_HOLD, POSITION, relative=True),
        Phase(close, None, None, GRIP_CLOSED, GRIPPER),
    )


def _paper_top_grasp_z(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """Robosuite ``top_grasp(z)``: descend ``|z|`` open, then a full close."""
    descend, close = durations
    below = state.ee_pos - abs(float(args[0])) * Z_AXIS
    return (
        Phase(descend, below, None, GRIP_OPEN, POSITION),
        Phase(close, None, None, GRIP_CLOSED, GRIPPER),
    )


def _primitive(name, arg_names, scale, durations, plan, drives) -> Primitive:
    n = len(arg_names)
    return Primitive(
        name,
        tuple(arg_names),
        (-scale,) * n,
        (scale,) * n,
        tuple(durations),
        plan,
        drives,
        rotates=name in ROTATING,
    )


def _paper_moves(scale: float, duration: float, grip, axes: dict[str, np.ndarray]) -> dict:
    """lift, drop and the four planar moves: one-sided ``goto_pose`` along a world axis."""
    arg = {
        "lift": "z",
        "drop": "z",
        "push": "y",
        "pull": "y",
        "shift_right": "x",
        "shift_left": "x",
    }
    return {
        name: _primitive(name, (arg[name],), scale, (duration,), _paper_move(axis, grip), POSITION)
        for name, axis in axes.items()
    }


_WORLD_AXES = {
    "lift": Z_AXIS, "drop": -Z_AXIS, "shift_left": -X_AXIS, "shift_right": X_AXIS,
    "push": Y_AXIS, "pull": -Y_AXIS,
}  # fmt: skip
# rlkit's RobosuitePrimitives: move_left -y, move_right +y, move_forward +x, move_backward -x.
_ROBOSUITE_AXES = {
    "lift": Z_AXIS, "drop": -Z_AXIS, "shift_left": -Y_AXIS, "shift_right": Y_AXIS,
    "push": X_AXIS, "pull": -X_AXIS,
}  # fmt: skip


def _ordered(primitives: dict[str, Primitive], order: tuple[str, ...], overrides, **kwargs):
    """The library in the authors' order, with H_k overrides (seconds) scaling each phase."""
    horizons = apply_overrides({n: primitives[n].horizon for n in order}, overrides)
    for name in overrides or {}:
        p = primitives[name]
        scale = horizons[name] / p.horizon
        primitives[name] = Primitive(
            p.name,
            p.arg_names,
            p.low,
            p.high,
            tuple(d * scale for d in p.phase_durations),
            p.plan,
            p.drives,
            p.rotates,
        )
    # the authors decode the flat scores as clip(scale * scores, 0, 1), then argmax
    kwargs.setdefault("score_scale", 1.0)
    return PrimitiveLibrary([primitives[n] for n in order], semantics="paper", **kwargs)


# --------------------------------------------------------------------- Metaworld
# The authors ran at Metaworld's simulator step (2.5 ms): goto_pose and close_gripper 300 steps,
# open_gripper 200.
_MW_MOVE, _MW_CLOSE, _MW_OPEN = 300 * 0.0025, 300 * 0.0025, 200 * 0.0025
# _set_action: mocap = hand + 0.05 * (target - hand), at every simulator step.
_MW_GAIN = 0.05


def metaworld_paper_library(horizons: dict[str, float] | None = None) -> PrimitiveLibrary:
    """The authors' ``SawyerXYZEnvMetaworldPrimitives`` (K=10)."""
    s = 1.0  # primitives_make_env: action_scale 1
    primitives = {
        # move_delta_ee_pose: finger ctrl = qpos[8:10] (a quirk of the authors' code, which
        # indexes one finger and an object coordinate); GRIP_HOLD is what it was meant to do
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", s, (_MW_MOVE,), _paper_go_to_pose(GRIP_HOLD), POSITION
        ),
        "top_grasp": _primitive(
            "top_grasp",
            "xyz",
            s,
            (_MW_OPEN, _MW_MOVE, _MW_MOVE, _MW_MOVE, _MW_CLOSE),
            _paper_top_x_y_grasp,
            POSITION + GRIPPER,
        ),
        **_paper_moves(s, _MW_MOVE, GRIP_CLOSED, _WORLD_AXES),
        "release": _primitive(
            "release", (), s, (_MW_OPEN,), _paper_gripper(lambda a: GRIP_OPEN), GRIPPER
        ),
        "grasp": _primitive(
            "grasp", (), s, (_MW_CLOSE,), _paper_gripper(lambda a: GRIP_CLOSED), GRIPPER
        ),
    }
    return _ordered(primitives, METAWORLD_ORDER, horizons, position_gain=_MW_GAIN)


# --------------------------------------------------------------------- Robosuite
# The authors' controller period (s) per task: int(control_timestep / model_timestep) substeps of
# 2 ms (their go_to_pose iterations are controller steps).
_ROBOSUITE_PERIOD = {"Lift": 12 * 0.002, "Door": 25 * 0.002}
#: The tasks the authors' Robosuite horizons and gains are known for.
ROBOSUITE_PAPER_TASKS = tuple(_ROBOSUITE_PERIOD)
# go_to_pose_iterations (controller steps), and the OSC's max action, which is the authors' gain
# (the OSC input is the error in metres, scaled to ±max_action).
_ROBOSUITE_GOTO = {"Lift": 100, "Door": 40}
_ROBOSUITE_GAIN = {"Lift": 0.05, "Door": 0.1}
# close_gripper 150 substeps, open_gripper 300
_RS_CLOSE, _RS_OPEN = 150 * 0.002, 300 * 0.002


def robosuite_paper_library(
    task: str, horizons: dict[str, float] | None = None
) -> PrimitiveLibrary:
    """The authors' ``RobosuitePrimitives`` for ``task`` (one of :data:`ROBOSUITE_PAPER_TASKS`)."""
    s, goto = 1.0, _ROBOSUITE_GOTO[task] * _ROBOSUITE_PERIOD[task]
    primitives = {
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", s, (goto,), _paper_go_to_pose(GRIP_CLOSED), POSITION
        ),
        "top_z_grasp": _primitive(
            "top_z_grasp", "z", s, (goto, _RS_CLOSE), _paper_top_grasp_z, POSITION + GRIPPER
        ),
        **_paper_moves(s, goto, GRIP_CLOSED, _ROBOSUITE_AXES),
        "release": _primitive(
            "release", (), s, (_RS_OPEN,), _paper_gripper(lambda a: GRIP_OPEN), GRIPPER
        ),
        "grasp": _primitive(
            "grasp", (), s, (_RS_CLOSE,), _paper_gripper(lambda a: GRIP_CLOSED), GRIPPER
        ),
    }
    return _ordered(primitives, ROBOSUITE_ORDER, horizons, position_gain=_ROBOSUITE_GAIN[task])


# --------------------------------------------------------------------- Kitchen
_KITCHEN_SCALE = 1.4  # the authors' Kitchen action_scale
# mujoco_py steps of 2 ms: goto_pose 300, rotate_ee 200, open/close_gripper 200
_K_MOVE, _K_TURN, _K_GRIP = 300 * 0.002, 200 * 0.002, 200 * 0.002
_K_GAIN = 0.05  # mocap = link7 + 0.05 * (target - ee), at every simulator step
_K_ROTATION_GAIN = 1.0  # rotate_ee writes the target quaternion into the mocap directly


def _kitchen_open(args: np.ndarray) -> float:
    # open_gripper(d): finger targets |d| * 0.04, clipped by the actuators at the open end
    return 1.0 - 2.0 * min(abs(float(args[0])), 1.0)


def _kitchen_paper_primitives(scale: float) -> dict[str, Primitive]:
    return {
        "angled_forward_grasp": _primitive(
            "angled_forward_grasp",
            ("theta", "x", "y", "d"),
            scale,
            (_K_TURN, _K_MOVE, _K_MOVE, _K_GRIP),
            _paper_angled_x_y_grasp,
            POSE + GRIPPER,
        ),
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", scale, (_K_MOVE,), _paper_go_to_pose(GRIP_HOLD), POSITION
        ),
        "y_twist": _primitive(
            "y_twist", ("theta",), scale, (_K_TURN,), _paper_kitchen_twist("y"), ORIENTATION
        ),
        **_paper_moves(scale, _K_MOVE, GRIP_HOLD, _WORLD_AXES),
        "x_twist": _primitive(
            "x_twist", ("theta",), scale, (_K_TURN,), _paper_kitchen_twist("x"), ORIENTATION
        ),
        "release": _primitive(
            "release", ("d",), scale, (_K_GRIP,), _paper_gripper(_kitchen_open), GRIPPER
        ),
        # close_gripper(d): targets -|d| * 0.04, clipped to the closed end whatever d is
        "grasp": _primitive(
            "grasp", ("d",), scale, (_K_GRIP,), _paper_gripper(lambda a: GRIP_CLOSED), GRIPPER
        ),
    }


def kitchen_paper_library(horizons: dict[str, float] | None = None) -> PrimitiveLibrary:
    """The authors' ``KitchenV0`` primitives (K=12)."""
    return _ordered(
        _kitchen_paper_primitives(_KITCHEN_SCALE),
        KITCHEN_ORDER,
        horizons,
        position_gain=_K_GAIN,
        rotation_gain=_K_ROTATION_GAIN,
        score_scale=_KITCHEN_SCALE,  # KitchenV0 multiplies the whole action by 1.4 first
        arg_order=KITCHEN_ARG_ORDER,
    )


# --------------------------------------------------------------------- all 14 (toy robot)
def full_paper_library(horizons: dict[str, float] | None = None) -> PrimitiveLibrary:
    """Each primitive from the authors' code where it lives: Kitchen's (scale 1, holding the
    fingers during moves), Metaworld's ``top_grasp`` and Robosuite's ``top_z_grasp``, with the
    robot's own controller gains.
    """
    primitives = _kitchen_paper_primitives(1.0)
    primitives["top_grasp"] = _primitive(
        "top_grasp",
        "xyz",
        1.0,
        (_K_GRIP, _K_MOVE, _K_MOVE, _K_MOVE, _K_GRIP),
        _paper_top_x_y_grasp,
        POSITION + GRIPPER,
    )
    primitives["top_z_grasp"] = _primitive(
        "top_z_grasp", "z", 1.0, (_K_MOVE, _K_GRIP), _paper_top_grasp_z, POSITION + GRIPPER
    )
    return _ordered(primitives, PRIMITIVE_NAMES, horizons)
