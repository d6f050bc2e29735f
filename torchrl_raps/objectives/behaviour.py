"""Dreamer-RAPS behaviour learning in imagination: latent actor / value networks,
the imagination rollout, :class:`DreamerRAPSActorLoss` and :class:`DreamerRAPSValueLoss`.

Why not TorchRL's :class:`~torchrl.objectives.DreamerV3ActorLoss` (0.14.1)? Its
``use_reinforce=True`` path is the right estimator (it scores the detached rollout action from
detached imagined states), but for RAPS it differs in four places: it divides advantages by an EMA
return-percentile span (``return_normalization``, off-able); it multiplies the predicted
continuation by ``gamma`` again (RAPS' continuation head already predicts ``gamma * (1 -
terminal)``); its weights start at ``c(s_0)`` instead of 1; and it bootstraps and baselines with the
online value network (RAPS: the target network, hard-copied every 100 updates). It also imagines
through a :class:`~torchrl.envs.model_based.dreamer.DreamerEnv`, one TensorDict step per imagined
step; here the rollout is a plain tensor loop over the RSSM. :class:`DreamerV3ValueLoss` regresses
in symlog space (or two-hot) with an optional EMA slow-critic regulariser; RAPS regresses a
unit-variance Gaussian on raw returns with a hard-copied target. So both are written here, with the
math in :mod:`torchrl_raps.objectives.functional` (whose ``lambda_return`` is TorchRL's
``td_lambda_return_estimate`` with per-step discounts).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import LossModule
from torchrl.objectives.utils import hold_out_net

from torchrl_raps.modules import (
    HybridHead,
    TanhNormalHead,
    make_hybrid_actor,
    make_tanh_normal_actor,
)
from torchrl_raps.objectives.functional import (
    continuation_weights,
    lambda_return,
    reinforce_actor_loss,
    weighted_value_loss,
)
from torchrl_raps.objectives.world_model import DreamerRAPSWorldModel

__all__ = [
    "DreamerRAPSActorLoss",
    "DreamerRAPSValueLoss",
    "imagine",
    "make_latent_actor",
    "make_latent_value",
]

LATENT_KEYS = ["state", "belief"]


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
) -> ProbabilisticActor:
    """The Dreamer actor on the latent ``("state", "belief")``: RAPS' 4 x 400 ELU MLP.

    With ``num_primitives=K`` it is the hybrid actor of
    :func:`torchrl_raps.modules.make_hybrid_actor`
    over the flat ``K + A`` action (``A = action_dim - K``); with ``None`` a tanh-normal actor over
    the raw action (:func:`torchrl_raps.modules.make_tanh_normal_actor`).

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
        net = _LatentNet(features, hidden, num_layers, TanhNormalHead(hidden, action_dim))
        return make_tanh_normal_actor(net, LATENT_KEYS, return_log_prob=False)
    if not 0 < num_primitives < action_dim:
        raise ValueError(
            f"num_primitives must be in (0, action_dim={action_dim}), got {num_primitives}"
        )
    head = HybridHead(hidden, num_primitives, action_dim - num_primitives)
    return make_hybrid_actor(
        _LatentNet(features, hidden, num_layers, head),
        LATENT_KEYS,
        num_primitives=num_primitives,
        return_log_prob=False,
    )


def make_latent_value(
    world_model: DreamerRAPSWorldModel, *, hidden: int = 400, num_layers: int = 3
) -> ValueOperator:
    """``V(state, belief)`` -> ``"state_value"``: RAPS' 3 x 400 ELU MLP."""
    features = world_model.rssm.stoch + world_model.rssm.deter
    return ValueOperator(
        _LatentNet(features, hidden, num_layers, nn.Linear(hidden, 1)), in_keys=LATENT_KEYS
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
    params)``; step ``t`` takes ``actions[:, t]`` from latent ``t`` to ``t + 1`` and ``params`` is
    the ``[N, H]`` TensorDict of the actor's distribution parameters (``actor.module[-1].get_dist``
    rebuilds the per-step distributions from it, differentiably in the actor's weights).
    With ``through_dynamics=False`` (REINFORCE) the RSSM runs under ``no_grad`` and the actor sees
    detached latents, so nothing differentiable connects the actor to the imagined states; with
    ``True`` the reparameterised actions flow through the dynamics (the caller holds the world
    model's weights out).
    """
    states, beliefs, actions, params = [state], [belief], [], []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(horizon):
            td = actor(TensorDict(state=state, belief=belief, batch_size=state.shape[:-1]))
            action = td.get("action")
            with torch.set_grad_enabled(through_dynamics and torch.is_grad_enabled()):
                state, belief = world_model.rssm.img_step(
                    state, belief, action if through_dynamics else action.detach()
                )
            params.append(td.exclude("state", "belief", "action"))
            states.append(state), beliefs.append(belief), actions.append(action)
    return (
        torch.stack(states, 1),
        torch.stack(beliefs, 1),
        torch.stack(actions, 1),
        torch.stack(params, 1),
    )


class DreamerRAPSActorLoss(LossModule):
    r"""Dreamer-RAPS actor loss: REINFORCE in imagination (or dynamics backprop for raw actions).

    From every start latent (the posterior ``state``/``belief`` the model loss wrote, flattened)
    the actor imagines ``horizon`` steps in the prior. With :math:`d_t` the predicted discount at
    :math:`s_{t+1}` (the continuation head, trained on :math:`\gamma(1 - \text{terminal})`),
    :math:`G_t` the :math:`\lambda`-return on the **target** value network
    (:func:`~torchrl_raps.objectives.functional.lambda_return`) and
    :math:`w_t = \prod_{k<t} d_k`
    (:func:`~torchrl_raps.objectives.functional.continuation_weights`):

    - ``gradient="reinforce"`` (RAPS):
      :math:`L = -\overline{w_t(\log\pi(a_t|s_t)\,\mathrm{sg}(G_t - V_{targ}(s_t)) +
      \eta\mathcal{H}_t)}`.
      The RSSM runs under ``no_grad`` and the actions are scored at detached latents, so no
      gradient reaches the actor through the dynamics (and none reaches the world model).
    - ``gradient="dynamics"`` (DreamerV2's default for continuous actions, our raw-action baseline):
      :math:`L = -\overline{w_t(G_t + \eta\mathcal{H}_t)}` with reparameterised actions; the world
      model and target value are held out of the graph, so only the actor gets gradients.

    Returns ``(losses, imagined)``: ``loss_actor`` and detached metrics, and the detached ``[N, H]``
    imagined trajectory (``state``, ``belief``, ``action``, ``lambda_target``,
    ``continuation_weight``, ``discount``, ``reward``) that :class:`DreamerRAPSValueLoss` consumes,
    as TorchRL's Dreamer losses do.

    Args:
        actor: a :class:`~torchrl.modules.ProbabilisticActor` reading ``("state", "belief")``
            (:func:`make_latent_actor`); its distribution needs ``log_prob`` and ``entropy``.
        world_model: the :class:`DreamerRAPSWorldModel`.
        target_value: the target value network (``DreamerRAPSValueLoss.target_value_network``).
        horizon: imagination steps (RAPS: the primitive horizon, 5 or 15).
        gamma: discount used when ``predict_continuation=False`` (RAPS: ``1 - 1/H``).
        lmbda: :math:`\lambda` of the returns (0.95).
        entropy_coeff: :math:`\eta` (1e-4).
        gradient: ``"reinforce"`` or ``"dynamics"``.
        predict_continuation: use the continuation head for :math:`d_t` (else the constant
            ``gamma``).

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=5, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> actor = make_latent_actor(wm, num_primitives=2, hidden=8, num_layers=1)
        >>> value_loss = DreamerRAPSValueLoss(make_latent_value(wm, hidden=8, num_layers=1))
        >>> target = value_loss.target_value_network
        >>> loss = DreamerRAPSActorLoss(actor, wm, target, horizon=5, gamma=0.8)
        >>> start = TensorDict(
        ...     state=torch.zeros(3, 2, 4), belief=torch.zeros(3, 2, 8), batch_size=[3, 2]
        ... )
        >>> losses, imagined = loss(start)
        >>> imagined.batch_size, losses["loss_actor"].requires_grad
        (torch.Size([6, 5]), True)
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            state: stochastic start latent (read), imagined latents (written).
            belief: deterministic start latent (read), imagined beliefs (written).
            action: imagined actions (written).
            lambda_target: the :math:`\\lambda`-returns (written).
            continuation_weight: the weights :math:`w_t` (written).
        """

        state: NestedKey = "state"
        belief: NestedKey = "belief"
        action: NestedKey = "action"
        lambda_target: NestedKey = "lambda_target"
        continuation_weight: NestedKey = "continuation_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor: ProbabilisticActor,
        world_model: DreamerRAPSWorldModel,
        target_value: TensorDictModule,
        *,
        horizon: int,
        gamma: float,
        lmbda: float = 0.95,
        entropy_coeff: float = 1e-4,
        gradient: str = "reinforce",
        predict_continuation: bool = True,
    ) -> None:
        super().__init__()
        if gradient not in ("reinforce", "dynamics"):
            raise ValueError(f"gradient must be 'reinforce' or 'dynamics', got {gradient!r}")
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        self.actor = actor
        # Not registered as submodules: their parameters belong to other losses / optimisers.
        self.__dict__["world_model"] = world_model
        self.__dict__["target_value"] = target_value
        self.horizon, self.gamma, self.lmbda = horizon, float(gamma), float(lmbda)
        self.entropy_coeff, self.gradient = float(entropy_coeff), gradient
        self.predict_continuation = predict_continuation

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _latent_td(self, state: Tensor, belief: Tensor) -> TensorDict:
        return TensorDict(state=state, belief=belief, batch_size=state.shape[:-1])

    def forward(self, tensordict: TensorDictBase) -> tuple[TensorDict, TensorDict]:
        keys = self.tensor_keys
        wm, target_value = self.world_model, self.target_value
        start_state = tensordict.get(keys.state).detach().reshape(-1, wm.rssm.stoch)
        start_belief = tensordict.get(keys.belief).detach().reshape(-1, wm.rssm.deter)

        reinforce = self.gradient == "reinforce"
        with hold_out_net(wm), hold_out_net(target_value):
            states, beliefs, actions, params = imagine(
                wm,
                self.actor,
                start_state,
                start_belief,
                self.horizon,
                through_dynamics=not reinforce,
            )
            reward = wm.reward(states[:, 1:], beliefs[:, 1:])
            if self.predict_continuation:
                discount = wm.continuation(states[:, 1:], beliefs[:, 1:])
            else:
                discount = torch.full_like(reward, self.gamma)
            values = target_value(self._latent_td(states, beliefs)).get("state_value")
        returns = lambda_return(reward, values[:, 1:], discount, self.lmbda)
        weight = continuation_weights(discount)

        # the per-step policies of the rollout itself (no second actor pass): under REINFORCE
        # their inputs were detached latents, so their gradient is the score function only
        dist = self.actor.module[-1].get_dist(params)
        entropy = dist.entropy().unsqueeze(-1)
        if reinforce:
            log_prob = dist.log_prob(actions.detach()).unsqueeze(-1)
            advantage = returns - values[:, :-1]
            loss = reinforce_actor_loss(log_prob, advantage, weight, entropy, self.entropy_coeff)
        else:
            advantage = returns - values[:, :-1]
            loss = -(weight * (returns + self.entropy_coeff * entropy)).mean()

        imagined = TensorDict(
            {
                keys.state: states[:, :-1],
                keys.belief: beliefs[:, :-1],
                keys.action: actions,
                keys.lambda_target: returns,
                keys.continuation_weight: weight,
                "discount": discount,
                "reward": reward,
            },
            batch_size=[states.shape[0], self.horizon],
        ).detach()
        losses = TensorDict(
            {
                "loss_actor": loss,
                "entropy": entropy.detach().mean(),
                "imagined_return": returns.detach().mean(),
                "imagined_reward": reward.detach().mean(),
                "advantage": advantage.detach().mean(),
                "discount": discount.detach().mean(),
            },
            [],
        )
        return losses, imagined


class DreamerRAPSValueLoss(LossModule):
    r"""Value regression on imagined :math:`\lambda`-returns, with a hard-copied target network.

    :math:`L = \overline{w_t \tfrac12 (V(s_t) - \mathrm{sg}(G_t))^2}` on the trajectory
    :class:`DreamerRAPSActorLoss` returns
    (:func:`~torchrl_raps.objectives.functional.weighted_value_loss`).
    ``target_value_network`` is a frozen copy of ``value_network``; :meth:`step` (call it once per
    update) copies the online weights into it every ``target_update_period`` calls (RAPS: 100).
    TorchRL's :class:`~torchrl.objectives.HardUpdate` needs functional target params inside one
    loss; here the actor loss reads the target, so it is a plain module.

    Args:
        value_network: ``("state", "belief") -> "state_value"`` (:func:`make_latent_value`).
        target_update_period: updates between two copies.

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=5, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> value = make_latent_value(wm, hidden=8, num_layers=1)
        >>> value_loss = DreamerRAPSValueLoss(value, target_update_period=2)
        >>> imagined = TensorDict(state=torch.zeros(3, 5, 4), belief=torch.zeros(3, 5, 8),
        ...     lambda_target=torch.ones(3, 5, 1), continuation_weight=torch.ones(3, 5, 1),
        ...     batch_size=[3, 5])
        >>> value_loss(imagined)["loss_value"].requires_grad
        True
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            value: output of the value network.
            lambda_target: regression target.
            continuation_weight: per-step weight.
        """

        value: NestedKey = "state_value"
        lambda_target: NestedKey = "lambda_target"
        continuation_weight: NestedKey = "continuation_weight"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(self, value_network: TensorDictModule, *, target_update_period: int = 100) -> None:
        super().__init__()
        if target_update_period < 1:
            raise ValueError(f"target_update_period must be >= 1, got {target_update_period}")
        self.value_network = value_network
        self.target_value_network = copy.deepcopy(value_network).requires_grad_(False)
        self.target_update_period = int(target_update_period)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def parameters(self, recurse: bool = True):  # the optimiser must not see the frozen copy
        return self.value_network.parameters(recurse)

    @torch.no_grad()
    def step(self) -> bool:
        """Counts one update; copies the online weights into the target every period. Returns
        whether it copied.
        """
        self.updates += 1
        if int(self.updates) % self.target_update_period:
            return False
        self.target_value_network.load_state_dict(self.value_network.state_dict())
        return True

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        td = self.value_network(tensordict.select(*self.value_network.in_keys).detach())
        value = td.get(keys.value)
        loss = weighted_value_loss(
            value, tensordict.get(keys.lambda_target), tensordict.get(keys.continuation_weight)
        )
        return TensorDict({"loss_value": loss, "value": value.detach().mean()}, [])
