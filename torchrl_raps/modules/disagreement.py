"""Plan2Explore's one-step ensemble (Sekar et al. 2020): M predictors of the next latent, whose
disagreement is the intrinsic reward of reward-free exploration.

Each member is an MLP from the world model's latent and an action (the authors' Plan2Explore
with primitives: the deterministic state and the action, ``[belief_t, a_t]``; or the features,
``[state_t, belief_t, a_t]``) to the next posterior stochastic state ``state_{t+1}``
(``targets="stoch"``, 10 members of 4 x 400 ELU layers). The members are
computed together: each layer holds the M members' weights in one ``[M, in, out]`` tensor and
runs one batched matrix product, so an ensemble costs one wide MLP, not M small ones.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["OneStepEnsemble"]


class _MemberLinear(nn.Module):
    """M independent ``Linear(in, out)`` layers on M inputs (``[M, N, in] -> [M, N, out]``)."""

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation, per member
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class OneStepEnsemble(nn.Module):
    """M MLPs predicting the next stochastic latent from a latent and an action.

    :meth:`forward` returns every member's prediction; :meth:`disagreement` their spread, the
    standard deviation across members averaged over the predicted dimensions (the authors'
    ``compute_exploration_reward`` with ``log_disagreement=False``): high where the members were
    trained on too little data to agree, so an actor that maximises it seeks transitions the world
    model has not seen.

    Args:
        in_features: ``deter + action_dim`` (``[belief, action]``), or ``stoch + deter +
            action_dim`` (``[state, belief, action]``).
        out_features: ``stoch``, the predicted next state's size.
        members: M (authors: 10).
        hidden: units per hidden layer (authors: 400).
        num_layers: hidden layers (authors: 4).

    Examples:
        >>> ensemble = OneStepEnsemble(in_features=12, out_features=4, members=5, hidden=16)
        >>> x = torch.randn(7, 12)
        >>> ensemble(x).shape, ensemble.disagreement(x).shape
        (torch.Size([5, 7, 4]), torch.Size([7, 1]))
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        *,
        members: int = 10,
        hidden: int = 400,
        num_layers: int = 4,
    ) -> None:
        super().__init__()
        for name, value, least in (
            ("in_features", in_features, 1),
            ("out_features", out_features, 1),
            ("members", members, 2),
            ("hidden", hidden, 1),
            ("num_layers", num_layers, 1),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(f"{name} must be an int >= {least}, got {value!r}")
        self.members, self.in_features, self.out_features = members, in_features, out_features
        sizes = [in_features] + [hidden] * num_layers + [out_features]
        self.layers = nn.ModuleList(
            _MemberLinear(members, a, b) for a, b in zip(sizes[:-1], sizes[1:])
        )

    def forward(self, inputs: Tensor) -> Tensor:
        """``[..., in_features] -> [members, ..., out_features]``: each member's prediction."""
        if inputs.shape[-1] != self.in_features:
            raise ValueError(
                f"expected inputs of {self.in_features} features (the latent and the action), "
                f"got shape {tuple(inputs.shape)}"
            )
        batch = inputs.shape[:-1]
        x = inputs.reshape(1, -1, self.in_features).expand(self.members, -1, -1)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = nn.functional.elu(x)
        return x.reshape(self.members, *batch, self.out_features)

    def disagreement(self, inputs: Tensor) -> Tensor:
        """``[..., in_features] -> [..., 1]``: the members' std, averaged over the outputs."""
        return self(inputs).std(dim=0).mean(dim=-1, keepdim=True)
