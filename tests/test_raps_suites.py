"""The real suites through ``make_env``: specs (raw and RAPS, pixels on and off, ParallelEnv),
scripted primitives by name that solve a task per suite, pixels on the RAPS path, bad input.

The per-suite files (``test_env_metaworld.py``, ``test_env_robosuite.py``, ``test_env_kitchen.py``)
already check the bare robot envs (raw actions, no pixels, alone and in a ``ParallelEnv``), the
robot keys against the simulator, unknown task names at the class level and multitask rewards at
the low level; this file covers what ``make_env`` adds on top.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from torchrl.envs import ParallelEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_raps.envs import make_env, primitive_transform_of  # noqa: E402
from torchrl_raps.envs.robosuite import ROBOSUITE_ROBOTS  # noqa: E402

from _helpers import Script  # noqa: E402

torch.set_num_threads(1)

pytest.importorskip("metaworld")
pytest.importorskip("robosuite")
pytest.importorskip("gymnasium_robotics")

SUITE_TASKS = [
    ("metaworld", "drawer-close"),
    ("robosuite", "Lift"),
    ("robosuite", "Door"),
    ("kitchen", "microwave"),
]
RAW_ACTION_DIM = {"metaworld": 4, "robosuite": 4, "kitchen": 7}
MICROWAVE_QPOS = 22  # qpos index of the microwave door hinge
MICROWAVE_SOLVED = -0.45  # the hinge angle below which the door is within 0.3 of its goal (-0.75)


# ---------------------------------------------------------------------------- specs
# raw without pixels is not here: the per-suite files check the bare robot envs
@pytest.mark.parametrize("suite, task", SUITE_TASKS)
@pytest.mark.parametrize(
    "action_space, from_pixels", [("raw", True), ("raps", False), ("raps", True)]
)
@pytest.mark.slow  # real suites
def test_check_env_specs(suite, task, action_space, from_pixels):
    env = make_env(suite, task, action_space=action_space, from_pixels=from_pixels, seed=0)
    try:
        check_env_specs(env, seed=0)
        action = env.action_spec
        if action_space == "raw":
            assert action.shape == (RAW_ACTION_DIM[suite],)
        else:
            assert action.shape == (primitive_transform_of(env).library.flat_dim,)
        td = env.reset()
        assert ("pixels" in td.keys()) == from_pixels
        if from_pixels:
            assert td["pixels"].shape == (3, 64, 64) and td["pixels"].dtype == torch.uint8
    finally:
        env.close()


@pytest.fixture(scope="module")
def start_method() -> str:
    """Workers forked from one preloaded server start ~3x faster than spawned ones (which re-import
    torch, torchrl and the simulator each); a plain fork of this process hangs once it rendered."""
    import multiprocessing

    multiprocessing.set_forkserver_preload(
        ["torchrl_raps.envs", "torchrl_raps.envs.metaworld", "torchrl_raps.envs.robosuite",
         "torchrl_raps.envs.kitchen", "metaworld", "robosuite", "gymnasium_robotics"]
    )  # fmt: skip
    return "forkserver"


@pytest.mark.slow  # worker start-up: ~15-30 s each on a busy 2-core machine
@pytest.mark.parametrize(
    "suite, task", [("metaworld", "drawer-close"), ("robosuite", "Door"), ("kitchen", "microwave")]
)
def test_raps_with_pixels_in_a_parallel_env(suite, task, start_method):
    make = functools.partial(make_env, suite, task, from_pixels=True, seed=0)
    env = ParallelEnv(2, make, mp_start_method=start_method)
    try:
        check_env_specs(env, seed=0)
        td = env.rollout(2, break_when_any_done=False)
        assert td["next", "pixels"].shape == (2, 2, 3, 64, 64)
        assert (td["next", "pixels"].float().mean((-3, -2, -1)) > 20).all()  # no black frames
        assert (td["next", "low_level_steps"] > 0).all()
    finally:
        env.close()


# ---------------------------------------------------------------------------- scripted primitives
# Under "paper" semantics the authors' controller closes only part of the error in a primitive's
# fixed horizon (~45-65% of a move), so the scripts ask for about twice the distance they need.
def _twice(offset: np.ndarray, scale: float = 1.0) -> np.ndarray:
    return np.clip(2.0 * offset, -scale, scale)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.slow  # real suites
def test_primitives_by_name_close_the_metaworld_drawer(seed):
    env = make_env("metaworld", "drawer-close", seed=seed)
    run = Script(env)
    handle = run.td["observation"][4:7].double().numpy()  # a scripted policy may read the object
    out = run("pull", 0.3)  # back off: the hand starts over the open drawer
    in_front_of_the_handle = handle + [0.0, -0.06, 0.045]
    out = run("go_to_pose", *_twice(in_front_of_the_handle - run.ee))
    assert not out["success"].item() and out["reward"].item() == 0.0
    out = run("push", 0.5)  # push it in
    assert out["success"].item() and out["reward"].item() == 1.0
    assert out["robot", "ee_pos"][1].item() > handle[1] + 0.1
    env.close()


@pytest.mark.slow  # real suites
def test_tuned_primitives_by_name_close_the_metaworld_drawer():
    env = make_env("metaworld", "drawer-close", seed=0, semantics="tuned")
    run = Script(env)
    handle = run.td["observation"][4:7].double().numpy()
    out = run("go_to_pose", *(handle + [0.0, -0.05, 0.045] - run.ee))  # in front of the handle
    assert not out["success"].item() and out["reward"].item() == 0.0
    out = run("push", 0.25)  # push it in
    assert out["success"].item() and out["reward"].item() == 1.0
    env.close()


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.slow  # real suites
def test_primitives_by_name_lift_the_robosuite_cube(seed):
    env = make_env("robosuite", "Lift", seed=seed)
    run = Script(env)
    robot = env.base_env
    cube = robot.object_pos  # read at reset only, as a scripted policy would
    for _ in range(2):  # two calls: the authors' OSC gain (0.05 x error) reaches ~60% in one
        run("go_to_pose", *(cube + [0.0, 0.0, 0.04] - run.ee))
    out = run("top_z_grasp", 0.15)  # descend |z| (~half of it), then a full close
    assert not out["success"].item() and 0.1 < out["robot", "gripper"].item() < 0.9  # on the cube
    out = run("lift", 0.5)
    assert out["success"].item() and out["reward"].item() == 1.0
    # the lift's target is clipped to the authors' workspace once (its top, z = 1.0, is about
    # 0.17 above the table): the hand heads for the box's top, not 0.5 m up
    assert robot.object_pos[2] > cube[2] + 0.05
    assert robot.robot_state().ee_pos[2] <= robot.workspace[1][2] + 0.01
    env.close()


@pytest.mark.slow  # one robosuite model per arm
@pytest.mark.parametrize("robot", ROBOSUITE_ROBOTS)
def test_every_arm_lifts_the_cube_with_the_same_scripted_primitives(robot):
    """go_to_pose until 1 cm above the cube, top_z_grasp, lift: the same plan on every arm. Seed
    0's cube lies inside the authors' workspace box (x >= 0); seeds 1-3 put it at x < 0, where no
    arm's hand can be centred over it. Sawyer and xArm7 close the last centimetre slowly
    (Sawyer's OSC closes ~20% of a y error a call near the table): up to 15 calls."""
    env = make_env("robosuite", "Lift", seed=0, robot=robot)
    run = Script(env)
    robot_env = env.base_env
    cube = robot_env.object_pos
    above = cube + [0.0, 0.0, 0.04]
    for _ in range(15):
        if np.abs(run.ee - above).max() <= 0.01:
            break
        run("go_to_pose", *(above - run.ee))
    assert np.abs(run.ee - above).max() < 0.015, (robot, run.ee - above)
    out = run("top_z_grasp", 0.15)
    assert not out["success"].item()
    out = run("lift", 0.5)
    assert out["success"].item() and out["reward"].item() == 1.0, robot
    assert robot_env.object_pos[2] > cube[2] + 0.05  # in the hand, not pushed
    env.close()


@pytest.mark.slow  # real suites
def test_tuned_primitives_by_name_lift_the_robosuite_cube():
    env = make_env("robosuite", "Lift", seed=0, semantics="tuned")
    run = Script(env)
    robot = env.base_env
    cube = robot.object_pos
    run("go_to_pose", *(cube + [0.0, 0.0, 0.06] - run.ee))
    out = run("top_z_grasp", 0.06, 1.0)
    assert not out["success"].item() and 0.1 < out["robot", "gripper"].item() < 0.9  # on the cube
    out = run("lift", 0.2)
    assert out["success"].item() and out["reward"].item() == 1.0
    assert robot.object_pos[2] > cube[2] + 0.1
    env.close()


@pytest.mark.slow  # real suites
def test_primitives_by_name_open_the_kitchen_microwave():
    """Grasp the handle bar deep between the pads, then one straight pull to where the handle is
    with the door at -0.6 rad (a pull along -y alone, or a shallow grasp, lets the bar slip out)."""
    env = make_env("kitchen", "microwave", seed=0)
    run = Script(env)
    model, data = env.base_env.model, env.base_env.data
    # object poses at reset, for the script only (the primitives never see them)
    handle = data.site_xpos[model.site("microhandle_site").id].copy()
    hinge = data.xpos[model.body("microdoorroot").id].copy()
    grasp = handle + [0.0, -0.01, 0.0]  # the bar 1 cm from the palm side of the pads' middle
    for _ in range(2):  # 12 cm in front of the bar (args are metres, within the 1.4 action scale)
        out = run("go_to_pose", *_twice(grasp - [0.0, 0.12, 0.0] - run.ee, 1.4))
    out = run("angled_forward_grasp", 0.0, 0.0, 0.2, 1.0)  # forward onto the bar, full close
    assert 0.2 < out["robot", "gripper"].item() < 0.8  # closed on the 4 cm bar
    assert not out["success"].item()
    angle = -0.6
    c, s = np.cos(angle), np.sin(angle)
    pulled = hinge + np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ (grasp - hinge)
    out = run("go_to_pose", *_twice(pulled - run.ee, 1.4))
    assert data.qpos[MICROWAVE_QPOS] < MICROWAVE_SOLVED, data.qpos[MICROWAVE_QPOS]
    assert out["success"].item() and out["reward"].item() == 1.0
    assert not out["done"].item()  # within the paper's 5 primitive calls
    env.close()


@pytest.mark.slow  # real suites
def test_multitask_raps_reward_counts_each_subtask_once():
    """Through the primitive transform (reward ``sum`` over a call's low-level steps), a subtask
    achieved for a whole primitive is still worth 1, once (the low level is in test_env_kitchen)."""
    env = make_env("kitchen", "multitask-1", seed=0)
    for _ in range(2):  # the second episode: reset forgets what was completed
        run = Script(env)
        data = env.base_env.data
        data.qpos[MICROWAVE_QPOS] = -0.75  # the microwave's goal: one subtask done
        rewards = [run("grasp", 1.0)["reward"].item(), run("lift", 0.05)["reward"].item()]
        assert rewards == [1.0, 0.0]
        assert not run.outputs[-1]["success"].item()  # three subtasks to go
    assert env.transform[-1].max_steps == 15  # the paper's multitask horizon
    env.close()


# ---------------------------------------------------------------------------- pixels (RAPS path)
MOVES = {
    "metaworld": ("push", 0.3),  # the authors' controller covers about half of it
    "robosuite": ("drop", 0.15),
    "kitchen": ("go_to_pose", 0.15, 0.0, 0.15),
}


@pytest.mark.parametrize("suite, task", SUITE_TASKS)
@pytest.mark.slow  # real suites
def test_raps_pixels_are_rendered_once_per_primitive_and_follow_the_arm(suite, task):
    env = make_env(suite, task, from_pixels=True, seed=0)
    robot = env.base_env
    try:
        run = Script(env)
        first = run.td["pixels"].clone()
        assert first.float().mean() > 20 and first.float().std() > 5  # not black, not flat
        start, rendered = run.ee, robot.frames_rendered
        out = run(*MOVES[suite])
        assert out["low_level_steps"].item() > 1
        # one frame per outer step, none per low-level step
        assert robot.frames_rendered == rendered + 1
        assert np.linalg.norm(run.ee - start) > 0.08
        moved = out["pixels"]
        assert (moved.int() - first.int()).abs().float().mean() > 1.0
        # the frame is of the state the primitive ended in
        final = torch.from_numpy(robot.render()).permute(2, 0, 1)
        torch.testing.assert_close(moved, final)
    finally:
        env.close()


@pytest.mark.slow  # real suites
def test_no_black_frames_after_another_env_was_closed():
    """The gymnasium offscreen viewer's bug: its shared GL context renders black once an env is
    closed. Ours own one context per env, across suites and within one."""
    sequence = [("metaworld", "drawer-close"), ("kitchen", "kettle"), ("robosuite", "Lift")]
    for suite, task in sequence + sequence[:1]:
        env = make_env(suite, task, from_pixels=True, seed=0)
        pixels = env.reset()["pixels"].float()
        env.close()
        assert pixels.mean() > 20 and pixels.std() > 5, (suite, task)


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "suite, task, listed",
    [
        ("metaworld", "drawer-opn", r"valid tasks: \['assembly', .*'drawer-open'.*'window-close'"),
        ("robosuite", "Stack", r"valid tasks: \['Lift', 'Door'\]"),
        ("kitchen", "fridge", r"valid tasks: \['microwave', .*'multitask-2'\]"),
    ],
)
def test_make_env_rejects_unknown_tasks_of_real_suites(suite, task, listed):
    # unknown suites (and toy tasks) are in test_robot_env.py
    with pytest.raises(ValueError, match=listed):
        make_env(suite, task)


@pytest.mark.slow  # a subprocess
def test_unset_mujoco_gl_gets_a_working_headless_default():
    """``import torchrl`` imports MuJoCo, which picks its GL backend then (GLFW when ``MUJOCO_GL``
    is unset: no display, a FatalError at the first render); the renderer must still work."""
    script = textwrap.dedent(
        """
        import os, torch
        torch.set_num_threads(1)
        from torchrl_raps.envs import make_env
        env = make_env("metaworld", "drawer-close", from_pixels=True, seed=0)
        pixels = env.reset()["pixels"]
        print("MUJOCO_GL", os.environ["MUJOCO_GL"], "mean", float(pixels.float().mean()))
        """
    )
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=240, env=environ
    )
    assert result.returncode == 0, result.stderr[-3000:]
    line = [ln for ln in result.stdout.splitlines() if ln.startswith("MUJOCO_GL")][-1]
    _, backend, _, mean = line.split()
    assert backend == "egl" and float(mean) > 20, line


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"horizon": 2.5}, "horizon must be a positive int"),
        ({"horizon": True}, "horizon must be a positive int"),
        ({"horizon": "5"}, "horizon must be a positive int"),
        ({"image_size": 0}, "image_size must be an int >= 8"),
        ({"seed": "3"}, "seed must be a non-negative int or None"),
        ({"tolerance": float("inf")}, "tolerance must be finite"),
    ],
)
def test_make_env_rejects_bad_values_before_building_a_simulator(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_env("toy", "lift", **kwargs)


def test_video_frames_are_rendered_at_their_own_size_apart_from_the_policys_pixels():
    env = make_env("toy", "lift", from_pixels=True, video_size=128, seed=0)
    td = env.reset()
    assert td["pixels"].shape == (3, 64, 64) and td["video_frame"].shape == (3, 128, 128)
    before = env.base_env.frames_rendered
    td["action"] = primitive_transform_of(env).library.encode("lift", 0.1)
    out = env.step(td)["next"]
    assert out["video_frame"].shape == (3, 128, 128) and out["video_frame"].float().std() > 5
    assert env.base_env.frames_rendered == before + 1  # one policy-size frame per outer step
    small = torch.nn.functional.interpolate(out["video_frame"][None].float(), size=64, mode="area")[
        0
    ]
    assert (small - out["pixels"].float()).abs().mean() < 25  # the same view, at another size
    env.close()
