"""MetaworldRobotEnv on the real Metaworld 3.x simulator: specs, robot state, physics, seeding,
pixels.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs, step_mdp

pytest.importorskip("metaworld")

from torchrl_raps.envs.metaworld import METAWORLD_TASKS, MetaworldRobotEnv, _first_mt1_task  # noqa: E402

pytestmark = pytest.mark.slow  # a real suite simulator throughout


@pytest.fixture
def drawer_close():
    env = MetaworldRobotEnv("drawer-close", seed=0)
    yield env
    env.close()


def _p_step(env, target: np.ndarray, grip: float = -1.0):
    """One raw action of a P-controller on ee_pos with the env's declared gain."""
    spec = env.robot_spec
    error = target - env.robot_state().ee_pos
    action = np.append(np.clip(spec.position_gain * error / spec.metres_per_unit, -1, 1), grip)
    return env.step_low_level(action)


def test_check_env_specs(drawer_close):
    check_env_specs(drawer_close)
    assert drawer_close.action_spec.shape == (4,)
    assert drawer_close.observation_spec["observation"].shape == (39,)
    assert not drawer_close.robot_spec.has_rotation
    assert drawer_close.robot_spec.metres_per_unit == drawer_close.sim.action_scale


def test_parallel_env_passes_check_env_specs():
    env = ParallelEnv(2, lambda: MetaworldRobotEnv("drawer-close-v3", seed=0))
    try:
        check_env_specs(env)
        env.set_seed(5)  # one configuration per worker seed
        td = env.reset()
        assert td["observation"].shape == (2, 39)
        assert td["robot", "ee_pos"].shape == (2, 3)
        assert not torch.allclose(td["observation"][0, -3:], td["observation"][1, -3:])
    finally:
        env.close()


def test_task_names_with_and_without_suffix():
    assert len(METAWORLD_TASKS) == 50 and len(set(METAWORLD_TASKS)) == 50
    assert "drawer-open" in METAWORLD_TASKS
    env = MetaworldRobotEnv("drawer-open-v3", seed=0)
    assert env.task == "drawer-open" and env.env_name == "drawer-open-v3"
    env.close()


def test_unknown_task_raises_with_valid_names():
    with pytest.raises(
        ValueError, match="unknown Metaworld task 'drawer-opn'.*drawer-open.*window-close"
    ):
        MetaworldRobotEnv("drawer-opn")
    with pytest.raises(ValueError, match="unknown Metaworld camera"):
        MetaworldRobotEnv("reach", camera="nope")


def test_ee_pos_is_metaworlds_hand_position(drawer_close):
    env = drawer_close
    td = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        td = step_mdp(
            env.step(td.set("action", torch.as_tensor(rng.uniform(-1, 1, 4), dtype=torch.float32)))
        )
    ee = td["robot", "ee_pos"].double().numpy()
    np.testing.assert_allclose(ee, env.sim.get_endeff_pos(), atol=1e-6)
    np.testing.assert_allclose(ee, td["observation"][:3].double().numpy(), atol=1e-6)
    # the fingertip centre hangs 4.5 cm below the hand
    np.testing.assert_allclose(env.tcp_center - ee, [0.0, 0.0, -0.045], atol=0.006)
    # Metaworld forces the mocap quaternion to [1, 0, 1, 0] (wxyz): the hand follows it
    quat = td["robot", "ee_quat"].double().numpy()
    assert abs(np.dot(quat, [2**-0.5, 0.0, 2**-0.5, 0.0])) > 0.99
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-5)


def test_gripper_opening_closes_and_opens(drawer_close):
    env = drawer_close
    td = env.reset()
    assert td["robot", "gripper"].item() == pytest.approx(1.0, abs=0.02)
    hold = env.robot_state().ee_pos
    for _ in range(30):
        _p_step(env, hold, grip=1.0)
    assert env.robot_state().gripper < 0.05
    for _ in range(30):
        _p_step(env, hold, grip=-1.0)
    assert env.robot_state().gripper > 0.95


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)])
def test_p_control_moves_the_hand_ten_centimetres(direction):
    env = MetaworldRobotEnv("reach", seed=0)
    env.reset()
    unit = np.asarray(direction)
    start = env.robot_state().ee_pos
    target = start + 0.1 * unit
    reached, overshoot = None, 0.0
    for step in range(1, 51):
        _p_step(env, target)
        ee = env.robot_state().ee_pos
        overshoot = max(overshoot, float(np.dot(ee - target, unit)))
        if reached is None and np.linalg.norm(ee - target) < 0.01:
            reached = step
    assert reached is not None and reached <= 50
    assert overshoot < 0.01
    assert np.linalg.norm(env.robot_state().ee_pos - target) < 0.005
    env.close()


def test_scripted_raw_actions_close_the_drawer(drawer_close):
    env = drawer_close
    td = env.reset()
    handle = (
        td["observation"][4:7].double().numpy()
    )  # the test may read the object; primitives never do

    def go(td, target, steps):
        spec = env.robot_spec
        success = False
        for _ in range(steps):
            error = target - td["robot", "ee_pos"].double().numpy()
            delta = np.clip(spec.position_gain * error / spec.metres_per_unit, -1, 1)
            out = env.step(td.set("action", torch.tensor([*delta, 1.0], dtype=torch.float32)))[
                "next"
            ]
            assert out["reward"].item() == float(out["success"].item())  # sparse success reward
            success |= bool(out["success"])
            td = out
        return td, success

    td, success = go(td, handle + np.array([0.0, -0.05, 0.045]), 40)  # in front of the handle
    assert not success
    td, success = go(td, handle + np.array([0.0, 0.2, 0.045]), 60)  # push it in
    assert success and bool(td["success"])


def test_seed_fixes_the_task_configuration():
    a, b, c = (MetaworldRobotEnv("pick-place", seed=s) for s in (3, 3, 4))
    obs_a, obs_b, obs_c = (env.reset()["observation"] for env in (a, b, c))
    torch.testing.assert_close(obs_a, obs_b)
    assert not torch.allclose(obs_a[4:], obs_c[4:])  # object / goal differ
    torch.testing.assert_close(a.reset()["observation"], obs_a)  # fixed across resets
    a.set_seed(4)
    torch.testing.assert_close(a.reset()["observation"], obs_c)
    # the configuration is exactly MT1(task, seed).train_tasks[0]
    import metaworld

    ref = pickle.loads(metaworld.MT1("pick-place-v3", seed=4).train_tasks[0].data)
    mine = pickle.loads(_first_mt1_task(b.sim, "pick-place-v3", 4).data)
    assert ref.keys() == mine.keys()
    np.testing.assert_array_equal(ref.pop("rand_vec"), mine.pop("rand_vec"))
    assert ref == mine
    for env in (a, b, c):
        env.close()


def test_all_fifty_tasks_construct_and_reset():
    for task in METAWORLD_TASKS:
        env = MetaworldRobotEnv(task, seed=0)
        td = env.reset()
        assert td["observation"].shape == (39,) and torch.isfinite(td["observation"]).all(), task
        assert td["robot", "gripper"].item() > 0.9, task
        result = env.step_low_level(np.array([0.0, 0.0, 0.0, -1.0]))
        assert not result.truncated, task
        env.close()


def test_images_are_upright_and_follow_the_arm():
    # the stock corner camera, whose raw image is upside down and mirrored (the authors' free
    # camera, the default, renders upright: tests/test_fidelity_second_pass.py)
    env = MetaworldRobotEnv("drawer-close", seed=0, camera="corner")
    env.reset()
    first = env.render()
    assert first.shape == (64, 64, 3) and first.dtype == np.uint8
    assert first.mean() > 20  # not black
    # upright: the table fills the bottom rows, the (skybox-off) background the top ones
    assert first[-12:].mean() > first[:12].mean() + 30
    hold = env.robot_state().ee_pos + np.array([0.0, 0.0, 0.15])
    for _ in range(40):
        _p_step(env, hold)
    moved = env.render()
    assert np.abs(moved.astype(int) - first.astype(int)).mean() > 1.0
    assert env.frames_rendered == 2
    env.close()


def test_instability_truncates_with_a_warning_and_reset_recovers(
    drawer_close, monkeypatch, tmp_path
):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    warnings = []
    from torchrl_raps.envs import robot_env

    monkeypatch.setattr(
        robot_env.torchrl_logger, "warning", lambda msg, *a, **k: warnings.append(msg)
    )
    env = drawer_close
    start = env.reset()
    env.data.qvel[:] = np.nan
    td = env.step(start.set("action", torch.zeros(4)))["next"]
    assert td["truncated"].item() and td["done"].item() and not td["terminated"].item()
    assert not td["success"].item()  # MuJoCo's own reset of the data looks like a closed drawer
    assert len(warnings) == 1 and "BADQVEL" in warnings[0]
    again = env.reset()
    torch.testing.assert_close(again["observation"], start["observation"])
    td = env.step(again.set("action", torch.zeros(4)))["next"]
    assert not td["truncated"].item() and torch.isfinite(td["observation"]).all()
    assert len(warnings) == 1


def test_the_warning_check_reads_the_data_the_env_has_now(drawer_close):
    import mujoco

    env = drawer_close
    env.reset()
    assert env._sim_instability() is None
    original, replacement = env.data, mujoco.MjData(env.model)
    replacement.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number = 1
    env.data = replacement  # a suite that replaces its MjData: its counters, not the old ones
    try:
        assert "mjWARN_BADQACC" in env._sim_instability()
    finally:
        env.data = original
    assert env._sim_instability() is None
    restored = pickle.loads(pickle.dumps(env._warning_counters))
    assert restored.data is None and restored.number is None  # never a stale view
