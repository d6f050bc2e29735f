"""Dreamer-RAPS losses: loss math against hand-computed values, gradient isolation, LossModule
conventions (parameters and state_dict, make_value_estimator, reduction), REINFORCE on a bandit,
continuation weighting, a tiny end-to-end learner, shapes for horizons 5 and 15."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.utils import ValueEstimators

from torchrl_raps.modules import (
    DreamerRAPSWorldModel,
    HybridActionDistribution,
    explore_hybrid,
    make_latent_actor,
    make_latent_value,
)
from torchrl_raps.objectives import (
    DreamerRAPSActorLoss,
    DreamerRAPSModelLoss,
    DreamerRAPSValueLoss,
    continuation_weights,
    kl_balance_loss,
    lambda_return,
    raps_discount,
    reinforce_actor_loss,
)

torch.set_num_threads(1)
TINY = dict(stoch=4, deter=8, rssm_hidden=8, hidden=16, channels=2)
K, A = 3, 4
STEPS = 150  # of the end-to-end test


def _agent(
    num_primitives: int | None = K,
    action_dim: int = K + A,
    horizon: int = 5,
    gradient: str = "reinforce",
    **sizes,
):
    wm = DreamerRAPSWorldModel(action_dim=action_dim, **{**TINY, **sizes})
    actor = make_latent_actor(wm, num_primitives=num_primitives, hidden=16, num_layers=2)
    value_loss = DreamerRAPSValueLoss(make_latent_value(wm, hidden=16, num_layers=2))
    actor_loss = DreamerRAPSActorLoss(
        actor,
        wm,
        value_loss.target_value_network,
        horizon=horizon,
        gamma=raps_discount(horizon),
        gradient=gradient,
    )
    return wm, actor, actor_loss, value_loss


def _model_loss(wm, gamma):
    loss = DreamerRAPSModelLoss(wm, gamma=gamma)
    loss.set_keys(terminated="done")  # RAPS stores the time limit as terminal
    return loss


def _episodes(batch: int, steps: int, action_dim: int = K + A) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "pixels": torch.randint(
                0, 255, (batch, steps, 3, 64, 64), dtype=torch.uint8, generator=g
            ),
            "action": torch.rand(batch, steps, action_dim, generator=g) * 2 - 1,
            ("next", "pixels"): torch.randint(
                0, 255, (batch, steps, 3, 64, 64), dtype=torch.uint8, generator=g
            ),
            ("next", "reward"): torch.rand(batch, steps, 1, generator=g),
            ("next", "done"): torch.zeros(batch, steps, 1, dtype=torch.bool).index_fill_(
                1, torch.tensor([steps - 1]), True
            ),
        },
        [batch, steps],
    )


# ---------------------------------------------------------------------- pure math
def test_raps_discount_is_one_minus_one_over_horizon():
    assert raps_discount(5) == pytest.approx(0.8) and raps_discount(15) == pytest.approx(1 - 1 / 15)
    with pytest.raises(ValueError, match="positive int"):
        raps_discount(0)


def test_lambda_return_matches_the_recursion_by_hand():
    reward = torch.tensor([[1.0], [2.0], [3.0]])
    value = torch.tensor([[10.0], [20.0], [30.0]])  # V(s_1), V(s_2), V(s_3)
    disc = torch.tensor([[0.5], [0.8], [0.0]])
    lam = 0.5
    g2 = 3.0 + 0.0 * 30.0  # predicted terminal: nothing bootstrapped past it
    g1 = 2.0 + 0.8 * ((1 - lam) * 20.0 + lam * g2)
    g0 = 1.0 + 0.5 * ((1 - lam) * 10.0 + lam * g1)
    out = lambda_return(reward, value, disc, lam)
    torch.testing.assert_close(out.flatten(), torch.tensor([g0, g1, g2]))
    # batched [B, T, 1] equals the unbatched recursion row by row
    r, v, d = torch.rand(4, 6, 1), torch.rand(4, 6, 1), torch.rand(4, 6, 1)
    rows = torch.stack([lambda_return(r[i], v[i], d[i], 0.95) for i in range(4)])
    torch.testing.assert_close(lambda_return(r, v, d, 0.95), rows)
    with pytest.raises(ValueError, match=r"\[\*batch, T, 1\]"):
        lambda_return(torch.rand(3), torch.rand(3), torch.rand(3), 0.9)


def test_continuation_weights_zero_steps_after_a_predicted_terminal():
    disc = torch.tensor([[0.8], [0.0], [0.8], [0.8]])
    torch.testing.assert_close(
        continuation_weights(disc).flatten(), torch.tensor([1.0, 0.8, 0.0, 0.0])
    )


def test_kl_balance_free_nats_and_balance():
    mean, std = torch.zeros(2, 3), torch.ones(2, 3)
    loss, kl = kl_balance_loss(mean, std, mean, std, free_nats=1.0)
    assert float(kl) == 0.0 and float(loss) == pytest.approx(1.0)  # clamped at the free nats
    post_mean = torch.full((2, 3), 2.0, requires_grad=True)
    prior_mean = torch.zeros(2, 3, requires_grad=True)
    loss, kl = kl_balance_loss(post_mean, std, prior_mean, std, balance=0.8, free_nats=0.0)
    assert float(kl) == pytest.approx(6.0)  # 3 dims x 0.5 * 2^2
    loss.backward()
    # the prior is pulled with weight 0.8, the posterior with 0.2
    torch.testing.assert_close(prior_mean.grad.sum() / post_mean.grad.sum(), torch.tensor(-4.0))


def test_explore_hybrid_random_primitive_rate_and_arg_noise():
    torch.manual_seed(0)
    action = torch.cat([torch.tensor([1.0, -1.0, -1.0]), torch.zeros(A)]).expand(20_000, K + A)
    out = explore_hybrid(action, K, random_prob=0.3, noise=0.3)
    changed = (out[:, :K].argmax(-1) != 0).float().mean()
    # a random primitive is the same one 1/3 of the time
    assert changed == pytest.approx(0.3 * 2 / 3, abs=0.02)
    assert out[:, K:].std() == pytest.approx(0.3, abs=0.02)
    assert ((out[:, :K] == 1).sum(-1) == 1).all()


def test_reinforce_moves_a_bandit_policy_to_its_optimum():
    """Reward 1 for primitive 1 and -(args - 0.5)^2: the policy goes to primitive 1, args 0.5."""
    torch.manual_seed(0)
    logits = torch.zeros(K, requires_grad=True)
    loc = torch.zeros(2, requires_grad=True)
    raw_scale = torch.zeros(2, requires_grad=True)
    optim = torch.optim.Adam([logits, loc, raw_scale], lr=0.05)
    for _ in range(300):
        dist = HybridActionDistribution(
            logits.expand(256, K),
            loc.expand(256, 2),
            torch.nn.functional.softplus(raw_scale).expand(256, 2) + 0.05,
        )
        action = dist.sample()
        reward = (action[:, :K].argmax(-1) == 1).float() - (action[:, K:] - 0.5).pow(2).sum(-1)
        advantage = (reward - reward.mean()).unsqueeze(-1)
        ones = torch.ones_like(advantage)
        loss = reinforce_actor_loss(
            dist.log_prob(action).unsqueeze(-1), advantage, ones, dist.entropy().unsqueeze(-1), 1e-4
        )
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert torch.softmax(logits, -1)[1] > 0.95
    torch.testing.assert_close(torch.tanh(loc), torch.full((2,), 0.5), atol=0.1, rtol=0)


def test_the_dreamer_actor_loss_learns_a_narrow_band_bandit_in_imagination():
    """One imagined step; only primitive 2 pays, and only with its own arg in (0.35, 0.65); the
    other args are noise nothing reads. ``DreamerRAPSActorLoss`` (REINFORCE on the chosen args'
    log-prob, the target value as baseline) with ``DreamerRAPSValueLoss`` finds the primitive
    and the band; the imagined reward is the bandit's (``reward_fn``), not a learned head's."""
    torch.manual_seed(0)
    k, a = 4, 6  # primitive j reads arg j (j < 4); args 4 and 5 belong to nobody
    mask = torch.zeros(k, a, dtype=torch.bool)
    mask[torch.arange(k), torch.arange(k)] = True
    wm = DreamerRAPSWorldModel(action_dim=k + a, **TINY)
    actor = make_latent_actor(wm, num_primitives=k, hidden=32, num_layers=2, arg_mask=mask)
    value_loss = DreamerRAPSValueLoss(make_latent_value(wm, hidden=16, num_layers=1),
                                      target_update_period=10)  # fmt: skip

    def pays(state, belief, action):
        chosen, arg = action[..., :k].argmax(-1), action[..., k + 2]
        return ((chosen == 2) & ((arg - 0.5).abs() < 0.15)).float().unsqueeze(-1)

    loss = DreamerRAPSActorLoss(actor, wm, value_loss.target_value_network, horizon=1,
                                gamma=0.8, entropy_coeff=1e-3, reward_fn=pays)  # fmt: skip
    latent = {"state": torch.zeros(256, TINY["stoch"]), "belief": torch.zeros(256, TINY["deter"])}
    start = TensorDict(latent, batch_size=[256])
    optim = torch.optim.Adam([*actor.parameters(), *value_loss.parameters()], lr=3e-3)

    def deterministic_reward() -> float:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = actor(start[:1].clone())["action"]
        return pays(None, None, action).item()

    assert deterministic_reward() == 0.0
    for _ in range(300):
        losses, imagined = loss(start)
        optim.zero_grad()
        (losses["loss_actor"] + value_loss(imagined)["loss_value"]).backward()
        optim.step()
        value_loss.step()
    assert deterministic_reward() == 1.0
    assert float(imagined["reward"].mean()) > 0.5  # the sampling policy pays too


def test_the_latent_actor_with_an_arg_mask_scores_only_the_chosen_primitives_args():
    """``make_latent_actor(arg_mask=)`` (the Dreamer recipe's ``--score_args chosen``): the
    REINFORCE log-prob is log pi(k) + the chosen primitive's args' tanh-normal log-probs, by hand;
    an unchosen arg changes nothing, while the unmasked actor (the authors') scores it."""
    torch.manual_seed(0)
    mask = torch.tensor(
        [[True, False, False, False], [False, True, True, False], [False, False, False, True]]
    )
    wm = DreamerRAPSWorldModel(action_dim=K + A, **TINY)
    masked = make_latent_actor(wm, num_primitives=K, hidden=16, num_layers=2, arg_mask=mask)
    every = make_latent_actor(wm, num_primitives=K, hidden=16, num_layers=2)
    every.load_state_dict(masked.state_dict())
    latent = TensorDict(state=torch.randn(6, 4), belief=torch.randn(6, 8), batch_size=[6])
    dist, dist_every = masked.get_dist(latent), every.get_dist(latent)
    action = dist.sample()
    k = action[:, :K].argmax(-1)
    params = masked(latent.clone())
    args = action[:, K:]
    per_arg = torch.distributions.Normal(params["loc"], params["scale"]).log_prob(
        torch.atanh(args.clamp(-1 + 1e-6, 1 - 1e-6))
    ) - torch.log1p(-args.pow(2))
    by_hand = torch.log_softmax(params["logits"], -1).gather(-1, k[:, None]).squeeze(-1) + (
        per_arg * mask[k]
    ).sum(-1)
    torch.testing.assert_close(dist.log_prob(action), by_hand, atol=1e-4, rtol=1e-4)
    unchosen = action.clone()
    unchosen[:, K:] = torch.where(mask[k], args, -args.sign() * 0.9)
    torch.testing.assert_close(dist.log_prob(unchosen), dist.log_prob(action))
    assert (dist_every.log_prob(unchosen) - dist_every.log_prob(action)).abs().min() > 1e-3


# ---------------------------------------------------------------------- gradient isolation
@pytest.mark.parametrize("gradient", ["reinforce", "dynamics"])
def test_actor_loss_gives_no_gradient_to_the_world_model_or_value(gradient):
    torch.manual_seed(0)
    wm, actor, actor_loss, value_loss = _agent(gradient=gradient)
    batch = _episodes(2, 5)
    _model_loss(wm, 0.8)(batch)
    losses, _ = actor_loss(batch)
    losses["loss_actor"].backward()
    # The loss lists the world model among its parameters (a submodule it reads), but only the
    # actor's get a gradient.
    reached = {name for name, p in actor_loss.named_parameters() if p.grad is not None}
    assert reached == {"actor." + name for name, _ in actor.named_parameters()}
    assert all(p.grad.any() for p in actor.parameters())
    assert all(p.grad is None for p in wm.parameters())
    assert all(p.grad is None for p in value_loss.parameters())
    # and the world model is trainable again after the loss held it out
    assert all(p.requires_grad for p in wm.parameters())


def test_value_loss_gives_gradient_to_the_value_network_only():
    torch.manual_seed(0)
    wm, actor, actor_loss, value_loss = _agent()
    start = TensorDict(state=torch.randn(4, 4), belief=torch.randn(4, 8), batch_size=[4])
    _, imagined = actor_loss(start)
    value_loss(imagined)["loss_value"].backward()
    assert all(p.grad is not None and p.grad.any() for p in value_loss.value_network.parameters())
    assert all(p.grad is None for p in [*actor.parameters(), *wm.parameters()])


def test_reinforce_actor_gradient_is_the_score_function_at_stopped_latents():
    """Under REINFORCE the actor's gradient equals the one recomputed from the detached imagined
    trajectory alone: nothing flows through the imagined states or actions (no dynamics path)."""
    torch.manual_seed(0)
    wm, actor, actor_loss, value_loss = _agent(gradient="reinforce")
    start = TensorDict(state=torch.randn(4, 4), belief=torch.randn(4, 8), batch_size=[4])
    losses, imagined = actor_loss(start)
    assert not imagined["state"].requires_grad and not imagined["action"].requires_grad
    grads = torch.autograd.grad(losses["loss_actor"], list(actor.parameters()))
    dist = actor.get_dist(imagined.select("state", "belief"))
    baseline = value_loss.target_value_network(imagined.select("state", "belief"))["state_value"]
    manual = reinforce_actor_loss(
        dist.log_prob(imagined["action"]).unsqueeze(-1),
        imagined["lambda_target"] - baseline,
        imagined["continuation_weight"],
        dist.entropy().unsqueeze(-1),
        1e-4,
    )
    for got, want in zip(grads, torch.autograd.grad(manual, list(actor.parameters()))):
        torch.testing.assert_close(got, want)


def test_model_loss_gives_no_gradient_to_the_actor():
    torch.manual_seed(0)
    wm, actor, _, value_loss = _agent()
    batch = _episodes(2, 5)
    out = _model_loss(wm, 0.8)(batch)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert all(p.grad is None for p in actor.parameters())
    assert all(p.grad is None for p in value_loss.parameters())
    assert all(p.grad is not None for p in wm.parameters())


def test_imagined_steps_after_a_predicted_terminal_get_zero_weight():
    torch.manual_seed(0)
    wm, _, actor_loss, value_loss = _agent()
    with torch.no_grad():
        wm.continuation_head[-1].bias.fill_(-50.0)  # every imagined state is predicted terminal
    start = TensorDict(state=torch.randn(3, 4), belief=torch.randn(3, 8), batch_size=[3])
    _, imagined = actor_loss(start)
    weight = imagined["continuation_weight"].squeeze(-1)
    torch.testing.assert_close(
        weight, torch.tensor([1.0, 0, 0, 0, 0]).expand(3, 5), atol=1e-12, rtol=0
    )
    # nothing is bootstrapped past the terminal: the return is the first reward
    torch.testing.assert_close(
        imagined["lambda_target"][:, 0], imagined["reward"][:, 0], atol=1e-6, rtol=0
    )


def test_value_target_is_copied_every_period():
    wm, _, _, value_loss = _agent()
    value_loss = DreamerRAPSValueLoss(value_loss.value_network, target_update_period=100)
    with torch.no_grad():
        for p in value_loss.value_network.parameters():
            p.add_(1.0)
    online = next(iter(value_loss.value_network.parameters()))
    target = next(iter(value_loss.target_value_network.buffers()))
    assert not torch.equal(online, target)
    copies = [value_loss.step() for _ in range(100)]
    assert copies.count(True) == 1 and copies[-1]
    torch.testing.assert_close(online, target)
    assert not target.requires_grad
    assert len(list(value_loss.parameters())) == len(list(value_loss.value_network.parameters()))


# ---------------------------------------------------------------------- LossModule conventions
def test_parameters_named_parameters_and_state_dict_agree():
    wm, actor, actor_loss, value_loss = _agent()
    model_loss = _model_loss(wm, 0.8)
    for loss in (model_loss, actor_loss, value_loss):
        named = dict(loss.named_parameters())
        assert list(loss.parameters()) == list(named.values())
        state = loss.state_dict()
        assert set(named) <= set(state)
        for name, param in named.items():
            assert state[name].data_ptr() == param.data_ptr()
    # The value loss trains the online network; its target is saved but is not a parameter.
    online = {"value_network." + n for n, _ in value_loss.value_network.named_parameters()}
    assert set(dict(value_loss.named_parameters())) == online
    target = {n.replace("value_network.", "target_value_network.", 1) for n in online}
    assert target <= set(value_loss.state_dict())
    # The actor loss holds the actor, the world model and the target as ordinary submodules.
    assert dict(actor_loss.named_children()).keys() >= {"actor", "world_model", "target_value"}
    assert {id(p) for p in actor_loss.parameters()} == {
        id(p) for p in [*actor.parameters(), *wm.parameters()]
    }


def test_make_value_estimator_returns_self_and_sets_the_lambda_return():
    torch.manual_seed(0)
    wm, _, actor_loss, value_loss = _agent()
    assert actor_loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=0.0) is actor_loss
    assert actor_loss.lmbda == 0.0
    start = TensorDict(state=torch.randn(3, 4), belief=torch.randn(3, 8), batch_size=[3])
    _, imagined = actor_loss(start)
    # lambda = 0 is the one-step target r_t + d_t V_targ(s_{t+1}) (checked where s_{t+1} is kept)
    next_value = value_loss.target_value_network(imagined[:, 1:].select("state", "belief"))
    one_step = imagined["reward"][:, :-1] + imagined["discount"][:, :-1] * next_value["state_value"]
    torch.testing.assert_close(imagined["lambda_target"][:, :-1], one_step)
    with pytest.raises(NotImplementedError, match="TDLambda"):
        actor_loss.make_value_estimator(ValueEstimators.GAE)
    with pytest.raises(TypeError, match="gamma or lmbda"):
        actor_loss.make_value_estimator(lambda_=0.5)
    with pytest.raises(ValueError, match=r"lmbda must be in \[0, 1\]"):
        actor_loss.make_value_estimator(lmbda=1.5)


@pytest.mark.parametrize("gradient", ["reinforce", "dynamics"])
def test_reduction_none_returns_the_per_step_losses(gradient):
    wm, _, actor_loss, value_loss = _agent(gradient=gradient)
    start = TensorDict(state=torch.randn(3, 4), belief=torch.randn(3, 8), batch_size=[3])
    per_loss = {}
    for reduction in ("none", "mean", "sum"):
        actor_loss.reduction = value_loss.reduction = reduction
        torch.manual_seed(0)  # the same imagined rollout for each reduction
        losses, imagined = actor_loss(start)
        per_loss[reduction] = (losses["loss_actor"], value_loss(imagined)["loss_value"])
    for per_step, mean, total in zip(*per_loss.values()):
        assert per_step.shape == imagined.batch_size == (3, 5)
        torch.testing.assert_close(per_step.mean(), mean)
        torch.testing.assert_close(per_step.sum(), total)
    with pytest.raises(ValueError, match="reduction"):
        DreamerRAPSValueLoss(value_loss.value_network, reduction="max")


# ---------------------------------------------------------------------- shapes
@pytest.mark.parametrize("horizon", [5, 15])
def test_shapes_for_primitive_horizons(horizon):
    torch.manual_seed(0)
    wm, _, actor_loss, value_loss = _agent(horizon=horizon)
    batch = _episodes(2, horizon)
    out = _model_loss(wm, raps_discount(horizon))(batch)
    assert all(out[k].shape == () for k in out.keys() if k.startswith("loss_"))
    assert batch["state"].shape == (2, horizon, 4) and batch["next", "belief"].shape == (
        2,
        horizon,
        8,
    )
    losses, imagined = actor_loss(batch)
    assert imagined.batch_size == (2 * horizon, horizon)
    assert imagined["action"].shape == (2 * horizon, horizon, K + A)
    assert imagined["lambda_target"].shape == (2 * horizon, horizon, 1)
    assert value_loss(imagined)["loss_value"].shape == ()


def test_model_loss_rejects_bad_input():
    wm = DreamerRAPSWorldModel(action_dim=K + A, **TINY)
    loss = _model_loss(wm, 0.8)
    with pytest.raises(ValueError, match=r"\[batch, time\]"):
        loss(_episodes(2, 5)[:, 0])
    with pytest.raises(ValueError, match="features"):
        loss(_episodes(2, 5, action_dim=K + A + 1))
    with pytest.raises(ValueError, match="gradient"):
        _agent(gradient="pathwise")


def test_world_model_loss_goes_down():
    torch.manual_seed(0)
    wm = DreamerRAPSWorldModel(action_dim=K + A, **TINY)
    loss = _model_loss(wm, 0.8)
    batch = _episodes(4, 5)
    for key in ("pixels", ("next", "pixels")):  # learnable frames: a left-right gradient
        batch[key] = torch.linspace(0, 255, 64).to(torch.uint8).expand_as(batch[key]).clone()
    optim = torch.optim.Adam(wm.parameters(), lr=3e-3)
    totals = []
    for _ in range(30):
        out = loss(batch)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        optim.zero_grad()
        total.backward()
        optim.step()
        totals.append(total.item())
    assert totals[-1] < 0.5 * totals[0]


# ---------------------------------------------------------------------- end to end
def test_tiny_dreamer_learns_a_one_step_task():
    """One-step episodes from a fixed frame; only primitive 2 pays. The world model learns reward
    and termination from random data; the REINFORCE actor, trained only in imagination, then
    picks primitive 2 from the filtered latent."""
    torch.manual_seed(0)
    n = 256
    wm, actor, actor_loss, value_loss = _agent(horizon=1, deter=32, rssm_hidden=32, hidden=32)
    frames = torch.linspace(0, 255, 64).to(torch.uint8).expand(n, 1, 3, 64, 64).clone()
    actions = explore_hybrid(torch.zeros(n, 1, K + A), K, random_prob=1.0, noise=0.5)
    reward = (actions[..., :K].argmax(-1, keepdim=True) == 2).float()
    data = TensorDict(
        {
            "pixels": frames,
            "action": actions,
            ("next", "pixels"): frames,
            ("next", "reward"): reward,
            ("next", "done"): torch.ones(n, 1, 1, dtype=torch.bool),
        },
        [n, 1],
    )
    model_loss = _model_loss(wm, raps_discount(5))
    wm_optim = torch.optim.Adam(wm.parameters(), lr=3e-3)
    ac_optim = torch.optim.Adam([*actor.parameters(), *value_loss.parameters()], lr=1e-3)
    for step in range(STEPS):
        batch = data[torch.randint(0, n, (32,))]
        out = model_loss(batch)
        wm_optim.zero_grad()
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        wm_optim.step()
        if step >= STEPS // 3:
            losses, imagined = actor_loss(batch)
            total = losses["loss_actor"] + value_loss(imagined)["loss_value"]
            ac_optim.zero_grad()
            total.backward()
            ac_optim.step()
            value_loss.step()
    assert out["reward_mse"] < 0.05  # reward learned from the action alone
    with torch.no_grad():
        probe = data[:16].clone()
        model_loss(probe)
        probs = actor.get_dist(probe[:, 0].select("state", "belief")).probs
    assert (probs[:, 2] > 0.9).all(), probs
