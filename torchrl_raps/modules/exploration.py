"""Exploration on the policy side: RAPS' primitive resampling and argument noise (flat layout),
and the authors' random warm-up."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn
from torchrl.data.utils import DEVICE_TYPING

from torchrl_raps.primitives import PrimitiveLibrary

__all__ = ["AuthorsRandomPolicy", "WarmupPolicy", "authors_random_action", "explore_hybrid"]


def explore_hybrid(
    action: Tensor, num_primitives: int, *, random_prob: float = 0.3, noise: float = 0.3
) -> Tensor:
    """RAPS exploration on flat hybrid actions ``[..., K + A]`` in ``[-1, 1]``.

    With probability ``random_prob`` per action the primitive is replaced by a uniformly random one
    (signed one-hot, the layout of :class:`~torchrl_raps.modules.HybridActionDistribution`); every
    argument gets ``N(0, noise)`` added, clamped to ``[-1, 1]``.

    Examples:
        >>> a = explore_hybrid(torch.tensor([[1.0, -1.0, 0.0, 0.0]]), 2, random_prob=1.0, noise=0.0)
        >>> sorted(a[0, :2].tolist())
        [-1.0, 1.0]
    """
    if not 0.0 <= random_prob <= 1.0 or noise < 0:
        raise ValueError(
            f"random_prob must be in [0, 1] and noise >= 0, got {random_prob}, {noise}"
        )
    scores, args = action[..., :num_primitives], action[..., num_primitives:]
    random_index = torch.randint(num_primitives, scores.shape[:-1], device=action.device)
    random_scores = 2.0 * nn.functional.one_hot(random_index, num_primitives).to(scores.dtype) - 1.0
    replace = torch.rand(scores.shape[:-1] + (1,), device=action.device) < random_prob
    scores = torch.where(replace, random_scores, scores)
    args = (args + noise * torch.randn_like(args)).clamp(-1.0, 1.0)
    return torch.cat([scores, args], -1)


def authors_random_action(
    library: PrimitiveLibrary,
    shape: Sequence[int] = (),
    *,
    generator: torch.Generator | None = None,
    device: DEVICE_TYPING | None = None,
) -> Tensor:
    """A flat action (``shape + (K + A,)``) drawn as the authors' random warm-up draws one.

    Their action space is scores in ``[0, 1]^K`` and args in ``[-c, c]``, ``c`` the suite's
    action scale (1; Kitchen 1.4), sampled uniformly; their env then multiplies the whole action
    by ``c`` again and clips it to that space before the argmax. In this package's flat units
    (decoded as ``clip(c * score, 0, 1)``, args times ``c``) that is: scores ``U[0, 1]``, args
    ``clip(U[-c, c], -1, 1)``. On Kitchen a score saturates with probability
    ``1 - 1/1.4 = 0.286`` and the lowest saturated index wins, so the primitive choice is skewed:
    ``P(k) ~ 0.286 * 0.714^k`` (28.7% the first, 0.9% the last), and 28.6% of the args sit at
    their bounds. Elsewhere (``c = 1``) the choice is uniform.

    Examples:
        >>> from torchrl_raps.primitives import kitchen_library
        >>> lib = kitchen_library()
        >>> a = authors_random_action(lib, (1000,), generator=torch.Generator().manual_seed(0))
        >>> a.shape, bool((a[:, :12] >= 0).all())
        (torch.Size([1000, 29]), True)
    """
    scale = library.score_scale or 1.0
    shape = tuple(shape)
    k, a = library.num_primitives, library.num_args
    scores = torch.rand(shape + (k,), generator=generator, device=device)
    args = (torch.rand(shape + (a,), generator=generator, device=device) * 2.0 - 1.0) * scale
    return torch.cat([scores, args.clamp(-1.0, 1.0)], -1)


class AuthorsRandomPolicy(TensorDictModuleBase):
    """A policy that writes :func:`authors_random_action` (the authors' random warm-up).

    In the ``"composite"`` layout the scores become the one-hot of the primitive the authors'
    decode picks (:meth:`~torchrl_raps.primitives.PrimitiveLibrary.choose`: ``clip(c * score, 0,
    1)``, ties to the lowest index), with the same args.

    Args:
        library: the env's primitive library.
        layout: the env's action layout, ``"flat"`` or ``"composite"``.
        action_key: the env's action entry.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_raps.primitives import metaworld_library
        >>> policy = AuthorsRandomPolicy(metaworld_library(), layout="composite")
        >>> td = policy(TensorDict(batch_size=[4]))
        >>> td["action", "primitive"].sum(-1).tolist()
        [1, 1, 1, 1]
    """

    def __init__(
        self, library: PrimitiveLibrary, *, layout: str = "flat", action_key: str = "action"
    ) -> None:
        super().__init__()
        if layout not in ("flat", "composite"):
            raise ValueError(f"layout must be 'flat' or 'composite', got {layout!r}")
        self.library, self.layout, self.action_key = library, layout, action_key
        self.in_keys = []
        self.out_keys = (
            [action_key] if layout == "flat" else [(action_key, "primitive"), (action_key, "args")]
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        library = self.library
        flat = authors_random_action(library, tensordict.batch_size, device=tensordict.device)
        if self.layout == "flat":
            return tensordict.set(self.action_key, flat)
        k = library.num_primitives
        chosen = torch.as_tensor(library.choose_each(flat[..., :k].cpu().numpy()))
        onehot = nn.functional.one_hot(chosen, k).to(device=flat.device, dtype=torch.int64)
        tensordict.set((self.action_key, "primitive"), onehot)
        return tensordict.set((self.action_key, "args"), flat[..., k:])


class WarmupPolicy(TensorDictModuleBase):
    """``warmup`` for the first ``frames`` frames it acts on, then ``policy``.

    For a collector whose random warm-up must draw from another distribution than the action
    spec's (the authors' warm-up, :class:`AuthorsRandomPolicy`): give it this policy and
    ``init_random_frames=0``. ``remaining`` counts down by each call's batch size; set it again
    after building the collector (its dry run calls the policy once).

    Args:
        policy: the policy after the warm-up (its parameters are this module's).
        warmup: the warm-up policy.
        frames: frames the warm-up lasts.

    Examples:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_raps.primitives import metaworld_library
        >>> zeros = TensorDictModule(lambda: torch.zeros(22), in_keys=[], out_keys=["action"])
        >>> policy = WarmupPolicy(zeros, AuthorsRandomPolicy(metaworld_library()), frames=1)
        >>> first, second = policy(TensorDict()), policy(TensorDict())
        >>> bool(first["action"].any()), bool(second["action"].any())
        (True, False)
    """

    def __init__(self, policy: nn.Module, warmup: nn.Module, *, frames: int) -> None:
        super().__init__()
        self.policy, self.warmup = policy, warmup
        self.remaining = int(frames)
        self.in_keys = list(getattr(policy, "in_keys", []))
        self.out_keys = list(getattr(policy, "out_keys", []))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.remaining > 0:
            self.remaining -= max(tensordict.numel(), 1)
            return self.warmup(tensordict)
        return self.policy(tensordict)
