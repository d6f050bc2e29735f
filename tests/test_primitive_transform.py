"""PrimitiveTransform: closed loop, stop at done, rewards, layouts, renders, TorchRL composition."""

from __future__ import annotations

import functools
import logging
from contextlib import contextmanager

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import (
    Compose,
    ParallelEnv,
    RenameTransform,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.utils import check_env_specs, step_mdp
from torchrl.record import PixelRenderTransform

from torchrl_raps.contract import RobotSpec
from torchrl_raps.envs import ToyRobotEnv, make_env, primitive_transform_of
from torchrl_raps.primitives import full_library
from torchrl_raps.transforms import PrimitiveTransform, Stall

from _helpers import Script, ee, toy_raps


def _toy():
    return ToyRobotEnv("lift")


def _toy_raps(**kwargs):
    return TransformedEnv(
        ToyRobotEnv("lift"), PrimitiveTransform(full_library(), tolerance=0.005, **kwargs)
    )


# ---------------------------------------------------------------- the closed loop
def test_one_outer_step_runs_the_primitive_horizon():
    run = Script(toy_raps())
    out = run("lift", 0.1)
    lib = run.library
    # H_k is simulated seconds; the toy's low-level step is 10 physics steps of 2 ms
    period = run.env.base_env.robot_spec.control_period
    assert period == pytest.approx(0.02)
    steps = lib.primitive("lift").steps(period)
    assert steps == round(lib.primitive("lift").horizon / 0.02) == 100
    assert out["low_level_steps"].item() == steps
    assert out["primitive"].item() == lib.index("lift")
    assert run.env.base_env.episode_steps == steps


def test_done_mid_primitive_stops_the_loop_at_that_step():
    env = toy_raps(robot_kwargs={"max_episode_steps": 130})
    run = Script(env)
    first = run("lift", 0.05)  # 100 steps
    assert first["low_level_steps"].item() == 100 and not first["done"].item()
    second = run("drop", 0.05)
    assert second["low_level_steps"].item() == 30
    assert second["truncated"].item() and second["done"].item()
    assert env.base_env.episode_steps == 130  # never stepped past the done


def test_terminal_success_stops_the_loop_and_is_reported():
    env = toy_raps("reach", robot_kwargs={"terminate_on_success": True})
    run = Script(env)
    goal, hand = env.base_env.goal_pos, ee(run.td)
    out = run("go_to_pose", *(goal - hand))
    assert out["terminated"].item() and out["success"].item()
    assert out["low_level_steps"].item() < 100
    assert np.linalg.norm(ee(out) - goal) < 0.02


@pytest.mark.parametrize("mode, expected", [("sum", None), ("any", 1.0), ("last", 1.0)])
def test_reward_modes_aggregate_the_low_level_rewards(mode, expected):
    env = toy_raps("reach", reward=mode)
    run = Script(env)
    goal, hand = env.base_env.goal_pos, ee(run.td)
    out = run("go_to_pose", *(goal - hand))
    steps = out["low_level_steps"].item()
    reward = out["reward"].item()
    if mode == "sum":
        # every step within 2 cm of the goal paid 1: more than one, fewer than all
        assert 1 < reward < steps and reward == int(reward)
    else:
        assert reward == expected
    away = run("lift", 0.1)  # leaves the goal within a few steps
    if mode == "last":
        assert away["reward"].item() == 0.0
    elif mode == "sum":
        assert 0 < away["reward"].item() < 10


def test_reward_any_keeps_success_reached_mid_primitive():
    env = toy_raps("reach", reward="any")
    run = Script(env)
    goal, hand = env.base_env.goal_pos, ee(run.td)
    # pass through the goal and beyond: only mid-primitive steps succeed
    overshoot = (goal - hand) * 2.0
    out = run("go_to_pose", *overshoot)
    assert np.linalg.norm(ee(out) - goal) > 0.02
    assert out["reward"].item() == 1.0 and out["success"].item()
    last = toy_raps("reach", reward="last")
    run = Script(last)
    assert run("go_to_pose", *overshoot)["reward"].item() == 0.0


def test_gripper_command_is_held_across_motion_primitives():
    run = Script(toy_raps())
    closed = run("grasp", 1.0)["robot", "gripper"].item()
    after_lift = run("lift", 0.05)["robot", "gripper"].item()
    assert after_lift == pytest.approx(closed, abs=0.02)


def test_flat_and_composite_layouts_give_identical_rollouts():
    flat, comp = Script(toy_raps()), Script(toy_raps(layout="composite"))
    lib = flat.library
    for name, args in [("go_to_pose", (0.05, 0.05, -0.05)), ("grasp", (0.7,)), ("x_twist", (0.3,))]:
        a = flat(name, *args)
        comp.td["action"] = TensorDict(lib.encode_composite(name, *args), batch_size=[])
        stepped = comp.env.step(comp.td)
        b = stepped["next"]
        comp.td = step_mdp(stepped)
        assert a["low_level_steps"].item() == b["low_level_steps"].item()
        torch.testing.assert_close(a["observation"], b["observation"], rtol=0, atol=0)


def test_fast_and_generic_paths_give_the_same_trajectory():
    fast = Script(toy_raps())
    # a transform before the primitive transform forces the TensorDict driver
    generic_env = TransformedEnv(
        ToyRobotEnv("lift", randomize=False),
        Compose(StepCounter(), PrimitiveTransform(full_library())),
    )
    assert generic_env.transform[1].driver.name == "tensordict"
    generic = Script(generic_env)
    for name, args in [("go_to_pose", (0.05, -0.03, -0.04)), ("grasp", (1.0,)), ("lift", (0.05,))]:
        a, b = fast(name, *args), generic(name, *args)
        assert a["low_level_steps"].item() == b["low_level_steps"].item()
        # read back from float32 tensors, the state is equal up to that rounding
        torch.testing.assert_close(a["observation"], b["observation"], rtol=0, atol=1e-6)


def test_tolerance_exit_cuts_steps_and_still_reaches():
    fixed, early = Script(toy_raps()), Script(toy_raps(tolerance=0.005))
    a, b = fixed("lift", 0.1), early("lift", 0.1)
    assert b["low_level_steps"].item() < a["low_level_steps"].item() / 2
    assert np.linalg.norm(ee(a) - ee(b)) < 0.006


def test_stall_exit_ends_a_push_against_the_table():
    fixed, stalled = Script(toy_raps()), Script(toy_raps(stall=(5, 1e-3)))
    a, b = fixed("drop", 0.3), stalled("drop", 0.3)  # the workspace floor stops the hand
    assert a["low_level_steps"].item() == 100
    assert b["low_level_steps"].item() < 60
    assert ee(b)[2] == pytest.approx(ee(a)[2], abs=0.005)


def test_stall_ends_a_grasp_once_the_fingers_stop():
    run = Script(toy_raps(stall=Stall(window=5, distance=1e-3)))
    out = run("grasp", 1.0)
    assert out["low_level_steps"].item() < 50 and out["robot", "gripper"].item() < 0.05


# ---------------------------------------------------------------- pixels: one render a primitive
def test_pixels_rendered_exactly_once_per_primitive():
    env = make_env("toy", "lift", from_pixels=True, seed=0)
    robot = env.base_env
    _ = env.observation_spec  # building the specs renders a probe frame; count from here
    before_reset = robot.frames_rendered
    td = env.reset()
    assert robot.frames_rendered - before_reset == 1  # the reset frame
    lib = env.transform[0].library
    for name, args in [("lift", (0.05,)), ("grasp", (1.0,)), ("push", (0.05,))]:
        td["action"] = lib.encode(name, *args)
        before = robot.frames_rendered
        out = env.step(td)
        assert robot.frames_rendered - before == 1
        assert out["next", "low_level_steps"].item() > 1
        td = step_mdp(out)
    assert td["pixels"].shape == (3, 64, 64) and td["pixels"].dtype == torch.uint8


def test_pixels_change_when_the_arm_moves():
    env = make_env("toy", "lift", from_pixels=True, seed=0)
    td = env.reset()
    td["action"] = env.transform[0].library.encode("go_to_pose", 0.2, 0.0, 0.1)
    out = env.step(td)["next"]
    assert td["pixels"].float().mean() > 10
    assert (out["pixels"].float() - td["pixels"].float()).abs().mean() > 1


# ---------------------------------------------------------------- bad input
def _qpos(env):
    return env.base_env.data.qpos.copy()


@pytest.mark.parametrize(
    "layout, action, match",
    [
        ("flat", torch.zeros(5), r"flat action Bounded\(-1, 1, \(37,\)\)"),
        ("flat", torch.zeros(37, dtype=torch.int64), "floating point"),
        ("flat", torch.full((37,), float("nan")), "finite"),
        ("flat", torch.cat([torch.zeros(36), torch.tensor([float("inf")])]), "finite"),
        (
            "composite",
            {"primitive": torch.zeros(14, dtype=torch.int64), "args": torch.zeros(23)},
            "one-hot",
        ),
        (
            "composite",
            {"primitive": torch.eye(14, dtype=torch.int64)[0], "args": torch.zeros(3)},
            r"args: Bounded\(-1, 1, \(23,\)\)",
        ),
        (
            "composite",
            {
                "primitive": torch.eye(14, dtype=torch.int64)[0],
                "args": torch.full((23,), float("nan")),
            },
            "finite",
        ),
    ],
)
def test_rejected_action_leaves_the_simulator_untouched(layout, action, match):
    env = toy_raps(layout=layout)
    td = env.reset()
    before = _qpos(env)
    steps = env.base_env.episode_steps
    td["action"] = TensorDict(action, batch_size=[]) if isinstance(action, dict) else action
    with pytest.raises(ValueError, match=match):
        env.step(td)
    np.testing.assert_array_equal(_qpos(env), before)
    assert env.base_env.episode_steps == steps
    # the env still works after the rejection
    td["action"] = (
        env.transform.library.encode("lift", 0.05)
        if layout == "flat"
        else TensorDict(env.transform.library.encode_composite("lift", 0.05), batch_size=[])
    )
    assert env.step(td)["next", "low_level_steps"].item() == 100


def test_out_of_range_args_are_clipped():
    # a sideways move, far from the toy's walls (a lift of 0.3 m from 0.13 m reached its 0.43 m
    # ceiling whether or not the arg was clipped): 5 is clipped to 1, i.e. 0.3 m, not 1.5 m
    run = Script(toy_raps())
    lib = run.library
    action = lib.encode("push", 0.1)
    action[lib.num_primitives + lib.arg_slice("push").start] = 5.0
    assert lib.decode(action).physical_args[0] == pytest.approx(0.3)
    before = ee(run.td)
    run.td["action"] = action
    out = run.env.step(run.td)["next"]
    assert ee(out)[1] - before[1] == pytest.approx(0.3, abs=0.015)


def test_bad_configuration_fails_early():
    with pytest.raises(ValueError, match="layout must be"):
        PrimitiveTransform(full_library(), layout="tree")
    with pytest.raises(ValueError, match="reward must be one of"):
        PrimitiveTransform(full_library(), reward="mean")
    with pytest.raises(ValueError, match="tolerance"):
        PrimitiveTransform(full_library(), tolerance=-1)
    with pytest.raises(ValueError, match="window >= 1"):
        PrimitiveTransform(full_library(), stall=(0, 0.001))


# ---------------------------------------------------------------- TorchRL's transform template
class TestPrimitiveTransformTemplate:
    def test_single_trans_env_check(self):
        check_env_specs(_toy_raps())
        check_env_specs(_toy_raps(layout="composite"))

    def test_serial_trans_env_check(self):
        env = SerialEnv(2, _toy_raps)
        check_env_specs(env)
        env.close()

    @pytest.mark.slow
    def test_parallel_trans_env_check(self):
        env = ParallelEnv(2, _toy_raps, mp_start_method="spawn")
        try:
            check_env_specs(env)
        finally:
            env.close()

    def test_trans_serial_env_check(self):
        env = TransformedEnv(
            SerialEnv(2, _toy), PrimitiveTransform(full_library(), tolerance=0.005)
        )
        check_env_specs(env)
        env.close()

    @pytest.mark.slow
    def test_trans_parallel_env_check(self):
        env = TransformedEnv(
            ParallelEnv(2, _toy, mp_start_method="spawn"),
            PrimitiveTransform(full_library(), tolerance=0.005),
        )
        try:
            check_env_specs(env)
        finally:
            env.close()

    def test_batched_envs_run_their_own_primitive_and_stop_at_their_own_done(self):
        env = TransformedEnv(
            SerialEnv(
                2,
                [
                    functools.partial(ToyRobotEnv, "lift", randomize=False, max_episode_steps=m)
                    for m in (1000, 40)
                ],
            ),
            PrimitiveTransform(full_library()),
        )
        lib = env.transform.library
        td = env.reset()
        td["action"] = torch.stack([lib.encode("lift", 0.1), lib.encode("grasp", 1.0)])
        out = env.step(td)["next"]
        assert out["low_level_steps"].squeeze(-1).tolist() == [100, 40]
        assert out["primitive"].squeeze(-1).tolist() == [lib.index("lift"), lib.index("grasp")]
        assert out["done"].squeeze(-1).tolist() == [False, True]
        assert out["robot", "ee_pos"][0, 2] - td["robot", "ee_pos"][0, 2] == pytest.approx(
            0.1, abs=0.01
        )
        assert out["robot", "gripper"][1].item() < 0.05
        env.close()

    def test_transform_compose(self):
        env = TransformedEnv(
            ToyRobotEnv("lift"),
            Compose(
                PrimitiveTransform(full_library(), tolerance=0.005),
                PixelRenderTransform(preproc=lambda x: torch.as_tensor(x).permute(2, 0, 1)),
                StepCounter(5),
            ),
        )
        check_env_specs(env)
        rollout = env.rollout(10, break_when_any_done=True)
        assert rollout.shape == (5,)  # StepCounter counts primitives, not low-level steps
        assert (rollout["next", "low_level_steps"] >= 1).all()

    def test_transform_no_env(self):
        with pytest.raises(RuntimeError, match="append it to a TransformedEnv"):
            PrimitiveTransform(full_library())(TensorDict({"action": torch.zeros(37)}, []))

    def test_transform_env(self):
        env = _toy_raps()
        rollout = env.rollout(4)
        assert rollout["action"].shape == (4, 37)
        assert env.base_env.episode_steps == rollout["next", "low_level_steps"].sum().item()

    def test_transform_inverse(self):
        env = _toy_raps()
        td = env.reset()
        td["action"] = env.transform.library.encode("lift", 0.1)
        raw = env.transform.inv(td.clone())
        assert raw["action"].shape == (7,)  # the first low-level action, toward +z
        assert raw["action"][2] > 0 and raw["action"][:2].abs().max() < 1e-6
        assert td["action"].shape == (37,)  # the caller's hybrid action is not modified

    def test_transform_rb(self):
        env = _toy_raps()
        rollout = env.rollout(3)
        rb = ReplayBuffer(storage=LazyTensorStorage(10))
        rb.extend(rollout)
        sample = rb.sample(4)
        assert sample["action"].shape == (4, 37)
        assert sample["next", "low_level_steps"].shape == (4, 1)

    def test_transform_with_collector(self):
        env = make_env("toy", "lift", seed=0, tolerance=0.005)
        collector = Collector(env, policy=None, frames_per_batch=6, total_frames=12)
        batches = list(collector)
        collector.shutdown()
        assert len(batches) == 2
        for batch in batches:
            assert batch["action"].shape == (6, 37)
            assert (batch["next", "low_level_steps"] >= 1).all()
            assert ((batch["next", "primitive"] >= 0) & (batch["next", "primitive"] < 14)).all()


# ---------------------------------------------------------------- drivers, keys, contract
@contextmanager
def _torchrl_debug_messages():
    """The torchrl logger's messages at debug level (it does not propagate to pytest's capture)."""
    logger = logging.getLogger("torchrl")
    messages: list[str] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = lambda record: messages.append(record.getMessage())
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    try:
        yield messages
    finally:
        logger.setLevel(level)
        logger.removeHandler(handler)


SCRIPT = [("go_to_pose", (0.05, -0.03, -0.04)), ("grasp", (1.0,)), ("lift", (0.05,))]


def test_the_driver_choice_is_logged_once_with_its_reason():
    env = toy_raps()
    with _torchrl_debug_messages() as messages:
        run = Script(env)
        for name, args in SCRIPT:
            run(name, *args)
        env.insert_transform(0, StepCounter())  # a new stack: the choice is made again
        run.td = env.reset()
        for name, args in SCRIPT:
            run(name, *args)
    chosen = [m for m in messages if "driver" in m]
    assert chosen == [
        "PrimitiveTransform on ToyRobotEnv: the numpy driver (driver='auto': an unbatched "
        "FastRobot with no transform before it)",
        "PrimitiveTransform on ToyRobotEnv: the tensordict driver (transforms sit before it "
        "(['StepCounter']) and must see every low-level step)",
    ]


def test_driver_tensordict_on_a_single_env_gives_the_numpy_trajectory():
    numpy_run, forced = Script(toy_raps()), Script(toy_raps(driver="tensordict"))
    assert forced.env.transform.driver.name == "tensordict"
    assert numpy_run.env.transform.driver.name == "numpy"
    for name, args in SCRIPT:
        a, b = numpy_run(name, *args), forced(name, *args)
        for key in ("low_level_steps", "primitive", "grip_command", "reward", "done", "success"):
            assert a[key].tolist() == b[key].tolist(), key
        # read back from float32 tensors, the state is equal up to that rounding
        torch.testing.assert_close(a["observation"], b["observation"], rtol=0, atol=1e-6)
    assert numpy_run.env.base_env.episode_steps == forced.env.base_env.episode_steps


def test_driver_numpy_where_it_cannot_run_raises_before_any_step():
    with pytest.raises(
        ValueError, match=r"driver must be one of \('auto', 'numpy', 'tensordict'\)"
    ):
        PrimitiveTransform(full_library(), driver="fast")
    env = TransformedEnv(
        ToyRobotEnv("lift"),
        Compose(StepCounter(), PrimitiveTransform(full_library(), driver="numpy")),
    )
    td = env.reset()
    td["action"] = full_library().encode("lift", 0.05)
    with pytest.raises(
        ValueError,
        match=r"driver='numpy' drives one unbatched FastRobot with no transform before the "
        r"PrimitiveTransform, but transforms sit before it \(\['StepCounter'\]\)",
    ):
        env.step(td)
    assert env.base_env.episode_steps == 0
    env = TransformedEnv(SerialEnv(2, _toy), PrimitiveTransform(full_library(), driver="numpy"))
    td = env.reset()
    td["action"] = torch.stack([full_library().encode("lift", 0.05)] * 2)
    with pytest.raises(ValueError, match=r"the base env is batched \(batch_size \(2,\)\)"):
        env.step(td)
    assert [robot.episode_steps for robot in env.base_env._envs] == [0, 0]
    env.close()


def test_nested_done_and_reward_keys_of_the_parent_are_the_ones_written():
    """Keys come from ``parent.done_keys`` / ``reward_keys``, as ``StepCounter``'s do."""
    task_keys = ["reward", "done", "terminated", "truncated"]
    rename = RenameTransform(task_keys, [("task", key) for key in task_keys])
    robot = ToyRobotEnv("reach", randomize=False, max_episode_steps=130)
    nested = TransformedEnv(robot, Compose(rename, PrimitiveTransform(full_library())))
    transform = primitive_transform_of(nested)
    assert transform.driver.reward_key == ("task", "reward")
    assert set(transform.driver.done_keys) == {("task", k) for k in task_keys[1:]}
    check_env_specs(nested)
    plain = toy_raps("reach", robot_kwargs={"max_episode_steps": 130})
    a, b = Script(nested), Script(plain)
    goal = plain.base_env.goal_pos
    for name, args in [("go_to_pose", tuple(goal - ee(b.td))), ("drop", (0.05,))]:
        x, y = a(name, *args), b(name, *args)
        assert x["low_level_steps"].item() == y["low_level_steps"].item()
        for key in task_keys:
            assert x["task", key].tolist() == y[key].tolist(), key
        assert "reward" not in x.keys() and "done" not in x.keys()
    assert x["task", "truncated"].item() and x["task", "done"].item()  # 130 steps: truncated
    assert robot.episode_steps == 130
    assert a.outputs[0]["task", "reward"].item() > 1  # the go_to_pose reached the goal


def test_the_spec_methods_check_nothing_the_contract_check_runs_before_any_step():
    four_d = RobotSpec(metres_per_unit=0.01, control_period=0.02)  # the toy's raw action is 7-D
    robot = ToyRobotEnv("lift")
    transform = PrimitiveTransform(full_library(), robot_spec=four_d)
    hybrid = transform.transform_input_spec(robot.input_spec.clone())
    assert hybrid["full_action_spec", "action"].shape == (37,)
    assert "low_level_steps" in transform.transform_observation_spec(robot.observation_spec.clone())
    # the explicit check, as the transform is appended to one env
    with pytest.raises(
        ValueError, match=r"raw action has 7 entries but its RobotSpec .* describes 4"
    ):
        TransformedEnv(robot, transform)
    # a batched env: before its first step
    env = TransformedEnv(SerialEnv(2, _toy), PrimitiveTransform(full_library(), robot_spec=four_d))
    assert env.full_action_spec["action"].shape == (2, 37)  # the specs build
    td = env.reset()
    td["action"] = torch.stack([full_library().encode("lift", 0.05)] * 2)
    with pytest.raises(
        ValueError, match=r"raw action has 7 entries but its RobotSpec .* describes 4"
    ):
        env.step(td)
    assert [r.episode_steps for r in env.base_env._envs] == [0, 0]
    env.close()
