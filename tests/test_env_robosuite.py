"""RobosuiteRobotEnv on the real robosuite 1.5 simulator: specs, OSC position control, workspace,
seeding, other arms, pixels, instability."""

from __future__ import annotations

import functools
import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl._utils import logger as torchrl_logger  # noqa: E402
from torchrl.envs import ParallelEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

from torchrl_raps.envs.robosuite import (  # noqa: E402
    ROBOSUITE_ROBOTS,
    ROBOSUITE_TASKS,
    RobosuiteRobotEnv,
)

torch.set_num_threads(1)

pytest.importorskip("robosuite")


# ---------------------------------------------------------------------------- helpers

pytestmark = pytest.mark.slow  # a real suite simulator throughout


def p_action(env: RobosuiteRobotEnv, target, grip: float) -> np.ndarray:
    """A P-controller on the end-effector position with the env's declared gain (raw action)."""
    spec, state = env.robot_spec, env.robot_state()
    action = spec.position_gain * (np.asarray(target, float) - state.ee_pos) / spec.metres_per_unit
    return np.append(np.clip(action, -1.0, 1.0), grip)


def drive(env: RobosuiteRobotEnv, target, grip: float, steps: int):
    """P-control toward ``target`` for ``steps`` low-level steps; ee positions and last result."""
    positions, result = [], None
    for _ in range(steps):
        result = env.step_low_level(p_action(env, target, grip))
        positions.append(env.robot_state().ee_pos)
    return np.array(positions), result


def check_reach(env: RobosuiteRobotEnv, start, offset, steps: int = 60) -> None:
    """From ``start``, a 10 cm move converges within 1 cm in ``steps``, overshooting < 1 cm."""
    drive(env, start, -1.0, 40)
    start = env.robot_state().ee_pos
    target = start + np.asarray(offset)
    positions, _ = drive(env, target, -1.0, steps)
    errors = np.linalg.norm(positions - target, axis=1)
    direction = np.asarray(offset) / np.linalg.norm(offset)
    overshoot = ((positions - target) @ direction).max()
    assert np.linalg.norm(positions[-1] - start) > 0.09, positions[-1] - start
    assert errors[-1] < 0.01, f"{env.robot}: still {errors[-1]:.4f} m off after {steps} steps"
    assert errors[:steps].min() < 0.01
    assert overshoot < 0.01, f"{env.robot}: overshoot {overshoot:.4f} m"


def project(env: RobosuiteRobotEnv, camera: str, point: np.ndarray, size: int) -> np.ndarray:
    """(row, column) where a world point lands in an upright ``size`` x ``size`` image."""
    model, data = env.model, env.data
    cam = model.camera(camera).id
    local = data.cam_xmat[cam].reshape(3, 3).T @ (
        point - data.cam_xpos[cam]
    )  # camera looks along -z
    focal = 0.5 * size / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    return np.array(
        [size / 2 - focal * local[1] / -local[2], size / 2 + focal * local[0] / -local[2]]
    )


@pytest.fixture(scope="module")
def lift():
    env = RobosuiteRobotEnv("Lift", seed=0, camera="agentview")  # the pixel test projects on it
    yield env
    env.close()


@pytest.fixture(scope="module")
def door():
    env = RobosuiteRobotEnv("door", seed=0)
    yield env
    env.close()


# ---------------------------------------------------------------------------- specs
def test_check_env_specs_lift(lift):
    check_env_specs(lift, seed=0)
    td = lift.reset()
    assert td["observation"].dtype == torch.float32
    # arm-agnostic: end effector (3), gripper opening (1), Lift object-state (10)
    assert td["observation"].shape == (14,)
    state = lift.robot_state()
    torch.testing.assert_close(td["observation"][:3], torch.as_tensor(state.ee_pos).float())
    assert float(td["observation"][3]) == pytest.approx(state.gripper, abs=1e-6)
    # the cube's position is robosuite's object-state's first entry
    np.testing.assert_allclose(td["observation"][4:7].numpy(), lift.object_pos, atol=1e-5)
    assert lift.action_spec.shape == (4,) and not lift.robot_spec.has_rotation
    assert lift.robot_spec.metres_per_unit == 0.05 and lift.control_freq == 40
    assert lift.task == "Lift" and lift.robot == "Panda"


@pytest.mark.slow  # builds two more robosuite models
def test_the_default_observation_is_the_same_size_on_every_arm_and_robosuites_is_not():
    sizes = {}
    for robot in ("Panda", "UR5e"):
        for observation in ("arm_agnostic", "robosuite"):
            env = RobosuiteRobotEnv("Lift", robot=robot, seed=0, observation=observation)
            sizes[robot, observation] = env.reset()["observation"].shape[0]
            env.close()
    assert sizes["Panda", "arm_agnostic"] == sizes["UR5e", "arm_agnostic"] == 14
    # proprio-state: 7 vs 6 joints, 2 vs 6 gripper joints
    assert (sizes["Panda", "robosuite"], sizes["UR5e", "robosuite"]) == (60, 63)
    with pytest.raises(ValueError, match=r"valid observations: \['arm_agnostic', 'robosuite'\]"):
        RobosuiteRobotEnv("Lift", observation="joints")


def test_check_env_specs_door(door):
    check_env_specs(door, seed=0)
    assert door.task == "Door"
    assert door.robot_spec.metres_per_unit == 0.1 and door.control_freq == 20
    assert door.reset()["observation"].shape == door.observation_spec["observation"].shape


def test_check_env_specs_parallel():
    penv = ParallelEnv(2, functools.partial(RobosuiteRobotEnv, "Lift"))
    try:
        check_env_specs(penv, seed=0)
        td = penv.reset()
        assert td["robot", "ee_pos"].shape == (2, 3)
    finally:
        penv.close()


def test_tasks_and_robots_exported():
    assert ROBOSUITE_TASKS == ("Lift", "Door")
    assert "Panda" in ROBOSUITE_ROBOTS and "Sawyer" in ROBOSUITE_ROBOTS


# ---------------------------------------------------------------------------- robot state
def test_robot_state_agrees_with_robosuite_observation(lift):
    lift.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        lift.step_low_level(rng.uniform(-1, 1, 4))
        obs = lift.robosuite_env._get_observations(force_update=True)
        state = lift.robot_state()
        np.testing.assert_allclose(state.ee_pos, obs["robot0_eef_pos"], atol=1e-9)
        x, y, z, w = obs["robot0_eef_quat_site"]  # robosuite is xyzw; ours is wxyz
        assert abs(abs(np.dot(state.ee_quat, [w, x, y, z])) - 1.0) < 1e-6
        assert 0.0 <= state.gripper <= 1.0


def test_gripper_opening_spans_zero_to_one(lift):
    lift.reset()
    assert 0.3 < lift.robot_state().gripper < 0.7  # robosuite starts the Panda half open
    for grip, low, high in ((1.0, 0.0, 0.05), (-1.0, 0.95, 1.0)):
        for _ in range(30):
            lift.step_low_level(np.array([0.0, 0.0, 0.0, grip]))
        assert low <= lift.robot_state().gripper <= high, (grip, lift.robot_state().gripper)


def test_fast_step_matches_robosuite_step(lift):
    """``step_low_level`` steps the physics exactly as robosuite's own ``env.step`` would."""
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 4))
    trajectories = []
    for use_robosuite_step in (False, True):
        lift.set_seed(5)
        lift.reset()
        qpos = []
        for action in actions:
            if use_robosuite_step:
                lift.robosuite_env.step(lift._workspace_action(action))
            else:
                lift.step_low_level(action)
            qpos.append(lift.data.qpos.copy())
        trajectories.append(np.array(qpos))
    np.testing.assert_array_equal(trajectories[0], trajectories[1])


# ---------------------------------------------------------------------------- control
def test_p_control_moves_ee_10cm_lift(lift):
    lift.reset()
    check_reach(lift, [0.1, 0.0, 0.95], [0.0, 0.0, -0.1])


def test_p_control_moves_ee_10cm_door(door):
    door.reset()
    start = door.robot_state().ee_pos  # inside the Door box; the door handle is at y = -0.25
    check_reach(door, start, [0.0, 0.1, 0.0])


def test_scripted_raw_actions_solve_lift(lift):
    lift.set_seed(0)
    td = lift.reset()
    cube = lift.object_pos  # read only here, by the test script: the env never hands it to a policy
    plan = [
        (cube + [0, 0, 0.08], -1.0, 40),
        (cube, -1.0, 30),
        (cube, 1.0, 15),
        (cube + [0, 0, 0.15], 1.0, 40),
    ]
    successes, rewards = [], []
    for target, grip, steps in plan:
        for _ in range(steps):
            td["action"] = torch.as_tensor(p_action(lift, target, grip), dtype=torch.float32)
            td = lift.step(td)
            successes.append(td["next", "success"].item())
            rewards.append(td["next", "reward"].item())
            td = step_mdp(td)
    assert successes[-1], f"cube at {lift.object_pos}, ee at {lift.robot_state().ee_pos}"
    assert rewards[-1] == 1.0 and not any(successes[:40])
    assert lift.robot_state().gripper < 0.9  # the gripper holds the cube


def test_workspace_limits_hold(lift):
    low, high = lift.workspace
    lift.reset()
    start = lift.robot_state().ee_pos
    assert start[0] < low[0] and start[2] > high[2]  # robosuite's Lift starts outside the box
    drive(lift, start + [-0.5, 0.0, 0.5], -1.0, 30)  # pushing further out pulls it in
    ee = lift.robot_state().ee_pos
    assert np.all(ee > low - 0.005) and np.all(ee < high + 0.005), (start, ee)
    drive(lift, [0.15, 0.0, 0.95], -1.0, 40)
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1), (2, 1)):  # (-z: the table is above 0.6)
        push = np.zeros(4)
        push[axis] = sign
        push[3] = -1.0
        for _ in range(80):
            lift.step_low_level(push)
            ee = lift.robot_state().ee_pos
            # the target is clipped to the box; a full-speed sweep overshoots a face by up to
            # ~1.6 cm for a few steps (robosuite's OSC holds no uncommanded axis, and brakes
            # late), then comes back
            assert np.all(ee > low - 0.02) and np.all(ee < high + 0.02), (axis, sign, ee)
        bound = high[axis] if sign > 0 else low[axis]
        # it did go (nearly) all the way: x = 0.3 is at the edge of the Panda's reach there
        assert abs(ee[axis] - bound) < 0.02, (axis, sign, ee)


def test_other_arm_constructs_and_moves():
    env = RobosuiteRobotEnv("lift", robot="ur5e", seed=0)
    try:
        assert env.robot == "UR5e"
        td = env.reset()
        assert td["observation"].shape == env.observation_spec["observation"].shape
        check_reach(env, [0.05, 0.0, 0.95], [0.1, 0.0, 0.0])
        for grip, low, high in ((1.0, 0.0, 0.05), (-1.0, 0.95, 1.0)):
            for _ in range(40):
                env.step_low_level(np.array([0.0, 0.0, 0.0, grip]))
            assert low <= env.robot_state().gripper <= high, (grip, env.robot_state().gripper)
    finally:
        env.close()


@pytest.mark.slow  # one robosuite model (and gripper calibration) per arm
@pytest.mark.parametrize("robot", ROBOSUITE_ROBOTS)
def test_every_arm_builds_reads_the_same_observation_and_closes_its_gripper_on_plus_one(robot):
    # Jaco included: robosuite ramps its three fingers 20x slower than the others (the adapter
    # ramps them as fast); whether +1 physically closes is tests/test_raps_suites.py's lift per arm
    env = RobosuiteRobotEnv("Lift", robot=robot, seed=0)
    try:
        assert env.reset()["observation"].shape == (14,)
        # closed within 1 s at 40 Hz; open within 2 s (Jaco's fingers open slower: 0.72 at 1 s)
        for grip, steps, low, high in ((1.0, 40, 0.0, 0.1), (-1.0, 80, 0.9, 1.0)):
            for _ in range(steps):
                env.step_low_level(np.array([0.0, 0.0, 0.0, grip]))
            assert low <= env.robot_state().gripper <= high, (grip, env.robot_state().gripper)
    finally:
        env.close()


# ---------------------------------------------------------------------------- resets and seeds
def test_soft_reset_is_seeded(lift):
    # (how fast a soft reset is belongs to benchmarks/throughput.py, not to a timed test)
    lift.set_seed(3)
    lift.reset()
    cube, ee = lift.object_pos, lift.robot_state().ee_pos
    lift.step_low_level(np.array([1.0, 1.0, -1.0, 1.0]))
    lift.set_seed(3)
    lift.reset()
    np.testing.assert_array_equal(lift.object_pos, cube)
    np.testing.assert_array_equal(lift.robot_state().ee_pos, ee)
    assert lift.episode_steps == 0
    lift.set_seed(4)
    lift.reset()
    assert np.abs(lift.object_pos - cube).max() > 1e-4


# ---------------------------------------------------------------------------- pixels
def test_pixels_upright_non_black_and_change_with_the_arm(lift):
    lift.set_seed(0)
    lift.reset()
    rendered = lift.frames_rendered
    lift.step(TensorDict({"action": torch.zeros(4)}, []))
    assert lift.frames_rendered == rendered  # stepping never renders
    # put the red cube near a table corner (a test-only edit of the state) and find it in the image
    qpos = lift.robosuite_env.sim.model.get_joint_qpos_addr(lift.robosuite_env.cube.joints[0])[0]
    lift.data.qpos[qpos : qpos + 3] = [0.2, 0.2, 0.83]
    lift._mj.mj_forward(lift.model, lift.data)
    frame = lift.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.mean() > 40 and frame.std() > 10
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    red = (r > 100) & (r > g + 60) & (r > b + 60)  # the cube's red wood
    assert red.sum() >= 2
    found = np.argwhere(red).mean(axis=0)
    expected = project(lift, "agentview", lift.object_pos, 64)
    assert np.abs(found - expected).max() < 4, (found, expected)  # upright, not mirrored
    assert abs(expected[0] - 32) > 8 and abs(expected[1] - 32) > 8  # a flip would be far off
    drive(lift, lift.robot_state().ee_pos + [0.1, 0.0, -0.1], -1.0, 30)
    moved = lift.render()
    assert np.abs(moved.astype(int) - frame).mean() > 1.0


# ---------------------------------------------------------------------------- errors
def test_unknown_task_names_valid_ones():
    with pytest.raises(ValueError, match=r"valid tasks: \['Lift', 'Door'\]"):
        RobosuiteRobotEnv("Stack")


def test_unknown_robot_names_valid_ones():
    with pytest.raises(ValueError, match=r"valid robots: .*'Panda'.*'UR5e'"):
        RobosuiteRobotEnv("Lift", robot="R2D2")
    with pytest.raises(ValueError, match="Baxter"):  # bimanual: listed as registered, not supported
        RobosuiteRobotEnv("Lift", robot="Baxter")


def test_forced_instability_truncates_and_next_reset_works(lift):
    td = lift.reset()
    lift.data.qvel[:] = 1e12  # MuJoCo flags BADQVEL and resets its data
    records = _Records()
    torchrl_logger.addHandler(records)
    try:
        td["action"] = torch.zeros(4)
        out = lift.step(td)["next"]
    finally:
        torchrl_logger.removeHandler(records)
    assert out["truncated"].item() and out["done"].item() and not out["terminated"].item()
    assert out["reward"].item() == 0.0
    assert any("unstable" in m and "BADQVEL" in m for m in records.messages), records.messages
    td = lift.reset()
    assert torch.isfinite(td["robot", "ee_pos"]).all()
    assert lift._sim_instability() is None
    result = lift.step_low_level(np.zeros(4))
    assert not result.truncated and not result.done


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())
