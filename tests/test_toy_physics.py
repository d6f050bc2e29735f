"""Primitives move real MuJoCo physics on the toy robot as the paper's table says."""

from __future__ import annotations

import numpy as np
import pytest

from torchrl_raps.primitives.quaternion import (
    quat_angle_between,
    quat_conjugate,
    quat_multiply,
    quat_to_rotation_vector,
)

from _helpers import Script, ee, toy_raps


def test_lift_raises_the_end_effector_by_its_argument():
    run = Script(toy_raps())
    before = ee(run.td)
    after = ee(run("lift", 0.1))
    assert after[2] - before[2] == pytest.approx(0.1, abs=0.01)
    np.testing.assert_allclose(after[:2], before[:2], atol=0.01)


def test_drop_and_shift_move_along_their_axes():
    run = Script(toy_raps())
    start = ee(run.td)
    moved = ee(run("shift_left", 0.08))
    assert moved[0] - start[0] == pytest.approx(-0.08, abs=0.01)
    pushed = ee(run("push", 0.05))
    assert pushed[1] - moved[1] == pytest.approx(0.05, abs=0.01)
    dropped = ee(run("drop", 0.05))
    assert dropped[2] - pushed[2] == pytest.approx(-0.05, abs=0.01)


def test_go_to_pose_reaches_its_target_within_a_centimetre():
    run = Script(toy_raps())
    target = ee(run.td) + np.array([0.12, -0.08, -0.05])
    reached = ee(run("go_to_pose", 0.12, -0.08, -0.05))
    assert np.linalg.norm(reached - target) < 0.01


def test_grasp_closes_and_release_opens_the_gripper():
    run = Script(toy_raps())
    assert run.td["robot", "gripper"].item() > 0.95
    assert run("grasp", 1.0)["robot", "gripper"].item() < 0.05
    assert run("release", 1.0)["robot", "gripper"].item() > 0.95


def test_top_grasp_then_lift_carries_the_block_up():
    env = toy_raps(reward="any")
    run = Script(env)
    robot = env.base_env
    block, hand = robot.block_pos, ee(run.td)
    grasped = run("top_grasp", block[0] - hand[0], block[1] - hand[1], hand[2] - block[2], 1.0)
    # the fingers stopped on the 4 cm block: partly closed, not shut
    assert 0.2 < grasped["robot", "gripper"].item() < 0.8
    lifted = run("lift", 0.1)
    assert robot.block_pos[2] - block[2] > 0.08  # physics carried it by friction
    assert lifted["success"].item() and lifted["reward"].item() == 1.0


@pytest.mark.parametrize("name, axis", [("x_twist", 0), ("y_twist", 1)])
@pytest.mark.parametrize("theta", [0.6, -1.2])
def test_twist_rotates_by_theta_about_its_axis(name, axis, theta):
    run = Script(toy_raps())
    q0 = run.td["robot", "ee_quat"].numpy().astype(np.float64)
    q1 = run(name, theta)["robot", "ee_quat"].numpy().astype(np.float64)
    assert abs(quat_angle_between(q0, q1) - abs(theta)) < np.deg2rad(3)
    rotvec = quat_to_rotation_vector(quat_multiply(q1, quat_conjugate(q0)))
    assert np.sign(rotvec[axis]) == np.sign(theta)
    assert abs(rotvec[axis]) > 0.95 * np.linalg.norm(rotvec)


def test_angled_forward_grasp_rotates_moves_and_closes():
    run = Script(toy_raps())
    start = ee(run.td)
    q0 = run.td["robot", "ee_quat"].numpy().astype(np.float64)
    out = run("angled_forward_grasp", 0.4, 0.05, 0.06, 1.0)
    np.testing.assert_allclose(ee(out) - start, [0.05, 0.06, 0.0], atol=0.01)
    assert abs(
        quat_angle_between(q0, out["robot", "ee_quat"].numpy().astype(np.float64)) - 0.4
    ) < np.deg2rad(3)
    assert out["robot", "gripper"].item() < 0.05


def test_top_z_grasp_descends_with_the_gripper_open_then_closes():
    env = toy_raps()
    run = Script(env)
    start = ee(run.td)
    out = run("top_z_grasp", 0.05, 1.0)
    assert ee(out)[2] - start[2] == pytest.approx(-0.05, abs=0.01)
    assert out["robot", "gripper"].item() < 0.05
