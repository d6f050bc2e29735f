"""Dreamer-RAPS actor and value networks on the world model's latent ``("state", "belief")``, and
the imagination rollout.

:func:`make_latent_actor` builds RAPS' 4 x 400 ELU actor (hybrid over the primitives, or
tanh-normal over raw actions) and :func:`make_latent_value` its 3 x 400 ELU value network. The
sizes of the latent are read from a :class:`~torchrl_raps.modules.DreamerRAPSWorldModel`; the
networks do not hold the world model. :func:`imagine` rolls the actor out in the world model's
prior, as TorchRL's ``DreamerEnv`` does, but as a plain tensor loop.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor, nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from torchrl_raps.modules.actors import make_hybrid_actor, make_tanh_normal_actor
from torchrl_raps.modules.heads import HybridHead, TanhNormalHead
from torchrl_raps.modules.world_model import DreamerRAPSWorldModel

__all__ = ["imagine", "make_latent_actor", "make_latent_value"]

# The latent entries the actor and value networks read: the stochastic and deterministic states.
_LATENT_KEYS = ["state", "belief"]


class _LatentNet(nn.Module):
    """``(state, belief) -> num_layers x (Linear(hidden), ELU) -> head``."""

    def __init__(self, in_features: int, hidden: int, num_layers: int, head: nn.Module) -> None:
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}")
        self.trunk = MLP(
            in_features=in_features,
            out_features=hidden,
            depth=num_layers - 1,
            num_cells=hidden,
            activation_class=nn.ELU,
            activate_last_layer=True,
        )
        self.head = head

    def forward(self, state: Tensor, belief: Tensor):
        return self.head(self.trunk(state, belief))


def make_latent_actor(
    world_model: DreamerRAPSWorldModel,
    *,
    num_primitives: int | None,
    hidden: int = 400,
    num_layers: int = 4,
    arg_std: float | None = None,
    arg_mask: torch.Tensor | None = None,
) -> ProbabilisticActor:
    """The Dreamer actor on the latent ``("state", "belief")``: RAPS' 4 x 400 ELU MLP.

    ``arg_std``: a constant pre-tanh std of the args (raw: of the action), as the authors' Dreamer
    configs have it (``init_std=0`` makes it 0.1, with no gradient); ``None``: learned,
    ``softplus(s) + 0.1`` (about 0.79 at init).

    ``arg_mask``: which args each primitive reads, bool ``(K, A)``
    (:func:`~torchrl_raps.modules.arg_mask`); given, the REINFORCE log-prob and the entropy count
    only the chosen primitive's args; ``None``: every primitive's, as the authors' Dreamer did.

    With ``num_primitives=K`` it is the hybrid actor of
    :func:`~torchrl_raps.modules.make_hybrid_actor` over the flat ``K + A`` action
    (``A = action_dim - K``); with ``None`` it is a tanh-normal actor over the raw action
    (:func:`~torchrl_raps.modules.make_tanh_normal_actor`).

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=7, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> actor = make_latent_actor(wm, num_primitives=3, hidden=16, num_layers=2)
        >>> latent = TensorDict(state=torch.zeros(2, 4), belief=torch.zeros(2, 8), batch_size=[2])
        >>> td = actor(latent)
        >>> td["action"].shape
        torch.Size([2, 7])
    """
    features = world_model.rssm.stoch + world_model.rssm.deter
    action_dim = world_model.action_dim
    if num_primitives is None:
        head = TanhNormalHead(hidden, action_dim, fixed_std=arg_std)
        net = _LatentNet(features, hidden, num_layers, head)
        return make_tanh_normal_actor(net, _LATENT_KEYS, return_log_prob=False)
    if not 0 < num_primitives < action_dim:
        raise ValueError(
            f"num_primitives must be in (0, action_dim={action_dim}), got {num_primitives}"
        )
    head = HybridHead(hidden, num_primitives, action_dim - num_primitives, fixed_std=arg_std)
    return make_hybrid_actor(
        _LatentNet(features, hidden, num_layers, head),
        _LATENT_KEYS,
        num_primitives=num_primitives,
        return_log_prob=False,
        arg_mask=arg_mask,
    )


def make_latent_value(
    world_model: DreamerRAPSWorldModel, *, hidden: int = 400, num_layers: int = 3
) -> ValueOperator:
    """``V(state, belief)`` -> ``"state_value"``: RAPS' 3 x 400 ELU MLP.

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=7, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> value = make_latent_value(wm, hidden=16, num_layers=2)
        >>> latent = TensorDict(state=torch.zeros(2, 4), belief=torch.zeros(2, 8), batch_size=[2])
        >>> value(latent)["state_value"].shape
        torch.Size([2, 1])
    """
    features = world_model.rssm.stoch + world_model.rssm.deter
    return ValueOperator(
        _LatentNet(features, hidden, num_layers, nn.Linear(hidden, 1)), in_keys=_LATENT_KEYS
    )


def imagine(
    world_model: DreamerRAPSWorldModel,
    actor: ProbabilisticActor,
    state: Tensor,
    belief: Tensor,
    horizon: int,
    *,
    through_dynamics: bool = False,
) -> tuple[Tensor, Tensor, Tensor, TensorDict]:
    """Rolls the actor out in the RSSM prior for ``horizon`` steps from ``[N]`` start latents.

    Returns ``(states [N, H+1, stoch], beliefs [N, H+1, deter], actions [N, H, action_dim],
    params)``. Step ``t`` takes ``actions[:, t]`` from latent ``t`` to ``t + 1``, and ``params``
    is the ``[N, H]`` TensorDict of the actor's distribution parameters
    (``actor.dist_params_keys``), from which ``actor.build_dist_from_params`` rebuilds the per-step
    distributions, differentiably in the actor's weights. With ``through_dynamics=False``
    (REINFORCE) the RSSM runs under ``no_grad`` and the actor sees detached latents, so nothing
    differentiable connects the actor to the imagined states. With ``True`` the reparameterised
    actions flow through the dynamics (the caller holds the world model's weights out).

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=5, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> actor = make_latent_actor(wm, num_primitives=2, hidden=8, num_layers=1)
        >>> states, beliefs, actions, params = imagine(
        ...     wm, actor, torch.zeros(3, 4), torch.zeros(3, 8), horizon=5
        ... )
        >>> states.shape, actions.shape, sorted(params.keys())
        (torch.Size([3, 6, 4]), torch.Size([3, 5, 5]), ['loc', 'logits', 'scale'])
    """
    params_keys = actor.dist_params_keys
    states, beliefs, actions, params = [state], [belief], [], []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(horizon):
            td = actor(TensorDict(state=state, belief=belief, batch_size=state.shape[:-1]))
            action = td.get("action")
            with torch.set_grad_enabled(through_dynamics and torch.is_grad_enabled()):
                state, belief = world_model.rssm.img_step(
                    state, belief, action if through_dynamics else action.detach()
                )
            params.append(td.select(*params_keys))
            states.append(state), beliefs.append(belief), actions.append(action)
    return (
        torch.stack(states, 1),
        torch.stack(beliefs, 1),
        torch.stack(actions, 1),
        torch.stack(params, 1),
    )
