"""TorchRL's stock ``PPOTrainer`` on a RAPS env, fed by any TorchRL collector.

The policy is the hybrid distribution of ``make_actor``: a categorical over the K primitives and a
tanh-Gaussian over all A arguments, with its exact log-prob (flat layout), or the same as a
tensordict ``CompositeDistribution`` (composite layout). Nothing of the trainer is changed: the
RAPS-specific bits are configuration.

RAPS-specific configuration of the stock trainer:

* ``episode_reward_key="episode_reward"``: the trainer logs the episode return from the batch
  (``r_total``); our :class:`~torchrl_raps.envs.EnvFactory` appends TorchRL's ``RewardSum``,
  which writes ``"episode_reward"`` (the trainers' default ``"reward_sum"`` is written by
  nothing and its logging hook would raise a ``KeyError``).
* ``log_actions``: the trainer logs ``action.norm()`` assuming the action is one tensor. The flat
  layout is; the composite layout (``("action", "primitive")`` + ``("action", "args")``) is a
  TensorDict, so that hook is off for it.
* ``weight_update_map={"policy": "loss_module.actor_network"}``: multi-process and Ray collectors
  carry weight-sync schemes, and ``PPOTrainer`` asks which trainer module feeds them.

    python examples/trainers/ppo_trainer.py                                   # Metaworld, 2 worker
    processes
    python examples/trainers/ppo_trainer.py --collector ray --workers 2       # the same on Ray
    python examples/trainers/ppo_trainer.py --preset debug                    # seconds, toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.data import Composite, LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import EnvBase
from torchrl.objectives import ClipPPOLoss
from torchrl.record.loggers import get_logger
from torchrl.trainers.algorithms import PPOTrainer

from torchrl_raps.envs import EnvFactory, primitive_transform_of
from torchrl_raps.modules import make_actor, make_critic
from torchrl_raps.training import LossHistory, make_collector
from torchrl_raps.training.config import (
    LOGGERS,
    RecipeConfig,
    check_collector,
    parse_config,
    resolve_gamma,
)


@dataclass
class PPOTrainerConfig(RecipeConfig):
    """PPOTrainer (stock TorchRL) on a RAPS env, hybrid distribution, fed by a TorchRL collector."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    seed: int = 0
    layout: str = "flat"  # flat | composite
    collector: str = "sync"
    workers: int = 2
    total_frames: int = 100_000
    frames_per_batch: int = 500
    epochs: int = 10
    minibatch_size: int = 50
    lr: float = 3e-4
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 0.5
    gamma: float | None = None  # None: 1 - 1/H (raps_discount), H the primitive calls per episode
    gae_lambda: float = 0.95
    clip_norm: float = 0.5
    hidden: int = 256
    logger: str = "csv"
    run_dir: str = "runs/ppo_trainer"
    log_interval: int = 1_000
    progress: bool = True

    DOMAINS: ClassVar[dict] = dict(
        suite="any",
        task="any",
        seed="any",
        layout=("flat", "composite"),
        collector="any",
        workers="positive",
        total_frames="positive",
        frames_per_batch="positive",
        epochs="positive",
        minibatch_size="positive",
        lr="positive",
        clip_epsilon="open_unit",
        entropy_coeff="non_negative",
        critic_coeff="positive",
        gamma="fraction",
        gae_lambda="probability",
        clip_norm="positive",
        hidden="positive",
        logger=LOGGERS,
        run_dir="any",
        log_interval="positive",
        progress="any",
    )

    def check(self) -> None:
        check_collector(self)
        if self.frames_per_batch % self.minibatch_size:
            raise ValueError(
                f"frames_per_batch={self.frames_per_batch} must be a multiple of "
                f"minibatch_size={self.minibatch_size}"
            )


_DEBUG = dict(
    suite="toy",
    task="reach",
    collector="single",
    workers=1,
    hidden=32,
    logger="none",
    progress=False,
)
PRESETS = {
    "debug": dict(_DEBUG, total_frames=60, frames_per_batch=20, epochs=2, minibatch_size=10),
}


def main(argv: list[str] | None = None, *, env: Callable[[], EnvBase] | None = None) -> dict:
    """Train; returns the per-batch average losses and the frames collected.

    ``env`` replaces the env recipe built from the config (any picklable env factory).
    """
    cfg = parse_config(
        PPOTrainerConfig, argv, PRESETS
    )  # every field checked (PPOTrainerConfig.DOMAINS)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # ---- env recipe: every collector worker calls it (make_env + RewardSum, one thread)
    if env is None:
        env = EnvFactory(
            cfg.suite, cfg.task, make_env_kwargs={"seed": cfg.seed, "layout": cfg.layout}
        )
    proof_env = env()  # to size the networks from the specs

    # ---- agent: hybrid actor (exact log-prob of primitive + args), state-value critic, stock
    # ClipPPOLoss
    actor = make_actor(
        proof_env, hidden=cfg.hidden, library=primitive_transform_of(proof_env).library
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

    # ---- collector: one RAPS env per worker (process or Ray actor), same arguments for all kinds
    collector = make_collector(
        env,
        actor,
        kind=cfg.collector,
        num_workers=cfg.workers,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
    )

    # ---- the stock trainer, configured for RAPS (the module docstring says why each RAPS-specific
    # value)
    trainer = PPOTrainer(
        collector=collector,
        total_frames=cfg.total_frames,
        frame_skip=1,  # one frame = one primitive call
        optim_steps_per_batch=cfg.frames_per_batch // cfg.minibatch_size,
        num_epochs=cfg.epochs,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=cfg.lr, eps=1e-5),
        logger=None if cfg.logger == "none" else get_logger(cfg.logger, cfg.run_dir, "ppo_trainer"),
        clip_norm=cfg.clip_norm,
        progress_bar=cfg.progress,
        seed=cfg.seed,
        log_interval=cfg.log_interval,
        replay_buffer=ReplayBuffer(
            storage=LazyTensorStorage(cfg.frames_per_batch),
            sampler=SamplerWithoutReplacement(),
            batch_size=cfg.minibatch_size,
        ),
        gamma=gamma,
        lmbda=cfg.gae_lambda,
        episode_reward_key="episode_reward",
        log_actions=one_action_tensor,  # the action-norm hook needs one action tensor
        # multi-process / Ray collectors sync weights through schemes: name the module that feeds
        # them
        weight_update_map={"policy": "loss_module.actor_network"}
        if collector._weight_sync_schemes
        else None,
    )
    history = LossHistory()
    trainer.register_op("post_optim_complete_log", history)
    trainer.train()  # shuts the collector down at the end

    if history.losses:
        first, last = history.losses[0], history.losses[-1]
        torchrl_logger.info(
            f"ppo_trainer {cfg.collector}x{cfg.workers}: {trainer.collected_frames} frames, "
            f"{len(history.losses)} batches; loss_critic {first['loss_critic']:.4f} -> "
            f"{last['loss_critic']:.4f}"
        )
    return {"losses": history.losses, "frames": trainer.collected_frames}


if __name__ == "__main__":
    main()
