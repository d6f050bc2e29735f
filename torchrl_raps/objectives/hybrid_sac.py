"""``HybridSACLoss``: SAC over a parameterized action, exact in the choice, pathwise in its args.

The stock :class:`~torchrl.objectives.SACLoss` on RAPS's flat layout is the paper's continuous
relaxation (one tanh-Gaussian over K scores and A args). This loss keeps the action hybrid:
``pi(k, args | s) = pi(k | s) pi(args_k | s, k)`` with the expectation over the ``K`` choices
taken exactly (as discrete SAC does) and only the arguments reparameterised. It serves any env
whose action is ``Composite(primitive=OneHot(K), args=Bounded(A))``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import TensorSpec
from torchrl.objectives import LossModule
from torchrl.objectives.utils import (
    ValueEstimators,
    _vmap_func,
    dispatch_value_estimator,
    distance_loss,
)

from torchrl_raps.objectives.hybrid_critics import (
    critic_values,
    critic_values_every_choice,
    observation_keys_of,
)
from torchrl_raps.objectives.hybrid_functional import (
    hybrid_arg_mask,
    hybrid_policy_sample,
    hybrid_soft_value,
    hybrid_target_entropies,
    temperature_loss,
)

__all__ = [
    "ARGS_ENTROPIES",
    "HybridSACLoss",
    "hybrid_arg_mask",
    "hybrid_policy_sample",
    "hybrid_soft_value",
    "hybrid_target_entropies",
    "temperature_loss",
]

#: The ``args_entropy=`` choices of :class:`HybridSACLoss`.
ARGS_ENTROPIES = ("chosen", "all")


class HybridSACLoss(LossModule):
    r"""SAC for a parameterized action: a categorical over ``K`` choices and tanh-normal args.

    **Policy.** ``pi(k|s) pi(args|s, k)``. The actor (e.g.
    :func:`~torchrl_raps.modules.make_hybrid_sac_actor`) writes ``K`` logits and the tanh-normal
    ``(loc, scale)`` of all ``A`` args; the args of choice ``k`` are those ``arg_mask[k]`` selects.
    With disjoint rows each choice owns its output units: in effect per-choice argument heads on a
    shared trunk, with one forward pass for every ``k`` (the exact expectation below needs all
    ``K``).

    **Critic.** Twin ``Q(s, onehot k, args * mask_k)``: args outside the chosen primitive's mask
    are zeroed, so the critic sees only what the env executes. Target copies are made with
    ``convert_to_functional``, so :class:`~torchrl.objectives.SoftUpdate` updates them. A critic
    whose module has ``every_primitive`` (:class:`~torchrl_raps.modules.HybridQValueNetwork`)
    scores all ``K`` choices of a state in one pass that shares the observation's part; any other
    critic is run on the K-fold expanded batch, with the same values.

    **Losses.** One draw ``u ~ N(loc, scale)`` of all ``A`` pre-tanh args, ``a = tanh(u)``, gives a
    draw ``a_k`` of every choice's args; ``log pi(a_k|s, k)`` sums the per-arg log-probs over
    ``k``'s mask. With :func:`~torchrl_raps.objectives.hybrid_soft_value`, the soft value is
    ``V(s) = sum_k pi(k|s) [min_i Q_i(s, k, a_k) - alpha_c log pi(a_k|s, k) - alpha_d log pi(k|s)]``
    and the losses are:

    * ``loss_actor = -V(s)`` with the critic's parameters detached: exact in ``k`` (gradient to
      the logits through ``pi(k|s)``), pathwise in the args (gradient to ``loc`` and ``scale``);
    * ``loss_qvalue = sum_i d(Q_i(s, k, args), r + gamma (1 - terminated) V'(s'))``, ``V'`` with
      the target critics and without autograd, ``d`` the ``loss_function``;
    * two temperatures, each its own ``log_alpha`` and
      :func:`~torchrl_raps.objectives.temperature_loss`: ``alpha_discrete`` on ``H[pi(.|s)]``
      (exact) and ``alpha_continuous`` on the entropy of the chosen args,
      ``sum_k pi(k|s) (-log pi(a_k|s, k))``.

    Each is averaged over the batch (``reduction``), weighted by the replay buffer's importance
    weights when the batch has them (``use_prioritized_weights``), as :class:`SACLoss` does.

    **Target entropies** (:func:`~torchrl_raps.objectives.hybrid_target_entropies`). ``"auto"``
    is ``0.5 log K`` for the discrete one: discrete SAC's ``0.98 log K`` keeps the policy near
    uniform (its alpha grows without bound once the policy commits), and 0.5 still lets it put most
    mass on one or two choices. The continuous one is SAC's ``-dim`` per choice, weighted by
    ``pi(k|s)`` like the entropy it is compared with. With ``K = 1`` the discrete terms vanish and
    the loss equals stock ``SACLoss`` with ``target_entropy=-A``.

    Args:
        actor_network: a :class:`~tensordict.nn.ProbabilisticTensorDictSequential` whose
            ``get_dist_params`` writes the logits, loc and scale (``tensor_keys.logits``, ``loc``,
            ``scale``). The args are taken in ``[-1, 1]``.
        qvalue_network: ``Q(s, primitive, args)`` writing ``"state_action_value"``, e.g.
            :func:`~torchrl_raps.modules.make_hybrid_qvalue`; copied ``num_qvalue_nets`` times.
        arg_mask: which args each choice reads, bool ``(K, A)``
            (:func:`~torchrl_raps.modules.arg_mask` builds it from a RAPS library).
        action_spec: the composite action spec, for ``K`` and ``A`` when no ``arg_mask`` is given:
            then every choice reads every arg.
        num_qvalue_nets: critics whose minimum is used.
        loss_function: ``"smooth_l1"`` (SACLoss's default), ``"l2"`` or ``"l1"``.
        alpha_init_discrete, alpha_init_continuous: initial temperatures (> 0).
        target_entropy_discrete, target_entropy_continuous: see above.
        args_entropy: whose args the continuous log-prob of choice ``k`` sums over.
            ``"chosen"`` (default): ``k``'s own, as above. ``"all"``: all ``A`` args for every
            choice (the authors' RAPS SAC, one tanh-Gaussian over every dim, and MAPLE's padded
            width do the same), with the target ``-A``. With ``"chosen"`` the term
            ``-alpha_c log pi(a_k|s, k)`` differs between choices by their arg counts: it
            favours the choices with the most args while their entropy is high (early in
            training) and the ones with the fewest once it is below zero, whatever the
            critic says. With ``"all"`` it is the same for every ``k`` and drops out of the
            choice; the entropy of the args a choice ignores is only held at its target.
        fixed_alpha: keep both temperatures at their initial values.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` (per-sample losses, batch-shaped
            output without the scalar entries unless ``scalar_output_mode="non_tensor"``).
        use_prioritized_weights: ``"auto"``/``True``: weigh the losses by the batch's
            ``tensor_keys.priority_weight`` when present; ``False``: never.
        scalar_output_mode: with ``reduction="none"``, ``"exclude"`` or ``"non_tensor"`` (see
            :class:`~torchrl.objectives.SACLoss`).

    The value target is TD(0) by default; :meth:`make_value_estimator` sets ``gamma``
    (``ValueEstimators.TD1`` and ``TDLambda`` need batches with a time dim).

    Examples:
        >>> from torchrl_raps.envs import make_env, primitive_transform_of
        >>> from torchrl_raps.modules import arg_mask, make_hybrid_qvalue, make_hybrid_sac_actor
        >>> env = make_env("toy", "reach", layout="composite")
        >>> library = primitive_transform_of(env).library
        >>> actor = make_hybrid_sac_actor(env, hidden=32)
        >>> qvalue = make_hybrid_qvalue(env, hidden=32, library=library)
        >>> loss = HybridSACLoss(actor, qvalue, arg_mask=arg_mask(library))
        >>> loss = loss.make_value_estimator(gamma=0.8)
        >>> batch = env.rollout(4, actor).reshape(-1)
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_alpha_continuous', 'loss_alpha_discrete', 'loss_qvalue']
        >>> sum(out[k] for k in out.keys() if k.startswith("loss_")).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes (``set_keys(name=key)`` changes them).

        ``primitive`` and ``args`` are the stored action's; ``logits``, ``loc`` and ``scale`` the
        actor's outputs; ``state_action_value`` the critic's; ``value`` the soft value of
        ``"next"`` handed to the value estimator; ``priority`` where the TD error is written;
        ``priority_weight`` the replay buffer's importance weights; ``reward``, ``done`` and
        ``terminated`` the transition's, under ``"next"``.
        """

        primitive: NestedKey = ("action", "primitive")
        args: NestedKey = ("action", "args")
        logits: NestedKey = ("params", "primitive", "logits")
        loc: NestedKey = ("params", "args", "loc")
        scale: NestedKey = ("params", "args", "scale")
        state_action_value: NestedKey = "state_action_value"
        value: NestedKey = "state_value"
        priority: NestedKey = "td_error"
        priority_weight: NestedKey = "priority_weight"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = tuple(ValueEstimators[name] for name in ("TD0", "TD1", "TDLambda"))
    out_keys = ["loss_actor", "loss_qvalue", "loss_alpha_discrete", "loss_alpha_continuous"]
    out_keys += ["alpha_discrete", "alpha_continuous", "entropy_discrete", "entropy_continuous"]

    actor_network: ProbabilisticTensorDictSequential
    qvalue_network: TensorDictModule
    actor_network_params: TensorDictParams
    qvalue_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams | None
    target_qvalue_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        *,
        arg_mask: Tensor | None = None,
        action_spec: TensorSpec | None = None,
        num_qvalue_nets: int = 2,
        loss_function: str = "smooth_l1",
        alpha_init_discrete: float = 1.0,
        alpha_init_continuous: float = 1.0,
        target_entropy_discrete: float | str = "auto",
        target_entropy_continuous: float | str = "auto",
        args_entropy: str = "chosen",
        fixed_alpha: bool = False,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
        scalar_output_mode: str | None = None,
    ) -> None:
        super().__init__()
        mask = hybrid_arg_mask(arg_mask, action_spec)
        if args_entropy not in ARGS_ENTROPIES:
            raise ValueError(f"args_entropy must be one of {ARGS_ENTROPIES}, got {args_entropy!r}")
        if num_qvalue_nets < 1:
            raise ValueError(f"num_qvalue_nets must be >= 1, got {num_qvalue_nets}")
        reduction = "mean" if reduction is None else reduction
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if reduction == "none" and scalar_output_mode is None:
            message = "reduction='none' leaves the alphas and entropies out: pass"
            warnings.warn(f"{message} scalar_output_mode='exclude' or 'non_tensor'", stacklevel=2)
        self.reduction = reduction
        self.scalar_output_mode = scalar_output_mode or "exclude"
        self.use_prioritized_weights = use_prioritized_weights
        alpha_inits = {"discrete": alpha_init_discrete, "continuous": alpha_init_continuous}
        for kind, value in alpha_inits.items():
            if not value > 0:
                raise ValueError(f"alpha_init_{kind} must be > 0, got {value}")
        self.convert_to_functional(actor_network, "actor_network", create_target_params=False)
        self.convert_to_functional(
            qvalue_network, "qvalue_network", num_qvalue_nets, create_target_params=True
        )
        self.num_qvalue_nets = num_qvalue_nets
        self.loss_function = loss_function
        self.num_primitives = mask.shape[0]
        device = next(self.parameters()).device
        self.register_buffer("arg_mask", mask.to(device))
        # "all": every choice's log-prob is that of all A args, so no choice is favoured for
        # the number of args it has (see the class docstring)
        self.args_entropy = args_entropy
        entropy_mask = mask if args_entropy == "chosen" else torch.ones_like(mask)
        self.register_buffer("entropy_mask", entropy_mask.to(device))
        target_discrete, target_continuous = hybrid_target_entropies(
            entropy_mask, target_entropy_discrete, target_entropy_continuous
        )
        self.register_buffer("target_entropy_discrete", target_discrete.to(device))
        self.register_buffer("target_entropy_continuous", target_continuous.to(device))
        self.fixed_alpha = fixed_alpha
        for kind, init in alpha_inits.items():
            value = torch.tensor(math.log(init), device=device)
            if fixed_alpha:
                self.register_buffer(f"log_alpha_{kind}", value)
            else:
                self.register_parameter(f"log_alpha_{kind}", torch.nn.Parameter(value))
        self._vmap_qvalue = _vmap_func(
            self.qvalue_network, (None, 0), randomness=self.vmap_randomness
        )

    # ------------------------------------------------------------------ keys and value estimator
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self._value_estimator is not None:
            self._value_estimator.set_keys(
                value=self.tensor_keys.value,
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )

    def make_value_estimator(
        self, value_type: ValueEstimators | None = None, **hyperparams
    ) -> HybridSACLoss:
        """Build the value target's estimator (TD(0) by default); ``gamma=`` sets the discount."""
        value_type, hp = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return self
        dispatch_value_estimator(
            self,
            value_type,
            supported=self.SUPPORTED_VALUE_ESTIMATORS,
            tensor_keys={
                "value": self.tensor_keys.value,
                "value_target": "value_target",
                "reward": self.tensor_keys.reward,
                "done": self.tensor_keys.done,
                "terminated": self.tensor_keys.terminated,
            },
            value_network=None,
            **hp,
        )
        return self

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = [
            self.tensor_keys.primitive,
            self.tensor_keys.args,
            ("next", self.tensor_keys.reward),
            ("next", self.tensor_keys.done),
            ("next", self.tensor_keys.terminated),
            *self.actor_network.in_keys,
            *[("next", key) for key in self.actor_network.in_keys],
            *self._observation_keys(),
        ]
        return list(dict.fromkeys(unravel_key(k) for k in keys))

    def _observation_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return observation_keys_of(self.qvalue_network, keys.primitive, keys.args)

    @property
    def alpha_discrete(self) -> Tensor:
        with torch.no_grad():
            return self.log_alpha_discrete.exp()

    @property
    def alpha_continuous(self) -> Tensor:
        with torch.no_grad():
            return self.log_alpha_continuous.exp()

    # ------------------------------------------------------------------ pieces
    def _policy(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """:func:`~torchrl_raps.objectives.hybrid_policy_sample` of the actor's outputs."""
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            params = self.actor_network.get_dist_params(
                tensordict.select(*self.actor_network.in_keys, strict=False)
            )
        keys = self.tensor_keys
        return hybrid_policy_sample(
            params.get(keys.logits), params.get(keys.loc), params.get(keys.scale), self.entropy_mask
        )

    def _soft_value(self, tensordict: TensorDictBase, params: TensorDictBase) -> tuple:
        """``V(s)`` with the critics ``params``; and ``log pi(k|s)``, ``log pi(a_k|s, k)``."""
        log_probs, args, args_log_prob = self._policy(tensordict)
        q = critic_values_every_choice(
            self.qvalue_network,
            self._vmap_qvalue,
            tensordict,
            args.unsqueeze(-2) * self.arg_mask,  # row k: k's args, the others 0
            params,
            primitive_key=self.tensor_keys.primitive,
            args_key=self.tensor_keys.args,
            value_key=self.tensor_keys.state_action_value,
            randomness=self.vmap_randomness,
        )
        alphas = {"alpha_discrete": self.alpha_discrete, "alpha_continuous": self.alpha_continuous}
        value = hybrid_soft_value(log_probs, args_log_prob, q.min(0).values, **alphas)
        return value, log_probs, args_log_prob

    def _value_target(self, tensordict: TensorDictBase) -> Tensor:
        with torch.no_grad():
            next_value, _, _ = self._soft_value(
                tensordict.get("next"), self.target_qvalue_network_params
            )
            td = tensordict.clone(False)  # shallow: the estimator's input, not the caller's batch
            td.set(("next", self.tensor_keys.value), next_value.unsqueeze(-1))
            return self.value_estimator.value_estimate(td).squeeze(-1)

    def _reduce(self, loss: Tensor, tensordict: TensorDictBase) -> Tensor:
        weights = self._maybe_get_priority_weight(tensordict)
        if weights is not None and weights.shape != loss.shape:
            weights = weights.reshape(loss.shape)
        return self._reduce_loss(loss, tensordict=tensordict, weights=weights)

    def qvalue_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """The critics' loss on the stored transitions and the TD error ``max_i |Q_i - target|``."""
        target = self._value_target(tensordict)
        primitive = tensordict.get(self.tensor_keys.primitive)
        args = tensordict.get(self.tensor_keys.args)
        if (primitive.shape[-1], args.shape[-1]) != tuple(self.arg_mask.shape):
            raise ValueError(
                f"expected {self.tensor_keys.primitive} and {self.tensor_keys.args} of sizes "
                f"(K, A) = {tuple(self.arg_mask.shape)}, got shapes {tuple(primitive.shape)} and "
                f"{tuple(args.shape)}"
            )
        td = tensordict.select(*self._observation_keys(), strict=False)
        td.set(self.tensor_keys.primitive, primitive)
        chosen_args = primitive.to(args.dtype) @ self.arg_mask.to(args.dtype)
        td.set(self.tensor_keys.args, args * chosen_args)
        pred = critic_values(
            self._vmap_qvalue, td, self.qvalue_network_params, self.tensor_keys.state_action_value
        ).squeeze(-1)
        loss = distance_loss(pred, target.expand_as(pred), loss_function=self.loss_function).sum(0)
        return self._reduce(loss, tensordict), (pred - target).abs().max(0).values.detach()

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, dict[str, Tensor]]:
        """``-V(s)`` (reduced) with the critics held fixed, and the policy's entropy terms."""
        value, log_probs, args_log_prob = self._soft_value(
            tensordict, self.qvalue_network_params.detach()
        )
        probs = log_probs.exp().detach()
        return self._reduce(-value, tensordict), {
            "entropy_discrete": -(probs * log_probs.detach()).sum(-1),
            "entropy_continuous": -(probs * args_log_prob.detach()).sum(-1),
            "target_entropy_continuous": (probs * self.target_entropy_continuous).sum(-1),
        }

    # ------------------------------------------------------------------ forward
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        # the critics' loss first (it draws the args at s'), then the actor's (at s): SACLoss's
        # order, so that both draw the same numbers from the same seed
        loss_qvalue, td_error = self.qvalue_loss(tensordict)
        tensordict.set(self.tensor_keys.priority, td_error)
        loss_actor, terms = self.actor_loss(tensordict)
        losses = {"loss_actor": loss_actor, "loss_qvalue": loss_qvalue}
        targets = {"discrete": self.target_entropy_discrete}
        targets["continuous"] = terms["target_entropy_continuous"]
        for kind, target in targets.items():
            log_alpha, entropy = getattr(self, f"log_alpha_{kind}"), terms[f"entropy_{kind}"]
            per_sample = temperature_loss(log_alpha, entropy, target, reduction="none")
            losses[f"loss_alpha_{kind}"] = self._reduce(per_sample, tensordict)
        scalars = {
            "alpha_discrete": self.alpha_discrete,
            "alpha_continuous": self.alpha_continuous,
            "entropy_discrete": terms["entropy_discrete"].mean(),
            "entropy_continuous": terms["entropy_continuous"].mean(),
        }
        if self.reduction != "none":
            return TensorDict({**losses, **scalars}, batch_size=[])
        out = TensorDict(losses, batch_size=tensordict.batch_size)
        if self.scalar_output_mode == "non_tensor":
            for key, value in scalars.items():
                out.set_non_tensor(key, value)
        return out
