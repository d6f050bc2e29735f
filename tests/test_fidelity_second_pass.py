"""The second fidelity pass (issue 18): each "paper" choice against the authors' code."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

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
