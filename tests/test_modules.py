"""Policy heads: the hybrid distribution (exact log-prob, straight-through one-hot, entropy, mode),
the composite-layout actor, encoders, and the actor / critic factories on the toy robot and
Metaworld."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torch import distributions as D
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import (
    ConvEncoder,
    HybridActionDistribution,
    HybridHead,
    StateEncoder,
    TanhNormalWithEntropy,
    make_actor,
    make_composite_actor,
    make_critic,
    make_hybrid_actor,
    make_qvalue,
    tanh_normal_entropy,
)

K, A = 4, 6


def _params(batch=(8,), dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(*batch, K, generator=g, dtype=dtype)
    loc = torch.randn(*batch, A, generator=g, dtype=dtype)
    scale = torch.rand(*batch, A, generator=g, dtype=dtype) + 0.2
    return logits, loc, scale


def _hand_log_prob(logits, loc, scale, action):
    """Categorical(logits) of the argmax + Normal(loc, scale) of atanh(args) - log|d tanh|."""
    index = action[..., :K].argmax(-1)
    args = action[..., K:]
    pre_tanh = torch.atanh(args)
    args_lp = D.Normal(loc, scale).log_prob(pre_tanh) - torch.log1p(-args.pow(2))
    return D.Categorical(logits=logits).log_prob(index) + args_lp.sum(-1)


# ---------------------------------------------------------------------- distribution
def test_log_prob_equals_hand_computation():
    logits, loc, scale = _params()
    dist = HybridActionDistribution(logits, loc, scale, num_primitives=K)
    action = dist.sample()
    torch.testing.assert_close(dist.log_prob(action), _hand_log_prob(logits, loc, scale, action))
    # any flat action, e.g. a scripted one: only the argmax of the scores matters
    scores = torch.tensor([0.3, 0.9, -0.2, 0.1])
    scripted = torch.cat([scores, torch.linspace(-0.9, 0.9, A)]).double().expand(8, -1)
    hand = _hand_log_prob(logits, loc, scale, scripted)
    torch.testing.assert_close(dist.log_prob(scripted), hand)
    primitive_1 = D.Categorical(logits=logits).log_prob(torch.ones(8).long())
    assert (dist.primitive_log_prob(scripted) == primitive_1).all()


def test_rsample_and_log_prob_scores_the_same_draw():
    logits, loc, scale = _params()
    dist = HybridActionDistribution(logits, loc, scale)
    action, log_prob = dist.rsample_and_log_prob()
    torch.testing.assert_close(log_prob, _hand_log_prob(logits, loc, scale, action))
    action, log_prob = dist.sample_and_log_prob((3,))
    assert action.shape == (3, 8, K + A) and log_prob.shape == (3, 8)
    torch.testing.assert_close(log_prob, dist.log_prob(action))


def test_samples_are_signed_one_hots_with_the_categorical_frequencies():
    logits = torch.tensor([2.0, 0.0, -1.0, 0.5])
    dist = HybridActionDistribution(logits, torch.zeros(A), torch.ones(A))
    action = dist.sample((20_000,))
    scores = action[:, :K]
    assert set(scores.unique().tolist()) == {-1.0, 1.0}
    assert ((scores == 1).sum(-1) == 1).all()
    assert ((action[:, K:] > -1) & (action[:, K:] < 1)).all()
    freq = (scores == 1).double().mean(0)
    torch.testing.assert_close(freq, logits.softmax(-1).double(), atol=0.015, rtol=0)
    # the transform's argmax reads back the sampled index
    assert (scores.argmax(-1) == (scores == 1).double().argmax(-1)).all()


def test_straight_through_gradient_reaches_logits_and_rsample_reaches_args():
    logits, loc, scale = (p.float().requires_grad_() for p in _params(seed=1))
    dist = HybridActionDistribution(logits, loc, scale)
    torch.manual_seed(0)
    action = dist.rsample()
    weights = torch.randn(K + A)
    (action * weights).sum().backward()
    # value is the one-hot; gradient is that of low + (high - low) * softmax(logits)
    probe = logits.detach().clone().requires_grad_()
    (2.0 * probe.softmax(-1) * weights[:K]).sum().backward()
    torch.testing.assert_close(logits.grad, probe.grad)
    assert logits.grad.abs().sum() > 0 and loc.grad.abs().sum() > 0 and scale.grad.abs().sum() > 0
    # sample() is detached
    assert not dist.sample().requires_grad


def test_log_prob_gradient_is_the_score_function():
    logits, loc, scale = (p.float().requires_grad_() for p in _params(seed=2))
    dist = HybridActionDistribution(logits, loc, scale)
    action = dist.sample()
    dist.log_prob(action).sum().backward()
    onehot = (action[:, :K] > 0).float()
    torch.testing.assert_close(logits.grad, onehot - logits.detach().softmax(-1))


def test_entropy_is_categorical_plus_tanh_normal():
    logits, loc, scale = _params(batch=(3,))
    dist = HybridActionDistribution(logits, loc, scale)
    torch.testing.assert_close(dist.primitive_entropy(), D.Categorical(logits=logits).entropy())
    torch.manual_seed(0)
    draws = dist.args_dist.sample((200_000,))
    monte_carlo = -dist.args_dist.log_prob(draws).mean(0)
    torch.testing.assert_close(dist.args_dist.entropy(), monte_carlo, atol=0.03, rtol=0)
    torch.testing.assert_close(dist.entropy(), dist.primitive_entropy() + dist.args_dist.entropy())
    # a uniform categorical has log K nats; a narrow tanh-normal at 0 has the Normal's entropy
    narrow = HybridActionDistribution(torch.zeros(K), torch.zeros(A), torch.full((A,), 1e-3))
    assert narrow.primitive_entropy().item() == pytest.approx(math.log(K))
    normal = D.Normal(0.0, 1e-3).entropy().item()
    assert narrow.args_dist.entropy().item() == pytest.approx(A * normal, abs=1e-4)
    # the entropy shrinks as the std shrinks
    assert (tanh_normal_entropy(torch.zeros(3), torch.tensor([0.1, 0.5, 1.0])).diff() > 0).all()


def test_mode_is_deterministic_argmax_and_tanh_loc():
    logits, loc, scale = _params()
    dist = HybridActionDistribution(logits, loc, scale)
    mode = dist.mode
    torch.testing.assert_close(mode, dist.deterministic_sample)
    torch.testing.assert_close(mode, HybridActionDistribution(logits, loc, scale).mode)
    expected_scores = 2.0 * torch.nn.functional.one_hot(logits.argmax(-1), K).double() - 1.0
    torch.testing.assert_close(mode[:, :K], expected_scores)
    torch.testing.assert_close(mode[:, K:], torch.tanh(loc))


def test_hybrid_actor_plugs_into_probabilistic_actor():
    net = nn.Sequential(nn.Linear(5, 16), nn.ELU(), HybridHead(16, K, A))
    actor = make_hybrid_actor(net, ["observation"], num_primitives=K)
    assert isinstance(actor, ProbabilisticActor)
    td = TensorDict(observation=torch.randn(7, 5), batch_size=[7])
    out = actor(td.clone())
    dist = actor.get_dist(out)
    assert isinstance(dist, HybridActionDistribution)
    torch.testing.assert_close(out["action_log_prob"], dist.log_prob(out["action"]))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first, second = actor(td.clone())["action"], actor(td.clone())["action"]
    torch.testing.assert_close(first, second)
    torch.testing.assert_close(first, dist.deterministic_sample)


def test_composite_and_flat_give_the_same_joint_log_prob():
    net = nn.Sequential(nn.Linear(5, 16), nn.ELU(), HybridHead(16, K, A))
    flat = make_hybrid_actor(net, ["observation"], num_primitives=K)
    composite = make_composite_actor(net, ["observation"])
    obs = TensorDict(observation=torch.randn(9, 5), batch_size=[9])
    flat_td = flat(obs.clone())
    action = flat_td["action"]
    comp_td = composite(obs.clone())
    # the same choice, written in the composite layout
    comp_td["action", "primitive"] = (action[:, :K] > 0).long()
    comp_td["action", "args"] = action[:, K:]
    comp_dist = composite.get_dist(comp_td)
    leaves = comp_dist.log_prob(comp_td)
    joint = leaves["action", "primitive_log_prob"] + leaves["action", "args_log_prob"]
    torch.testing.assert_close(joint, flat.get_dist(flat_td).log_prob(action))
    # the composite actor's own samples: an int64 one-hot and args in (-1, 1)
    sample = composite(obs.clone())
    assert sample["action", "primitive"].dtype == torch.int64
    assert (sample["action", "primitive"].sum(-1) == 1).all()
    assert (sample["action", "args"].abs() < 1).all()


def test_tanh_normal_with_entropy_matches_torchrl_elsewhere():
    loc, scale = torch.randn(4, 3), torch.rand(4, 3) + 0.1
    dist = TanhNormalWithEntropy(loc, scale, low=-2.0, high=2.0)
    x = dist.sample()
    assert ((x > -2) & (x < 2)).all()
    u = x / 2  # the tanh output before the affine map to [-2, 2]
    normal = D.Normal(loc, scale).log_prob(torch.atanh(u))
    hand = (normal - torch.log1p(-u.pow(2)) - math.log(2)).sum(-1)
    torch.testing.assert_close(dist.log_prob(x), hand, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(dist.deterministic_sample, 2 * torch.tanh(loc))


def test_bad_shapes_raise_value_errors():
    logits, loc, scale = _params()
    with pytest.raises(ValueError, match="loc and scale must have the same shape"):
        HybridActionDistribution(logits, loc, scale[:, :3])
    with pytest.raises(ValueError, match="share the batch dims"):
        HybridActionDistribution(logits[:4], loc, scale)
    with pytest.raises(ValueError, match="num_primitives=5"):
        HybridActionDistribution(logits, loc, scale, num_primitives=5)
    with pytest.raises(ValueError, match="feature dim"):
        HybridActionDistribution(torch.tensor(1.0), loc, scale)
    dist = HybridActionDistribution(logits, loc, scale)
    with pytest.raises(ValueError, match=r"K \+ A = 4 \+ 6 = 10"):
        dist.log_prob(torch.zeros(8, 9))
    with pytest.raises(ValueError, match="batch shape"):
        dist.log_prob(torch.zeros(3, K + A))
    with pytest.raises(ValueError, match=r"\(\*batch, 3, 64, 64\)"):
        ConvEncoder()(torch.zeros(2, 3, 32, 32))
    with pytest.raises(ValueError, match=r"\(\*batch, 18\)"):
        StateEncoder(18, 8)(torch.zeros(2, 17))


# ---------------------------------------------------------------------- encoders
def test_encoders_output_shapes_on_64x64_pixels():
    encoder = ConvEncoder()
    pixels = torch.randint(0, 256, (2, 5, 3, 64, 64), dtype=torch.uint8)
    out = encoder(pixels)
    assert out.shape == (2, 5, 1024) == (2, 5, encoder.out_features)
    # uint8 is scaled to [0, 1]: the same image as floats gives the same embedding
    torch.testing.assert_close(encoder(pixels.float() / 255), out)
    assert ConvEncoder(channels=8)(pixels[0]).shape == (5, 256)
    assert StateEncoder(39, 64, hidden=32, num_layers=2)(torch.zeros(4, 3, 39)).shape == (4, 3, 64)
    with pytest.raises(ValueError, match="too small"):
        ConvEncoder(image_size=16)


# ---------------------------------------------------------------------- factories from an env
TOY_CASES = [
    dict(action_space="raps"),
    dict(action_space="raps", layout="composite"),
    dict(action_space="raw"),
    dict(action_space="raps", from_pixels=True),
    dict(action_space="raw", from_pixels=True),
]


def _check_factories(env, from_pixels, library=None):
    actor = make_actor(env, hidden=32, conv_channels=8, library=library)
    critic = make_critic(env, hidden=32, conv_channels=8)
    qvalue = make_qvalue(env, hidden=32, conv_channels=8, library=library)
    obs_key = "pixels" if from_pixels else "observation"
    assert actor.module[0].in_keys == [obs_key]
    td = actor(env.reset())
    assert env.full_action_spec.is_in(td.select(*env.action_keys))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        det = actor(td.clone())
    assert env.full_action_spec.is_in(det.select(*env.action_keys))
    assert critic(td.clone())["state_value"].shape == (1,)
    assert qvalue(td.clone())["state_action_value"].shape == (1,)
    stepped = env.step(td)
    assert stepped["next", "observation"].shape == td["observation"].shape
    return actor


@pytest.mark.parametrize("kwargs", TOY_CASES, ids=lambda k: "-".join(map(str, k.values())))
def test_factories_on_toy(kwargs):
    env = make_env("toy", "lift", seed=0, **kwargs)
    raps = kwargs["action_space"] == "raps"
    library = primitive_transform_of(env).library if raps else None
    actor = _check_factories(env, kwargs.get("from_pixels", False), library)
    with torch.no_grad():
        rollout = env.rollout(3, actor)
    assert rollout.shape == (3,)
    if raps:
        # the transform executed the primitive the actor chose
        if kwargs.get("layout") == "composite":
            chosen = rollout["action", "primitive"].argmax(-1)
        else:
            chosen = rollout["action"][:, : library.num_primitives].argmax(-1)
        assert (rollout["next", "primitive"].squeeze(-1) == chosen).all()
    if kwargs.get("layout") != "composite":
        sac = make_actor(env, hidden=32, conv_channels=8, relaxed=True)
        assert env.action_spec.is_in(sac(env.reset())["action"])


@pytest.mark.slow
@pytest.mark.parametrize(
    "kwargs",
    [dict(action_space="raps"), dict(action_space="raw", from_pixels=True)],
    ids=["raps-state", "raw-pixels"],
)
def test_factories_on_metaworld(kwargs):
    env = make_env("metaworld", "drawer-close", seed=0, **kwargs)
    raps = kwargs["action_space"] == "raps"
    library = primitive_transform_of(env).library if raps else None
    _check_factories(env, kwargs.get("from_pixels", False), library)
    sac = make_actor(env, hidden=32, conv_channels=8, relaxed=True)
    assert env.action_spec.is_in(sac(env.reset())["action"])
    env.close()


def test_factories_reject_what_they_cannot_build():
    composite = make_env("toy", "reach", layout="composite")
    with pytest.raises(ValueError, match="needs a flat action vector"):
        make_actor(composite, relaxed=True)
    state = make_env("toy", "reach")
    with pytest.raises(ValueError, match="no 'pixels' observation"):
        make_actor(state, from_pixels=True)
    with pytest.raises(ValueError, match="num_layers must be >= 1"):
        make_critic(state, num_layers=0)


def test_batched_raps_env_needs_the_library_and_is_never_mistaken_for_raw():
    from torchrl.envs import SerialEnv

    from torchrl_raps.primitives import full_library

    env = SerialEnv(2, lambda: make_env("toy", "reach"))
    with pytest.raises(ValueError, match="pass library="):
        make_actor(env, hidden=16)
    actor = make_actor(env, hidden=16, library=full_library())
    action = actor(env.reset())["action"]
    assert action.shape == (2, full_library().flat_dim)
    raw = SerialEnv(2, lambda: make_env("toy", "reach", action_space="raw"))
    assert raw.action_spec.is_in(make_actor(raw, hidden=16)(raw.reset())["action"])
    env.close()
    raw.close()


def test_factories_read_several_observation_entries_concatenated():
    torch.manual_seed(0)
    env = make_env("toy", "reach", action_space="raw", seed=0)
    keys = ["observation", ("robot", "ee_pos")]
    actor = make_actor(env, in_keys=keys, hidden=16)
    critic = make_critic(env, in_keys=keys, hidden=16)
    qvalue = make_qvalue(env, in_keys=keys, hidden=16)
    td = actor(env.reset())
    assert actor.module[0].in_keys == keys and qvalue.in_keys == [*keys, "action"]
    assert env.action_spec.is_in(td["action"])
    moved = td.clone()
    moved["robot", "ee_pos"] = moved["robot", "ee_pos"] + 1.0
    for net, out in ((critic, "state_value"), (qvalue, "state_action_value")):
        assert net(td.clone())[out].shape == (1,)
        assert not torch.equal(net(td.clone())[out], net(moved.clone())[out]), out
    with pytest.raises(ValueError, match="no 'goal' observation"):
        make_critic(env, in_keys=["observation", "goal"])
    env.close()
