"""TorchRL's stock ``PPOTrainer`` on a RAPS env, fed by any TorchRL collector.

The policy is the hybrid distribution of ``make_actor``: a categorical over the K primitives and a
tanh-Gaussian over all A arguments, with its exact log-prob (flat layout), or the same as a
tensordict ``CompositeDistribution`` (composite layout). Nothing of the trainer is changed: the
RAPS-specific bits are configuration (see ``trainer_config.py``).

    python examples/trainers/ppo_trainer.py                                   # Metaworld, 2 worker processes
    python examples/trainers/ppo_trainer.py --collector ray --workers 2       # the same on Ray
    python examples/trainers/ppo_trainer.py --preset debug                    # seconds, toy robot
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from typing import Callable

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.data import Composite, LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import EnvBase
from torchrl.objectives import ClipPPOLoss
from torchrl.record.loggers import get_logger
from torchrl.trainers.algorithms import PPOTrainer

from torchrl_raps.collectors import EnvSpec, make_collector
from torchrl_raps.modules import make_actor, make_critic
from torchrl_raps.training.config import parse_config

try:  # run as a script, or imported as examples.trainers.ppo_trainer
    from trainer_config import PPO_PRESETS, LossHistory, PPOTrainerConfig, check_config
except ImportError:  # pragma: no cover
    from examples.trainers.trainer_config import PPO_PRESETS, LossHistory, PPOTrainerConfig, check_config


def main(argv: list[str] | None = None, *, env: Callable[[], EnvBase] | None = None) -> dict:
    """Train; returns the per-batch average losses and the frames collected.

    ``env`` replaces the env recipe built from the config (any picklable env factory).
    """
    cfg = parse_config(PPOTrainerConfig, argv, PPO_PRESETS)
    check_config(cfg)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # ---- env recipe: every collector worker calls it (make_env + RewardSum, one thread)
    if env is None:
        env = EnvSpec(cfg.suite, cfg.task, make_env_kwargs={"seed": cfg.seed, "layout": cfg.layout})
    proof_env = env()  # to size the networks from the specs

    # ---- agent: hybrid actor (exact log-prob of primitive + args), state-value critic, stock ClipPPOLoss
    actor = make_actor(proof_env, hidden=cfg.hidden)
    critic = make_critic(proof_env, hidden=cfg.hidden)
    loss = ClipPPOLoss(
        actor, critic, clip_epsilon=cfg.clip_epsilon, entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff, loss_critic_type="l2", normalize_advantage=True,
    )
    one_action_tensor = not isinstance(proof_env.action_spec, Composite)  # flat layout (or raw)
    proof_env.close()

    # ---- collector: one RAPS env per worker (process or Ray actor), same arguments for all kinds
    collector = make_collector(
        env, actor, kind=cfg.collector, num_workers=cfg.workers, frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
    )

    # ---- the stock trainer, configured for RAPS (see trainer_config.py for why each RAPS-specific value)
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
            storage=LazyTensorStorage(cfg.frames_per_batch), sampler=SamplerWithoutReplacement(),
            batch_size=cfg.minibatch_size,
        ),
        gamma=cfg.gamma,
        lmbda=cfg.gae_lambda,
        episode_reward_key="episode_reward",
        log_actions=one_action_tensor,  # the action-norm hook needs one action tensor
        # multi-process / Ray collectors sync weights through schemes: name the module that feeds them
        weight_update_map={"policy": "loss_module.actor_network"} if collector._weight_sync_schemes else None,
    )
    history = LossHistory()
    trainer.register_op("post_optim_complete_log", history)
    trainer.train()  # shuts the collector down at the end

    if history.losses:
        first, last = history.losses[0], history.losses[-1]
        torchrl_logger.info(
            f"ppo_trainer {cfg.collector}x{cfg.workers}: {trainer.collected_frames} frames, "
            f"{len(history.losses)} batches; loss_critic {first['loss_critic']:.4f} -> {last['loss_critic']:.4f}"
        )
    return {"losses": history.losses, "frames": trainer.collected_frames}


if __name__ == "__main__":
    main()
