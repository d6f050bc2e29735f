"""TorchRL's stock ``SACTrainer`` on a RAPS env, fed by any TorchRL collector.

The flat layout (the paper's continuous relaxation): one tanh-Gaussian over the K primitive scores
and the A arguments; the env's argmax picks the primitive. Nothing of the trainer is changed: the
RAPS-specific bits are configuration (see ``trainer_config.py``).

    python examples/trainers/sac_trainer.py                                   # Metaworld, 2 worker processes
    python examples/trainers/sac_trainer.py --collector ray --workers 2       # the same on Ray
    python examples/trainers/sac_trainer.py --preset debug                    # seconds, toy robot
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from typing import Callable

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.record.loggers import get_logger
from torchrl.trainers.algorithms import SACTrainer

from torchrl_raps.collectors import EnvSpec, make_collector
from torchrl_raps.modules import make_qvalue, make_sac_actor
from torchrl_raps.training.config import parse_config

try:  # run as a script, or imported as examples.trainers.sac_trainer
    from trainer_config import SAC_PRESETS, LossHistory, SACTrainerConfig, check_config
except ImportError:  # pragma: no cover
    from examples.trainers.trainer_config import SAC_PRESETS, LossHistory, SACTrainerConfig, check_config


def main(argv: list[str] | None = None, *, env: Callable[[], EnvBase] | None = None) -> dict:
    """Train; returns the per-batch average losses and the frames collected.

    ``env`` replaces the env recipe built from the config (any picklable env factory).
    """
    cfg = parse_config(SACTrainerConfig, argv, SAC_PRESETS)
    check_config(cfg)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # ---- env recipe: every collector worker calls it (make_env + RewardSum, one thread)
    if env is None:
        env = EnvSpec(cfg.suite, cfg.task, make_env_kwargs={"seed": cfg.seed, "layout": "flat"})
    proof_env = env()  # to size the networks from the specs

    # ---- agent: tanh-Gaussian actor over the whole flat action, twin Q networks, stock SACLoss
    actor = make_sac_actor(proof_env, hidden=cfg.hidden)
    qvalue = make_qvalue(proof_env, hidden=cfg.hidden)
    loss = SACLoss(
        actor, qvalue, num_qvalue_nets=2, alpha_init=cfg.alpha_init,
        target_entropy=-float(proof_env.action_spec.shape[-1]),
    )
    loss.make_value_estimator(gamma=cfg.gamma)
    proof_env.close()

    # ---- collector: one RAPS env per worker (process or Ray actor), same arguments for all kinds
    collector = make_collector(
        env, actor, kind=cfg.collector, num_workers=cfg.workers, frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames, init_random_frames=cfg.init_random_frames,
    )

    # ---- the stock trainer, configured for RAPS (see trainer_config.py for why each RAPS-specific value)
    trainer = SACTrainer(
        collector=collector,
        total_frames=cfg.total_frames,
        frame_skip=1,  # one frame = one primitive call
        optim_steps_per_batch=cfg.updates_per_batch,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=cfg.lr),
        logger=None if cfg.logger == "none" else get_logger(cfg.logger, cfg.run_dir, "sac_trainer"),
        clip_norm=cfg.clip_norm,
        progress_bar=cfg.progress,
        seed=cfg.seed,
        log_interval=cfg.log_interval,
        replay_buffer=ReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size),
        target_net_updater=SoftUpdate(loss, tau=cfg.tau),
        episode_reward_key="episode_reward",
    )
    history = LossHistory()
    trainer.register_op("post_optim_complete_log", history)
    trainer.train()  # shuts the collector down at the end

    if history.losses:
        first, last = history.losses[0], history.losses[-1]
        torchrl_logger.info(
            f"sac_trainer {cfg.collector}x{cfg.workers}: {trainer.collected_frames} frames, "
            f"{len(history.losses)} batches; loss_qvalue {first['loss_qvalue']:.4f} -> {last['loss_qvalue']:.4f}"
        )
    return {"losses": history.losses, "frames": trainer.collected_frames}


if __name__ == "__main__":
    main()
