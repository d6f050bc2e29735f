"""Configs of the stock-trainer recipes, and the two small pieces both recipes share.

The recipes drive TorchRL's own ``SACTrainer`` / ``PPOTrainer`` unmodified; what RAPS needs is
configuration, collected here:

* ``episode_reward_key="episode_reward"``: the trainers log the episode return from the batch
  (``r_total``); our :class:`~torchrl_raps.collectors.EnvSpec` appends TorchRL's ``RewardSum``,
  which writes ``"episode_reward"`` (``SACTrainer``'s default ``"reward_sum"`` is written by
  nothing and its logging hook would raise a ``KeyError``).
* ``log_actions``: the trainers log ``action.norm()`` assuming the action is one tensor. The flat
  layout is; the composite layout (``("action", "primitive")`` + ``("action", "args")``) is a
  TensorDict, so the PPO recipe turns that hook off for it.
* ``weight_update_map={"policy": "loss_module.actor_network"}``: multi-process and Ray collectors
  carry weight-sync schemes, and ``PPOTrainer`` asks which trainer module feeds them.
"""
from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

__all__ = ["SACTrainerConfig", "PPOTrainerConfig", "SAC_PRESETS", "PPO_PRESETS", "LossHistory", "check_config"]


@dataclass
class SACTrainerConfig:
    """SACTrainer (stock TorchRL) on a RAPS env, flat layout, fed by a TorchRL collector."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    seed: int = 0
    collector: str = "sync"  # single | sync | async | ray  (torchrl_raps.make_collector)
    workers: int = 2
    total_frames: int = 20_000  # outer steps = primitive calls
    frames_per_batch: int = 10  # all workers together
    init_random_frames: int = 500
    updates_per_batch: int = 10
    batch_size: int = 512
    buffer_size: int = 100_000
    lr: float = 3e-4
    tau: float = 0.01  # Polyak
    gamma: float = 0.8  # 1 - 1/H with H = 5 primitive calls per episode
    alpha_init: float = 0.1
    clip_norm: float = 10.0
    hidden: int = 256
    logger: str = "csv"  # csv | tensorboard | wandb | none
    run_dir: str = "runs/sac_trainer"
    log_interval: int = 100  # frames between two logged values of a metric
    progress: bool = True


@dataclass
class PPOTrainerConfig:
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
    gamma: float = 0.8
    gae_lambda: float = 0.95
    clip_norm: float = 0.5
    hidden: int = 256
    logger: str = "csv"
    run_dir: str = "runs/ppo_trainer"
    log_interval: int = 1_000
    progress: bool = True


_DEBUG = dict(suite="toy", task="reach", collector="single", workers=1, hidden=32, logger="none", progress=False)
SAC_PRESETS = {
    "debug": dict(_DEBUG, total_frames=60, frames_per_batch=10, init_random_frames=10, updates_per_batch=4, batch_size=16),
}
PPO_PRESETS = {
    "debug": dict(_DEBUG, total_frames=60, frames_per_batch=20, epochs=2, minibatch_size=10),
}


def check_config(cfg: SACTrainerConfig | PPOTrainerConfig) -> None:
    """Fail at start, with the valid values, instead of deep inside a worker."""
    from torchrl_raps.collectors import COLLECTOR_KINDS
    from torchrl_raps.envs import SUITES, suite_tasks

    if cfg.suite not in SUITES:
        raise ValueError(f"unknown suite {cfg.suite!r}; valid suites: {list(SUITES)}")
    tasks = suite_tasks(cfg.suite)
    if cfg.task not in tasks and cfg.task.removesuffix("-v3") not in tasks:
        raise ValueError(f"unknown {cfg.suite} task {cfg.task!r}; valid tasks: {list(tasks)}")
    if cfg.collector not in COLLECTOR_KINDS:
        raise ValueError(f"collector must be one of {COLLECTOR_KINDS}, got {cfg.collector!r}")
    if cfg.collector == "single" and cfg.workers != 1:
        raise ValueError(f"collector='single' has one env; got workers={cfg.workers}")
    if cfg.frames_per_batch % cfg.workers:
        raise ValueError(f"frames_per_batch={cfg.frames_per_batch} must be a multiple of workers={cfg.workers}")
    if cfg.logger not in ("csv", "tensorboard", "wandb", "none"):
        raise ValueError(f"logger must be csv, tensorboard, wandb or none, got {cfg.logger!r}")
    if isinstance(cfg, PPOTrainerConfig):
        if cfg.layout not in ("flat", "composite"):
            raise ValueError(f"layout must be 'flat' or 'composite', got {cfg.layout!r}")
        if cfg.frames_per_batch % cfg.minibatch_size:
            raise ValueError(
                f"frames_per_batch={cfg.frames_per_batch} must be a multiple of minibatch_size={cfg.minibatch_size}"
            )


class LossHistory:
    """A ``"post_optim_complete_log"`` trainer hook: keeps each batch's average losses.

    The stock trainers average the loss entries over a batch's optimisation steps and hand them to
    this stage; the recipe keeps them to print a summary and to let tests assert that training
    moved the losses.

    Examples:
        >>> history = LossHistory()
        >>> trainer.register_op("post_optim_complete_log", history)  # doctest: +SKIP
    """

    def __init__(self) -> None:
        self.losses: list[dict[str, float]] = []

    def __call__(self, optim_steps: int, average_losses: TensorDictBase | None) -> None:
        if average_losses is not None:
            self.losses.append(
                {key: float(value) for key, value in average_losses.items() if key.startswith("loss_")}
            )
