"""RAD's shared pixel encoder for SAC (issue 18 item 7): the authors' shapes and init, which loss
trains which part, the encoder's own target weight, and the recipe's paper schedule (the actor and
temperatures every second update) and buffer."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torch import nn

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import (
    RAD_CONV,
    RAD_EMBEDDING,
    RADEncoder,
    RADFeatures,
    arg_mask,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
)
from torchrl_raps.objectives import HybridSACLoss

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


def test_the_encoder_has_the_authors_layers_sizes_and_init():
    encoder = RADEncoder(12, 64)
    convs = [m for m in encoder.convs if isinstance(m, nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (32, (3, 3), (2, 2)),
        *[(32, (3, 3), (1, 1))] * 3,
    ]
    # 64 -> 31 (stride 2) -> 29 -> 27 -> 25: RAD's OUT_DIM_64[4] = 25
    assert encoder.conv_features == 32 * 25 * 25
    # delta-orthogonal: only the centre tap is set, and it is orthogonal
    first = convs[1].weight.detach()
    assert first[:, :, [0, 2]].abs().max() == 0 and first[:, :, :, [0, 2]].abs().max() == 0
    centre = first[:, :, 1, 1]
    gain = nn.init.calculate_gain("relu")
    torch.testing.assert_close(centre @ centre.T, gain**2 * torch.eye(32), atol=1e-5, rtol=0)
    pixels = torch.randint(0, 256, (5, 12, 64, 64), dtype=torch.uint8)
    out = encoder(pixels)
    assert out.shape == (5, 50) and out.abs().max() <= 1  # tanh
    # the LayerNorm sits before the tanh: the pre-tanh features are normalised per sample
    pre = encoder.head.ln(encoder.head.fc(encoder.features(pixels)))
    torch.testing.assert_close(pre.mean(-1), torch.zeros(5), atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match=r"pixels of shape \(\*batch, 12, 64, 64\)"):
        encoder(torch.zeros(5, 3, 64, 64))


def _agent():
    env = make_env("toy", "reach", from_pixels=True, layout="composite")
    library = primitive_transform_of(env).library
    channels, _, size = env.observation_spec["pixels"].shape[-3:]
    rad = RADFeatures(channels, size)
    layers = dict(hidden=32, activation=nn.ReLU)
    actor = make_hybrid_sac_actor(env, in_keys=[RAD_CONV], encoder=rad.actor_encoder(), **layers)
    qvalue = make_hybrid_qvalue(
        env, library=library, in_keys=[RAD_EMBEDDING], encoder=rad.critic_encoder(), **layers
    )
    loss = HybridSACLoss(actor, qvalue, arg_mask=arg_mask(library))
    loss.make_value_estimator(gamma=0.8)
    n, k, a = 16, library.num_primitives, library.num_args
    g = torch.Generator().manual_seed(0)
    pixels = torch.randint(0, 256, (n, channels, size, size), dtype=torch.uint8, generator=g)
    done = torch.zeros(n, 1, dtype=torch.bool)
    batch = TensorDict(
        pixels=pixels,
        action=TensorDict(
            primitive=F.one_hot(torch.randint(k, (n,), generator=g), k),
            args=torch.rand(n, a, generator=g) * 2 - 1,
            batch_size=[n],
        ),
        next=TensorDict(
            pixels=pixels.flip(0),
            reward=torch.rand(n, 1, generator=g),
            done=done,
            terminated=done.clone(),
            batch_size=[n],
        ),
        batch_size=[n],
    )
    env.close()
    return rad, actor, loss, batch


def _grads(module: nn.Module) -> list[bool]:
    return [p.grad is not None and bool(p.grad.abs().sum() > 0) for p in module.parameters()]


def test_only_the_critic_loss_trains_the_encoder_and_the_actor_reads_its_convs_detached():
    torch.manual_seed(0)
    rad, actor, loss, batch = _agent()
    sample = rad(batch.clone())
    assert not sample[RAD_CONV].requires_grad and sample[RAD_EMBEDDING].requires_grad
    loss(sample)["loss_qvalue"].backward()
    assert all(_grads(rad.encoder)), "the critic loss must train the whole critic encoder"
    assert not any(_grads(actor)), "the critic loss reached the actor"
    rad.encoder.zero_grad(set_to_none=True)
    acted = loss(rad.detached(sample))
    (acted["loss_actor"] + acted["loss_alpha_discrete"] + acted["loss_alpha_continuous"]).backward()
    assert not any(_grads(rad.encoder)), "the actor's losses reached the encoder"
    head = actor.module[0].module[0][0]  # the actor's own RAD head on the conv features
    assert all(_grads(head)), "the actor's own head (fc, LayerNorm) did not learn"
    assert all(p.grad is None for p in rad.target_encoder.parameters())


def test_the_value_target_reads_the_target_encoder_which_follows_at_its_own_tau():
    torch.manual_seed(0)
    rad, _, _, batch = _agent()
    with torch.no_grad():
        for p in rad.encoder.parameters():
            p.add_(0.1)
    old = [p.clone() for p in rad.target_encoder.parameters()]
    sample = rad(batch.clone())
    next_pixels = batch["next", "pixels"]
    with torch.no_grad():
        torch.testing.assert_close(sample["next", RAD_EMBEDDING], rad.target_encoder(next_pixels))
        assert not torch.allclose(sample["next", RAD_EMBEDDING], rad.encoder(next_pixels))
        torch.testing.assert_close(sample["next", RAD_CONV], rad.encoder.features(next_pixels))
    rad.update_target(0.05)
    for before, online, after in zip(
        old, rad.encoder.parameters(), rad.target_encoder.parameters(), strict=True
    ):
        torch.testing.assert_close(after, 0.95 * before + 0.05 * online)


@pytest.fixture
def sac_recipe():
    from _helpers import load_recipe

    return load_recipe("examples/sac/sac.py")


def test_the_paper_preset_runs_rad_with_its_schedule_and_says_what_the_buffer_costs(
    sac_recipe, capsys
):
    from torchrl_raps.training.config import parse_config

    cfg = parse_config(sac_recipe.SACConfig, ["--preset", "paper"], sac_recipe.PRESETS)
    assert (cfg.encoder, cfg.encoder_tau, cfg.actor_update_period, cfg.alpha_beta) == (
        "rad",
        0.05,
        2,
        0.5,
    )
    assert (cfg.buffer_size, cfg.buffer_on_disk, cfg.activation) == (1_000_000, True, "relu")
    # what one paper transition holds: 4 stacked 3x64x64 uint8 frames, at s and at s'
    gigabytes = 1_000_000 * 2 * 4 * 3 * 64 * 64 / 1e9
    assert math.isclose(gigabytes, 98.3, abs_tol=0.1)
    with pytest.raises(SystemExit):
        sac_recipe.main(["--help"])
    assert "~98 GB" in capsys.readouterr().out
    with pytest.raises(ValueError, match="--encoder rad encodes pixels"):
        parse_config(sac_recipe.SACConfig, ["--encoder", "rad"], sac_recipe.PRESETS)


@pytest.mark.slow
def test_a_rad_run_updates_the_actor_and_temperatures_every_second_update(tmp_path, sac_recipe):
    run_dir = tmp_path / "rad"
    summary = sac_recipe.main(
        [
            "--preset",
            "debug",
            "--from_pixels",
            "true",
            "--encoder",
            "rad",
            "--actor_update_period",
            "2",
            "--save_buffer",
            "false",
            "--run_dir",
            str(run_dir),
        ]  # fmt: skip
    )
    updates = summary["updates"]
    assert updates == 8
    snapshot = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert set(snapshot) >= {"loss", "optim", "rad"}
    steps = [int(state["step"]) for state in snapshot["optim"]["state"].values()]
    # Adam counts a step only for parameters that had a gradient: the critics and the encoder
    # at every update, the actor and the two temperatures at every second one
    rad, _, loss, _ = _agent()
    critic = [p for p in loss.qvalue_network_params.values(True, True) if p.requires_grad]
    n_critic_and_encoder = len(critic) + len(list(rad.encoder.parameters()))
    assert steps.count(updates) == n_critic_and_encoder
    assert steps.count(updates // 2) == len(steps) - n_critic_and_encoder
