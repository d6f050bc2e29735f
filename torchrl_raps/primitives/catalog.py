"""The 14 primitives of the paper's appendix table and the three per-suite libraries.

Each primitive computes its targets as ``s* = s_start + args`` from the robot state at its start
(paper, appendix B). Every suite library comes in two definitions, picked by ``semantics``:

``"paper"`` (the default)
    The authors' definitions, read from mihdalal/raps (``rlkit/envs/primitives_wrappers.py`` for
    Metaworld and Robosuite, ``d4rl/kitchen/adept_envs/franka/kitchen_multitask_v0.py`` for
    Kitchen): args are metres (radians) times the suite's action scale (1, Kitchen 1.4), so a
    normalised arg ``a`` in [-1, 1] means ``a * scale``; one-sided moves take ``max(arg, 0)`` (half
    the arg space is no motion); Metaworld and Robosuite moves run with the gripper closed, Kitchen
    moves hold the fingers where they are; Metaworld/Robosuite grasp and release take no argument;
    Kitchen twists are the authors' ZYZ-Euler edits; multi-phase primitives re-read the pose before
    each sub-move; horizons are the authors' simulated seconds; the controller gain is the
    authors' (5% of the error per simulator step; Robosuite: the OSC's max action times the error).
``"tuned"``
    This project's first definitions: args map linearly onto [0, 0.3] m for one-sided moves,
    ±0.3 m for ``go_to_pose`` and grasp offsets, θ ±π about world axes; moves keep the grip command
    in force; grasp/release close/open to a degree ``d`` in [0, 1]; horizons of 100 (moves) and 50
    (gripper) low-level steps of the suite's raw action; the robot's own controller gains.

Directions (paper and tuned alike, Metaworld and Kitchen world axes): ``push`` +y, ``pull`` −y,
``shift_right`` +x, ``shift_left`` −x, ``lift`` +z, ``drop`` −z. Robosuite under ``"paper"`` uses
the authors' robosuite frame: ``push`` (move_forward) +x, ``pull`` −x, ``shift_left`` −y,
``shift_right`` +y.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from torchrl_raps.primitives.primitive import GRIP_HOLD, Phase, Primitive
from torchrl_raps.primitives.primitive_library import PrimitiveLibrary
from torchrl_raps.primitives.quaternion import quat_from_axis_angle, quat_multiply
from torchrl_raps.primitives.robot_state import RobotState

__all__ = [
    "PRIMITIVE_NAMES",
    "SEMANTICS",
    "make_primitive",
    "full_library",
    "metaworld_library",
    "robosuite_library",
    "kitchen_library",
]

#: The valid ``semantics`` of every library factory and of ``make_env``.
SEMANTICS = ("paper", "tuned")

_X, _Y, _Z = np.eye(3)
_POSE = ("position", "orientation")
_POSITION = ("position",)
_ORIENTATION = ("orientation",)
_GRIPPER = ("gripper",)
GRIP_OPEN = -1.0
GRIP_CLOSED = 1.0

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
_ROTATING = frozenset({"x_twist", "y_twist", "angled_forward_grasp"})


def _positive_finite(value) -> bool:
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
        and value > 0
    )


def _check_semantics(semantics: str) -> None:
    if semantics not in SEMANTICS:
        raise ValueError(f"unknown semantics {semantics!r}; valid: {list(SEMANTICS)}")


# ===================================================================== "tuned" definitions
def _grip_close(d: float) -> float:
    """Raw grip command closing the gripper to degree ``d`` in [0, 1] (1 = fully closed)."""
    return 2.0 * d - 1.0


def _grip_open(d: float) -> float:
    """Raw grip command opening the gripper to degree ``d`` in [0, 1] (1 = fully open)."""
    return 1.0 - 2.0 * d


def _translate(direction: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = state.ee_pos + args[0] * direction
        return (Phase(durations[0], target, state.ee_quat, None, _POSE),)

    return plan


def _go_to_pose(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    return (Phase(durations[0], state.ee_pos + args[:3], state.ee_quat, None, _POSE),)


def _gripper(command):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], state.ee_pos, state.ee_quat, command(args[0]), _GRIPPER),)

    return plan


def _twist(axis: np.ndarray):
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = quat_multiply(quat_from_axis_angle(axis, args[0]), state.ee_quat)
        return (Phase(durations[0], state.ee_pos, target, None, _POSE),)

    return plan


def _angled_forward_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    theta, dx, dy, d = args
    rotate, move_x, move_y, close = durations
    quat = quat_multiply(quat_from_axis_angle(_X, theta), state.ee_quat)
    at_x = state.ee_pos + dx * _X
    at_y = at_x + dy * _Y
    return (
        Phase(rotate, state.ee_pos, quat, GRIP_OPEN, _POSE),
        Phase(move_x, at_x, quat, GRIP_OPEN, _POSE),
        Phase(move_y, at_y, quat, GRIP_OPEN, _POSE),
        Phase(close, at_y, quat, _grip_close(d), _GRIPPER),
    )


def _top_z_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    dz, d = args
    descend, close = durations
    below = state.ee_pos - dz * _Z
    return (
        Phase(descend, below, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), _GRIPPER),
    )


def _top_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    dx, dy, dz, d = args
    move, descend, close = durations
    above = state.ee_pos + dx * _X + dy * _Y
    below = above - dz * _Z
    return (
        Phase(move, above, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(descend, below, state.ee_quat, GRIP_OPEN, _POSE),
        Phase(close, below, state.ee_quat, _grip_close(d), _GRIPPER),
    )


# fractions of H_k each phase of a tuned multi-phase primitive gets
_TUNED_SPLITS = {
    "angled_forward_grasp": (0.25, 0.25, 0.25, 0.25),
    "top_z_grasp": (0.6, 0.4),
    "top_grasp": (0.4, 0.35, 0.25),
}


def make_primitive(name: str, horizon: float, max_translation: float = 0.3) -> Primitive:
    """Build one primitive of the paper's table with the ``"tuned"`` definitions.

    Args:
        name: one of :data:`PRIMITIVE_NAMES`.
        horizon: H_k in simulated seconds (multi-phase primitives split it in fixed fractions).
        max_translation: the largest translation (metres) any argument may ask for.
    """
    t = max_translation
    pose, grip = _POSE, _GRIPPER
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
    if not _positive_finite(horizon):
        raise ValueError(f"{name}: horizon must be positive simulated seconds, got {horizon!r}")
    if not _positive_finite(max_translation):
        raise ValueError(
            f"max_translation must be a finite number > 0 (metres), got {max_translation!r}"
        )
    arg_names, low, high, plan, drives = table[name]
    durations = tuple(horizon * f for f in _TUNED_SPLITS.get(name, (1.0,)))
    return Primitive(name, arg_names, low, high, durations, plan, drives, rotates=name in _ROTATING)


# Tuned budgets: 100 low-level steps a motion, 50 a gripper command, on each suite's raw action.
_TUNED_MOTION_STEPS = 100
_TUNED_GRIP_STEPS = 50
_TUNED_MULTIPLES = {"angled_forward_grasp": 4, "top_grasp": 3, "top_z_grasp": 2}


def _tuned_library(
    names: tuple[str, ...],
    control_period: float,
    max_translation: float,
    overrides: dict[str, float] | None,
) -> PrimitiveLibrary:
    horizons = {}
    for name in names:
        steps = _TUNED_GRIP_STEPS if name in ("grasp", "release") else _TUNED_MOTION_STEPS
        horizons[name] = steps * _TUNED_MULTIPLES.get(name, 1) * control_period
    horizons = _apply_overrides(horizons, overrides)
    return PrimitiveLibrary(
        [make_primitive(n, h, max_translation) for n, h in horizons.items()], semantics="tuned"
    )


def _apply_overrides(horizons: dict[str, float], overrides: dict[str, float] | None) -> dict:
    unknown = set(overrides or {}) - set(horizons)
    for name, seconds in (overrides or {}).items():
        if name in horizons and not _positive_finite(seconds):
            raise ValueError(
                f"horizons[{name!r}] must be positive finite simulated seconds, got {seconds!r}"
            )
    if unknown:
        raise ValueError(
            f"horizons given for primitives not in this library: {sorted(unknown)}; "
            f"its primitives: {list(horizons)}"
        )
    return {**horizons, **(overrides or {})}


# ===================================================================== "paper" definitions
def _paper_move(direction: np.ndarray, grip, one_sided: bool = True) -> Callable:
    """The authors' ``goto_pose(ee + max(arg, 0) * direction)``: position only."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        distance = max(float(args[0]), 0.0) if one_sided else float(args[0])
        return (Phase(durations[0], state.ee_pos + distance * direction, None, grip, _POSITION),)

    return plan


def _paper_go_to_pose(grip) -> Callable:
    """``move_delta_ee_pose``: ``goto_pose(ee + (x, y, z))``."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], state.ee_pos + args[:3], None, grip, _POSITION),)

    return plan


def _paper_gripper(command: Callable[[np.ndarray], float]) -> Callable:
    """``open_gripper`` / ``close_gripper``: the arm is not commanded, the fingers are."""

    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        return (Phase(durations[0], None, None, command(args), _GRIPPER),)

    return plan


def _kitchen_turn(state_quat: np.ndarray, theta: float, about: str) -> np.ndarray:
    """The authors' Kitchen twists, ``rotate_about_{x,y}_axis``, on ``wxyz`` quaternions.

    They subtract θ (clipped to ±π) from one ZYZ Euler angle of the hand's quaternion
    (numpy-quaternion ``as_euler_angles``: ``q = Rz(α) Ry(β) Rz(γ)``): ``"x"`` edits α, a turn by
    −θ about world Z applied on the left; ``"y"`` edits γ, a turn by −θ about the hand's own z
    (approach) axis, applied on the right.
    """
    turn = quat_from_axis_angle(_Z, -float(np.clip(theta, -math.pi, math.pi)))
    if about == "x":
        return quat_multiply(turn, state_quat)
    return quat_multiply(state_quat, turn)


def _paper_kitchen_twist(about: str) -> Callable:
    def plan(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
        target = _kitchen_turn(state.ee_quat, args[0], about)
        return (Phase(durations[0], None, target, GRIP_HOLD, _ORIENTATION),)

    return plan


def _paper_angled_x_y_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """``angled_x_y_grasp``: x-twist, ``goto(ee + x)``, ``goto(ee + y)`` (re-read), full close."""
    theta, dx, dy, _ = args  # close_gripper(d) clips -|d|*0.04 to the closed end: always full
    rotate, move_x, move_y, close = durations
    target = _kitchen_turn(state.ee_quat, theta, "x")
    return (
        Phase(rotate, None, target, GRIP_HOLD, _ORIENTATION),
        Phase(move_x, np.array([dx, 0.0, 0.0]), None, GRIP_HOLD, _POSITION, relative=True),
        Phase(move_y, np.array([0.0, dy, 0.0]), None, GRIP_HOLD, _POSITION, relative=True),
        Phase(close, None, None, GRIP_CLOSED, _GRIPPER),
    )


def _paper_top_x_y_grasp(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """Metaworld ``top_x_y_grasp``: open, +y, +x, signed +z (each re-read), full close."""
    dx, dy, dz = args
    open_, move_y, move_x, move_z, close = durations
    return (
        Phase(open_, None, None, GRIP_OPEN, _GRIPPER),
        Phase(move_y, np.array([0.0, dy, 0.0]), None, GRIP_HOLD, _POSITION, relative=True),
        Phase(move_x, np.array([dx, 0.0, 0.0]), None, GRIP_HOLD, _POSITION, relative=True),
        Phase(move_z, np.array([0.0, 0.0, dz]), None, GRIP_HOLD, _POSITION, relative=True),
        Phase(close, None, None, GRIP_CLOSED, _GRIPPER),
    )


def _paper_top_grasp_z(state: RobotState, args: np.ndarray, durations) -> tuple[Phase, ...]:
    """Robosuite ``top_grasp(z)``: descend ``|z|`` open, then a full close."""
    descend, close = durations
    below = state.ee_pos - abs(float(args[0])) * _Z
    return (
        Phase(descend, below, None, GRIP_OPEN, _POSITION),
        Phase(close, None, None, GRIP_CLOSED, _GRIPPER),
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
        rotates=name in _ROTATING,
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
        name: _primitive(name, (arg[name],), scale, (duration,), _paper_move(axis, grip), _POSITION)
        for name, axis in axes.items()
    }


_WORLD_AXES = {
    "lift": _Z, "drop": -_Z, "shift_left": -_X, "shift_right": _X, "push": _Y, "pull": -_Y,
}  # fmt: skip
# rlkit RobosuitePrimitives: move_left -y, move_right +y, move_forward +x, move_backward -x
_ROBOSUITE_AXES = {
    "lift": _Z, "drop": -_Z, "shift_left": -_Y, "shift_right": _Y, "push": _X, "pull": -_X,
}  # fmt: skip


def _ordered(primitives: dict[str, Primitive], order: tuple[str, ...], overrides, **kwargs):
    """The library in the authors' order, with H_k overrides (seconds) scaling each phase."""
    horizons = _apply_overrides({n: primitives[n].horizon for n in order}, overrides)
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
    return PrimitiveLibrary([primitives[n] for n in order], semantics="paper", **kwargs)


# --------------------------------------------------------------------- Metaworld
_METAWORLD_ORDER = (
    "go_to_pose", "top_grasp", "lift", "drop", "shift_left", "shift_right", "push", "pull",
    "release", "grasp",
)  # fmt: skip
# Metaworld's simulator step (2.5 ms): goto_pose and close_gripper 300 steps, open_gripper 200
_MW_MOVE, _MW_CLOSE, _MW_OPEN = 300 * 0.0025, 300 * 0.0025, 200 * 0.0025
_MW_GAIN = 0.05  # _set_action: mocap = hand + 0.05 * (target - hand), every simulator step


def metaworld_library(
    *,
    semantics: str = "paper",
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Metaworld library: no rotations, adds ``top_grasp`` (K=10).

    Args:
        semantics: ``"paper"`` (the authors' ``SawyerXYZEnvMetaworldPrimitives``) or ``"tuned"``.
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.
    """
    _check_semantics(semantics)
    if semantics == "tuned":
        return _tuned_library(_METAWORLD_ORDER, 0.0125, max_translation, horizons)
    s = 1.0  # primitives_make_env: action_scale 1
    primitives = {
        # move_delta_ee_pose: finger ctrl = qpos[8:10] (a quirk of the authors' code, which
        # indexes one finger and an object coordinate); GRIP_HOLD is what it was meant to do
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", s, (_MW_MOVE,), _paper_go_to_pose(GRIP_HOLD), _POSITION
        ),
        "top_grasp": _primitive(
            "top_grasp",
            "xyz",
            s,
            (_MW_OPEN, _MW_MOVE, _MW_MOVE, _MW_MOVE, _MW_CLOSE),
            _paper_top_x_y_grasp,
            _POSITION + _GRIPPER,
        ),
        **_paper_moves(s, _MW_MOVE, GRIP_CLOSED, _WORLD_AXES),
        "release": _primitive(
            "release", (), s, (_MW_OPEN,), _paper_gripper(lambda a: GRIP_OPEN), _GRIPPER
        ),
        "grasp": _primitive(
            "grasp", (), s, (_MW_CLOSE,), _paper_gripper(lambda a: GRIP_CLOSED), _GRIPPER
        ),
    }
    return _ordered(primitives, _METAWORLD_ORDER, horizons, position_gain=_MW_GAIN)


# --------------------------------------------------------------------- Robosuite
_ROBOSUITE_ORDER = _METAWORLD_ORDER[:1] + ("top_z_grasp",) + _METAWORLD_ORDER[2:]
# control period (s) of robosuite's substeps: int(control_timestep / model_timestep) * 2 ms
_ROBOSUITE_PERIOD = {"Lift": 12 * 0.002, "Door": 25 * 0.002}
# go_to_pose_iterations (controller steps) and the OSC's max action (= the authors' gain: the OSC
# input is the error in metres, scaled to ±max_action)
_ROBOSUITE_GOTO = {"Lift": 100, "Door": 40}
_ROBOSUITE_GAIN = {"Lift": 0.05, "Door": 0.1}
_RS_CLOSE, _RS_OPEN = 150 * 0.002, 300 * 0.002  # close_gripper 150, open_gripper 300 substeps


def robosuite_library(
    *,
    semantics: str = "paper",
    task: str = "Lift",
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Robosuite library: no rotations, adds ``top_z_grasp`` (K=10).

    Args:
        semantics: ``"paper"`` (the authors' ``RobosuitePrimitives``) or ``"tuned"``.
        task: ``"Lift"`` or ``"Door"``: the authors' horizons and gains differ per task.
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.
    """
    _check_semantics(semantics)
    given = task
    task = {t.lower(): t for t in _ROBOSUITE_PERIOD}.get(str(task).lower())
    if task is None:
        raise ValueError(f"unknown robosuite task {given!r}; valid: {list(_ROBOSUITE_PERIOD)}")
    period = _ROBOSUITE_PERIOD[task]
    if semantics == "tuned":
        return _tuned_library(_ROBOSUITE_ORDER, period, max_translation, horizons)
    s, goto = 1.0, _ROBOSUITE_GOTO[task] * period
    primitives = {
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", s, (goto,), _paper_go_to_pose(GRIP_CLOSED), _POSITION
        ),
        "top_z_grasp": _primitive(
            "top_z_grasp", "z", s, (goto, _RS_CLOSE), _paper_top_grasp_z, _POSITION + _GRIPPER
        ),
        **_paper_moves(s, goto, GRIP_CLOSED, _ROBOSUITE_AXES),
        "release": _primitive(
            "release", (), s, (_RS_OPEN,), _paper_gripper(lambda a: GRIP_OPEN), _GRIPPER
        ),
        "grasp": _primitive(
            "grasp", (), s, (_RS_CLOSE,), _paper_gripper(lambda a: GRIP_CLOSED), _GRIPPER
        ),
    }
    return _ordered(primitives, _ROBOSUITE_ORDER, horizons, position_gain=_ROBOSUITE_GAIN[task])


# --------------------------------------------------------------------- Kitchen
_KITCHEN_ORDER = (
    "angled_forward_grasp", "go_to_pose", "y_twist", "lift", "drop", "shift_left", "shift_right",
    "push", "pull", "x_twist", "release", "grasp",
)  # fmt: skip
_KITCHEN_SCALE = 1.4  # the authors' Kitchen action_scale
# mujoco_py steps of 2 ms: goto_pose 300, rotate_ee 200, open/close_gripper 200
_K_MOVE, _K_TURN, _K_GRIP = 300 * 0.002, 200 * 0.002, 200 * 0.002
_K_GAIN = 0.05  # mocap = link7 + 0.05 * (target - ee), every simulator step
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
            _POSE + _GRIPPER,
        ),
        "go_to_pose": _primitive(
            "go_to_pose", "xyz", scale, (_K_MOVE,), _paper_go_to_pose(GRIP_HOLD), _POSITION
        ),
        "y_twist": _primitive(
            "y_twist", ("theta",), scale, (_K_TURN,), _paper_kitchen_twist("y"), _ORIENTATION
        ),
        **_paper_moves(scale, _K_MOVE, GRIP_HOLD, _WORLD_AXES),
        "x_twist": _primitive(
            "x_twist", ("theta",), scale, (_K_TURN,), _paper_kitchen_twist("x"), _ORIENTATION
        ),
        "release": _primitive(
            "release", ("d",), scale, (_K_GRIP,), _paper_gripper(_kitchen_open), _GRIPPER
        ),
        # close_gripper(d): targets -|d| * 0.04, clipped to the closed end whatever d is
        "grasp": _primitive(
            "grasp", ("d",), scale, (_K_GRIP,), _paper_gripper(lambda a: GRIP_CLOSED), _GRIPPER
        ),
    }


def kitchen_library(
    *,
    semantics: str = "paper",
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Kitchen library: rotations and ``angled_forward_grasp`` (K=12).

    Args:
        semantics: ``"paper"`` (the authors' ``KitchenV0`` primitives) or ``"tuned"``.
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.
    """
    _check_semantics(semantics)
    if semantics == "tuned":
        return _tuned_library(_KITCHEN_ORDER, 0.04, max_translation, horizons)
    primitives = _kitchen_paper_primitives(_KITCHEN_SCALE)
    return _ordered(
        primitives, _KITCHEN_ORDER, horizons, position_gain=_K_GAIN, rotation_gain=_K_ROTATION_GAIN
    )


# --------------------------------------------------------------------- all 14 (toy robot)
def full_library(
    *,
    semantics: str = "tuned",
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """All 14 primitives (the toy robot's library; it has 6-DoF control).

    The paper has no 14-primitive library, so ``"tuned"`` is the default here. ``"paper"`` takes
    each primitive from the authors' code where it lives: Kitchen's (scale 1, holding the fingers
    during moves), Metaworld's ``top_grasp`` and Robosuite's ``top_z_grasp``, with the robot's own
    controller gains.
    """
    _check_semantics(semantics)
    order = PRIMITIVE_NAMES
    if semantics == "tuned":
        return _tuned_library(order, 0.02, max_translation, horizons)
    primitives = _kitchen_paper_primitives(1.0)
    primitives["top_grasp"] = _primitive(
        "top_grasp",
        "xyz",
        1.0,
        (_K_GRIP, _K_MOVE, _K_MOVE, _K_MOVE, _K_GRIP),
        _paper_top_x_y_grasp,
        _POSITION + _GRIPPER,
    )
    primitives["top_z_grasp"] = _primitive(
        "top_z_grasp", "z", 1.0, (_K_MOVE, _K_GRIP), _paper_top_grasp_z, _POSITION + _GRIPPER
    )
    return _ordered(primitives, order, horizons)
