"""The second fidelity pass (issue 18): each "paper" choice against the authors' code."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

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


# ---------------------------------------------------------------- N1: the authors' random warm-up
# KitchenV0.primitive_idx_to_name (KMT:158-171) and primitive_name_to_action_idx, in our names
AUTHORS_KITCHEN_ONE_HOT = (
    "angled_forward_grasp", "go_to_pose", "y_twist", "lift", "drop", "shift_left", "shift_right",
    "push", "pull", "release", "grasp", "x_twist",
)  # fmt: skip
AUTHORS_KITCHEN_ARGS = {
    "angled_forward_grasp": (0, 4), "go_to_pose": (4, 7), "y_twist": (7, 8), "lift": (8, 9),
    "drop": (9, 10), "shift_left": (10, 11), "shift_right": (11, 12), "push": (12, 13),
    "pull": (13, 14), "x_twist": (14, 15), "release": (15, 16), "grasp": (16, 17),
}  # fmt: skip


def test_the_kitchen_one_hot_and_args_follow_the_authors_two_orders():
    from torchrl_raps.primitives import kitchen_library

    for semantics in ("paper",):
        lib = kitchen_library(semantics=semantics)
        assert lib.names == AUTHORS_KITCHEN_ONE_HOT
        slices = {name: (lib.arg_slice(name).start, lib.arg_slice(name).stop) for name in lib.names}
        assert slices == AUTHORS_KITCHEN_ARGS and lib.num_args == 17
        # encode / decode keep each primitive's own args through the reordered layout
        action = lib.encode("x_twist", 0.7)
        assert action[12 + 14].item() == pytest.approx(0.5) and lib.decode(action).name == "x_twist"


def test_arg_order_must_name_every_primitive_once():
    from torchrl_raps.primitives import PrimitiveLibrary, metaworld_library

    primitives = metaworld_library().primitives
    with pytest.raises(ValueError, match="arg_order must name each primitive once"):
        PrimitiveLibrary(primitives, arg_order=[p.name for p in primitives[:-1]])


def _authors_kitchen_choice() -> dict[str, float]:
    # scores U[0, 1], times 1.4, clipped to [0, 1]: each saturates with p = 1 - 1/1.4 and the
    # lowest saturated index wins; when none does (prob (1 - p)^12) the argmax is uniform
    p, k = 1.0 - 1.0 / 1.4, 12
    return {
        name: p * (1 - p) ** i + (1 - p) ** k / k for i, name in enumerate(AUTHORS_KITCHEN_ONE_HOT)
    }


@pytest.mark.parametrize("layout", ["flat", "composite"])
def test_the_authors_warmup_on_the_kitchen_skews_the_choice_as_theirs_did(layout):
    from torchrl_raps.modules import AuthorsRandomPolicy
    from torchrl_raps.primitives import kitchen_library

    lib = kitchen_library()
    torch.manual_seed(0)
    td = AuthorsRandomPolicy(lib, layout=layout)(TensorDict(batch_size=[10_000]))
    if layout == "flat":
        flat = td["action"]
        assert flat.shape == (10_000, 29) and flat.min() >= -1.0 and flat.max() <= 1.0
        chosen = torch.tensor([lib.choose(row[:12].numpy()) for row in flat])
        args = flat[:, 12:]
    else:
        chosen, args = td["action", "primitive"].argmax(-1), td["action", "args"]
    share = torch.bincount(chosen, minlength=12).double() / 10_000
    expected = _authors_kitchen_choice()
    assert expected["angled_forward_grasp"] == pytest.approx(0.287, abs=0.001)
    assert expected["x_twist"] == pytest.approx(0.0085, abs=0.001)
    for name, value in zip(lib.names, share.tolist()):
        assert value == pytest.approx(expected[name], abs=0.02), name
    # the args: U[-1.4, 1.4] clipped to the normalised [-1, 1], so 28.6% sit at the bounds
    assert (args.abs() == 1.0).double().mean().item() == pytest.approx(0.286, abs=0.02)


def test_the_authors_warmup_elsewhere_is_uniform():
    from torchrl_raps.modules import authors_random_action
    from torchrl_raps.primitives import metaworld_library

    lib = metaworld_library()
    flat = authors_random_action(lib, (10_000,), generator=torch.Generator().manual_seed(0))
    chosen = torch.tensor([lib.choose(row[:10].numpy()) for row in flat])
    share = torch.bincount(chosen, minlength=10).double() / 10_000
    assert torch.allclose(share, torch.full_like(share, 0.1), atol=0.02)
    assert (flat[:, 10:].abs() == 1.0).sum() == 0  # args uniform in [-1, 1]


def test_a_collector_takes_the_warmup_policy_for_its_first_frames_then_the_actor():
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector

    from torchrl_raps.modules import AuthorsRandomPolicy, WarmupPolicy

    env = make_env("toy", "reach", layout="composite", seed=0)
    library = primitive_transform_of(env).library
    fixed = library.encode_composite("lift", 0.05)
    actor = TensorDictModule(
        lambda: (fixed["primitive"], fixed["args"]),
        in_keys=[],
        out_keys=[("action", "primitive"), ("action", "args")],
    )
    policy = WarmupPolicy(actor, AuthorsRandomPolicy(library, layout="composite"), frames=0)
    collector = Collector(
        env, policy, frames_per_batch=4, total_frames=12, auto_register_policy_transforms=False
    )
    policy.remaining = 6  # after the collector's dry run, as the SAC recipe does
    batches = [batch.reshape(-1) for batch in collector]
    collector.shutdown()
    args = torch.cat([b["action", "args"] for b in batches])
    is_actor = (args == fixed["args"]).all(-1)
    assert is_actor.tolist() == [False] * 6 + [True] * 6


def test_the_paper_presets_use_the_authors_warmup_and_the_defaults_stay_uniform():
    sac = load_recipe("examples/sac/sac.py")
    assert sac.PRESETS["paper"]["warmup"] == "authors" and sac.SACConfig().warmup == "uniform"
    assert dreamer.PRESETS["paper"]["prefill"] == "authors"
    assert dreamer.DreamerConfig().prefill == "uniform"


# ---------------------------------------------------------------- N6: the workspace clip, once
def test_a_phase_target_is_clipped_to_the_robots_workspace_once_when_it_starts():
    from torchrl_raps.contract import RobotState
    from torchrl_raps.primitives import Phase

    box = RobotSpec(metres_per_unit=0.05, workspace=((-0.5, -0.5, 0.8), (0.5, 0.5, 1.2)))
    state = RobotState(np.array([0.4, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    far = Phase(1.0, np.array([0.6, 0.0, 0.0]), None, None, ("position",), relative=True)
    np.testing.assert_allclose(far.resolve(state, box).position, [0.5, 0.0, 1.0])
    free = RobotSpec(metres_per_unit=0.05)  # no workspace (Metaworld's): the target as planned
    np.testing.assert_allclose(far.resolve(state, free).position, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="workspace must be"):
        RobotSpec(metres_per_unit=0.05, workspace=((0.0, 0.0, 1.0), (0.0, 1.0, 2.0)))


def test_a_robosuite_move_past_the_box_tracks_the_clipped_target():
    # the authors' goto_pose: target = clip(ee + delta, box) once; every step then commands
    # max_action * (target - ee). Ours used to clip each step's command, moving 0.05 * the
    # unclipped error: faster, and along another path
    env = make_env("robosuite", "Lift", seed=0)
    try:
        robot, library = env.base_env, primitive_transform_of(env).library
        low, high = robot.workspace
        assert robot.robot_spec.workspace == (tuple(low), tuple(high))
        td = env.reset()
        td["action"] = library.encode("go_to_pose", 0.25, 0.0, -0.15)  # into the box first
        td = step_mdp(env.step(td))
        start = robot.robot_state().ee_pos
        commands = []
        apply = robot._sim_apply
        robot._sim_apply = lambda action: (commands.append(action.copy()), apply(action))[1]
        td["action"] = library.encode("shift_right", 1.0)  # +y by 1 m: far past the box
        env.step(td)
        target = np.clip(start + [0.0, 1.0, 0.0], low, high)
        first = commands[0][:3] * robot.robot_spec.metres_per_unit
        gain = library.position_gain or robot.robot_spec.position_gain
        np.testing.assert_allclose(first, gain * (target - start), atol=1e-9)
        end = robot.robot_state().ee_pos
        assert end[1] <= high[1] + 0.01  # tracked to the clipped target, not past it
        assert np.linalg.norm(end - target) < np.linalg.norm(start - target)
    finally:
        env.close()


# ---------------------------------------------------------------- N3, N4: PPO as the authors ran it
ppo = load_recipe("examples/ppo/ppo.py")


def test_the_paper_ppo_preset_is_the_authors_gaussian_reward_scaling_and_clipped_value():
    assert {
        k: ppo.PRESETS["paper"][k] for k in ("distribution", "reward_scaling", "clip_value")
    } == {
        "distribution": "gaussian",
        "reward_scaling": True,
        "clip_value": True,
    }
    default = ppo.PPOConfig()
    assert (default.distribution, default.reward_scaling, default.clip_value) == (
        "hybrid",
        False,
        False,
    )
    with pytest.raises(ValueError, match="needs --layout flat"):
        ppo.PPOConfig(distribution="gaussian", layout="composite").check()


def test_the_gaussian_actor_is_unbounded_and_the_env_decodes_its_samples_as_clipped():
    from torchrl_raps.modules import make_actor

    env = make_env("toy", "lift", seed=0)
    library = primitive_transform_of(env).library
    actor = make_actor(env, hidden=16, gaussian=True)
    torch.manual_seed(0)
    td = actor(env.reset().expand(256).clone())
    action = td["action"]
    assert action.abs().max() > 1.5  # std 1 at init: samples leave [-1, 1]
    assert torch.allclose(td["scale"], torch.ones_like(td["scale"]))  # state-independent, e^0
    expected = torch.distributions.Normal(td["loc"], td["scale"]).log_prob(action).sum(-1)
    assert torch.allclose(td["action_log_prob"], expected, atol=1e-5)
    assert library.decode(action[0]).name in library.names  # the env takes any real vector
    # a paper library reads an out-of-range action as the clipped one, as the authors' env did
    # (np.clip to the action space, then the argmax of the clipped scores)
    from torchrl_raps.primitives import metaworld_library

    paper = metaworld_library()
    for row in 2.0 * torch.randn(200, paper.flat_dim):
        raw, clipped = paper.decode(row), paper.decode(row.clamp(-1.0, 1.0))
        assert raw.index == clipped.index
        np.testing.assert_array_equal(raw.physical_args, clipped.physical_args)
    with pytest.raises(ValueError, match="gaussian=True\\) needs a flat action vector"):
        make_actor(make_env("toy", "lift", layout="composite"), gaussian=True)


def _vec_normalize_rewards(rewards, dones, gamma, clip=10.0, eps=1e-8):
    # stable-baselines3's VecNormalize(norm_obs=False), step by step over (envs, T) numpy arrays
    mean, var, count = 0.0, 1.0, 1e-4
    returns = np.zeros(rewards.shape[0])
    out = np.empty_like(rewards)
    for t in range(rewards.shape[1]):
        returns = returns * gamma + rewards[:, t]
        batch_mean, batch_var, n = returns.mean(), returns.var(), returns.size
        delta, total = batch_mean - mean, count + n
        m2 = var * count + batch_var * n + delta**2 * count * n / total
        mean, var, count = mean + delta * n / total, m2 / total, total
        out[:, t] = np.clip(rewards[:, t] / np.sqrt(var + eps), -clip, clip)
        returns[dones[:, t]] = 0.0
    return out


def test_return_scaling_matches_vec_normalize_across_batches_and_episode_ends():
    from torchrl_raps.training import ReturnScaler

    rng = np.random.default_rng(0)
    rewards = rng.random((2, 12)) * (rng.random((2, 12)) < 0.4)
    dones = np.zeros((2, 12), dtype=bool)
    dones[:, 4::5] = True
    expected = _vec_normalize_rewards(rewards, dones, gamma=0.8)
    scaler = ReturnScaler(gamma=0.8, num_envs=2)
    got = []
    for part in (slice(0, 7), slice(7, 12)):  # the running return carries over to the next batch
        batch = TensorDict(
            {
                "next": {
                    "reward": torch.tensor(rewards[:, part], dtype=torch.float32).unsqueeze(-1),
                    "done": torch.tensor(dones[:, part]).unsqueeze(-1),
                }
            },
            batch_size=[2, part.stop - part.start],
        )
        scaler(batch)
        assert torch.equal(
            batch["next", "reward_unscaled"],
            torch.tensor(rewards[:, part], dtype=torch.float32).unsqueeze(-1),
        )
        got.append(batch["next", "reward"].squeeze(-1).double().numpy())
    np.testing.assert_allclose(np.concatenate(got, 1), expected, rtol=1e-5)
    state = scaler.state_dict()  # what a snapshot keeps
    assert set(state) == {"returns", "mean", "var", "count"}


def test_the_paper_ppo_runs_with_the_gaussian_scaling_and_clipped_value(tmp_path):
    summary = ppo.main(
        [
            "--preset",
            "debug",
            "--distribution",
            "gaussian",
            "--reward_scaling",
            "true",
            "--clip_value",
            "true",
            "--run_dir",
            str(tmp_path / "run"),
        ]
    )
    assert summary["frames"] == 40 and summary["updates"] > 0


# ---------------------------------------------------------------- #14: the authors' cameras
AUTHORS_CAMERAS = {  # rlkit/experiments/.../dreamer_v2_single_task_primitives*.py
    ("metaworld", "drawer-open"):
        (0.38227, (0.21052547, 0.32329237, 0.587819), 141.328125, -53.2031),
    ("robosuite", "Lift"): (0.26131, (-0.13467, -0.08086, 0.89875), 30.234, -34.219),
    ("robosuite", "Door"): (0.95325, (-0.30495, -0.43945, 0.94920), -125.859, -29.0625),
}  # fmt: skip


@pytest.mark.slow  # two envs of each suite, rendered
@pytest.mark.parametrize("suite, task", list(AUTHORS_CAMERAS))
def test_pixels_come_from_the_authors_free_camera_and_the_stock_ones_stay(suite, task):
    import mujoco

    from torchrl_raps.envs.rendering import FreeCamera, MujocoFrameRenderer

    distance, lookat, azimuth, elevation = AUTHORS_CAMERAS[suite, task]
    env = make_env(suite, task, action_space="raw", seed=0)
    robot = env.base_env if hasattr(env, "base_env") else env
    try:
        env.reset()
        assert robot._render_camera() == FreeCamera(distance, lookat, azimuth, elevation)
        frame = robot.render(64)
        by_hand = mujoco.MjvCamera()
        by_hand.type = mujoco.mjtCamera.mjCAMERA_FREE
        by_hand.distance, by_hand.azimuth, by_hand.elevation = distance, azimuth, elevation
        by_hand.lookat[:] = lookat
        renderer = MujocoFrameRenderer(robot.model, 64, 64, by_hand)
        try:
            expected = renderer.render(robot.data)
        finally:
            renderer.close()
        assert np.array_equal(frame, expected) and frame.std() > 10  # that pose, and not blank
    finally:
        env.close()
    stock = "corner" if suite == "metaworld" else "agentview"
    env = make_env(suite, task, action_space="raw", seed=0, camera=stock)
    robot = env.base_env if hasattr(env, "base_env") else env
    try:
        env.reset()
        assert robot._render_camera() == stock and not np.array_equal(robot.render(64), frame)
    finally:
        env.close()
    with pytest.raises(ValueError, match="'paper' \\(the authors'\\)"):
        make_env(suite, task, action_space="raw", seed=0, camera="nowhere")


# ---------------------------------------------------------------- #16a: the Kitchen's physics
def test_the_kitchen_can_run_the_authors_arm_servos_and_weld_for_comparison():
    from torchrl_raps.envs.kitchen import _N_ARM, _base_model

    ours, theirs = _base_model("project"), _base_model("authors")
    weld = ours.equality("raps_ee_weld").id
    assert (ours.actuator_gainprm[:_N_ARM, 0] == 0).all()  # servos off, gravity compensated
    assert (ours.body_gravcomp > 0).any() and ours.eq_solref[weld, 0] == 0.01
    assert ours.site(ours.eq_obj2id[weld]).name == "end_effector"
    # the authors': kp 870 / 120 servos (ctrl 0), no gravcomp, solref 0.02, welded at link7
    assert theirs.actuator_gainprm[:_N_ARM, 0].tolist() == [870.0] * 4 + [120.0] * 3
    assert (theirs.body_gravcomp == 0).all() and theirs.eq_solref[weld, 0] == 0.02
    assert theirs.site(theirs.eq_obj2id[weld]).name == "raps_link7_site"
    with pytest.raises(ValueError, match='needs control="sim_step"'):
        make_env("kitchen", "microwave", action_space="raw", physics="authors")
    with pytest.raises(ValueError, match="unknown physics"):
        make_env("kitchen", "microwave", physics="mujoco-py")


# ---------------------------------------------------------------- N7: Robosuite gripper phases
def test_a_robosuite_grasp_outside_the_box_does_not_move_the_arm():
    # the authors' close/open_gripper step robosuite with policy_step=False: the OSC keeps its goal.
    # A zero arm delta used to re-anchor it at the hand, clipped into the box: Lift starts outside
    # the box (x < 0, z > 1), so every gripper step pulled the arm in
    env = make_env("robosuite", "Lift", seed=0)
    try:
        robot, library = env.base_env, primitive_transform_of(env).library
        td = env.reset()
        low, high = robot.workspace
        start = robot.robot_state().ee_pos
        assert not ((start >= low) & (start <= high)).all()  # outside the box
        td["action"] = library.encode("grasp")
        td = step_mdp(env.step(td))
        assert np.linalg.norm(robot.robot_state().ee_pos - start) < 0.005
        assert robot.robot_state().gripper < 0.5  # the fingers did close
        # an arm command still goes to the clipped target (and so pulls the hand inward)
        td["action"] = library.encode("go_to_pose", 0.0, 0.0, 0.05)
        env.step(td)
        assert np.linalg.norm(robot.robot_state().ee_pos - start) > 0.01
    finally:
        env.close()
