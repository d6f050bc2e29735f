"""What the two stock-trainer recipes share: the run's config fields, the env recipe, the
collector, the trainer's run-level arguments, and the loss and time summary at the end.

The algorithm stays in each recipe (``sac_trainer.py``, ``ppo_trainer.py``): its networks, its
loss, its optimiser and its trainer class with the algorithm's own arguments.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from torchrl._utils import logger as torchrl_logger
from torchrl.envs import EnvBase
from torchrl.record.loggers import get_logger

from torchrl_raps.envs import EnvFactory
from torchrl_raps.training import LossHistory
from torchrl_raps.training.collectors import CollectorKind, make_collector
from torchrl_raps.training.config import Domain, Logger, RecipeConfig, check_collector
from torchrl_raps.training.run import TimeBreakdown


@dataclass
class TrainerConfig(RecipeConfig):
    """The fields of a stock-trainer run; each recipe adds its algorithm's."""

    suite: str = "metaworld"
    """Robot suite: toy, metaworld, kitchen or robosuite."""
    task: str = "drawer-open"
    """A task of the suite (e.g. drawer-open on Metaworld)."""
    seed: Annotated[int, Domain.any] = 0
    """Seed of torch, of the trainer and of the envs (Metaworld: also the task configuration)."""
    collector: CollectorKind = "sync"
    """The collector of make_collector: one env here (single), processes (sync, async) or Ray."""
    workers: int = 2
    """Envs, one per process or Ray actor (single: 1)."""
    lr: float = 3e-4
    """Adam learning rate."""
    gamma: Annotated[float | None, Domain.fraction] = None
    """Discount; None: 1 - 1/H (raps_discount), H the primitive calls per episode."""
    hidden: int = 256
    """Hidden units per layer."""
    logger: Logger = "csv"
    """The trainer's logger; tensorboard and wandb are optional extras (pip install -e
    ".[loggers]")."""
    progress: bool = True
    """Show the trainer's progress bar."""

    def check(self) -> None:
        check_collector(self)


#: What ``--preset debug`` of both recipes shares: seconds on the toy robot, one env, no logs.
DEBUG = dict(
    suite="toy",
    task="reach",
    collector="single",
    workers=1,
    hidden=32,
    logger="none",
    progress=False,
)


def env_recipe(cfg: TrainerConfig, layout: str) -> EnvFactory:
    """The picklable env recipe every collector worker calls: make_env + RewardSum, one thread."""
    return EnvFactory(cfg.suite, cfg.task, make_env_kwargs={"seed": cfg.seed, "layout": layout})


def collector_of(cfg: Any, env: Callable[[], EnvBase], policy: Any, **kwargs: Any) -> Any:
    """One RAPS env per worker (process or Ray actor), the same arguments for every kind."""
    return make_collector(
        env,
        policy,
        kind=cfg.collector,
        num_workers=cfg.workers,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
        **kwargs,
    )


def run_arguments(cfg: Any, name: str) -> dict[str, Any]:
    """The stock trainers' run-level arguments, the same for SAC and PPO.

    ``episode_reward_key="episode_reward"``: the trainer logs the episode return from the batch
    (``r_total``); :class:`~torchrl_raps.envs.EnvFactory` appends TorchRL's ``RewardSum``,
    which writes ``"episode_reward"`` (the trainers' default ``"reward_sum"`` is written by nothing
    and their logging hook would raise a ``KeyError``).
    """
    return dict(
        total_frames=cfg.total_frames,
        frame_skip=1,  # one frame = one primitive call
        logger=None if cfg.logger == "none" else get_logger(cfg.logger, cfg.run_dir, name),
        clip_norm=cfg.clip_norm,
        progress_bar=cfg.progress,
        seed=cfg.seed,
        log_interval=cfg.log_interval,
        episode_reward_key="episode_reward",
    )


class TrainerPhases:
    """Times a stock trainer's phases from its hooks (its loop is TorchRL's, not ours to wrap).

    Simulation: from the end of an iteration's updates (or the start) to the collected batch's
    first ``batch_process`` hook, after the trainer's own (the replay buffer's write); updates:
    ``pre_optim_steps`` to ``post_steps``. These recipes neither evaluate nor snapshot.
    """

    def __init__(self, trainer: Any) -> None:
        self.timer = TimeBreakdown()
        self.start = self._mark = time.perf_counter()
        self._updating = False
        trainer.register_op("batch_process", self._collected)
        trainer.register_op("pre_optim_steps", self._updates_begin)
        trainer.register_op("post_steps", self._updates_end)

    def _collected(self, batch: Any) -> Any:
        now = time.perf_counter()
        self.timer.seconds["simulation"] += now - self._mark
        self._mark = now
        return batch

    def _updates_begin(self) -> None:
        self._mark, self._updating = time.perf_counter(), True

    def _updates_end(self) -> None:
        now = time.perf_counter()
        if self._updating:  # no updates during the random warm-up
            self.timer.seconds["updates"] += now - self._mark
        self._mark, self._updating = now, False


def train(trainer: Any, cfg: Any, name: str, watched_loss: str) -> dict:
    """Run the trainer (it shuts the collector down at the end); returns the per-batch average
    losses, the frames collected and where the wall-clock went (``"time"``, as the other recipes'
    ``summary.json``), and logs how ``watched_loss`` moved and the time breakdown.
    """
    history = LossHistory()
    trainer.register_op("post_optim_complete_log", history)
    phases = TrainerPhases(trainer)
    trainer.train()
    wall_clock = time.perf_counter() - phases.start
    breakdown = phases.timer.summary(wall_clock)
    torchrl_logger.info(f"{name} {wall_clock:.1f} s: {TimeBreakdown.format(breakdown)}")
    if history.losses:
        first, last = history.losses[0][watched_loss], history.losses[-1][watched_loss]
        torchrl_logger.info(
            f"{name} {cfg.collector}x{cfg.workers}: {trainer.collected_frames} frames, "
            f"{len(history.losses)} batches; {watched_loss} {first:.4f} -> {last:.4f}"
        )
    return {"losses": history.losses, "frames": trainer.collected_frames, "time": breakdown}
