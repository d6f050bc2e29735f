"""Dreamer-RAPS behaviour learning in imagination: :class:`DreamerRAPSActorLoss` and
:class:`DreamerRAPSValueLoss`. The latent actor and value networks they train are built by
:func:`~torchrl_raps.modules.make_latent_actor` and :func:`~torchrl_raps.modules.make_latent_value`,
and the imagination rollout is :func:`~torchrl_raps.modules.imagine`.

Why not TorchRL's :class:`~torchrl.objectives.DreamerV3ActorLoss` (0.14.1)? Its
``use_reinforce=True`` path is the right estimator (it scores the detached rollout action from
detached imagined states), but for RAPS it differs in four places: it divides advantages by an EMA
return-percentile span (``return_normalization``, off-able); it multiplies the predicted
continuation by ``gamma`` again (RAPS' continuation head already predicts
``gamma * (1 - terminal)``); its weights start at ``c(s_0)`` instead of 1; and it bootstraps and
baselines with the online value network (RAPS: the target network, hard-copied every 100 updates).
It also imagines through a :class:`~torchrl.envs.model_based.dreamer.DreamerEnv`, one TensorDict
step per imagined step; here the rollout is a plain tensor loop over the RSSM.
:class:`DreamerV3ValueLoss` regresses in symlog space (or two-hot) with an optional EMA slow-critic
regulariser; RAPS regresses a unit-variance Gaussian on raw returns with a hard-copied target. So
both are written here, with the math in :mod:`torchrl_raps.objectives.functional`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import LossModule
from torchrl.objectives.utils import ValueEstimators, hold_out_net

from torchrl_raps.modules import (  # make_latent_*: doctests
    DreamerRAPSWorldModel,
    imagine,
    make_latent_actor,  # noqa: F401
    make_latent_value,  # noqa: F401
)
from torchrl_raps.objectives.functional import (
    continuation_weights,
    lambda_return,
    reinforce_actor_loss,
    weighted_value_loss,
)

__all__ = ["DreamerRAPSActorLoss", "DreamerRAPSValueLoss"]

_REDUCTIONS = ("mean", "sum", "none")


def _check_reduction(reduction: str) -> str:
    if reduction not in _REDUCTIONS:
        raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}")
    return reduction


def _frozen_copy(module: nn.Module) -> nn.Module:
    """A deep copy of ``module`` whose parameters are buffers of the same names.

    ``state_dict`` saves it (and ``load_state_dict`` of the original's state fills it), but it has
    no parameters, so no optimiser or ``parameters()`` call sees it: TorchRL keeps target
    parameters as buffers for the same reason.
    """
    frozen = copy.deepcopy(module)
    for sub in frozen.modules():
        for name, param in list(sub.named_parameters(recurse=False)):
            delattr(sub, name)
            sub.register_buffer(name, param.detach())
    return frozen


class DreamerRAPSActorLoss(LossModule):
    r"""Dreamer-RAPS actor loss: REINFORCE in imagination (or dynamics backprop for raw actions).

    From every start latent (the posterior ``state``/``belief`` the model loss wrote, flattened)
    the actor imagines ``horizon`` steps in the prior. With :math:`d_t` the predicted discount at
    :math:`s_{t+1}` (the continuation head, trained on :math:`\gamma(1 - \text{terminal})`),
    :math:`G_t` the :math:`\lambda`-return on the **target** value network
    (:func:`~torchrl_raps.objectives.functional.lambda_return`) and :math:`w_t = \prod_{k<t} d_k`
    (:func:`~torchrl_raps.objectives.functional.continuation_weights`):

    - ``gradient="reinforce"`` (RAPS):
      :math:`L = -\overline{w_t(\log\pi(a_t|s_t)\,\mathrm{sg}(G_t - V_{targ}(s_t)) +
      \eta\mathcal{H}_t)}`. The RSSM runs under ``no_grad`` and the actions are scored at
      detached latents, so no gradient reaches the actor through the dynamics (and none reaches
      the world model).
    - ``gradient="dynamics"`` (DreamerV2's default for continuous actions, our raw-action
      baseline): :math:`L = -\overline{w_t(G_t + \eta\mathcal{H}_t)}` with reparameterised
      actions. The world model and the target value are held out of the graph, so only the actor
      gets a gradient.

    ``actor``, ``world_model`` and ``target_value`` are ordinary submodules: ``state_dict()``
    saves them and ``parameters()`` lists the actor's and the world model's (the target's weights
    are buffers). The loss trains only the actor, and the world model has its own optimiser on
    :class:`~torchrl_raps.objectives.DreamerRAPSModelLoss`, so optimise ``loss.actor.parameters()``
    (as TorchRL's Dreamer recipe optimises each network, not each loss).

    Returns ``(losses, imagined)``: ``loss_actor`` and detached metrics, and the detached ``[N, H]``
    imagined trajectory (``state``, ``belief``, ``action``, ``lambda_target``,
    ``continuation_weight``, ``discount``, ``reward``) that :class:`DreamerRAPSValueLoss` consumes,
    as TorchRL's Dreamer losses do.

    Args:
        actor: a :class:`~torchrl.modules.ProbabilisticActor` reading ``("state", "belief")``
            (:func:`~torchrl_raps.modules.make_latent_actor`); its distribution needs
            ``log_prob`` and ``entropy``.
        world_model: the :class:`~torchrl_raps.modules.DreamerRAPSWorldModel`.
        target_value: the target value network (``DreamerRAPSValueLoss.target_value_network``).
        horizon: imagination steps (RAPS: the primitive horizon, 5 or 15).
        gamma: discount used when ``predict_continuation=False`` (RAPS: ``1 - 1/H``).
        lmbda: :math:`\lambda` of the returns (0.95).
        entropy_coeff: :math:`\eta` (1e-4).
        gradient: ``"reinforce"`` or ``"dynamics"``.
        predict_continuation: use the continuation head for :math:`d_t` (else the constant
            ``gamma``).
        reward_fn: ``(state_t, belief_t, action_t) -> [..., 1]`` rewards of the imagined
            transitions, in place of the reward head's prediction at :math:`s_{t+1}`: an
            intrinsic reward, such as Plan2Explore's disagreement
            (:meth:`~torchrl_raps.objectives.Plan2ExploreLoss.intrinsic_reward`), for an actor
            that never reads the task reward.
        reduction: ``"mean"`` (the loss above), ``"sum"``, or ``"none"`` (the ``[N, H]`` steps).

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
        >>> loss.make_value_estimator(lmbda=0.5) is loss
        True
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
    default_value_estimator = ValueEstimators.TDLambda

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
        reward_fn: Callable[[Tensor, Tensor, Tensor], Tensor] | None = None,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        if gradient not in ("reinforce", "dynamics"):
            raise ValueError(f"gradient must be 'reinforce' or 'dynamics', got {gradient!r}")
        if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        self.actor = actor
        self.world_model = world_model
        self.target_value = target_value
        self.horizon = horizon
        self.entropy_coeff, self.gradient = float(entropy_coeff), gradient
        self.predict_continuation = predict_continuation
        self.reward_fn = reward_fn
        self.reduction = _check_reduction(reduction)
        self.make_value_estimator(gamma=gamma, lmbda=lmbda)

    def make_value_estimator(
        self, value_type: ValueEstimators | None = None, **hyperparams
    ) -> DreamerRAPSActorLoss:
        """Sets the hyperparameters of the :math:`\\lambda`-returns and returns ``self``.

        The returns are always TD(:math:`\\lambda`) with the world model's per-step discounts
        (:func:`~torchrl_raps.objectives.functional.lambda_return`), so ``value_type`` can only be
        ``ValueEstimators.TDLambda`` (the default). ``hyperparams`` may set ``lmbda`` and ``gamma``
        (the constant discount used when ``predict_continuation=False``); a ``device`` is
        accepted and ignored, since the returns are computed where the latents are.
        """
        value_type = self.default_value_estimator if value_type is None else value_type
        if value_type != ValueEstimators.TDLambda:
            raise NotImplementedError(
                f"{type(self).__name__} computes TD(lambda) returns with the predicted per-step "
                f"discounts; value_type must be ValueEstimators.TDLambda, got {value_type!r}"
            )
        hyperparams.pop("device", None)
        for name, value in hyperparams.items():
            if name not in ("gamma", "lmbda"):
                raise TypeError(f"unknown hyperparameter {name!r}: expected gamma or lmbda")
            if not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
            setattr(self, name, float(value))
        self.value_type = value_type
        return self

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
            if self.reward_fn is None:
                reward = wm.reward(states[:, 1:], beliefs[:, 1:])
            else:
                # through the dynamics the actor follows the reward's gradient in its actions
                taken = actions.detach() if reinforce else actions
                reward = self.reward_fn(states[:, :-1], beliefs[:, :-1], taken)
            if self.predict_continuation:
                discount = wm.continuation(states[:, 1:], beliefs[:, 1:])
            else:
                discount = torch.full_like(reward, self.gamma)
            values = target_value(self._latent_td(states, beliefs)).get("state_value")
        returns = lambda_return(reward, values[:, 1:], discount, self.lmbda)
        weight = continuation_weights(discount)
        advantage = returns - values[:, :-1]

        # The per-step policies of the rollout itself (no second actor pass). Under REINFORCE
        # their inputs were detached latents, so their gradient is the score function only.
        dist = self.actor.build_dist_from_params(params)
        entropy = dist.entropy().unsqueeze(-1)
        if reinforce:
            log_prob = dist.log_prob(actions.detach()).unsqueeze(-1)
            per_step = reinforce_actor_loss(
                log_prob, advantage, weight, entropy, self.entropy_coeff, reduction="none"
            )
        else:
            per_step = -(weight * (returns + self.entropy_coeff * entropy))
        loss = self._reduce_loss(per_step.squeeze(-1))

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

    :math:`L = \overline{w_t \tfrac12 (V(s_t) - \mathrm{sg}(G_t))^2}`
    (:func:`~torchrl_raps.objectives.functional.weighted_value_loss`) on the trajectory that
    :class:`DreamerRAPSActorLoss` returns.

    ``target_value_network`` is a frozen copy of ``value_network`` whose weights are buffers, so
    ``parameters()`` lists the online network only while ``state_dict()`` saves both. :meth:`step`
    (call it once per update) copies the online weights into it every ``target_update_period``
    calls (RAPS: 100). TorchRL's :class:`~torchrl.objectives.HardUpdate` updates target params
    read inside one loss; here the actor loss reads the target, so it is a module of its own.

    Args:
        value_network: ``("state", "belief") -> "state_value"``
            (:func:`~torchrl_raps.modules.make_latent_value`).
        target_update_period: updates between two copies.
        reduction: ``"mean"`` (the loss above), ``"sum"``, or ``"none"`` for the per-step terms
            (the batch shape of the imagined trajectory).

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
        >>> [value_loss.step() for _ in range(2)]
        [False, True]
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

    def __init__(
        self,
        value_network: TensorDictModule,
        *,
        target_update_period: int = 100,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        if target_update_period < 1:
            raise ValueError(f"target_update_period must be >= 1, got {target_update_period}")
        self.value_network = value_network
        self.target_value_network = _frozen_copy(value_network)
        self.target_update_period = int(target_update_period)
        self.reduction = _check_reduction(reduction)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def step(self) -> bool:
        """Counts one update and copies the online weights into the target every period.

        Returns whether it copied.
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
        per_step = weighted_value_loss(
            value,
            tensordict.get(keys.lambda_target),
            tensordict.get(keys.continuation_weight),
            reduction="none",
        )
        loss = self._reduce_loss(per_step.squeeze(-1))
        return TensorDict({"loss_value": loss, "value": value.detach().mean()}, [])
