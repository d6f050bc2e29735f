"""Plan2Explore (Sekar et al. 2020) on the Dreamer-RAPS world model: :class:`Plan2ExploreLoss`
trains the :class:`~torchrl_raps.modules.OneStepEnsemble` on real transitions, and its
:meth:`~Plan2ExploreLoss.intrinsic_reward` is what the exploration actor maximises in imagination
(pass it as ``DreamerRAPSActorLoss(reward_fn=...)``), in place of the reward head's prediction.

Neither reads a task reward: a reward-free exploration phase trains the world model without its
reward head (``DreamerRAPSModelLoss(reward_scale=0)``), this ensemble, and an exploration actor
and value on the disagreement.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives import LossModule
from torchrl.objectives.utils import hold_out_net

from torchrl_raps.modules.disagreement import OneStepEnsemble

__all__ = ["Plan2ExploreLoss"]


class Plan2ExploreLoss(LossModule):
    r"""The one-step ensemble's regression on the world model's posterior latents.

    Each member :math:`f_m` predicts the next posterior stochastic state from the deterministic
    state and the action taken, :math:`f_m(h_t, a_t) \approx s_{t+1}`, under a unit-variance
    Gaussian: :math:`L = \sum_m \overline{\tfrac12 \lVert f_m(h_t, a_t) - \mathrm{sg}(s_{t+1})
    \rVert^2}` (their members' summed NLL). That is the authors' Plan2Explore with primitives:
    their Kitchen experiments sweep ``inputs="deter"``, ``targets="stoch"`` and
    ``prior_to_next_post`` (the prior's :math:`h_t` is the posterior's). ``inputs="feat"`` also
    gives the members the posterior sample :math:`s_t`, :math:`f_m(s_t, h_t, a_t)` (their
    variant's default, ``post_to_next_post``, which their DMC runs keep). Its input is the batch
    :class:`~torchrl_raps.objectives.DreamerRAPSModelLoss` filtered, which wrote ``state`` /
    ``belief`` at the root and ``("next", "state")``; nothing of it is differentiated but the
    ensemble.

    The intrinsic reward of a transition is the members' disagreement on it,
    :math:`r^{int}_t = \overline{\mathrm{std}_m f_m(h_t, a_t)}`
    (:meth:`~torchrl_raps.modules.OneStepEnsemble.disagreement`).

    Args:
        ensemble: the :class:`~torchrl_raps.modules.OneStepEnsemble`, of ``deter + action_dim``
            input features (``inputs="feat"``: ``stoch + deter + action_dim``).
        inputs: ``"deter"`` (the authors' primitives runs) or ``"feat"``.
        reduction: ``"mean"`` over the transitions (the loss above), ``"sum"`` or ``"none"``.

    Examples:
        >>> ensemble = OneStepEnsemble(in_features=8 + 3, out_features=4, members=3, hidden=8)
        >>> loss = Plan2ExploreLoss(ensemble)
        >>> td = TensorDict({"state": torch.zeros(2, 5, 4), "belief": torch.zeros(2, 5, 8),
        ...     "action": torch.zeros(2, 5, 3), ("next", "state"): torch.ones(2, 5, 4)}, [2, 5])
        >>> loss(td)["loss_ensemble"].requires_grad
        True
        >>> loss.intrinsic_reward(torch.zeros(6, 4), torch.zeros(6, 8), torch.zeros(6, 3)).shape
        torch.Size([6, 1])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            state: posterior stochastic state at ``t`` (read); its ``("next", state)`` at
                ``t + 1`` is the target.
            belief: deterministic state at ``t`` (read).
            action: the action taken at ``t`` (read).
        """

        state: NestedKey = "state"
        belief: NestedKey = "belief"
        action: NestedKey = "action"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        ensemble: OneStepEnsemble,
        *,
        inputs: Literal["deter", "feat"] = "deter",
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if inputs not in ("deter", "feat"):
            raise ValueError(f"inputs must be 'deter' or 'feat', got {inputs!r}")
        self.ensemble = ensemble
        self.inputs = inputs
        self.reduction = reduction

    def _inputs(self, state: Tensor, belief: Tensor, action: Tensor) -> Tensor:
        if self.inputs == "deter":
            return torch.cat([belief, action.float()], -1)
        return torch.cat([state, belief, action.float()], -1)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        state = tensordict.get(keys.state)
        inputs = self._inputs(state, tensordict.get(keys.belief), tensordict.get(keys.action))
        target = tensordict.get(("next", keys.state))
        if target.shape != state.shape:
            raise ValueError(
                f"('next', {keys.state!r}) must have the shape of {keys.state!r}, "
                f"{tuple(state.shape)}; got {tuple(target.shape)}"
            )
        predictions = self.ensemble(inputs.detach())  # [M, *batch, stoch]
        per_member = 0.5 * (predictions - target.detach()).pow(2).sum(-1)
        loss = self._reduce_loss(per_member.sum(0))
        disagreement = predictions.detach().std(dim=0).mean(-1)
        return TensorDict(
            {"loss_ensemble": loss, "disagreement": disagreement.mean()}, batch_size=[]
        )

    def intrinsic_reward(self, state: Tensor, belief: Tensor, action: Tensor) -> Tensor:
        """``[..., 1]``: the disagreement on the transitions ``(s_t, h_t, a_t)``.

        Differentiable in its inputs (an actor trained through the dynamics follows it), never
        in the ensemble's weights: only :meth:`forward`'s regression trains them.
        """
        with hold_out_net(self.ensemble):
            return self.ensemble.disagreement(self._inputs(state, belief, action))
