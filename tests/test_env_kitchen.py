"""KitchenRobotEnv on the real FrankaKitchen MuJoCo model: specs, 6-DoF control, tasks, pixels."""

from __future__ import annotations

import functools
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from torchrl._utils import logger as torchrl_logger  # noqa: E402
from torchrl.envs import ParallelEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_raps.envs.kitchen import KITCHEN_TASKS, KitchenRobotEnv  # noqa: E402

torch.set_num_threads(1)

MICROWAVE_QPOS = 22  # qpos index of the microwave door hinge


# ---------------------------------------------------------------------------- helpers

pytestmark = pytest.mark.slow  # a real suite simulator throughout


def quat_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """World-frame rotation vector taking ``current`` to ``target`` (both wxyz)."""
    conj = np.empty(4)
    mujoco.mju_negQuat(conj, current)
    delta = np.empty(4)
    mujoco.mju_mulQuat(delta, target, conj)
    rotvec = np.empty(3)
    mujoco.mju_quat2Vel(rotvec, delta, 1.0)
    return rotvec


def turned(quat: np.ndarray, axis, angle: float) -> np.ndarray:
    """``quat`` turned by ``angle`` about a world axis."""
    delta = np.empty(4)
    mujoco.mju_axisAngle2Quat(delta, np.asarray(axis, float), angle)
    out = np.empty(4)
    mujoco.mju_mulQuat(out, delta, quat)
    return out


def p_action(env: KitchenRobotEnv, pos, quat, grip: float) -> np.ndarray:
    """The raw action of a P-controller on the end-effector pose, with the env's declared gains."""
    spec, state = env.robot_spec, env.robot_state()
    action = np.zeros(7)
    action[:3] = spec.position_gain * (np.asarray(pos) - state.ee_pos) / spec.metres_per_unit
    action[3:6] = spec.rotation_gain * quat_error(quat, state.ee_quat) / spec.radians_per_unit
    action[6] = grip
    return np.clip(action, -1.0, 1.0)


def drive(env, pos, quat, grip, steps, tol=None):
    """P-control to a pose for ``steps`` low-level steps (or until within ``tol`` metres)."""
    rewards, result = [], None
    for _ in range(steps):
        result = env.step_low_level(p_action(env, pos, quat, grip))
        rewards.append(result.reward)
        if tol is not None and np.linalg.norm(env.robot_state().ee_pos - pos) < tol:
            break
    return result, rewards


@pytest.fixture(scope="module")
def env():
    env = KitchenRobotEnv("microwave")
    yield env
    env.close()


@pytest.fixture(scope="module")
def multitask_env():
    env = KitchenRobotEnv("multitask-1")
    yield env
    env.close()


# ---------------------------------------------------------------------------- construction, specs
def test_unknown_task_lists_valid_names():
    with pytest.raises(ValueError, match="valid tasks:.*microwave.*multitask-2"):
        KitchenRobotEnv("open-the-fridge")


def test_tasks_table():
    assert set(KITCHEN_TASKS) == {
        "microwave",
        "kettle",
        "light-switch",
        "slide-cabinet",
        "hinge-cabinet",
        "top-left-burner",
        "bottom-left-burner",
        "multitask-1",
        "multitask-2",
    }
    assert KITCHEN_TASKS["multitask-1"] == ("microwave", "kettle", "light switch", "top burner")
    assert KITCHEN_TASKS["multitask-2"] == (
        "hinge cabinet",
        "slide cabinet",
        "bottom burner",
        "light switch",
    )


def test_check_env_specs_single_task(env):
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["observation"].shape == (39,) and td["observation"].dtype == torch.float32
    assert env.action_spec.shape == (7,) and env.robot_spec.has_rotation


def test_check_env_specs_multitask(multitask_env):
    check_env_specs(multitask_env, seed=0)


def test_check_env_specs_parallel():
    penv = ParallelEnv(2, functools.partial(KitchenRobotEnv, "multitask-2"))
    try:
        check_env_specs(penv, seed=0)
    finally:
        penv.close()


def test_ee_pose_keys_match_the_site(env):
    td = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        td = env.step(td.set("action", torch.as_tensor(rng.uniform(-1, 1, 7), dtype=torch.float32)))
        td = td["next"]
    site = env.model.site("end_effector").id
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, env.data.site_xmat[site])
    np.testing.assert_allclose(td["robot", "ee_pos"].numpy(), env.data.site_xpos[site], atol=1e-5)
    got = td["robot", "ee_quat"].numpy()
    assert min(np.abs(got - quat).max(), np.abs(got + quat).max()) < 1e-5
    assert abs(np.linalg.norm(got) - 1.0) < 1e-5


# ---------------------------------------------------------------------------- 6-DoF control
@pytest.mark.parametrize("direction", [[1, 0, 0], [0, -1, 0], [0, 0, 1], [-1, 1, -1]])
def test_position_control_moves_10cm(env, direction):
    env.reset()
    start = env.robot_state()
    offset = 0.1 * np.asarray(direction, float) / np.linalg.norm(direction)
    target = start.ee_pos + offset
    errors = []
    for _ in range(25):
        env.step_low_level(p_action(env, target, start.ee_quat, -1.0))
        errors.append(np.linalg.norm(env.robot_state().ee_pos - target))
    assert errors[-1] < 0.01, errors
    first = int(np.argmax(np.array(errors) < 0.01))
    assert first <= 10, errors  # about 5 steps of 2 cm at full speed
    # no big overshoot: progress along the move never passes the target by more than 1 cm
    assert max(errors[first:]) < 0.01, errors


@pytest.mark.parametrize("axis", [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
def test_rotation_command_turns_30_degrees(env, axis):
    env.reset()
    start = env.robot_state()
    target = turned(start.ee_quat, axis, np.radians(30))
    errors = []
    for _ in range(30):
        env.step_low_level(p_action(env, start.ee_pos, target, -1.0))
        errors.append(np.degrees(np.linalg.norm(quat_error(target, env.robot_state().ee_quat))))
    assert errors[-1] < 3.0, errors
    first = int(np.argmax(np.array(errors) < 3.0))
    assert max(errors[first:]) < 4.0, errors
    assert np.linalg.norm(env.robot_state().ee_pos - start.ee_pos) < 0.01


def test_zero_action_holds_the_pose(env):
    env.reset()
    start = env.robot_state()
    for _ in range(50):
        env.step_low_level(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    assert np.linalg.norm(env.robot_state().ee_pos - start.ee_pos) < 1e-3


def test_fingers_close_and_open(env):
    env.reset()
    assert env.robot_state().gripper > 0.9
    for _ in range(15):
        env.step_low_level(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    assert env.robot_state().gripper < 0.05
    for _ in range(15):
        env.step_low_level(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    assert env.robot_state().gripper > 0.95


# ---------------------------------------------------------------------------- tasks and rewards
def test_scripted_raw_actions_open_the_microwave(env):
    """Grasp the microwave handle from the front and pull it along the door's arc."""
    env.reset()
    model, data = env.model, env.data
    handle = data.site_xpos[model.site("microhandle_site").id].copy()  # the test may read objects
    door = model.body("microdoorroot").id
    hinge, door_inward = data.xpos[door].copy(), data.xmat[door].reshape(3, 3)[:, 1].copy()
    start = env.robot_state()
    approach = data.site_xmat[model.site("end_effector").id].reshape(3, 3)[:, 2]
    grasp = handle - 0.02 * approach  # the bar sits between the finger pads
    drive(env, grasp - 0.12 * door_inward, start.ee_quat, -1.0, 40, tol=0.005)
    drive(env, grasp, start.ee_quat, -1.0, 30, tol=0.003)
    drive(env, env.robot_state().ee_pos, start.ee_quat, 1.0, 15)
    assert 0.2 < env.robot_state().gripper < 0.8  # closed on the 4 cm bar
    radius = grasp - hinge
    rewards, success = [], False
    for angle in np.linspace(0.0, -0.9, 19)[1:]:
        c, s = np.cos(angle), np.sin(angle)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        waypoint = hinge + turn @ radius  # the grasp point carried around the hinge
        result, step_rewards = drive(env, waypoint, turned(start.ee_quat, [0, 0, 1], angle), 1.0, 8)
        rewards += step_rewards
        success = success or result.success
    assert data.qpos[MICROWAVE_QPOS] < -0.45
    assert success and env.element_distance("microwave") < 0.3
    assert sum(rewards) > 0 and set(rewards) <= {0.0, 1.0}


def test_single_task_reward_and_termination():
    env = KitchenRobotEnv("microwave", terminate_on_success=True, max_episode_steps=50)
    try:
        td = env.reset()
        assert not td["success"].item()
        env.data.qpos[MICROWAVE_QPOS] = -0.75  # the goal
        mujoco.mj_forward(env.model, env.data)
        td = env.rand_step(td)["next"]
        assert td["reward"].item() == 1.0 and td["success"].item()
        assert td["terminated"].item() and td["done"].item()
    finally:
        env.close()


def test_multitask_rewards_each_subtask_once(multitask_env):
    env = multitask_env
    for _ in range(2):  # the second episode checks that reset clears the completed set
        env.reset()
        assert env.completed_subtasks == frozenset()
        env.data.qpos[MICROWAVE_QPOS] = -0.75
        mujoco.mj_forward(env.model, env.data)
        still = np.array([0, 0, 0, 0, 0, 0, -1.0])
        results = [env.step_low_level(still) for _ in range(3)]
        assert [r.reward for r in results] == [1.0, 0.0, 0.0]
        assert env.completed_subtasks == {"microwave"}
        assert not any(r.success for r in results)  # three subtasks are still to do


def test_multitask_success_when_every_element_is_done():
    env = KitchenRobotEnv("multitask-2")
    try:
        env.reset()
        from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
            OBS_ELEMENT_GOALS,
            OBS_ELEMENT_INDICES,
        )

        for element in env.task_elements:
            env.data.qpos[OBS_ELEMENT_INDICES[element]] = OBS_ELEMENT_GOALS[element]
        mujoco.mj_forward(env.model, env.data)
        result = env.step_low_level(np.zeros(7))
        assert result.success and result.reward == 4.0
        assert env.step_low_level(np.zeros(7)).reward == 0.0
    finally:
        env.close()


# ---------------------------------------------------------------------------- pixels
def _color_body(env, body_name: str, rgba) -> None:
    """Paint a body and all its descendants one flat colour (a marker for the upright check)."""
    model, root = env.model, env.model.body(body_name).id

    def under_root(body: int) -> bool:
        while body != 0:
            if body == root:
                return True
            body = model.body_parentid[body]
        return False

    for geom in range(model.ngeom):
        if under_root(model.geom_bodyid[geom]):
            model.geom_matid[geom] = -1
            model.geom_rgba[geom] = rgba


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    assert rows.size > 10, "marker not visible"
    return np.array([rows.mean(), cols.mean()])


def test_frames_are_upright_and_follow_the_arm():
    env = KitchenRobotEnv("microwave", image_size=96)
    try:
        env.reset()
        frame = env.render()
        assert frame.shape == (96, 96, 3) and frame.dtype == np.uint8 and frame.mean() > 30
        # paint the microwave red (low, left) and the slide cabinet green (high, right)
        _color_body(env, "microwave", [1, 0, 0, 1])
        _color_body(env, "slidecabinet", [0, 1, 0, 1])
        marked = env.render().astype(int)
        red = (marked[..., 0] > 150) & (marked[..., 1] < 60) & (marked[..., 2] < 60)
        green = (marked[..., 1] > 150) & (marked[..., 0] < 60) & (marked[..., 2] < 60)
        red_at, green_at = _centroid(red), _centroid(green)
        assert green_at[0] < red_at[0], (green_at, red_at)  # the wall cabinet is above
        assert green_at[1] > red_at[1], (green_at, red_at)  # and right of the microwave
        before = env.render()
        start = env.robot_state()
        drive(env, start.ee_pos + np.array([0.15, 0.0, 0.15]), start.ee_quat, -1.0, 20)
        after = env.render()
        assert np.abs(after.astype(int) - before.astype(int)).sum(-1).astype(bool).mean() > 0.01
        assert env.frames_rendered == 4
    finally:
        env.close()


def test_new_env_renders_after_another_is_closed():
    first = KitchenRobotEnv("kettle")
    first.reset()
    assert first.render().mean() > 30
    first.close()
    second = KitchenRobotEnv("kettle")
    try:
        second.reset()
        frame = second.render()
        assert frame.mean() > 30 and frame.std() > 10
    finally:
        second.close()


# ---------------------------------------------------------------------------- instability
class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def test_instability_truncates_with_a_warning_and_reset_recovers(env):
    td = env.reset()
    env.data.qvel[3] = np.nan
    records = _Records()
    torchrl_logger.addHandler(records)
    try:
        out = env.rand_step(td)["next"]
    finally:
        torchrl_logger.removeHandler(records)
    assert out["truncated"].item() and out["done"].item() and not out["terminated"].item()
    assert out["reward"].item() == 0.0
    assert any("unstable" in m and "BADQVEL" in m for m in records.messages), records.messages
    td = env.reset()
    assert np.isfinite(td["robot", "ee_pos"].numpy()).all()
    result = env.step_low_level(np.zeros(7))
    assert not result.truncated and not result.done
    assert np.linalg.norm(env.robot_state().ee_pos - td["robot", "ee_pos"].numpy()) < 0.01


def test_reset_is_deterministic_and_seedable():
    env = KitchenRobotEnv("kettle", seed=3)
    try:
        first = env.reset()["observation"]
        env.step_low_level(np.ones(7))
        env.set_seed(5)
        second = env.reset()["observation"]
        torch.testing.assert_close(first, second)
    finally:
        env.close()
