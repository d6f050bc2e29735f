"""TorchRL's stock ``PPOTrainer`` on a RAPS env, fed by any TorchRL collector.

The policy is the hybrid distribution of ``make_actor``: a categorical over the K primitives and a
tanh-Gaussian over all A arguments, with its exact log-prob (flat layout), or the same as a
tensordict ``CompositeDistribution`` (composite layout). Nothing of the trainer is changed: the
RAPS-specific bits are configuration (``trainer_common.run_arguments`` has the ones shared with
SAC), and two more here:

* ``log_actions``: the trainer logs ``action.norm()`` assuming the action is one tensor. The flat
  layout is; the composite layout (``("action", "primitive")`` + ``("action", "args")``) is a
  TensorDict, so that hook is off for it.
* ``weight_update_map={"policy": "loss_module.actor_network"}``: multi-process and Ray collectors
  carry weight-sync schemes, and ``PPOTrainer`` asks which trainer module feeds them.

    python examples/trainers/ppo_trainer.py                               # Metaworld, 2 processes
    python examples/trainers/ppo_trainer.py --collector ray --workers 2   # the same on Ray
    python examples/trainers/ppo_trainer.py --preset debug                # seconds, toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Literal

import torch
from torchrl.data import Composite, LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import EnvBase
from torchrl.objectives import ClipPPOLoss
from torchrl.trainers.algorithms import PPOTrainer

from torchrl_raps.envs import primitive_transform_of
from torchrl_raps.modules import arg_mask, make_actor, make_critic
from torchrl_raps.training.config import Domain, parse_config, resolve_gamma

from trainer_common import DEBUG, TrainerConfig, collector_of, env_recipe, run_arguments, train


@dataclass
class PPOTrainerConfig(TrainerConfig):
    """PPOTrainer (stock TorchRL) on a RAPS env, hybrid distribution, fed by a TorchRL collector."""

    layout: Literal["flat", "composite"] = "flat"
    """The RAPS hybrid action: one flat tensor or the composite {"primitive", "args"}."""
    total_frames: int = 100_000
    """Outer steps to collect (primitive calls)."""
    frames_per_batch: int = 500
    """Outer steps per batch, all workers together."""
    epochs: int = 10
    """Passes over each batch."""
    minibatch_size: int = 50
    """Transitions per gradient step."""
    clip_epsilon: Annotated[float, Domain.open_unit] = 0.2
    """PPO's ratio clip."""
    entropy_coeff: Annotated[float, Domain.non_negative] = 0.01
    """Weight of the entropy bonus."""
    critic_coeff: float = 0.5
    """Weight of the critic loss."""
    gae_lambda: Annotated[float, Domain.probability] = 0.95
    """GAE's lambda."""
    clip_norm: float = 0.5
    """Gradient-norm clip."""
    run_dir: str = "runs/ppo_trainer"
    """Where the trainer's logger writes."""
    log_interval: int = 1_000
    """Frames between two logged values of a metric."""

    def check(self) -> None:
        super().check()
        if self.frames_per_batch % self.minibatch_size:
            raise ValueError(
                f"frames_per_batch={self.frames_per_batch} must be a multiple of "
                f"minibatch_size={self.minibatch_size}"
            )


PRESETS = {
    "debug": dict(DEBUG, total_frames=60, frames_per_batch=20, epochs=2, minibatch_size=10),
}


def main(argv: list[str] | None = None, *, env: Callable[[], EnvBase] | None = None) -> dict:
    """Train; returns the per-batch average losses and the frames collected.

    ``env`` replaces the env recipe built from the config (any picklable env factory).
    """
    cfg = parse_config(PPOTrainerConfig, argv, PRESETS)  # every field checked when it is built
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    env = env or env_recipe(cfg, layout=cfg.layout)
    proof_env = env()  # to size the networks from the specs

    # ---- agent: hybrid actor (exact log-prob of primitive + args), state value, stock ClipPPOLoss
    library = primitive_transform_of(proof_env).library
    # log-probs and entropy of the chosen primitive's args only (flat layout: the trainer's stock
    # loop stores the collector's log-probs; the composite layout's would count every arg)
    actor = make_actor(
        proof_env,
        hidden=cfg.hidden,
        library=library,
        arg_mask=arg_mask(library) if cfg.layout == "flat" else None,
    )
    critic = make_critic(proof_env, hidden=cfg.hidden)
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.clip_epsilon,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    one_action_tensor = not isinstance(proof_env.action_spec, Composite)  # flat layout (or raw)
    gamma = resolve_gamma(cfg.gamma, proof_env, "raps")
    proof_env.close()

    collector = collector_of(cfg, env, actor)
    trainer = PPOTrainer(
        collector=collector,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=cfg.lr, eps=1e-5),
        optim_steps_per_batch=cfg.frames_per_batch // cfg.minibatch_size,
        num_epochs=cfg.epochs,
        replay_buffer=ReplayBuffer(
            storage=LazyTensorStorage(cfg.frames_per_batch),
            sampler=SamplerWithoutReplacement(),
            batch_size=cfg.minibatch_size,
        ),
        gamma=gamma,
        lmbda=cfg.gae_lambda,
        log_actions=one_action_tensor,  # the action-norm hook needs one action tensor
        # multi-process and Ray collectors sync weights through schemes: name their source module
        weight_update_map=(
            {"policy": "loss_module.actor_network"} if collector._weight_sync_schemes else None
        ),
        **run_arguments(cfg, "ppo_trainer"),
    )
    return train(trainer, cfg, "ppo_trainer", watched_loss="loss_critic")


if __name__ == "__main__":
    main()
