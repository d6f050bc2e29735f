"""The robot contract on the toy robot: keys, raw action, validation, instability, make_env."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs import Compose, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_raps.envs import (
    EnvFactory,
    ToyRobotEnv,
    check_task,
    episode_horizon,
    make_env,
    make_library,
    primitive_transform_of,
)
from torchrl_raps.envs.rendering import ensure_mujoco_gl
from torchrl_raps.primitives import full_library
from torchrl_raps.transforms import PrimitiveTransform

ROOT = Path(__file__).resolve().parents[1]


def test_raw_toy_env_passes_check_env_specs_with_and_without_pixels():
    check_env_specs(ToyRobotEnv("lift"))
    check_env_specs(make_env("toy", "lift", action_space="raw", from_pixels=True, seed=0))


def test_robot_keys_agree_with_the_simulator():
    env = ToyRobotEnv("lift")
    td = env.reset()
    site = env.model.site("ee").id
    np.testing.assert_allclose(td["robot", "ee_pos"].numpy(), env.data.site_xpos[site], atol=1e-6)
    assert (
        td["robot", "ee_quat"].shape == (4,)
        and abs(td["robot", "ee_quat"].norm().item() - 1) < 1e-5
    )
    assert td["robot", "gripper"].item() == pytest.approx(1.0, abs=0.01)
    assert td["success"].dtype == torch.bool


def test_raw_action_moves_the_end_effector_by_its_scale():
    env = ToyRobotEnv("lift")
    td = env.reset()
    start = td["robot", "ee_pos"].clone()
    td["action"] = torch.tensor([1.0, 0, 0, 0, 0, 0, -1.0])
    for _ in range(5):
        td = env.step(td)["next"].set("action", td["action"])
    # 5 steps of one unit = 5 cm of mocap motion; the welded hand trails it slightly
    assert td["robot", "ee_pos"][0] - start[0] == pytest.approx(0.05, abs=0.006)


@pytest.mark.parametrize(
    "action, match",
    [
        (torch.zeros(4), r"shape \(7,\)"),
        (torch.zeros(7, dtype=torch.int64), "floating point"),
        (torch.full((7,), float("nan")), "finite"),
    ],
)
def test_bad_raw_action_is_rejected_before_the_simulator(action, match):
    env = ToyRobotEnv("lift")
    td = env.reset()
    qpos = env.data.qpos.copy()
    td["action"] = action
    with pytest.raises(ValueError, match=match):
        env.step(td)
    np.testing.assert_array_equal(env.data.qpos, qpos)


def test_max_episode_steps_truncates():
    env = make_env("toy", "reach", action_space="raw", seed=0, horizon=10)
    rollout = env.rollout(100, break_when_any_done=True)
    assert rollout.shape == (10,) and rollout["next", "truncated"][-1].item()


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def test_instability_truncates_with_a_warning_and_the_next_reset_works():
    env = ToyRobotEnv("lift")
    td = env.reset()
    env.data.qvel[:] = float("nan")  # blow the simulation up
    td["action"] = torch.zeros(7)
    records = _Records()
    logger = logging.getLogger("torchrl")  # torchrl's logger does not propagate to pytest's capture
    logger.addHandler(records)
    try:
        out = env.step(td)["next"]
    finally:
        logger.removeHandler(records)
    assert out["truncated"].item() and out["done"].item() and not out["terminated"].item()
    assert any("unstable" in m for m in records.messages)
    td = env.reset()
    assert torch.isfinite(td["robot", "ee_pos"]).all()
    td["action"] = torch.zeros(7)
    assert not env.step(td)["next", "done"].item()


def test_make_env_rejects_unknown_names():
    with pytest.raises(
        ValueError, match=r"unknown suite 'mujoco'.*'toy', 'metaworld', 'robosuite', 'kitchen'"
    ):
        make_env("mujoco", "lift")
    with pytest.raises(ValueError, match=r"unknown toy task 'stack'.*\['reach', 'lift'\]"):
        make_env("toy", "stack")
    with pytest.raises(ValueError, match="action_space must be"):
        make_env("toy", "lift", action_space="joint")


def test_unknown_mujoco_gl_is_rejected(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(ValueError, match="MUJOCO_GL='vulkan'.*egl"):
        ensure_mujoco_gl()


@pytest.mark.slow
def test_demo_runs_and_lifts_the_block():
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "demo.py")],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    log = result.stdout + result.stderr
    assert "lift(+0.100)" in log and "success True" in log


# ---------------------------------------------------------------------- the MuJoCo base
def test_mujoco_base_builds_one_renderer_per_size_and_close_releases_them():
    from torchrl_raps.envs import MujocoRobotEnv
    from torchrl_raps.envs.rendering import MujocoFrameRenderer

    before = MujocoFrameRenderer.open_count
    env = ToyRobotEnv("lift", image_size=32)
    assert isinstance(env, MujocoRobotEnv)
    env.reset()
    assert env.open_renderers == 0 and env.frames_rendered == 0  # built on the first frame only
    for _ in range(3):
        assert env.render().shape == (32, 32, 3)
    assert env.render(48).shape == (48, 48, 3)
    assert env.open_renderers == 2 and env.frames_rendered == 3  # policy-size frames only
    assert MujocoFrameRenderer.open_count == before + 2
    env.close()
    assert env.open_renderers == 0 and MujocoFrameRenderer.open_count == before


def test_mujoco_base_reports_the_chosen_warnings_only():
    import mujoco

    env = ToyRobotEnv("lift")
    env.reset()
    assert env._sim_instability() is None
    env.data.warning[mujoco.mjtWarning.mjWARN_CONTACTFULL].number = 1  # not a blow-up
    assert env._sim_instability() is None
    env.data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number = 2
    assert env._sim_instability() == "MuJoCo warnings mjWARN_BADQVEL"
    env.reset()  # mj_resetData clears the counters
    assert env._sim_instability() is None


# ---------------------------------------------------------------------- make_library and the lookup
def test_tuned_horizons_are_steps_of_the_robot_the_env_is_built_with():
    """A toy robot of 5 physics substeps has half the control period: the same step budgets."""
    for substeps in (10, 5):
        env = make_env("toy", "lift", seed=0, substeps=substeps)
        period = env.base_env.robot_spec.control_period
        assert period == pytest.approx(substeps * 0.002)
        library = primitive_transform_of(env).library
        assert library.primitive("lift").steps(period) == 100
        assert library.primitive("grasp").steps(period) == 50
        td = env.reset()
        td["action"] = library.encode("lift", 0.3)  # too far to reach early: the whole budget
        assert env.step(td)["next", "low_level_steps"].item() == 100
        env.close()


def test_make_library_builds_what_make_env_drives_before_any_env():
    library = make_library("toy", "lift")
    assert library.semantics == "tuned"
    assert library.primitive("lift").steps(ToyRobotEnv.control_period_of()) == 100
    assert make_library("toy", "lift", control_period=0.01).primitive("lift").horizon == 1.0
    env = make_env("toy", "lift", library=library, seed=0)
    assert primitive_transform_of(env).library is library
    env.close()
    paper = make_library("metaworld", "drawer-close-v3")
    assert paper.semantics == "paper" and paper.names[:2] == ("go_to_pose", "top_grasp")
    with pytest.raises(
        ValueError, match=r"unknown semantics 'authors'; valid: \['paper', 'tuned'\]"
    ):
        make_library("toy", "lift", semantics="authors")
    with pytest.raises(ValueError, match=r"unknown toy task 'lift-v3'"):
        make_library("toy", "lift-v3")  # the -v3 suffix is Metaworld's alone


def test_check_task_accepts_metaworld_names_with_their_suffix_only():
    check_task("metaworld", "drawer-close")
    check_task("metaworld", "drawer-close-v3")
    with pytest.raises(ValueError, match=r"unknown suite 'gym'; valid suites: \['toy'"):
        check_task("gym", "lift")
    with pytest.raises(ValueError, match=r"unknown metaworld task 'drawer-close-v2'"):
        check_task("metaworld", "drawer-close-v2")


@pytest.mark.parametrize(
    "suite, task",
    [
        ("toy", "lift"),
        ("metaworld", "drawer-close"),
        ("robosuite", "Door"),
        ("kitchen", "microwave"),
    ],
)
def test_the_control_period_make_library_assumes_is_the_built_robots(suite, task):
    """``make_library(semantics="tuned")`` without a robot reads each suite's declared period;
    it must be the one the suite's robot reports in its RobotSpec."""
    env = make_env(suite, task, seed=0, semantics="tuned")
    period = env.base_env.robot_spec.control_period
    built = primitive_transform_of(env).library
    declared = make_library(suite, task, "tuned")
    assert [p.horizon for p in declared.primitives] == pytest.approx(
        [p.horizon for p in built.primitives]
    )
    assert declared.primitive("lift").steps(period) == 100
    env.close()


def test_primitive_transform_of_walks_nested_stacks_and_explains_batched_envs():
    primitives = PrimitiveTransform(full_library())
    inner = TransformedEnv(ToyRobotEnv("lift"), Compose(primitives, StepCounter(5)))
    outer = TransformedEnv(inner, Compose(Compose(StepCounter(3))), auto_unwrap=False)
    assert primitive_transform_of(outer) is primitives
    assert episode_horizon(outer) == 3  # the outermost StepCounter, inside nested Composes
    with pytest.raises(ValueError, match="no PrimitiveTransform .*raw-action"):
        primitive_transform_of(make_env("toy", "lift", action_space="raw"))
    batched = SerialEnv(2, EnvFactory("toy", "lift"))
    with pytest.raises(ValueError, match=r"SerialEnv is a batched env.*make_library\(suite"):
        primitive_transform_of(TransformedEnv(batched, StepCounter(5)))
    batched.close(raise_if_closed=False)
