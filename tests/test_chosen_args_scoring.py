"""PPO on the hybrid action scores the chosen primitive and only its own args (issue 19, item 1):
log pi(k|s) + log pi(a_k|s,k), entropy H(k) + sum_k pi(k|s) H(a_k|s,k), in the flat and the
composite layout; the old sum over every arg stays behind ``arg_mask=None``."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import set_composite_lp_aggregate
from torch import nn
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import (
    HybridActionDistribution,
    HybridCompositeDistribution,
    HybridHead,
    arg_mask,
    make_actor,
    make_composite_actor,
    make_critic,
    make_hybrid_actor,
    rescore_actions,
)
from torchrl_raps.primitives import PrimitiveLibrary, full_library

torch.set_num_threads(1)


@pytest.fixture
def library() -> PrimitiveLibrary:
    # 3 primitives reading 1, 3 and 1 args: A = 5
    catalogue = full_library()
    return PrimitiveLibrary([catalogue.primitive(n) for n in ("lift", "go_to_pose", "drop")])


def _normal_tanh_log_prob(value: float, loc: float, scale: float) -> float:
    """log-density of a = tanh(u), u ~ N(loc, scale), at a = value (by hand)."""
    u = math.atanh(value)
    normal = -0.5 * ((u - loc) / scale) ** 2 - math.log(scale) - 0.5 * math.log(2 * math.pi)
    return normal - math.log(1 - value**2)


def test_the_log_prob_is_the_chosen_primitives_by_hand(library):
    mask = arg_mask(library)
    assert mask.tolist() == [
        [True, False, False, False, False],
        [False, True, True, True, False],
        [False, False, False, False, True],
    ]
    logits = torch.tensor([[0.3, -0.2, 1.0]])
    loc = torch.tensor([[0.1, -0.4, 0.2, 0.0, 0.5]])
    scale = torch.tensor([[0.5, 0.8, 0.3, 1.0, 0.6]])
    args = [0.2, -0.3, 0.1, 0.6, -0.7]
    action = torch.tensor([[-1.0, 1.0, -1.0, *args]])  # go_to_pose: args 1..3
    chosen = HybridActionDistribution(logits, loc, scale, arg_mask=mask)
    every = HybridActionDistribution(logits, loc, scale)
    log_pk = float(torch.log_softmax(logits, -1)[0, 1])
    by_hand = [
        _normal_tanh_log_prob(args[j], float(loc[0, j]), float(scale[0, j])) for j in range(5)
    ]
    assert float(chosen.log_prob(action)) == pytest.approx(log_pk + sum(by_hand[1:4]), abs=1e-5)
    assert float(every.log_prob(action)) == pytest.approx(log_pk + sum(by_hand), abs=1e-5)
    # the entropy: H(k) + sum_k pi_k H(a_k | k), per-arg entropies from the all-args distribution
    per_arg = [
        float(
            HybridActionDistribution(logits, loc[:, j : j + 1], scale[:, j : j + 1]).args_entropy()
        )
        for j in range(5)
    ]
    probs = torch.softmax(logits, -1)[0].tolist()
    expected = float(chosen.primitive_entropy()) + (
        probs[0] * per_arg[0] + probs[1] * sum(per_arg[1:4]) + probs[2] * per_arg[4]
    )
    assert float(chosen.entropy()) == pytest.approx(expected, abs=1e-5)
    assert float(every.entropy()) == pytest.approx(
        float(every.primitive_entropy()) + sum(per_arg), abs=1e-5
    )


def test_changing_an_unchosen_arg_leaves_the_log_prob_unchanged(library):
    mask = arg_mask(library)
    torch.manual_seed(0)
    logits, loc, scale = torch.randn(4, 3), torch.randn(4, 5), torch.rand(4, 5) + 0.2
    chosen = HybridActionDistribution(logits, loc, scale, arg_mask=mask)
    every = HybridActionDistribution(logits, loc, scale)
    action = chosen.sample()
    for row in range(4):
        k = int(action[row, :3].argmax())
        for j in range(5):
            moved = action.clone()
            moved[row, 3 + j] = -moved[row, 3 + j] * 0.5 + 0.1
            changed = chosen.log_prob(moved)[row] != chosen.log_prob(action)[row]
            assert bool(changed) == bool(mask[k, j]), (k, j)
            assert every.log_prob(moved)[row] != every.log_prob(action)[row]  # the old sum
    # the sample's own score agrees with log_prob (reparameterised and not)
    drawn, log_prob = chosen.rsample_and_log_prob()
    assert torch.allclose(log_prob, chosen.log_prob(drawn), atol=1e-4)
    drawn, log_prob = chosen.sample_and_log_prob()
    assert torch.allclose(log_prob, chosen.log_prob(drawn), atol=1e-4)


def test_the_composite_layout_scores_the_same_as_the_flat_one(library):
    mask = arg_mask(library)
    torch.manual_seed(1)
    network = nn.Sequential(nn.Linear(4, 16), nn.ELU(), HybridHead(16, 3, 5))
    flat = make_hybrid_actor(network, ["observation"], num_primitives=3, arg_mask=mask)
    composite = make_composite_actor(network, ["observation"], arg_mask=mask)
    observation = TensorDict(observation=torch.randn(6, 4), batch_size=[6])
    with torch.no_grad():
        sample = composite(observation.clone())
        dist = composite.get_dist(sample)
        assert isinstance(dist, HybridCompositeDistribution)
        with set_composite_lp_aggregate(False):
            scored = dist.log_prob(sample.select("action"))
        primitive = sample["action", "primitive"].float()
        flat_action = torch.cat([2 * primitive - 1, sample["action", "args"]], -1)
        flat_dist = flat.get_dist(observation.clone())
        total = scored["action", "primitive_log_prob"] + scored["action", "args_log_prob"]
        assert torch.allclose(total, flat_dist.log_prob(flat_action), atol=1e-5)
        assert torch.allclose(dist.args_entropy(), flat_dist.args_entropy(), atol=1e-6)
        # TorchRL's actor scores the leaves one by one at collection: every arg; rescore_actions
        # writes what the loss computes
        assert not torch.allclose(
            sample["action", "args_log_prob"], scored["action", "args_log_prob"]
        )
        rescore_actions(composite, sample)
        assert torch.allclose(sample["action", "args_log_prob"], scored["action", "args_log_prob"])


@pytest.mark.parametrize("layout", ["flat", "composite"])
def test_the_ppo_loss_gradient_reaches_no_unchosen_args_mean(layout):
    torch.manual_seed(2)
    env = make_env("toy", "lift", layout=layout)
    library = primitive_transform_of(env).library
    mask = arg_mask(library)
    actor = make_actor(env, hidden=32, library=library, arg_mask=mask)
    critic = make_critic(env, hidden=32)
    with torch.no_grad():
        batch = env.rollout(5, actor, break_when_any_done=False)
        if layout == "composite":
            rescore_actions(actor, batch)
        GAE(gamma=0.8, lmbda=0.95, value_network=critic)(batch)
    loss = ClipPPOLoss(actor, critic, entropy_bonus=False)
    out = loss(batch)
    assert float(out["kl_approx"]) == pytest.approx(0.0, abs=1e-6)  # stored = current log-probs
    captured = {}

    def keep_loc(module, inputs, output):
        output[1].retain_grad()  # HybridHead -> (logits, loc, scale)
        captured["loc"] = output[1]

    head = next(m for m in actor.modules() if isinstance(m, HybridHead))
    handle = head.register_forward_hook(keep_loc)
    out = loss(batch)
    handle.remove()
    out["loss_objective"].backward()
    grad = captured["loc"].grad  # (T, A)
    primitive = (
        batch["action"][..., : library.num_primitives].argmax(-1)
        if layout == "flat"
        else batch["action", "primitive"].argmax(-1)
    )
    unread = ~mask[primitive]
    assert grad.abs().sum() > 0  # the chosen args do get a gradient ...
    assert torch.all(grad[unread] == 0)  # ... and no unchosen arg's mean


def test_arg_mask_shape_and_raw_actions_are_checked(library):
    logits, loc, scale = torch.zeros(2, 3), torch.zeros(2, 5), torch.ones(2, 5)
    with pytest.raises(
        ValueError, match=r"arg_mask must be a bool tensor of shape \(K, A\) = \(3, 5\)"
    ):
        HybridActionDistribution(logits, loc, scale, arg_mask=torch.ones(3, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="arg_mask says which args each primitive reads"):
        make_actor(
            make_env("toy", "reach", action_space="raw"), hidden=8, arg_mask=arg_mask(library)
        )
