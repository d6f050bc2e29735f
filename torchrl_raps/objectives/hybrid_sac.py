"""``HybridSACLoss``: SAC over the RAPS composite action, exact over the primitive, pathwise in its
args.

The stock :class:`~torchrl.objectives.SACLoss` on the flat layout is the paper's continuous
relaxation (one tanh-Gaussian over K scores and A args). This loss keeps the action hybrid:
``pi(k, args | s) = pi(k | s) pi(args_k | s, k)`` with the expectation over the ``K`` primitives
taken exactly (as discrete SAC does) and only the arguments reparameterised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.modules.distributions import TanhNormal
from torchrl.objectives import LossModule
from torchrl.objectives.utils import (
    ValueEstimators,
    _vmap_func,
    dispatch_value_estimator,
    distance_loss,
)

from torchrl_raps.modules.hybrid_sac_heads import arg_mask
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["HybridSACLoss", "hybrid_soft_value", "temperature_loss"]


# ---------------------------------------------------------------------- pure math
def hybrid_soft_value(
    log_probs: Tensor,
    args_log_prob: Tensor,
    q: Tensor,
    *,
    alpha_discrete: Tensor | float,
    alpha_continuous: Tensor | float,
) -> Tensor:
    """``V(s) = sum_k pi(k|s) [Q(s, k, a_k) - alpha_c log pi(a_k|s, k) - alpha_d log pi(k|s)]``.

    The soft value of the hybrid policy with the expectation over the primitive ``k`` exact and
    the args ``a_k ~ pi(.|s, k)`` one reparameterised draw per ``k``. SAC's actor loss is
    ``-V(s)`` (with the critic held fixed); its value target is ``V(s')`` (with the target critic).

    Args:
        log_probs: ``log pi(k|s)``, ``(*batch, K)`` (normalised).
        args_log_prob: ``log pi(a_k|s, k)`` of primitive ``k``'s args only, ``(*batch, K)``.
        q: ``Q(s, k, a_k)``, ``(*batch, K)``.
        alpha_discrete, alpha_continuous: the two temperatures.

    Returns:
        ``(*batch,)``.

    Examples:
        >>> log_probs = torch.tensor([0.25, 0.75]).log()
        >>> v = hybrid_soft_value(log_probs, torch.tensor([1.0, -2.0]), torch.tensor([4.0, 8.0]),
        ...                       alpha_discrete=0.0, alpha_continuous=0.5)
        >>> float(v)  # 0.25 (4 - 0.5) + 0.75 (8 + 1)
        7.625
    """
    # a primitive of probability 0 contributes 0, not 0 * -inf
    log_probs = log_probs.clamp(min=torch.finfo(log_probs.dtype).min)
    terms = q - alpha_continuous * args_log_prob - alpha_discrete * log_probs
    return (log_probs.exp() * terms).sum(-1)


def temperature_loss(log_alpha: Tensor, entropy: Tensor, target: Tensor | float) -> Tensor:
    """``mean(log_alpha * (entropy - target))``: descending it lowers alpha while the entropy is
    above target.

    The same as SAC's ``-log_alpha * (log_prob + target_entropy)`` with ``entropy = -log_prob``.

    Examples:
        >>> log_alpha = torch.zeros((), requires_grad=True)
        >>> temperature_loss(log_alpha, torch.tensor([2.0, 1.0]), 0.5).backward()
        >>> float(log_alpha.grad)  # > 0: a gradient step decreases alpha
        1.0
    """
    return (log_alpha * (entropy.detach() - target)).mean()


# ---------------------------------------------------------------------- the loss
class HybridSACLoss(LossModule):
    r"""SAC for the RAPS composite action: a categorical over ``K`` primitives and tanh-normal args.

    **Policy.** ``pi(k|s) pi(args|s, k)``. The actor (see
    :func:`~torchrl_raps.modules.make_hybrid_sac_actor`) has one shared head writing ``K`` logits
    and
    the tanh-normal ``(loc, scale)`` of all ``A`` args; the args of primitive ``k`` are its slice
    ``library.arg_slice(k)``. The slices are disjoint, so each primitive owns its output units: in
    effect per-primitive argument heads on a shared trunk, with one forward pass for every ``k``
    (the exact expectation below needs all ``K``), and the composite action the env already takes.

    **Critic.** Twin ``Q(s, onehot k, args * mask_k)``: args outside the chosen primitive's slice
    are zeroed (here, and again in :class:`~torchrl_raps.modules.HybridQValueNetwork`), so the
    critic
    sees only what the env executes. Target copies are made with ``convert_to_functional``, so
    :class:`~torchrl.objectives.SoftUpdate` updates them.

    **Losses.** One draw ``u ~ N(loc, scale)`` of all ``A`` pre-tanh args, ``a = tanh(u)``, gives an
    independent draw ``a_k`` of every primitive's args (disjoint slices); ``log pi(a_k|s, k)`` sums
    the per-arg log-probs over ``k``'s slice. With :func:`hybrid_soft_value`
    ``V(s) = sum_k pi(k|s) [min_i Q_i(s, k, a_k) - alpha_c log pi(a_k|s, k) - alpha_d log
    pi(k|s)]``:

    * ``loss_actor = -mean V(s)`` with the critic's parameters detached: exact in ``k`` (gradient to
      the logits through ``pi(k|s)``), pathwise in the args (gradient to ``loc``, ``scale``);
    * ``loss_qvalue = sum_i mean d(Q_i(s, k, args), r + gamma (1 - terminated) V'(s'))``, ``V'``
      with the target critics, ``d`` the ``loss_function``;
    * two temperatures, each its own ``log_alpha`` and :func:`temperature_loss`:
      ``alpha_discrete`` on ``H[pi(.|s)]`` (exact) and ``alpha_continuous`` on the entropy of the
      chosen primitive's args, ``sum_k pi(k|s) (-log pi(a_k|s, k))``.

    **Target entropies.** ``target_entropy_discrete="auto"`` is ``0.5 log K``, half the uniform
    policy's entropy: discrete SAC's ``0.98 log K`` keeps the policy near uniform (its alpha grows
    without bound once the policy commits), and 0.5 still lets the policy put most mass on one or
    two
    primitives. It must be ``<= log K`` (no policy has more). ``target_entropy_continuous="auto"``
    is
    SAC's ``-dim`` rule per primitive, ``-(number of args of k)``, weighted by ``pi(k|s)`` like the
    entropy it is compared with (a primitive without args has entropy and target 0); a float is one
    target for whichever primitive is chosen. With ``K = 1`` the discrete terms vanish
    (``log pi = 0``, target ``0``) and the loss equals stock ``SACLoss`` with ``target_entropy=-A``.

    Args:
        actor_network: a :class:`~tensordict.nn.ProbabilisticTensorDictSequential` whose
            ``get_dist_params`` writes the logits, loc and scale (``tensor_keys.logits`` / ``loc`` /
            ``scale``), e.g. :func:`~torchrl_raps.modules.make_hybrid_sac_actor`. The args are
            taken in ``[-1, 1]`` (the composite spec's bounds).
        qvalue_network: ``Q(s, primitive, args)`` writing ``"state_action_value"``, e.g.
            :func:`~torchrl_raps.modules.make_hybrid_qvalue`; copied ``num_qvalue_nets`` times.
        library: the primitive library (``K``, ``A`` and the arg slices).
        num_qvalue_nets: critics whose minimum is used.
        loss_function: ``"smooth_l1"`` (SACLoss's default), ``"l2"`` or ``"l1"``.
        alpha_init_discrete, alpha_init_continuous: initial temperatures (> 0).
        target_entropy_discrete, target_entropy_continuous: see above.
        fixed_alpha: keep both temperatures at their initial values.

    The value target is TD(0) by default; :meth:`make_value_estimator` sets ``gamma``
    (``ValueEstimators.TD1`` / ``TDLambda`` need batches with a time dim).

    Examples:
        >>> from torchrl_raps.envs import make_env, primitive_transform_of
        >>> from torchrl_raps.modules import make_hybrid_qvalue, make_hybrid_sac_actor
        >>> env = make_env("toy", "reach", layout="composite")
        >>> actor = make_hybrid_sac_actor(env, hidden=32)
        >>> qvalue = make_hybrid_qvalue(env, hidden=32)
        >>> loss = HybridSACLoss(actor, qvalue, library=primitive_transform_of(env).library)
        >>> loss.make_value_estimator(gamma=0.8)
        >>> batch = env.rollout(4, actor).reshape(-1)
        >>> out = loss(batch)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_alpha_continuous', 'loss_alpha_discrete', 'loss_qvalue']
        >>> total = sum(out[k] for k in out.keys() if k.startswith("loss_"))
        >>> total.backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes (``set_keys(name=key)`` changes them).

        Attributes:
            primitive: the one-hot primitive of the stored action. Defaults to ``("action",
                "primitive")``.
            args: the args of the stored action. Defaults to ``("action", "args")``.
            logits: the primitive logits the actor writes. Defaults to ``("params", "primitive",
                "logits")``.
            loc: the args' pre-tanh mean. Defaults to ``("params", "args", "loc")``.
            scale: the args' pre-tanh std. Defaults to ``("params", "args", "scale")``.
            state_action_value: the critic's output. Defaults to ``"state_action_value"``.
            value: the soft value of ``"next"`` handed to the value estimator. Defaults to
                ``"state_value"``.
            priority: where the TD error is written. Defaults to ``"td_error"``.
            reward, done, terminated: the transition's, under ``"next"``.
        """

        primitive: NestedKey = ("action", "primitive")
        args: NestedKey = ("action", "args")
        logits: NestedKey = ("params", "primitive", "logits")
        loc: NestedKey = ("params", "args", "loc")
        scale: NestedKey = ("params", "args", "scale")
        state_action_value: NestedKey = "state_action_value"
        value: NestedKey = "state_value"
        priority: NestedKey = "td_error"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    SUPPORTED_VALUE_ESTIMATORS = (
        ValueEstimators.TD0,
        ValueEstimators.TD1,
        ValueEstimators.TDLambda,
    )
    out_keys = [
        "loss_actor",
        "loss_qvalue",
        "loss_alpha_discrete",
        "loss_alpha_continuous",
        "alpha_discrete",
        "alpha_continuous",
        "entropy_discrete",
        "entropy_continuous",
    ]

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
        library: PrimitiveLibrary,
        num_qvalue_nets: int = 2,
        loss_function: str = "smooth_l1",
        alpha_init_discrete: float = 1.0,
        alpha_init_continuous: float = 1.0,
        target_entropy_discrete: float | str = "auto",
        target_entropy_continuous: float | str = "auto",
        fixed_alpha: bool = False,
    ) -> None:
        super().__init__()
        if not isinstance(library, PrimitiveLibrary):
            raise TypeError(f"library must be a PrimitiveLibrary, got {type(library).__name__}")
        if num_qvalue_nets < 1:
            raise ValueError(f"num_qvalue_nets must be >= 1, got {num_qvalue_nets}")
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
        self.num_primitives = library.num_primitives
        device = next(self.parameters()).device

        mask = arg_mask(library).to(device)
        self.register_buffer("arg_mask", mask)
        max_entropy = math.log(self.num_primitives)
        if target_entropy_discrete == "auto":
            target_entropy_discrete = 0.5 * max_entropy
        elif (
            not isinstance(target_entropy_discrete, (int, float))
            or target_entropy_discrete > max_entropy + 1e-6
        ):
            # a target no policy reaches would grow alpha_discrete without bound
            raise ValueError(
                f"target_entropy_discrete must be 'auto' or a float <= log K = {max_entropy:.3f} "
                f"(the uniform policy's entropy), got {target_entropy_discrete!r}"
            )
        if target_entropy_continuous == "auto":
            per_primitive = -mask.sum(-1)  # SAC's -dim, per primitive
        elif isinstance(target_entropy_continuous, (int, float)):
            per_primitive = torch.full(
                (self.num_primitives,), float(target_entropy_continuous), device=device
            )
        else:
            raise ValueError(
                "target_entropy_continuous must be 'auto' or a float, got "
                f"{target_entropy_continuous!r}"
            )
        self.register_buffer(
            "target_entropy_discrete", torch.tensor(float(target_entropy_discrete), device=device)
        )
        self.register_buffer("target_entropy_continuous", per_primitive)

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
    ) -> None:
        """Build the value target's estimator (TD(0) by default); ``gamma=`` sets the discount."""
        value_type, hp = self._prepare_value_estimator_kwargs(value_type, **hyperparams)
        if value_type is None:
            return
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
        action_keys = {unravel_key(self.tensor_keys.primitive), unravel_key(self.tensor_keys.args)}
        return [k for k in self.qvalue_network.in_keys if unravel_key(k) not in action_keys]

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
        """``log pi(k|s)`` (*B, K), one reparameterised draw of all args (*B, A), ``log pi(a_k|s,
        k)`` (*B, K).

        The draw is pathwise (``rsample``): gradients reach ``loc`` and ``scale`` through ``a``.
        """
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            params = self.actor_network.get_dist_params(
                tensordict.select(*self.actor_network.in_keys, strict=False)
            )
        logits = params.get(self.tensor_keys.logits)
        if logits.shape[-1] != self.num_primitives:
            raise ValueError(
                f"expected {self.num_primitives} primitive logits, got shape {tuple(logits.shape)}"
            )
        loc, scale = params.get(self.tensor_keys.loc), params.get(self.tensor_keys.scale)
        # event_dims=0: per-arg log-probs, summed below over each primitive's own slice
        args_dist = TanhNormal(loc, scale, event_dims=0)
        args, per_arg_log_prob = args_dist.rsample_and_log_prob()
        return logits.log_softmax(-1), args, per_arg_log_prob @ self.arg_mask.T

    def _q_every_primitive(
        self, tensordict: TensorDictBase, args: Tensor, params: TensorDictBase
    ) -> Tensor:
        """``Q_i(s, k, a_k)`` for every critic ``i`` and primitive ``k``: ``(num_qvalue_nets, *B,
        K)``.
        """
        k = self.num_primitives
        batch = tensordict.batch_size
        td = (
            tensordict.select(*self._observation_keys(), strict=False)
            .unsqueeze(-1)
            .expand(*batch, k)
        )
        onehot = torch.eye(k, dtype=torch.int64, device=args.device).expand(*batch, k, k)
        td.set(self.tensor_keys.primitive, onehot)
        td.set(self.tensor_keys.args, args.unsqueeze(-2) * self.arg_mask)
        return self._critics(td, params).squeeze(-1)

    def _critics(self, td: TensorDictBase, params: TensorDictBase) -> Tensor:
        """Every critic on ``td``: ``(num_qvalue_nets, *td.batch_size, 1)``."""
        value = self._vmap_qvalue(td, params).get(self.tensor_keys.state_action_value, None)
        if value is None:
            raise ValueError(
                f"the qvalue network must write {self.tensor_keys.state_action_value!r} (its "
                "out_keys are "
                f"{self.qvalue_network.out_keys}): build it with out_keys=['state_action_value'] "
                "or "
                "set_keys(state_action_value=...)"
            )
        return value

    def _value_target(self, tensordict: TensorDictBase) -> Tensor:
        with torch.no_grad():
            next_td = tensordict.get("next")
            log_probs, args, args_log_prob = self._policy(next_td)
            q = (
                self._q_every_primitive(next_td, args, self.target_qvalue_network_params)
                .min(0)
                .values
            )
            next_value = hybrid_soft_value(
                log_probs,
                args_log_prob,
                q,
                alpha_discrete=self.alpha_discrete,
                alpha_continuous=self.alpha_continuous,
            )
            td = tensordict.clone(False)
            td.set(("next", self.tensor_keys.value), next_value.unsqueeze(-1))
            return self.value_estimator.value_estimate(td).squeeze(-1)

    def qvalue_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """The critics' loss on the stored transitions and the TD error ``max_i |Q_i - target|``."""
        target = self._value_target(tensordict)
        primitive = tensordict.get(self.tensor_keys.primitive)
        args = tensordict.get(self.tensor_keys.args)
        if primitive.shape[-1] != self.num_primitives or args.shape[-1] != self.arg_mask.shape[-1]:
            raise ValueError(
                f"expected {self.tensor_keys.primitive} (..., {self.num_primitives}) and "
                f"{self.tensor_keys.args} (..., {self.arg_mask.shape[-1]}), got shapes "
                f"{tuple(primitive.shape)} and {tuple(args.shape)}"
            )
        td = tensordict.select(*self._observation_keys(), strict=False)
        td.set(self.tensor_keys.primitive, primitive)
        td.set(self.tensor_keys.args, args * (primitive.to(args.dtype) @ self.arg_mask))
        pred = self._critics(td, self.qvalue_network_params).squeeze(-1)
        loss = distance_loss(pred, target.expand_as(pred), loss_function=self.loss_function).sum(0)
        return loss.mean(), (pred - target).abs().max(0).values.detach()

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[Tensor, dict[str, Tensor]]:
        """``-mean V(s)`` with the critics held fixed, and the policy's temperature terms."""
        log_probs, args, args_log_prob = self._policy(tensordict)
        q = (
            self._q_every_primitive(tensordict, args, self.qvalue_network_params.detach())
            .min(0)
            .values
        )
        value = hybrid_soft_value(
            log_probs,
            args_log_prob,
            q,
            alpha_discrete=self.alpha_discrete,
            alpha_continuous=self.alpha_continuous,
        )
        probs = log_probs.exp().detach()
        return -value.mean(), {
            "entropy_discrete": -(probs * log_probs.detach()).sum(-1),
            "entropy_continuous": -(probs * args_log_prob.detach()).sum(-1),
            "target_entropy_continuous": (probs * self.target_entropy_continuous).sum(-1),
        }

    # ------------------------------------------------------------------ forward
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        # the critics' loss first (it draws the args at s'), then the actor's (at s): SACLoss's
        # order
        loss_qvalue, td_error = self.qvalue_loss(tensordict)
        tensordict.set(self.tensor_keys.priority, td_error)
        loss_actor, terms = self.actor_loss(tensordict)
        loss_alpha_discrete = temperature_loss(
            self.log_alpha_discrete, terms["entropy_discrete"], self.target_entropy_discrete
        )
        loss_alpha_continuous = temperature_loss(
            self.log_alpha_continuous,
            terms["entropy_continuous"],
            terms["target_entropy_continuous"],
        )
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                "loss_alpha_discrete": loss_alpha_discrete,
                "loss_alpha_continuous": loss_alpha_continuous,
                "alpha_discrete": self.alpha_discrete,
                "alpha_continuous": self.alpha_continuous,
                "entropy_discrete": terms["entropy_discrete"].mean(),
                "entropy_continuous": terms["entropy_continuous"].mean(),
            },
            batch_size=[],
        )
