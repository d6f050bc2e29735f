"""Dreamer-RAPS world-model loss, :class:`DreamerRAPSModelLoss`.

The model itself (RSSM, decoder, reward and continuation heads) is
:class:`~torchrl_raps.modules.DreamerRAPSWorldModel`. The loss is our own: TorchRL's
``DreamerModelLoss`` (V1) has no continuation head and no KL balancing, and ``DreamerV3ModelLoss``
works on categorical latents with symlog/two-hot heads, not RAPS' Gaussian DreamerV2 model.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_raps.modules.world_model import DreamerRAPSWorldModel
from torchrl_raps.objectives.functional import kl_balance_loss

__all__ = ["DreamerRAPSModelLoss"]


class DreamerRAPSModelLoss(LossModule):
    """World-model loss of Dreamer-RAPS on batches of whole primitive episodes.

    The input is a ``[B, T]`` TensorDict of transitions (``T = H``, one row per episode, as sampled
    by a slice sampler). The model filters the ``T + 1`` frames ``pixels[:, 0], next.pixels[:, :]``
    from the zero state, feeding a zero action into the first frame (RAPS' episode layout). The
    reward and continuation targets of the first frame are 0 and ``gamma``. Losses:

    - ``loss_model_kl``: :func:`~torchrl_raps.objectives.functional.kl_balance_loss` (balance 0.8,
      free nats 1);
    - ``loss_model_reco``: ``sum_pixels 1/2 (x - x_hat)^2`` (unit Gaussian NLL), mean over frames;
    - ``loss_model_reward``: ``reward_scale * 1/2 (r - r_hat)^2`` (RAPS reward loss scale 2);
    - ``loss_model_continuation``: ``continuation_scale * BCE(logit, gamma * (1 - terminated))``,
      with RAPS' scale 10.

    As a side effect the posterior ``state``/``belief`` of frames ``0..T-1`` are written (detached)
    into the input at the root and those of frames ``1..T`` under ``"next"``: the root ones are the
    imagination starts (the terminal last frame is not one).

    There is no ``reduction`` argument: the free-nats clamp applies to the batch-mean KL (as in
    RAPS' code and DreamerV2's ``free_avg``), so the loss has no per-sample form.

    Args:
        world_model: a :class:`~torchrl_raps.modules.DreamerRAPSWorldModel`.
        gamma: the discount of the continuation target (RAPS: ``1 - 1/H``).
        kl_balance: :math:`\\alpha` of the KL balancing.
        free_nats: free nats of each KL term.
        reward_scale: weight of the reward loss; 0: the reward is not read (reward-free
            exploration) and the reward head is not trained.
        continuation_scale: weight of the continuation loss.
        image_scale: weight of the reconstruction loss.

    Examples:
        >>> wm = DreamerRAPSWorldModel(
        ...     action_dim=3, stoch=4, deter=8, rssm_hidden=8, hidden=8, channels=2
        ... )
        >>> loss = DreamerRAPSModelLoss(wm, gamma=0.8)
        >>> B, T = 2, 5
        >>> td = TensorDict({
        ...     "pixels": torch.zeros(B, T, 3, 64, 64, dtype=torch.uint8),
        ...     "action": torch.zeros(B, T, 3),
        ...     ("next", "pixels"): torch.zeros(B, T, 3, 64, 64, dtype=torch.uint8),
        ...     ("next", "reward"): torch.zeros(B, T, 1),
        ...     ("next", "terminated"): torch.zeros(B, T, 1, dtype=torch.bool),
        ... }, [B, T])
        >>> out = loss(td)
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_model_continuation', 'loss_model_kl', 'loss_model_reco', 'loss_model_reward']
        >>> td["state"].shape
        torch.Size([2, 5, 4])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable tensordict keys.

        Attributes:
            pixels: the observation (pixels, or the state vector of a state world model),
                read at the root (first frame) and under ``"next"``.
            action: the flat action.
            reward: reward, read under ``"next"``.
            terminated: termination flag, read under ``"next"``.
            state: written: posterior stochastic state.
            belief: written: deterministic state.
        """

        pixels: NestedKey = "pixels"
        action: NestedKey = "action"
        reward: NestedKey = "reward"
        terminated: NestedKey = "terminated"
        state: NestedKey = "state"
        belief: NestedKey = "belief"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self,
        world_model: DreamerRAPSWorldModel,
        *,
        gamma: float,
        kl_balance: float = 0.8,
        free_nats: float = 1.0,
        reward_scale: float = 2.0,
        continuation_scale: float = 10.0,
        image_scale: float = 1.0,
    ) -> None:
        super().__init__()
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        self.world_model = world_model
        self.gamma = float(gamma)
        self.kl_balance = float(kl_balance)
        self.free_nats = float(free_nats)
        self.reward_scale = float(reward_scale)
        self.continuation_scale = float(continuation_scale)
        self.image_scale = float(image_scale)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        keys = self.tensor_keys
        if tensordict.batch_dims != 2:
            raise ValueError(
                "expected a [batch, time] tensordict of episodes, got batch_size "
                f"{tuple(tensordict.batch_size)}"
            )
        wm = self.world_model
        pixels = tensordict.get(keys.pixels)
        next_pixels = tensordict.get(("next", keys.pixels))
        frames = torch.cat([pixels[:, :1], next_pixels], 1)  # [B, T+1, 3, 64, 64]
        action = tensordict.get(keys.action)
        if action.shape[-1] != wm.action_dim:
            raise ValueError(
                f"action must have {wm.action_dim} features, got shape {tuple(action.shape)}"
            )
        action = torch.cat([torch.zeros_like(action[:, :1]), action], 1).float()
        # reward_scale 0 (reward-free exploration): the reward is not read, its head not trained
        reward = None
        if self.reward_scale:
            reward = tensordict.get(("next", keys.reward), None)
            if reward is None:
                raise KeyError(
                    f"('next', {keys.reward!r}) is missing: the reward loss needs it "
                    "(reward_scale=0 trains the model without reward)"
                )
            reward = reward.float()
            reward = torch.cat([torch.zeros_like(reward[:, :1]), reward], 1)
        terminated = tensordict.get(("next", keys.terminated)).float()
        terminated = torch.cat([torch.zeros_like(terminated[:, :1]), terminated], 1)

        target = wm.preprocess(frames)
        seq = wm.rssm.observe(wm.embed(target), action)
        state, belief = seq["state"], seq["belief"]
        kl_loss, kl = kl_balance_loss(
            seq["post_mean"],
            seq["post_std"],
            seq["prior_mean"],
            seq["prior_std"],
            balance=self.kl_balance,
            free_nats=self.free_nats,
        )
        features = torch.cat([state, belief], -1)
        reco_error = wm.decoder(features) - target
        observation_dims = tuple(range(-len(wm.observation_shape), 0))
        reco_loss = 0.5 * reco_error.pow(2).sum(observation_dims).mean()
        if reward is None:
            reward_error = reward_loss = features.new_zeros(())
        else:
            reward_error = wm.reward_head(features) - reward
            reward_loss = 0.5 * reward_error.pow(2).mean()
        continuation_logit = wm.continuation_head(features)
        continuation_target = self.gamma * (1.0 - terminated)
        continuation_loss = F.binary_cross_entropy_with_logits(
            continuation_logit, continuation_target
        )

        with torch.no_grad():
            tensordict.set(keys.state, state[:, :-1].detach())
            tensordict.set(keys.belief, belief[:, :-1].detach())
            tensordict.set(("next", keys.state), state[:, 1:].detach())
            tensordict.set(("next", keys.belief), belief[:, 1:].detach())
        return TensorDict(
            {
                "loss_model_kl": kl_loss,
                "loss_model_reco": self.image_scale * reco_loss,
                "loss_model_reward": self.reward_scale * reward_loss,
                "loss_model_continuation": self.continuation_scale * continuation_loss,
                "kl": kl,
                "reco_mse": reco_loss.detach() * 2 / reco_error[0, 0].numel(),
                "reward_mse": reward_error.detach().pow(2).mean(),
                "continuation_mean": torch.sigmoid(continuation_logit.detach()).mean(),
                "prior_std": seq["prior_std"].detach().mean(),
                "post_std": seq["post_std"].detach().mean(),
            },
            [],
        )
