"""The second fidelity pass (issue 18): each "paper" choice against the authors' code."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_raps.contract import RobotSpec, hold_grip_command
from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import DreamerRAPSWorldModel, HybridHead, TanhNormalHead
from torchrl_raps.modules.latent import make_latent_actor

from _helpers import load_recipe

torch.set_num_threads(1)
dreamer = load_recipe("examples/dreamer/dreamer.py")


def _latent_actor(arg_std, num_primitives=3):
    world_model = DreamerRAPSWorldModel(
        action_dim=7, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
    )
    return make_latent_actor(
        world_model, num_primitives=num_primitives, hidden=16, num_layers=2, arg_std=arg_std
    )


@pytest.mark.parametrize("num_primitives", [3, None])  # RAPS and raw
def test_the_paper_dreamer_actor_has_a_constant_arg_std_of_0_1(num_primitives):
    # N2: the authors' init_std=0 gives std = softplus(s + log(e^0 - 1)) + 0.1 = 0.1, no gradient
    assert dreamer.PRESETS["paper"]["arg_std"] == 0.1
    assert dreamer.DreamerConfig().arg_std is None  # learned by default, said at the field
    torch.manual_seed(0)
    latent = TensorDict(state=torch.randn(5, 4), belief=torch.randn(5, 8), batch_size=[5])
    fixed = _latent_actor(0.1, num_primitives)
    dist = fixed.get_dist(latent)
    scale = dist.scale if num_primitives else dist.root_dist.scale
    assert torch.equal(scale, torch.full_like(scale, 0.1))
    dist.log_prob(dist.sample()).sum().backward()
    head = next(m for m in fixed.modules() if isinstance(m, (HybridHead, TanhNormalHead)))
    args = 7 - (num_primitives or 0)
    std_rows = head.linear.weight.grad[-args:]
    assert torch.all(std_rows == 0) and head.linear.weight.grad[:-args].abs().sum() > 0
    learned = _latent_actor(None, num_primitives).get_dist(latent)  # ~0.79 at init
    learned_scale = learned.scale if num_primitives else learned.root_dist.scale
    assert learned_scale.requires_grad and float(learned_scale.detach().mean()) > 0.5


def test_fixed_std_is_checked():
    with pytest.raises(ValueError, match="fixed_std must be a finite float > 0 or None"):
        HybridHead(4, 2, 3, fixed_std=0.0)


def test_paper_scores_are_clipped_to_0_1_before_the_argmax_ties_to_the_lowest_index():
    # N1: PW:435/781 and KMT:286/562-565: clip(scale * scores, 0, 1), then numpy's argmax
    import numpy as np

    from torchrl_raps.primitives import kitchen_library, metaworld_library, robosuite_library

    metaworld, kitchen = metaworld_library(), kitchen_library()
    assert (metaworld.score_scale, robosuite_library(task="Lift").score_scale) == (1.0, 1.0)
    assert kitchen.score_scale == 1.4
    rest = [-1.0] * 7
    assert metaworld.choose(np.array([0.2, 1.5, 3.0, *rest])) == 1  # 1.5, 3.0 both clip to 1
    assert metaworld.choose(np.array([-0.5, -0.2, -0.9, *rest])) == 0  # all clip to 0: a tie
    assert metaworld.choose(np.array([0.1, 0.4, 0.3, *rest])) == 1  # inside [0, 1]: the argmax
    # Kitchen: x 1.4 first, so every score >= 1/1.4 = 0.714 saturates and ties
    assert kitchen.choose(np.array([0.2, 0.72, 0.9, *[0.0] * 9])) == 1
    assert kitchen.choose(np.array([0.2, 0.70, 0.9, *[0.0] * 9])) == 2
    # through decode, with the args: the same choice
    action = np.concatenate([[0.2, 1.5, 3.0, *rest], np.zeros(metaworld.num_args)])
    assert metaworld.decode(action).index == 1
    # the tuned libraries keep the plain argmax; a signed one-hot decodes the same either way
    tuned = metaworld_library(semantics="tuned", control_period=0.0125)
    assert tuned.score_scale is None and tuned.choose(np.array([0.2, 1.5, 3.0, *rest])) == 2
    for lib in (metaworld, kitchen, tuned):
        for name in lib.names:
            assert (
                lib.names[lib.decode(lib.encode(name, *[0.0] * lib.primitive(name).num_args)).index]
                == name
            )


# ---------------------------------------------------------------- #3 / N9: Metaworld's held fingers
def _metaworld_opening(robot, right: float) -> float:
    """The env's gripper opening with the fingers' joints at ``(right, max(-right, -0.03))``."""
    import mujoco

    data = mujoco.MjData(robot.model)
    data.qpos[:] = robot.data.qpos
    data.qpos[7], data.qpos[8] = right, max(-right, -0.03)
    mujoco.mj_kinematics(robot.model, data)
    claws = [data.xpos[robot.model.body(name).id] for name in ("rightclaw", "leftclaw")]
    return (float(np.linalg.norm(claws[0] - claws[1])) - 0.0297) / (0.1003 - 0.0297)


def test_hold_grip_is_checked_and_the_linear_map_is_the_default():
    assert hold_grip_command(RobotSpec(metres_per_unit=0.01), 0.3) == pytest.approx(0.4)
    for bad in [((0.0, 1.0),), ((0.0, 1.0), (0.5, 0.0)), ((0.0, 2.0), (1.0, -1.0))]:
        with pytest.raises(ValueError, match="hold_grip"):
            RobotSpec(metres_per_unit=0.01, hold_grip=bad)


@pytest.mark.parametrize("opening", [0.05, 0.3, 0.6, 0.9])
def test_metaworld_hold_command_is_the_fingers_position_at_that_opening(opening):
    # Metaworld's grip command is the fingers' servo target in metres: holding an opening means
    # commanding the fingers where they are, not 1 - 2 * opening (a threshold at 0.5)
    env = make_env("metaworld", "reach", action_space="raw", seed=0)
    try:
        robot = env.base_env if hasattr(env, "base_env") else env
        command = hold_grip_command(robot.robot_spec, opening)
        assert _metaworld_opening(robot, command) == pytest.approx(opening, abs=0.01)
    finally:
        env.close()


def test_a_metaworld_go_to_pose_keeps_a_grasp_at_opening_0_6():
    import mujoco

    env = make_env("metaworld", "reach", seed=0)  # nothing under or around the hand
    try:
        robot, library = env.base_env, primitive_transform_of(env).library
        td = env.reset()
        right = 0.0353 * (1.0 - 0.6)  # symmetric fingers at opening 0.6
        robot.data.qpos[7], robot.data.qpos[8] = right, -right
        robot.data.qvel[7:9] = 0.0
        robot.data.ctrl[:] = (right, -right)
        mujoco.mj_forward(robot.model, robot.data)
        robot._step_state.robot = None  # the state was written behind the env's back
        assert robot.robot_state().gripper == pytest.approx(0.6, abs=0.01)
        start = robot.robot_state().ee_pos
        td["action"] = library.encode("go_to_pose", 0.1, 0.1, 0.1)
        out = env.step(td)["next"]
        assert out["low_level_steps"].item() == 300
        assert np.linalg.norm(robot.robot_state().ee_pos - start) > 0.05  # the arm moved
        # the linear map's hold (command -0.2) opened the fingers fully: opening > 0.95
        assert float(out["robot", "gripper"]) == pytest.approx(0.6, abs=0.05)
    finally:
        env.close()
