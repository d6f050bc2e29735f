"""TorchRL's stock ``SACTrainer`` on a RAPS env, fed by any TorchRL collector.

The flat layout (the paper's continuous relaxation): one tanh-Gaussian over the K primitive scores
and the A arguments; the env's argmax picks the primitive. Nothing of the trainer is changed: the
RAPS-specific bits are configuration.

RAPS-specific configuration of the stock trainer:

* ``episode_reward_key="episode_reward"``: the trainer logs the episode return from the batch
  (``r_total``); our :class:`~torchrl_raps.envs.EnvFactory` appends TorchRL's ``RewardSum``,
  which writes ``"episode_reward"`` (``SACTrainer``'s default ``"reward_sum"`` is written by
  nothing and its logging hook would raise a ``KeyError``).

    python examples/trainers/sac_trainer.py                                   # Metaworld, 2 worker
    processes
    python examples/trainers/sac_trainer.py --collector ray --workers 2       # the same on Ray
    python examples/trainers/sac_trainer.py --preset debug                    # seconds, toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.record.loggers import get_logger
from torchrl.trainers.algorithms import SACTrainer

from torchrl_raps.envs import EnvFactory
from torchrl_raps.modules import make_actor, make_qvalue
from torchrl_raps.training import LossHistory, make_collector
from torchrl_raps.training.config import (
    LOGGERS,
    RecipeConfig,
    check_collector,
    parse_config,
    resolve_gamma,
)


@dataclass
class SACTrainerConfig(RecipeConfig):
    """SACTrainer (stock TorchRL) on a RAPS env, flat layout, fed by a TorchRL collector."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    seed: int = 0
    collector: str = "sync"  # single | sync | async | ray  (torchrl_raps.training.make_collector)
    workers: int = 2
    total_frames: int = 20_000  # outer steps = primitive calls
    frames_per_batch: int = 10  # all workers together
    init_random_frames: int = 500
    updates_per_batch: int = 10
    batch_size: int = 512
    buffer_size: int = 100_000
    lr: float = 3e-4
    tau: float = 0.01  # Polyak
    gamma: float | None = None  # None: 1 - 1/H (raps_discount), H the primitive calls per episode
    alpha_init: float = 0.1
    clip_norm: float = 10.0
    hidden: int = 256
    logger: str = "csv"  # csv | tensorboard | wandb | none
    run_dir: str = "runs/sac_trainer"
    log_interval: int = 100  # frames between two logged values of a metric
    progress: bool = True

    DOMAINS: ClassVar[dict] = dict(
        suite="any",
        task="any",
        seed="any",
        collector="any",
        workers="positive",
        total_frames="positive",
        frames_per_batch="positive",
        init_random_frames="non_negative",
        updates_per_batch="positive",
        batch_size="positive",
        buffer_size="positive",
        lr="positive",
        tau="fraction",
        gamma="fraction",
        alpha_init="positive",
        clip_norm="positive",
        hidden="positive",
        logger=LOGGERS,
        run_dir="any",
        log_interval="positive",
        progress="any",
    )

    def check(self) -> None:
        check_collector(self)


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
    "debug": dict(
        _DEBUG,
        total_frames=60,
        frames_per_batch=10,
        init_random_frames=10,
        updates_per_batch=4,
        batch_size=16,
    ),
}


def main(argv: list[str] | None = None, *, env: Callable[[], EnvBase] | None = None) -> dict:
    """Train; returns the per-batch average losses and the frames collected.

    ``env`` replaces the env recipe built from the config (any picklable env factory).
    """
    cfg = parse_config(
        SACTrainerConfig, argv, PRESETS
    )  # every field checked (SACTrainerConfig.DOMAINS)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # ---- env recipe: every collector worker calls it (make_env + RewardSum, one thread)
    if env is None:
        env = EnvFactory(cfg.suite, cfg.task, make_env_kwargs={"seed": cfg.seed, "layout": "flat"})
    proof_env = env()  # to size the networks from the specs

    # ---- agent: tanh-Gaussian actor over the whole flat action, twin Q networks, stock SACLoss
    actor = make_actor(proof_env, hidden=cfg.hidden, relaxed=True)
    qvalue = make_qvalue(proof_env, hidden=cfg.hidden)
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        alpha_init=cfg.alpha_init,
        target_entropy=-float(proof_env.action_spec.shape[-1]),
    )
    loss.make_value_estimator(gamma=resolve_gamma(cfg.gamma, proof_env, "raps"))
    proof_env.close()

    # ---- collector: one RAPS env per worker (process or Ray actor), same arguments for all kinds
    collector = make_collector(
        env,
        actor,
        kind=cfg.collector,
        num_workers=cfg.workers,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
        init_random_frames=cfg.init_random_frames,
    )

    # ---- the stock trainer, configured for RAPS (the module docstring says why each RAPS-specific
    # value)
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
        replay_buffer=ReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size
        ),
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
            f"{len(history.losses)} batches; loss_qvalue {first['loss_qvalue']:.4f} -> "
            f"{last['loss_qvalue']:.4f}"
        )
    return {"losses": history.losses, "frames": trainer.collected_frames}


if __name__ == "__main__":
    main()
