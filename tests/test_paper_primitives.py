"""Every primitive of every suite library under ``semantics="paper"``, against the authors' code.

The references are functions of mihdalal/raps@1c56b0f: ``rlkit/rlkit/envs/primitives_wrappers.py``
(``SawyerXYZEnvMetaworldPrimitives``: Metaworld; ``RobosuitePrimitives``: Robosuite) and
``d4rl/d4rl/kitchen/adept_envs/franka/kitchen_multitask_v0.py`` (``KitchenV0``: Kitchen). Each test
names the function it checks. The authors' controller only closes part of the error within a
primitive's fixed horizon (5% of the error commanded per simulator step, through a soft weld or an
OSC), so motion is checked as "moved along the right axis by a good part of the argument", and the
command itself is checked exactly where it can be.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import TransformedEnv  # noqa: E402
from torchrl.envs.utils import step_mdp  # noqa: E402

from torchrl_raps.envs import make_env, primitive_transform_of  # noqa: E402
from torchrl_raps.primitives import (  # noqa: E402
    GRIP_HOLD,
    RobotSpec,
    RobotState,
    controller_action,
    full_library,
    kitchen_library,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.primitives.quaternion import (  # noqa: E402
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_to_rotation_vector,
)
from torchrl_raps.transforms import PrimitiveTransform  # noqa: E402

torch.set_num_threads(1)

THREE_DEGREES = math.radians(3.0)


class Run:
    """Steps a RAPS env one primitive at a time by name (physical args)."""

    def __init__(self, env):
        self.env = env
        self.library = primitive_transform_of(env).library
        self.td = env.reset()

    def __call__(self, name: str, *args: float):
        self.td["action"] = self.library.encode(name, *(float(a) for a in args))
        out = self.env.step(self.td)
        self.td = step_mdp(out)
        return out["next"]

    @property
    def ee(self) -> np.ndarray:
        return self.td["robot", "ee_pos"].double().numpy()

    @property
    def quat(self) -> np.ndarray:
        return self.td["robot", "ee_quat"].double().numpy()

    @property
    def gripper(self) -> float:
        return float(self.td["robot", "gripper"])


def _turn(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking ``before`` to ``after``."""
    return quat_to_rotation_vector(quat_multiply(after, quat_conjugate(before)))


def _state(quat=(1.0, 0.0, 0.0, 0.0), gripper=1.0):
    return RobotState(np.array([0.1, 0.5, 0.2]), np.asarray(quat, dtype=np.float64), gripper)


# ====================================================== library level (no simulator)
@pytest.mark.parametrize(
    "factory, k, a, scale",
    [
        (metaworld_library, 10, 12, 1.0),  # max_arg_len = 12, action_scale 1
        (lambda **kw: robosuite_library(task="Lift", **kw), 10, 10, 1.0),  # max_arg_len = 10
        (kitchen_library, 12, 17, 1.4),  # max_arg_len = 17, action_scale 1.4
    ],
)
def test_paper_layout_and_arg_scale(factory, k, a, scale):
    lib = factory()
    assert lib.semantics == "paper" and lib.num_primitives == k and lib.num_args == a
    for p in lib.primitives:  # every arg is metres (radians) x action scale: [-scale, scale]
        assert p.low == (-scale,) * p.num_args and p.high == (scale,) * p.num_args
    # an arg a in [-1, 1] of the policy means a * scale
    sl = lib.arg_slice("lift")
    action = torch.zeros(lib.flat_dim)
    action[lib.index("lift")] = 1.0
    action[k + sl.start] = 0.5
    assert lib.decode(action).physical_args[0] == pytest.approx(0.5 * scale)


def test_metaworld_and_robosuite_grasp_and_release_take_no_argument():
    # close_gripper(unused) / open_gripper(unused): full close / full open
    for lib in (metaworld_library(), robosuite_library()):
        assert lib.primitive("grasp").num_args == 0 and lib.primitive("release").num_args == 0
        (close,) = lib.primitive("grasp").phases(_state(), np.zeros(0))
        (open_,) = lib.primitive("release").phases(_state(), np.zeros(0))
        assert close.grip == 1.0 and open_.grip == -1.0
        assert close.position is None and close.orientation is None  # the arm is not commanded


@pytest.mark.parametrize("factory", [metaworld_library, robosuite_library, kitchen_library])
@pytest.mark.parametrize("name", ["lift", "drop", "push", "pull", "shift_left", "shift_right"])
def test_one_sided_moves_take_max_of_arg_and_zero(factory, name):
    # lift(z_dist): z_dist = np.maximum(z_dist, 0.0), and the same for the four planar moves
    primitive = factory().primitive(name)
    state = _state()
    (backwards,) = primitive.phases(state, np.array([-0.7]))
    np.testing.assert_array_equal(backwards.position, state.ee_pos)
    (forwards,) = primitive.phases(state, np.array([0.3]))
    assert np.linalg.norm(forwards.position - state.ee_pos) == pytest.approx(0.3)


def test_gripper_during_moves_follows_each_suite():
    # Metaworld lift/drop/move_*: goto_pose(grasp=True) -> finger ctrl [1, -1] (closed);
    # move_delta_ee_pose: ctrl = qpos (held). Robosuite: every goto_pose(grasp=True) but top_grasp's
    # descent. Kitchen: goto_pose holds gripper = qpos[7:9].
    (mw_lift,) = metaworld_library().primitive("lift").phases(_state(), np.array([0.1]))
    (mw_goto,) = metaworld_library().primitive("go_to_pose").phases(_state(), np.full(3, 0.1))
    (rs_goto,) = robosuite_library().primitive("go_to_pose").phases(_state(), np.full(3, 0.1))
    (k_lift,) = kitchen_library().primitive("lift").phases(_state(), np.array([0.1]))
    assert mw_lift.grip == 1.0 and rs_goto.grip == 1.0
    assert mw_goto.grip is GRIP_HOLD and k_lift.grip is GRIP_HOLD
    # held means the command that keeps the current opening: 1 - 2 * opening
    linear = RobotSpec(metres_per_unit=0.1)
    assert k_lift.resolve(_state(gripper=0.25), linear).grip == pytest.approx(0.5)
    # the authors' moves do not command orientation (mocap quat = the hand's own)
    assert mw_lift.orientation is None and k_lift.orientation is None


def test_metaworld_top_grasp_is_open_then_y_then_x_then_signed_z_then_close():
    # top_x_y_grasp(xyz): open_gripper, goto(ee + y), goto(ee + x), goto(ee + z), close_gripper
    primitive = metaworld_library().primitive("top_grasp")
    assert primitive.arg_names == ("x", "y", "z")
    phases = primitive.phases(_state(), np.array([0.1, 0.2, -0.05]))
    assert [p.grip for p in phases] == [-1.0, GRIP_HOLD, GRIP_HOLD, GRIP_HOLD, 1.0]
    offsets = [p.position for p in phases[1:4]]
    np.testing.assert_allclose(offsets, [[0, 0.2, 0], [0.1, 0, 0], [0, 0, -0.05]])
    assert all(p.relative for p in phases[1:4])  # each sub-move re-reads the pose
    # 200 + 300 + 300 + 300 + 300 simulator steps of 2.5 ms
    assert primitive.phase_durations == pytest.approx((0.5, 0.75, 0.75, 0.75, 0.75))


def test_robosuite_top_z_grasp_takes_one_arg_and_descends_its_magnitude():
    # top_grasp(z_down): goto(ee - |z_down|, grasp=False), close_gripper()
    primitive = robosuite_library().primitive("top_z_grasp")
    assert primitive.arg_names == ("z",)
    down, close = primitive.phases(_state(), np.array([-0.08]))
    np.testing.assert_allclose(down.position, _state().ee_pos - [0, 0, 0.08])
    assert down.grip == -1.0 and close.grip == 1.0


@pytest.mark.parametrize(
    "factory, period, expected",
    [
        # Metaworld: goto_pose/close 300, open 200 simulator steps of 2.5 ms
        (metaworld_library, 0.0025, {"lift": 300, "grasp": 300, "release": 200, "top_grasp": 1400}),
        # Robosuite Lift: go_to_pose_iterations 100 controller steps of 12 x 2 ms; close 150 and
        # open 300 substeps of 2 ms
        (robosuite_library, 0.024, {"lift": 100, "grasp": 12, "release": 25, "top_z_grasp": 112}),
        # Kitchen: goto_pose 300, rotate_ee and grippers 200 steps of 2 ms; angled grasp 1000
        (
            kitchen_library,
            0.002,
            {"lift": 300, "x_twist": 200, "grasp": 200, "angled_forward_grasp": 1000},
        ),
    ],
)
def test_horizons_are_the_authors_simulated_time(factory, period, expected):
    lib = factory()
    for name, steps in expected.items():
        assert lib.primitive(name).steps(period) == steps
        # 150 substeps of 2 ms are 12.5 controller steps of 24 ms: rounded to whole steps
        assert abs(lib.primitive(name).horizon - steps * period) <= period / 2


def test_robosuite_door_horizons_and_gains_differ_from_lift():
    # go_to_pose_iterations 40 for Door (20 Hz: 25 substeps), OSC max action 0.1 m
    door, lift = robosuite_library(task="Door"), robosuite_library(task="Lift")
    assert door.primitive("go_to_pose").steps(0.05) == 40
    assert door.primitive("go_to_pose").horizon == pytest.approx(2.0)
    assert lift.position_gain == 0.05 and door.position_gain == 0.1


def test_paper_controller_commands_five_percent_of_the_error():
    # goto_pose: _set_action(delta) with pos_ctrl *= 0.05 on the mocap reset to the hand
    spec = RobotSpec(metres_per_unit=0.1, control_period=0.0025)
    state = _state()
    (phase,) = metaworld_library().primitive("go_to_pose").phases(state, np.array([0.3, -0.2, 0.1]))
    phase = phase.resolve(state, spec)
    action = controller_action(spec, state, phase, 1.0, position_gain=0.05)
    np.testing.assert_allclose(action[:3] * spec.metres_per_unit, 0.05 * np.array([0.3, -0.2, 0.1]))


def test_kitchen_twists_edit_zyz_euler_angles():
    # rotate_about_x_axis(angle): rpy = as_euler_angles(q) - [angle, 0, 0] -> a yaw of -angle about
    # world Z; rotate_about_y_axis(angle): rpy - [0, 0, angle] -> a turn of -angle about the hand's
    # own z axis
    lib = kitchen_library()
    quat = quat_multiply(
        quat_from_axis_angle([1, 0, 0], -1.2), quat_from_axis_angle([0, 0, 1], 0.4)
    )
    state = _state(quat)
    (x_turn,) = lib.primitive("x_twist").phases(state, np.array([0.5]))
    np.testing.assert_allclose(_turn(quat, x_turn.orientation), [0.0, 0.0, -0.5], atol=1e-9)
    (y_turn,) = lib.primitive("y_twist").phases(state, np.array([0.5]))
    body = quat_to_rotation_vector(quat_multiply(quat_conjugate(quat), y_turn.orientation))
    np.testing.assert_allclose(body, [0.0, 0.0, -0.5], atol=1e-9)
    assert x_turn.position is None and y_turn.position is None  # the mocap stays at the wrist
    # angled_x_y_grasp: the x turn, +x, +y (re-read), close_gripper(d) (always a full close)
    turn, move_x, move_y, close = lib.primitive("angled_forward_grasp").phases(
        state, np.array([0.5, 0.1, 0.2, 0.0])
    )
    np.testing.assert_allclose(turn.orientation, x_turn.orientation)
    np.testing.assert_allclose([move_x.position, move_y.position], [[0.1, 0, 0], [0, 0.2, 0]])
    assert close.grip == 1.0


def test_kitchen_gripper_args():
    # close_gripper(d): ctrl -|d| * 0.04 clipped to the closed end; open_gripper(d): |d| * 0.04
    lib = kitchen_library()
    for d in (0.0, 0.3, -1.4, 1.4):
        (close,) = lib.primitive("grasp").phases(_state(), np.array([d]))
        assert close.grip == 1.0
    for d, opening in ((0.5, 0.5), (-0.5, 0.5), (1.4, 1.0), (0.0, 0.0)):
        (open_,) = lib.primitive("release").phases(_state(), np.array([d]))
        assert open_.grip == pytest.approx(1.0 - 2.0 * opening)  # the command for that opening


# ====================================================================== Metaworld (simulator)
@pytest.fixture(scope="module")
def metaworld_env():
    env = make_env("metaworld", "reach", seed=0)  # nothing under or around the hand
    yield env
    env.close()


@pytest.mark.slow
def test_metaworld_paper_runs_at_the_simulator_step(metaworld_env):
    robot = metaworld_env.base_env
    assert robot.control == "sim_step" and robot.robot_spec.control_period == pytest.approx(0.0025)
    # one low-level step sets the mocap relative to the hand: mocap = hand + 0.1 m * a
    metaworld_env.reset()
    hand = robot.robot_state().ee_pos
    robot.step_low_level(np.array([0.2, -0.1, 0.05, 1.0]))
    np.testing.assert_allclose(robot.data.mocap_pos[0], hand + [0.02, -0.01, 0.005], atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, axis, sign",
    [("push", 1, 1), ("pull", 1, -1), ("shift_right", 0, 1), ("shift_left", 0, -1), ("lift", 2, 1),
     ("drop", 2, -1)],
)  # fmt: skip
def test_metaworld_moves_go_along_their_axis_with_the_fingers_closed(
    metaworld_env, name, axis, sign
):
    # move_forward/backward/right/left, lift, drop: goto_pose(ee +- dist, grasp=True), 300 steps
    run = Run(metaworld_env)
    start = run.ee
    out = run(name, 0.2)
    moved = run.ee - start
    # the authors' controller through Metaworld's soft weld closes ~45% of the error in 0.75 s
    # (lift against gravity ~30%)
    assert sign * moved[axis] > 0.05, moved
    assert np.abs(np.delete(moved, axis)).max() < 0.5 * abs(moved[axis])
    assert run.gripper < 0.1  # closed (on nothing)
    assert out["low_level_steps"].item() == 300


@pytest.mark.slow
def test_metaworld_negative_arg_to_a_one_sided_move_does_not_move(metaworld_env):
    # np.maximum(y_dist, 0.0): push(-0.5) is goto_pose(ee), the same call as push(0)
    ends = []
    for arg in (-0.5, 0.0, 0.2):
        run = Run(metaworld_env)
        run("push", arg)
        ends.append(run.ee)
    np.testing.assert_array_equal(ends[0], ends[1])
    assert ends[2][1] - ends[1][1] > 0.06


@pytest.mark.slow
def test_metaworld_grasp_and_release_close_and_open_fully(metaworld_env):
    run = Run(metaworld_env)
    assert run.gripper > 0.9
    out = run("grasp")
    assert run.gripper < 0.05 and out["low_level_steps"].item() == 300
    out = run("release")
    assert run.gripper > 0.9 and out["low_level_steps"].item() == 200


@pytest.mark.slow
def test_metaworld_go_to_pose_holds_the_fingers(metaworld_env):
    # move_delta_ee_pose: goto_pose(ee + pose) without grasp, fingers commanded where they are
    run = Run(metaworld_env)
    start, opening = run.ee, run.gripper
    run("go_to_pose", 0.1, 0.1, 0.1)
    moved = run.ee - start
    assert moved[0] > 0.0 and moved[1] > 0.04 and moved[2] > 0.0, moved
    assert abs(run.gripper - opening) < 0.1


@pytest.mark.slow
def test_metaworld_top_grasp_ends_closed_and_z_is_signed(metaworld_env):
    run = Run(metaworld_env)
    start = run.ee
    out = run("top_grasp", 0.15, 0.15, -0.1)
    moved = run.ee - start
    assert moved[0] > 0.03 and moved[1] > 0.03 and moved[2] < -0.03, moved
    assert run.gripper < 0.1 and out["low_level_steps"].item() == 1400
    # the authors' z is signed: during its z sub-move the hand goes up for +z, down for -z (the
    # gripper phases leave the arm uncommanded, so it also sags under gravity around them)
    climbs = {
        z: _phase_climb(metaworld_env.base_env, "top_grasp", (0.0, 0.0, z), 3) for z in (0.1, -0.1)
    }
    assert climbs[0.1] > 0.0 and climbs[-0.1] < -0.02 and climbs[0.1] - climbs[-0.1] > 0.02, climbs


def _phase_climb(robot, name: str, args, phase: int) -> float:
    """Height gained by the end effector during one phase of a primitive, run on the robot alone."""
    from torchrl_raps.transforms.rollout import PrimitiveRollout

    robot.reset()
    lib = metaworld_library()
    decision = lib.decode(lib.encode(name, *args).numpy())
    state = robot.robot_state()
    rollout = PrimitiveRollout(
        decision, state, robot.robot_spec, -1.0, position_gain=lib.position_gain
    )
    heights = {}
    while not rollout.finished:
        robot.step_low_level(rollout.next_action(state))
        state = robot.robot_state()
        heights.setdefault(rollout.phase_index, state.ee_pos[2])
        rollout.record(state, 0.0, False, False)
    return float(heights[phase + 1] - heights[phase])


# ====================================================================== Robosuite (simulator)
@pytest.fixture(scope="module")
def robosuite_env():
    env = make_env("robosuite", "Lift", seed=0)
    yield env
    env.close()


def _into_workspace(run: Run) -> None:
    # robosuite's Lift starts outside the authors' workspace (x < 0, z > 1): move in first, and
    # on (x ~ 0.1), so that a move of 0.1 either way keeps its target inside the box (x in
    # [0, 0.3]: a target past it is clipped to it)
    run("go_to_pose", 0.25, 0.0, -0.15)
    run("go_to_pose", 0.25, 0.0, 0.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, axis, sign",
    # the authors' robosuite frame: move_forward +x, move_backward -x, move_left -y, move_right +y
    [("push", 0, 1), ("pull", 0, -1), ("shift_right", 1, 1), ("shift_left", 1, -1), ("lift", 2, 1),
     ("drop", 2, -1)],
)  # fmt: skip
def test_robosuite_moves_use_the_authors_axes_with_the_gripper_closed(
    robosuite_env, name, axis, sign
):
    # RobosuitePrimitives.move_*/lift/drop: goto_pose(eef + dist, grasp=True), OSC input = delta
    run = Run(robosuite_env)
    _into_workspace(run)
    start = run.ee
    out = run(name, 0.1)
    moved = run.ee - start
    assert sign * moved[axis] > 0.03, moved  # OSC at 0.05 x error per 24 ms step: ~45% in 2.4 s
    others = np.delete(moved, axis)
    assert np.abs(others).max() < 0.5 * abs(moved[axis])
    assert run.gripper < 0.05 and out["low_level_steps"].item() == 100


@pytest.mark.slow
def test_robosuite_go_to_pose_closes_the_gripper_and_gain_is_the_max_action(robosuite_env):
    run = Run(robosuite_env)
    run("release")  # robosuite's soft reset keeps the fingers as the last episode left them
    assert run.gripper > 0.9
    start = run.ee
    _into_workspace(run)
    assert run.gripper < 0.05  # goto_pose(grasp=True) for move_delta_ee_pose too
    assert run.ee[0] - start[0] > 0.1
    assert primitive_transform_of(robosuite_env).library.position_gain == 0.05


@pytest.mark.slow
def test_robosuite_grasp_commands_a_full_close_for_its_0_3_s(robosuite_env):
    run = Run(robosuite_env)
    out = run("grasp")
    closed_once = run.gripper
    assert out["low_level_steps"].item() == 12 and closed_once < 0.4  # closing, 150 substeps
    run("grasp")
    assert run.gripper < closed_once  # still closing: the command was a full close
    out = run("release")
    assert run.gripper > 0.9 and out["low_level_steps"].item() == 25


@pytest.mark.slow
def test_robosuite_top_z_grasp_ignores_the_sign_of_z(robosuite_env):
    descents = []
    for z in (-0.08, 0.08):
        run = Run(robosuite_env)
        start = run.ee
        run("top_z_grasp", z)
        descents.append(start[2] - run.ee[2])
    assert descents[0] > 0.03 and abs(descents[0] - descents[1]) < 0.005, descents


# ====================================================================== Kitchen (simulator)
@pytest.fixture(scope="module")
def kitchen_env():
    env = make_env("kitchen", "microwave", seed=0)
    yield env
    env.close()


@pytest.mark.slow
def test_kitchen_paper_runs_at_the_simulator_step(kitchen_env):
    assert kitchen_env.base_env.control == "sim_step"
    assert kitchen_env.base_env.robot_spec.control_period == pytest.approx(0.002)


@pytest.mark.slow
def test_kitchen_x_twist_is_a_yaw_about_world_z(kitchen_env):
    # rotate_about_x_axis(0.5): alpha - 0.5 in ZYZ Euler angles = -0.5 rad about world Z
    run = Run(kitchen_env)
    before = run.quat
    out = run("x_twist", 0.5)
    turn = _turn(before, run.quat)
    assert np.linalg.norm(turn - [0.0, 0.0, -0.5]) < THREE_DEGREES, turn
    assert out["low_level_steps"].item() == 200


@pytest.mark.slow
def test_kitchen_y_twist_turns_about_the_hands_approach_axis(kitchen_env):
    # rotate_about_y_axis(0.5): gamma - 0.5, a turn of -0.5 rad about the hand's own z axis
    run = Run(kitchen_env)
    before = run.quat
    w, x, y, z = before
    approach = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    run("y_twist", 0.5)
    turn = _turn(before, run.quat)
    assert np.linalg.norm(turn - (-0.5) * approach) < THREE_DEGREES, (turn, approach)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, axis, sign",
    [("push", 1, 1), ("pull", 1, -1), ("shift_right", 0, 1), ("shift_left", 0, -1), ("lift", 2, 1),
     ("drop", 2, -1)],
)  # fmt: skip
def test_kitchen_moves_hold_the_fingers(kitchen_env, name, axis, sign):
    # move_*/lift/drop: goto_pose(ee + dist) with gripper = qpos[7:9], 300 steps of 2 ms
    run = Run(kitchen_env)
    start, opening = run.ee, run.gripper
    out = run(name, 0.15)
    moved = run.ee - start
    assert sign * moved[axis] > 0.07, moved
    assert abs(run.gripper - opening) < 0.05
    assert out["low_level_steps"].item() == 300


@pytest.mark.slow
def test_kitchen_negative_arg_does_not_move(kitchen_env):
    ends = []
    for arg in (-0.4, 0.0):
        run = Run(kitchen_env)
        run("lift", arg)
        ends.append(run.ee)
    np.testing.assert_array_equal(ends[0], ends[1])


@pytest.mark.slow
def test_kitchen_go_to_pose_moves_and_holds(kitchen_env):
    run = Run(kitchen_env)
    start, opening = run.ee, run.gripper
    run("go_to_pose", 0.1, 0.1, -0.1)
    moved = run.ee - start
    assert moved[0] > 0.04 and moved[1] > 0.04 and moved[2] < -0.04, moved
    assert abs(run.gripper - opening) < 0.05


@pytest.mark.slow
def test_kitchen_grasp_closes_fully_whatever_d_and_release_opens_to_d(kitchen_env):
    ends = []
    for d in (0.1, 1.4):
        run = Run(kitchen_env)
        run("grasp", d)
        ends.append(run.gripper)
    assert ends[0] == ends[1] and ends[0] < 0.15
    run("release", 0.5)  # open_gripper(0.5): finger targets 0.5 * 0.04
    assert abs(run.gripper - 0.5) < 0.1
    half = run.gripper
    run = Run(kitchen_env)
    run("grasp", 1.0)
    run("release", -0.5)  # |d|
    assert run.gripper == half


@pytest.mark.slow
def test_kitchen_angled_forward_grasp_turns_moves_and_closes(kitchen_env):
    # angled_x_y_grasp: rotate_about_x_axis, goto +x, goto +y, close_gripper; 1000 steps
    run = Run(kitchen_env)
    start, before = run.ee, run.quat
    out = run("angled_forward_grasp", 0.3, 0.1, 0.1, 0.0)
    turn = _turn(before, run.quat)
    assert turn[2] < -0.25 and np.abs(turn[:2]).max() < THREE_DEGREES, turn  # a yaw (drifts)
    moved = run.ee - start
    assert moved[0] > 0.04 and moved[1] > 0.04
    assert run.gripper < 0.15 and out["low_level_steps"].item() == 1000


# ====================================================================== bad input
@pytest.mark.parametrize(
    "build",
    [
        lambda: metaworld_library(semantics="authors"),
        lambda: robosuite_library(semantics="authors"),
        lambda: kitchen_library(semantics="authors"),
        lambda: full_library(semantics="authors"),
        lambda: make_env("toy", "lift", semantics="authors"),
    ],
)
def test_unknown_semantics_lists_the_valid_ones(build):
    with pytest.raises(
        ValueError, match=r"unknown semantics 'authors'; valid: \['paper', 'tuned'\]"
    ):
        build()


@pytest.mark.slow
def test_a_kitchen_library_on_a_metaworld_env_fails_at_construction():
    from torchrl_raps.envs.metaworld import MetaworldRobotEnv

    robot = MetaworldRobotEnv("drawer-close", seed=0)
    with pytest.raises(ValueError, match=r"need a 7-D raw action .* has 4 entries"):
        TransformedEnv(robot, PrimitiveTransform(kitchen_library()))
    assert robot.episode_steps == 0 and robot.sim.curr_path_length == 0  # no simulator step
    robot.close()


def test_a_robot_spec_without_control_period_is_refused():
    from torchrl_raps.envs import ToyRobotEnv

    robot = ToyRobotEnv("lift")
    with pytest.raises(ValueError, match="control_period"):
        TransformedEnv(
            robot, PrimitiveTransform(full_library(), robot_spec=RobotSpec(0.01, 0.05, True))
        )
    assert robot.episode_steps == 0


def test_encode_rejects_nan_args():
    with pytest.raises(ValueError, match="out of range"):
        metaworld_library().encode("lift", float("nan"))
