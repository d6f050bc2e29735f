"""HybridSACLoss (composite layout): hybrid bandits, both temperatures, K = 1 against stock SACLoss,
the value target by hand, gradient routing, the critic's masking, reductions, and a stock
Collector + ReplayBuffer + SoftUpdate run."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Composite, LazyTensorStorage, OneHot, ReplayBuffer, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type
from torchrl.modules import TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import (
    HybridHead,
    HybridQValueNetwork,
    arg_mask,
    make_composite_actor,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.objectives import HybridSACLoss, hybrid_soft_value, temperature_loss
from torchrl_raps.primitives import PrimitiveLibrary, full_library

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
OBS = 4
ACTION_KEYS = [("action", "primitive"), ("action", "args")]


def _library(*names: str) -> PrimitiveLibrary:
    return PrimitiveLibrary([full_library().primitive(n) for n in names])


BANDIT = _library("lift", "push", "go_to_pose")  # K = 3, args 1 + 1 + 3 = 5


def _networks(library: PrimitiveLibrary, hidden: int = 32):
    """(head, actor, qvalue) on an ``OBS``-dim observation."""
    head = HybridHead(hidden, library.num_primitives, library.num_args, min_std=1e-4)
    net = nn.Sequential(nn.Linear(OBS, hidden), nn.ELU(), nn.Linear(hidden, hidden), nn.ELU(), head)
    actor = make_composite_actor(net, ["observation"], return_log_prob=False)
    critic = HybridQValueNetwork(nn.Identity(), OBS, arg_mask(library), hidden=hidden, num_layers=2)
    qvalue = ValueOperator(
        critic, in_keys=["observation", *ACTION_KEYS], out_keys=["state_action_value"]
    )
    return head, actor, qvalue


def _loss(library: PrimitiveLibrary = BANDIT, *, gamma: float = 0.9, **kwargs):
    head, actor, qvalue = _networks(library)
    loss = HybridSACLoss(actor, qvalue, arg_mask=arg_mask(library), **kwargs)
    assert loss.make_value_estimator(gamma=gamma) is loss
    return head, actor, loss


def _bandit_reward(td: TensorDict) -> torch.Tensor:
    """lift pays 1 only with its arg in (0.45, 0.75); push always 0.1 (a trap); go_to_pose 0."""
    k = td["action", "primitive"].argmax(-1)
    in_band = ((td["action", "args"][..., 0] - 0.6).abs() < 0.15).float()
    return torch.where(k == 0, in_band, torch.where(k == 1, 0.1, 0.0)).unsqueeze(-1)


def _transitions(td: TensorDict, generator: torch.Generator | None = None) -> TensorDict:
    """One-step episodes: the reward of the action, then a terminal next state."""
    n = td.shape[0]
    done = torch.ones(n, 1, dtype=torch.bool)
    td["next"] = TensorDict(
        observation=torch.randn(n, OBS, generator=generator),
        reward=_bandit_reward(td),
        done=done,
        terminated=done.clone(),
        batch_size=[n],
    )
    return td.exclude("params")


def _random_batch(n: int, library: PrimitiveLibrary = BANDIT, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    k = torch.randint(library.num_primitives, (n,), generator=g)
    action = TensorDict(
        primitive=F.one_hot(k, library.num_primitives),
        args=torch.rand(n, library.num_args, generator=g) * 2 - 1,
        batch_size=[n],
    )
    return _transitions(
        TensorDict(observation=torch.randn(n, OBS, generator=g), action=action, batch_size=[n]), g
    )


def _total(out: TensorDict) -> torch.Tensor:
    return (
        out["loss_actor"]
        + out["loss_qvalue"]
        + out["loss_alpha_discrete"]
        + out["loss_alpha_continuous"]
    )


# ---------------------------------------------------------------------- pure math
def test_soft_value_and_temperature_loss_match_hand_computed_values():
    log_probs = torch.tensor([[0.2, 0.8]]).log()
    args_log_prob, q = torch.tensor([[0.5, -1.0]]), torch.tensor([[1.0, 3.0]])
    v = hybrid_soft_value(log_probs, args_log_prob, q, alpha_discrete=0.1, alpha_continuous=0.2)
    expected = 0.2 * (1.0 - 0.2 * 0.5 - 0.1 * math.log(0.2)) + 0.8 * (
        3.0 + 0.2 * 1.0 - 0.1 * math.log(0.8)
    )
    torch.testing.assert_close(v, torch.tensor([expected]))
    # a primitive of probability 0 contributes nothing (no 0 * -inf NaN)
    v0 = hybrid_soft_value(
        torch.tensor([0.0, -math.inf]),
        torch.zeros(2),
        torch.tensor([2.0, 9.0]),
        alpha_discrete=1.0,
        alpha_continuous=1.0,
    )
    assert float(v0) == 2.0
    log_alpha = torch.tensor(0.3, requires_grad=True)
    out = temperature_loss(log_alpha, torch.tensor([1.0, 2.0]), torch.tensor([0.5, -1.0]))
    out.backward()
    assert out.item() == pytest.approx(0.3 * ((0.5 + 3.0) / 2))
    assert float(log_alpha.grad) == pytest.approx(1.75)


def test_default_target_entropies_and_bad_arguments():
    _, _, loss = _loss()
    assert float(loss.target_entropy_discrete) == pytest.approx(0.5 * math.log(3))
    torch.testing.assert_close(loss.target_entropy_continuous, torch.tensor([-1.0, -1.0, -3.0]))
    _, actor, qvalue = _networks(BANDIT)
    mask = arg_mask(BANDIT)
    with pytest.raises(ValueError, match="log K"):
        # log 3 = 1.1
        HybridSACLoss(actor, qvalue, arg_mask=mask, target_entropy_discrete=2.0)
    with pytest.raises(ValueError, match="alpha_init_continuous must be > 0"):
        HybridSACLoss(actor, qvalue, arg_mask=mask, alpha_init_continuous=0.0)
    with pytest.raises(TypeError, match="arg_mask="):
        HybridSACLoss(actor, qvalue)
    with pytest.raises(ValueError, match=r"\(K, A\) bool mask"):
        HybridSACLoss(actor, qvalue, arg_mask=torch.full((3, 5), 0.5))
    with pytest.raises(ValueError, match="reduction must be"):
        HybridSACLoss(actor, qvalue, arg_mask=mask, reduction="max")
    spec = Composite(primitive=OneHot(3), args=Bounded(-1, 1, (5,)))
    with pytest.raises(ValueError, match="does not match the action spec"):
        HybridSACLoss(actor, qvalue, arg_mask=mask[:, :4], action_spec=spec)
    # a spec without a mask: every primitive reads every arg, and SAC's -dim is -A for each
    from_spec = HybridSACLoss(actor, qvalue, action_spec=Composite(action=spec))
    assert from_spec.arg_mask.all() and from_spec.arg_mask.shape == (3, 5)
    torch.testing.assert_close(from_spec.target_entropy_continuous, torch.full((3,), -5.0))


@pytest.mark.parametrize("args_entropy", ["chosen", "all"])
def test_with_equal_critic_values_only_chosen_args_entropy_moves_the_logits(args_entropy):
    """Q = 0 for every choice and uniform logits: what is left to prefer a choice is the args'
    entropy term. Over each choice's own args (1, 1 and 3 here) it differs between choices and
    pushes the logits; over all args ("all") it is the same for every choice and does not."""
    torch.manual_seed(0)
    head, _, loss = _loss(args_entropy=args_entropy)
    k, a = BANDIT.num_primitives, BANDIT.num_args
    with torch.no_grad():
        for param in loss.qvalue_network_params.values(True, True):
            param.zero_()
        head.linear.weight[:k] = 0.0
        head.linear.bias[:k] = 0.0
    out = loss(_random_batch(64))
    out["loss_actor"].backward()
    logit_grad = head.linear.bias.grad[:k].abs().max()
    if args_entropy == "all":
        assert logit_grad < 1e-6  # float32 rounding
        expected = torch.full((k,), -float(a))
    else:
        assert logit_grad > 1e-3
        expected = torch.tensor([-1.0, -1.0, -3.0])
    torch.testing.assert_close(loss.target_entropy_continuous, expected)
    # the args' heads are still trained, every arg's (loc and scale rows)
    assert head.linear.weight.grad[k:].abs().sum(-1).gt(0).all()


def test_args_entropy_all_is_one_log_prob_for_every_choice_and_bad_values_are_refused():
    torch.manual_seed(0)
    _, _, loss = _loss(args_entropy="all")
    batch = _random_batch(16)
    _, _, args_log_prob = loss._policy(batch)
    assert args_log_prob.shape == (16, BANDIT.num_primitives)
    torch.testing.assert_close(args_log_prob, args_log_prob[:, :1].expand_as(args_log_prob))
    _, actor, qvalue = _networks(BANDIT)
    with pytest.raises(ValueError, match=r"args_entropy must be one of \('chosen', 'all'\)"):
        HybridSACLoss(actor, qvalue, arg_mask=arg_mask(BANDIT), args_entropy="own")


# ---------------------------------------------------------------------- learning
def test_hybrid_bandit_learns_the_right_primitive_and_an_argument_in_the_band():
    torch.manual_seed(0)
    _, actor, loss = _loss(alpha_init_discrete=0.05, alpha_init_continuous=0.05)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    replay = ReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=256)
    # uniform primitives and args: the band is 15% of lift's arg
    replay.extend(_random_batch(1000))
    for _ in range(400):
        with torch.no_grad():
            replay.extend(
                _transitions(actor(TensorDict(observation=torch.randn(32, OBS), batch_size=[32])))
            )
        out = loss(replay.sample())
        optim.zero_grad()
        _total(out).backward()
        optim.step()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        mode = actor(TensorDict(observation=torch.randn(200, OBS), batch_size=[200]))
    chosen = mode["action", "primitive"].argmax(-1)
    assert (chosen == BANDIT.index("lift")).all(), (
        f"mode picked {chosen.bincount(minlength=3).tolist()}"
    )
    arg = mode["action", "args"][:, 0]
    assert ((arg - 0.6).abs() < 0.15).all(), f"lift's arg in [{arg.min():.3f}, {arg.max():.3f}]"
    assert out["entropy_discrete"] < 0.5 * math.log(3)  # it committed


def _set_head(head: HybridHead, *, logits: list[float], scale_bias: float) -> None:
    k, a = head.num_primitives, head.num_args
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.zero_()
        head.linear.bias[:k] = torch.tensor(logits)
        head.linear.bias[k + a :] = scale_bias


@pytest.mark.parametrize("regime", ["spread", "committed"])
def test_both_temperatures_move_toward_their_targets(regime):
    head, _, loss = _loss(alpha_init_discrete=0.5, alpha_init_continuous=0.5)
    if regime == "spread":
        # uniform over K, pre-tanh std 0.69: both entropies above target
        _set_head(head, logits=[0.0, 0.0, 0.0], scale_bias=0.0)
    else:
        # all mass on lift, std ~1e-4: both entropies below target
        _set_head(head, logits=[30.0, 0.0, 0.0], scale_bias=-30.0)
    batch = _random_batch(64)
    out = loss(batch)
    high = regime == "spread"
    assert (out["entropy_discrete"] > loss.target_entropy_discrete) == high
    # the continuous target is the chosen primitive's: -1 for lift, -(1 + 1 + 3) / 3 on average
    # when uniform
    target_c = -5.0 / 3 if high else -1.0
    assert (out["entropy_continuous"] > target_c) == high
    alphas = [loss.log_alpha_discrete, loss.log_alpha_continuous]
    grads = torch.autograd.grad(out["loss_alpha_discrete"] + out["loss_alpha_continuous"], alphas)
    # d loss / d log_alpha = entropy - target: positive above the target (alpha goes down),
    # negative below it
    assert float(grads[0]) == pytest.approx(
        float(out["entropy_discrete"] - loss.target_entropy_discrete), abs=1e-5
    )
    assert float(grads[1]) == pytest.approx(float(out["entropy_continuous"]) - target_c, abs=1e-3)
    optim = torch.optim.SGD(alphas, lr=0.05)
    before = (float(out["alpha_discrete"]), float(out["alpha_continuous"]))
    # the policy is fixed: only the temperatures move
    for _ in range(5):
        out = loss(batch)
        optim.zero_grad()
        (out["loss_alpha_discrete"] + out["loss_alpha_continuous"]).backward()
        optim.step()
    after = (float(loss.alpha_discrete), float(loss.alpha_continuous))
    assert all((a < b) == high and a != b for a, b in zip(after, before)), (before, after)


# ---------------------------------------------------------------------- K = 1 is stock SAC
class _ArgsOnly(nn.Module):
    """The hybrid network without its single logit: ``(loc, scale)`` for a tanh-normal actor."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, observation: torch.Tensor):
        _, loc, scale = self.net(observation)
        return loc, scale


class _FlatCritic(HybridQValueNetwork):
    """The same critic on a flat action: the one-hot of the only primitive is a constant 1."""

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return super().forward(
            observation, torch.ones_like(action[..., :1], dtype=torch.int64), action
        )


def test_a_single_primitive_gives_the_losses_and_gradients_of_stock_sac():
    library = _library("go_to_pose")  # K = 1, A = 3
    torch.manual_seed(0)
    head, hybrid_actor, hybrid_q = _networks(library)
    stock_net = _ArgsOnly(copy.deepcopy(hybrid_actor.module[0].module))
    stock_head = stock_net.net[-1]
    stock_actor = make_tanh_normal_actor(stock_net, ["observation"], return_log_prob=False)
    stock_critic = _FlatCritic(nn.Identity(), OBS, arg_mask(library), hidden=32, num_layers=2)
    stock_critic.load_state_dict(hybrid_q.module.state_dict())
    stock_q = ValueOperator(stock_critic, in_keys=["observation", "action"])

    alpha = 0.3
    hybrid = HybridSACLoss(
        hybrid_actor, hybrid_q, arg_mask=arg_mask(library), alpha_init_continuous=alpha
    )
    stock = SACLoss(stock_actor, stock_q, num_qvalue_nets=2, alpha_init=alpha, target_entropy=-3.0)
    for loss in (hybrid, stock):
        loss.make_value_estimator(gamma=0.9)
    # the twin critics are re-sampled at construction: give stock's the hybrid's (and targets)
    for name in ("qvalue_network_params", "target_qvalue_network_params"):
        src, dst = getattr(hybrid, name), getattr(stock, name)
        for key, value in src.items(True, True):
            dst.get(key).data.copy_(value.data)

    g = torch.Generator().manual_seed(1)
    n = 32
    args = torch.rand(n, 3, generator=g) * 2 - 1
    done = torch.rand(n, 1, generator=g) < 0.3
    next_td = dict(
        observation=torch.randn(n, OBS, generator=g),
        reward=torch.randn(n, 1, generator=g),
        done=done,
        terminated=done.clone(),
    )
    obs = torch.randn(n, OBS, generator=g)
    batch_hybrid = TensorDict(
        observation=obs,
        action=TensorDict(primitive=torch.ones(n, 1, dtype=torch.int64), args=args, batch_size=[n]),
        next=TensorDict(next_td, [n]),
        batch_size=[n],
    )
    batch_stock = TensorDict(
        observation=obs, action=args, next=TensorDict(next_td, [n]).clone(), batch_size=[n]
    )

    torch.manual_seed(7)  # the same draws: the target's args at s', then the actor's at s
    out_h = hybrid(batch_hybrid)
    torch.manual_seed(7)
    out_s = stock(batch_stock)
    close = dict(rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out_h["loss_actor"], out_s["loss_actor"], **close)
    torch.testing.assert_close(out_h["loss_qvalue"], out_s["loss_qvalue"], **close)
    torch.testing.assert_close(out_h["loss_alpha_continuous"], out_s["loss_alpha"], **close)
    torch.testing.assert_close(out_h["entropy_continuous"], out_s["entropy"], **close)
    torch.testing.assert_close(out_h["alpha_continuous"], out_s["alpha"])
    assert float(out_h["loss_alpha_discrete"]) == 0.0 and float(out_h["entropy_discrete"]) == 0.0
    torch.testing.assert_close(batch_hybrid["td_error"], batch_stock["td_error"], **close)

    (out_h["loss_actor"] + out_h["loss_qvalue"]).backward()
    (out_s["loss_actor"] + out_s["loss_qvalue"]).backward()
    # the args rows of the head (loc, scale); row 0 is the single logit, which stock SAC never reads
    torch.testing.assert_close(
        head.linear.weight.grad[1:], stock_head.linear.weight.grad[1:], **close
    )
    for key, value in hybrid.qvalue_network_params.items(True, True):
        if value.requires_grad:
            torch.testing.assert_close(
                value.grad, stock.qvalue_network_params.get(key).grad, **close
            )


# ---------------------------------------------------------------------- gradient routing, masking
def test_gradients_reach_the_logits_and_the_argument_heads_and_nothing_else():
    torch.manual_seed(0)
    head, _, loss = _loss()
    out = loss(_random_batch(64))
    k, a = BANDIT.num_primitives, BANDIT.num_args
    out["loss_actor"].backward(retain_graph=True)
    grad = head.linear.weight.grad
    assert grad[:k].abs().sum(-1).gt(0).all(), "no gradient to some primitive's logit"
    assert grad[k : k + a].abs().sum(-1).gt(0).all(), "no gradient to some arg's loc"
    assert grad[k + a :].abs().sum(-1).gt(0).all(), "no gradient to some arg's scale"
    critic = [p for p in loss.qvalue_network_params.values(True, True) if p.requires_grad]
    assert all(p.grad is None or not p.grad.any() for p in critic), (
        "the actor loss moved the critics"
    )
    head.linear.weight.grad = None
    out["loss_qvalue"].backward()
    assert head.linear.weight.grad is None or not head.linear.weight.grad.any(), (
        "the critic loss moved the actor"
    )
    assert all(p.grad is not None and p.grad.any() for p in critic)


def test_the_critic_sees_only_the_chosen_primitives_args():
    torch.manual_seed(0)
    _, _, loss = _loss()
    batch = _random_batch(64)
    noisy = batch.clone()
    chosen = noisy["action", "primitive"].float() @ arg_mask(BANDIT).float()
    noisy["action", "args"] = torch.where(
        chosen.bool(), noisy["action", "args"], torch.randn_like(chosen) * 5
    )
    torch.manual_seed(3)
    out = loss(batch)
    torch.manual_seed(3)
    out_noisy = loss(noisy)
    assert float(out["loss_qvalue"]) == float(out_noisy["loss_qvalue"])
    # the chosen primitive's args do matter
    moved = batch.clone()
    moved["action", "args"] = moved["action", "args"] + 0.5
    torch.manual_seed(3)
    assert float(loss(moved)["loss_qvalue"]) != float(out["loss_qvalue"])


def test_set_keys_reaches_the_value_target():
    torch.manual_seed(0)
    _, _, loss = _loss()
    batch = _random_batch(32)
    torch.manual_seed(3)
    expected = loss(batch.clone())
    renamed = batch.clone()
    renamed["next", "bonus"] = renamed["next"].pop("reward")
    loss.set_keys(reward="bonus")
    torch.manual_seed(3)
    out = loss(renamed)
    torch.testing.assert_close(out["loss_qvalue"], expected["loss_qvalue"])
    # the renamed key is the one read
    renamed["next", "bonus"] = renamed["next", "bonus"] + 1.0
    torch.manual_seed(3)
    assert loss(renamed)["loss_qvalue"].item() != expected["loss_qvalue"].item()


# ---------------------------------------------------------------------- stock TorchRL pieces
def test_runs_with_a_stock_collector_replay_buffer_and_soft_update_on_the_toy_robot():
    torch.manual_seed(0)
    env = make_env("toy", "reach", layout="composite", seed=0)
    library = primitive_transform_of(env).library
    actor = make_hybrid_sac_actor(env, hidden=32)
    qvalue = make_hybrid_qvalue(env, hidden=32, library=library)
    loss = HybridSACLoss(actor, qvalue, arg_mask=arg_mask(library)).make_value_estimator(gamma=0.8)
    target_update = SoftUpdate(loss, tau=0.5)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    replay = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
    collector = Collector(
        env, actor, frames_per_batch=4, total_frames=8, auto_register_policy_transforms=False
    )
    target_before = loss.target_qvalue_network_params.clone()
    batches = 0
    for batch in collector:
        batches += 1
        assert batch["action", "primitive"].dtype == torch.int64
        assert (batch["action", "primitive"].sum(-1) == 1).all()
        assert env.action_spec.is_in(batch[0].select("action"))
        replay.extend(batch.reshape(-1))
        out = loss(replay.sample())
        assert all(torch.isfinite(v).all() for v in out.values())
        optim.zero_grad()
        _total(out).backward()
        optim.step()
        target_update.step()
        collector.update_policy_weights_()
    collector.shutdown()
    env.close()
    assert batches == 2
    moved = [
        (a - b).abs().max() > 0
        for a, b in zip(
            loss.target_qvalue_network_params.values(True, True), target_before.values(True, True)
        )
        if a.is_floating_point()
    ]
    assert any(moved), "SoftUpdate did not move the target critics"


def test_make_hybrid_sac_actor_rejects_the_flat_layout():
    env = make_env("toy", "reach", seed=0)
    with pytest.raises(ValueError, match="composite layout"):
        make_hybrid_sac_actor(env, hidden=32)
    with pytest.raises(ValueError, match="composite layout"):
        make_hybrid_qvalue(env, hidden=32)
    env.close()


@pytest.fixture
def sac_recipe():
    from _helpers import load_recipe

    return load_recipe("examples/sac/sac.py")


@pytest.mark.slow
def test_sac_recipe_debug_run_with_the_hybrid_loss(tmp_path, sac_recipe):
    run_dir = tmp_path / "hybrid"
    summary = sac_recipe.main(["--preset", "debug", "--loss", "hybrid", "--run_dir", str(run_dir)])
    assert summary["frames"] == 40 and summary["updates"] > 0
    assert summary["low_level_steps"] > 40
    logs = run_dir / "logs"
    for name in ("loss_alpha_discrete", "loss_alpha_continuous", "entropy_discrete"):
        assert list(logs.rglob(f"{name}*")), f"{name} was not logged"
    assert (run_dir / "checkpoint.pt").exists()


# ---------------------------------------------------------------------- the value target by hand
def _non_terminal_batch(n: int = 32, seed: int = 0) -> TensorDict:
    batch = _random_batch(n, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    batch["next", "done"] = torch.rand(n, 1, generator=g) < 0.25
    batch["next", "terminated"] = batch["next", "done"].clone()
    batch["next", "reward"] = torch.randn(n, 1, generator=g)
    return batch


def _critic_on(loss: HybridSACLoss, params, td: TensorDict) -> torch.Tensor:
    """``Q`` of one critic's ``params`` on ``td`` through the critic's plain ``forward``."""
    with params.to_module(loss.qvalue_network):
        return loss.qvalue_network(td.clone())["state_action_value"].squeeze(-1)


def test_a_non_terminal_value_target_with_two_temperatures_matches_a_hand_computation():
    torch.manual_seed(0)
    head, actor, loss = _loss(gamma=0.9, alpha_init_discrete=0.3, alpha_init_continuous=0.7)
    with torch.no_grad():  # the target critics differ from the online ones, as after updates
        for value in loss.target_qvalue_network_params.values(True, True):
            value.add_(0.05 * torch.randn_like(value))
    batch = _non_terminal_batch()
    torch.manual_seed(5)
    out = loss(batch.clone())

    # by hand: the same draw of the args at s' (the loss's first), then the formula spelled out
    torch.manual_seed(5)
    n, k = batch.shape[0], BANDIT.num_primitives
    mask = arg_mask(BANDIT)
    with torch.no_grad():
        logits, loc, scale = actor.module[0].module(batch["next", "observation"])
        args, per_arg = TanhNormal(loc, scale, event_dims=0).rsample_and_log_prob()
        log_pi = logits.log_softmax(-1)
        args_lp = (per_arg.unsqueeze(1) * mask).sum(-1)  # (n, K)
        q = (
            torch.stack(
                [
                    torch.stack(
                        [
                            _critic_on(
                                loss,
                                loss.target_qvalue_network_params[i],
                                TensorDict(
                                    observation=batch["next", "observation"],
                                    action=TensorDict(
                                        primitive=F.one_hot(torch.full((n,), j), k),
                                        args=args * mask[j],
                                        batch_size=[n],
                                    ),
                                    batch_size=[n],
                                ),
                            )
                            for j in range(k)
                        ],
                        -1,
                    )
                    for i in range(2)
                ]
            )
            .min(0)
            .values
        )
        v_next = (log_pi.exp() * (q - 0.7 * args_lp - 0.3 * log_pi)).sum(-1)
        not_done = (~batch["next", "terminated"]).float().squeeze(-1)
        target = batch["next", "reward"].squeeze(-1) + 0.9 * not_done * v_next
        pred = torch.stack(
            [_critic_on(loss, loss.qvalue_network_params[i], batch) for i in range(2)]
        )
        expected = F.smooth_l1_loss(pred, target.expand_as(pred), reduction="none").sum(0).mean()
    assert not_done.any() and not_done.lt(1).any()
    torch.testing.assert_close(out["loss_qvalue"], expected, rtol=1e-6, atol=1e-6)


def test_changing_the_target_critics_changes_the_critic_loss_and_not_the_actor_loss():
    torch.manual_seed(0)
    _, _, loss = _loss()
    batch = _non_terminal_batch()
    torch.manual_seed(3)
    before = loss(batch.clone())
    with torch.no_grad():
        for value in loss.target_qvalue_network_params.values(True, True):
            value.add_(0.1)
    torch.manual_seed(3)
    after = loss(batch.clone())
    assert abs(float(after["loss_qvalue"]) - float(before["loss_qvalue"])) > 1e-3
    assert float(after["loss_actor"]) == float(before["loss_actor"])


def test_temperature_losses_reach_only_the_temperatures_and_the_others_never_reach_them():
    torch.manual_seed(0)
    _, _, loss = _loss(alpha_init_discrete=0.3, alpha_init_continuous=0.7)
    out = loss(_non_terminal_batch())
    alphas = {"log_alpha_discrete", "log_alpha_continuous"}
    names, params = zip(*[(n, p) for n, p in loss.named_parameters() if p.requires_grad])

    def reached(value: torch.Tensor) -> set[str]:
        grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
        return {n for n, g in zip(names, grads) if g is not None and g.abs().sum() > 0}

    assert reached(out["loss_alpha_discrete"]) == {"log_alpha_discrete"}
    assert reached(out["loss_alpha_continuous"]) == {"log_alpha_continuous"}
    for key in ("loss_actor", "loss_qvalue"):
        moved = reached(out[key])
        assert moved and not moved & alphas, (key, moved & alphas)


def test_a_minus_inf_logit_contributes_nothing_even_with_a_discrete_temperature_above_one():
    logits = torch.tensor([1.0, -math.inf, 0.5], requires_grad=True)
    q = torch.tensor([2.0, 9.0, 1.0], requires_grad=True)
    log_probs = logits.log_softmax(-1)
    v = hybrid_soft_value(log_probs, torch.zeros(3), q, alpha_discrete=3.0, alpha_continuous=1.0)
    p = log_probs.detach().exp()
    expected = p[0] * (2.0 - 3.0 * p[0].log()) + p[2] * (1.0 - 3.0 * p[2].log())
    torch.testing.assert_close(v, expected)
    v.backward()
    assert torch.isfinite(logits.grad).all() and torch.isfinite(q.grad).all()
    assert float(q.grad[1]) == 0.0


# ---------------------------------------------------------------------- reductions and weights
def test_reduction_and_priority_weights_follow_sac_loss():
    torch.manual_seed(0)
    _, _, loss = _loss()
    batch = _non_terminal_batch()
    torch.manual_seed(3)
    mean = loss(batch.clone())
    loss.reduction = "none"
    torch.manual_seed(3)
    per_sample = loss(batch.clone())
    assert per_sample.batch_size == batch.batch_size and "alpha_discrete" not in per_sample
    loss.reduction = "sum"
    torch.manual_seed(3)
    total = loss(batch.clone())
    for key in ("loss_actor", "loss_qvalue", "loss_alpha_discrete", "loss_alpha_continuous"):
        torch.testing.assert_close(per_sample[key].mean(), mean[key])
        torch.testing.assert_close(per_sample[key].sum(), total[key])
    loss.reduction = "mean"
    weighted = batch.clone()
    weighted["priority_weight"] = torch.rand(batch.shape[0]) + 0.5
    torch.manual_seed(3)
    out = loss(weighted)
    w = weighted["priority_weight"]
    for key in ("loss_actor", "loss_qvalue"):
        torch.testing.assert_close(out[key], (per_sample[key] * w).sum() / w.sum())
    with pytest.warns(UserWarning, match="scalar_output_mode"):
        _loss(reduction="none")


class _PlainCritic(nn.Module):
    """A critic without ``every_primitive``: the loss runs it on the K-fold expanded batch."""

    def __init__(self, critic: HybridQValueNetwork) -> None:
        super().__init__()
        self.critic = critic

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.critic(*inputs)


def test_the_shared_pass_over_every_primitive_gives_the_expanded_batchs_losses_and_gradients():
    torch.manual_seed(0)
    _, actor, fast = _loss()
    plain_q = ValueOperator(
        _PlainCritic(copy.deepcopy(fast.qvalue_network.module)),
        in_keys=["observation", *ACTION_KEYS],
        out_keys=["state_action_value"],
    )
    plain = HybridSACLoss(actor, plain_q, arg_mask=arg_mask(BANDIT)).make_value_estimator(gamma=0.9)
    for name in ("qvalue_network_params", "target_qvalue_network_params"):
        for (_, src), (_, dst) in zip(
            getattr(fast, name).items(True, True), getattr(plain, name).items(True, True)
        ):
            dst.data.copy_(src.data)
    batch = _non_terminal_batch()
    outs = []
    for loss in (fast, plain):
        torch.manual_seed(3)
        out = loss(batch.clone())
        loss.zero_grad()
        _total(out).backward()
        outs.append((out, [p.grad for p in loss.qvalue_network_params.values(True, True)]))
    (out_fast, grads_fast), (out_plain, grads_plain) = outs
    for key in out_fast.keys():
        torch.testing.assert_close(out_fast[key], out_plain[key], rtol=1e-6, atol=1e-6)
    for a, b in zip(grads_fast, grads_plain):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("activation", [nn.ReLU, nn.ELU])
@pytest.mark.parametrize("grad", [False, True])
def test_the_copies_pass_is_vmaps_bit_for_bit_in_values_and_gradients(activation, grad):
    """every_primitive_of_copies (one baddbmm a layer for both critics) against torch.vmap of
    every_primitive over the same stacked params: equal to the last bit, on a (T, B) batch."""
    torch.manual_seed(0)
    mask = torch.rand(4, 6) < 0.5
    nets = [
        HybridQValueNetwork(nn.Identity(), 7, mask, hidden=16, num_layers=2, activation=activation)
        for _ in range(2)
    ]
    assert nets[0].stacks_copies
    params = TensorDict.from_modules(*nets)
    obs = torch.randn(3, 5, 7)
    args = torch.randn(3, 5, 4, 6, requires_grad=True)

    def one_copy(obs, args, copy_params):
        with copy_params.to_module(nets[0], preserve_module_state=False):
            return nets[0].every_primitive(obs, args)

    weights = [p for p in params.values(True, True) if p.requires_grad]
    results = []
    for run in (
        lambda: torch.vmap(one_copy, (None, None, 0))(obs, args, params),
        lambda: nets[0].every_primitive_of_copies(params, obs, args),
    ):
        with torch.set_grad_enabled(grad):
            q = run()
        assert q.shape == (2, 3, 5, 4, 1)
        grads = torch.autograd.grad(q.pow(2).sum(), [args, *weights]) if grad else ()
        results.append((q.detach(), grads))
    (q_vmap, grads_vmap), (q_copies, grads_copies) = results
    assert torch.equal(q_vmap, q_copies)
    assert all(torch.equal(a, b) for a, b in zip(grads_vmap, grads_copies, strict=True))


def test_a_critic_with_a_learned_encoder_is_mapped_over_its_copies_instead():
    from torchrl_raps.objectives.hybrid_critics import critic_values_every_choice

    torch.manual_seed(0)
    mask = torch.ones(2, 3, dtype=torch.bool)
    copies = [
        ValueOperator(
            HybridQValueNetwork(nn.Linear(7, 5), 5, mask, hidden=8, num_layers=1),
            in_keys=["observation", *ACTION_KEYS],
            out_keys=["state_action_value"],
        )
        for _ in range(2)
    ]
    assert not copies[0].module.stacks_copies  # weights of its own in the encoder: torch.vmap
    no_bias = HybridQValueNetwork(nn.Identity(), 7, mask, hidden=8, num_layers=1)
    assert no_bias.stacks_copies
    no_bias.mlp[0] = nn.Linear(12, 8, bias=False)
    assert not no_bias.stacks_copies  # a layer without a bias: torch.vmap too
    td = TensorDict(observation=torch.randn(4, 7), batch_size=[4])
    per_choice_args = torch.randn(4, 2, 3)
    q = critic_values_every_choice(
        copies[0],
        None,  # the K-fold expanded batch's function: not used when the module shares the pass
        td,
        per_choice_args,
        TensorDict.from_modules(*copies),
        primitive_key=ACTION_KEYS[0],
        args_key=ACTION_KEYS[1],
        value_key="state_action_value",
    )
    for i, critic in enumerate(copies):
        expected = critic.module.every_primitive(td["observation"], per_choice_args).squeeze(-1)
        torch.testing.assert_close(q[i], expected)


# ---------------------------------------------------------------------- a plain TorchRL env
class PickANumberEnv(EnvBase):
    """A one-step parameterized-action bandit built from plain TorchRL pieces, no robot.

    The action is ``Composite(primitive=OneHot(3), args=Bounded(-1, 1, (3,)))``: pick one of three
    choices and a number for each; choice ``k`` reads ``args[k]``. Choice 0 pays 1 when its number
    is in ``(0.45, 0.75)``, choice 1 always pays 0.1 (a trap), choice 2 pays 0. The observation is
    noise; with ``goal=True`` a ``"desired_goal"`` entry (noise too) is observed beside it.
    """

    def __init__(self, batch: int = 32, goal: bool = False) -> None:
        super().__init__(batch_size=[batch])
        observations = {"observation": Unbounded((batch, OBS))}
        if goal:
            observations["desired_goal"] = Unbounded((batch, 2))
        self.observation_spec = Composite(observations, shape=(batch,))
        self.full_action_spec = Composite(
            action=Composite(
                primitive=OneHot(3, shape=(batch, 3), dtype=torch.int64),
                args=Bounded(-1.0, 1.0, (batch, 3)),
                shape=(batch,),
            ),
            shape=(batch,),
        )
        self.reward_spec = Unbounded((batch, 1))
        self.goal = goal

    def _observe(self) -> TensorDict:
        n = self.batch_size[0]
        td = TensorDict(observation=torch.randn(n, OBS), batch_size=self.batch_size)
        if self.goal:
            td["desired_goal"] = torch.randn(n, 2)
        return td

    def _reset(self, tensordict=None) -> TensorDict:
        td = self._observe()
        td["done"] = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        td["terminated"] = td["done"].clone()
        return td

    def _step(self, tensordict: TensorDict) -> TensorDict:
        k = tensordict["action", "primitive"].argmax(-1)
        in_band = ((tensordict["action", "args"][..., 0] - 0.6).abs() < 0.15).float()
        reward = torch.where(k == 0, in_band, torch.where(k == 1, 0.1, 0.0)).unsqueeze(-1)
        td = self._observe()
        td["reward"] = reward
        td["done"] = torch.ones(*self.batch_size, 1, dtype=torch.bool)
        td["terminated"] = td["done"].clone()
        return td

    def _set_seed(self, seed: int | None) -> None:
        torch.manual_seed(seed)


PICK_MASK = torch.eye(3, dtype=torch.bool)


@pytest.mark.slow  # about a minute: 400 updates
def test_learns_a_parameterized_action_bandit_built_from_plain_torchrl_pieces():
    torch.manual_seed(0)
    env = PickANumberEnv()
    check_env_specs(env)
    actor = make_hybrid_sac_actor(env, hidden=32)
    qvalue = make_hybrid_qvalue(env, hidden=32, arg_mask=PICK_MASK)
    loss = HybridSACLoss(
        actor,
        qvalue,
        arg_mask=PICK_MASK,
        action_spec=env.full_action_spec,
        alpha_init_discrete=0.05,
        alpha_init_continuous=0.05,
    ).make_value_estimator(gamma=0.9)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    replay = ReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=256)
    for _ in range(30):  # uniform choices and numbers first
        replay.extend(env.rollout(1).reshape(-1))
    for _ in range(400):
        with torch.no_grad():
            replay.extend(env.rollout(1, actor).reshape(-1).exclude("params"))
        out = loss(replay.sample())
        optim.zero_grad()
        _total(out).backward()
        optim.step()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        mode = actor(env.reset())
    chosen = mode["action", "primitive"].argmax(-1)
    assert (chosen == 0).all(), f"mode picked {chosen.bincount(minlength=3).tolist()}"
    number = mode["action", "args"][:, 0]
    assert ((number - 0.6).abs() < 0.15).all(), f"in [{number.min():.3f}, {number.max():.3f}]"


def test_the_factories_alone_build_the_agent_for_a_goal_conditioned_env():
    torch.manual_seed(0)
    env = PickANumberEnv(batch=8, goal=True)
    keys = ["observation", "desired_goal"]
    actor = make_hybrid_sac_actor(env, in_keys=keys, hidden=16)
    qvalue = make_hybrid_qvalue(env, in_keys=keys, hidden=16)
    assert qvalue.out_keys == ["state_action_value"]
    loss = HybridSACLoss(actor, qvalue, action_spec=env.action_spec).make_value_estimator(gamma=0.9)
    assert loss.arg_mask.all()  # a spec alone: every choice reads every arg
    batch = env.rollout(1, actor).reshape(-1)
    out = loss(batch)
    _total(out).backward()
    head = actor.module[0].module.module[-1]
    assert head.linear.weight.grad.abs().sum() > 0
    # the goal is read: another goal, another value
    first = qvalue.module.encoder(batch["observation"], batch["desired_goal"])
    assert first.shape[-1] == OBS + 2
    moved = batch.clone()
    moved["desired_goal"] = moved["desired_goal"] + 1.0
    assert not torch.equal(qvalue(moved)["state_action_value"], qvalue(batch)["state_action_value"])
