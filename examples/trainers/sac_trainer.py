"""TorchRL's stock ``SACTrainer`` on a RAPS env, fed by any TorchRL collector.

The flat layout (the paper's continuous relaxation): one tanh-Gaussian over the K primitive scores
and the A arguments; the env's argmax picks the primitive. Nothing of the trainer is changed: the
RAPS-specific bits are configuration (``trainer_common.run_arguments`` says why each is needed).

    python examples/trainers/sac_trainer.py                               # Metaworld, 2 processes
    python examples/trainers/sac_trainer.py --collector ray --workers 2   # the same on Ray
    python examples/trainers/sac_trainer.py --preset debug                # seconds, toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.trainers.algorithms import SACTrainer

from torchrl_raps.modules import make_actor, make_qvalue
from torchrl_raps.training.config import Domain, parse_config, resolve_gamma

from trainer_common import DEBUG, TrainerConfig, collector_of, env_recipe, run_arguments, train


@dataclass
class SACTrainerConfig(TrainerConfig):
    """SACTrainer (stock TorchRL) on a RAPS env, flat layout, fed by a TorchRL collector."""

    total_frames: int = 20_000
    """Outer steps to collect (primitive calls)."""
    frames_per_batch: int = 10
    """Outer steps per batch, all workers together."""
    init_random_frames: Annotated[int, Domain.non_negative] = 500
    """Random-action warm-up steps."""
    updates_per_batch: int = 10
    """Gradient steps after each batch."""
    batch_size: int = 512
    """Transitions per gradient step."""
    buffer_size: int = 100_000
    """Replay buffer capacity, in transitions."""
    tau: Annotated[float, Domain.fraction] = 0.01
    """Polyak weight of the target-network update."""
    alpha_init: float = 0.1
    """Initial temperature."""
    clip_norm: float = 10.0
    """Gradient-norm clip."""
    run_dir: str = "runs/sac_trainer"
    """Where the trainer's logger writes."""
    log_interval: int = 100
    """Frames between two logged values of a metric."""


PRESETS = {
    "debug": dict(
        DEBUG,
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
    cfg = parse_config(SACTrainerConfig, argv, PRESETS)  # every field checked when it is built
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    env = env or env_recipe(cfg, layout="flat")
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

    collector = collector_of(cfg, env, actor, init_random_frames=cfg.init_random_frames)
    trainer = SACTrainer(
        collector=collector,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=cfg.lr),
        optim_steps_per_batch=cfg.updates_per_batch,
        replay_buffer=ReplayBuffer(
            storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size
        ),
        target_net_updater=SoftUpdate(loss, tau=cfg.tau),
        **run_arguments(cfg, "sac_trainer"),
    )
    return train(trainer, cfg, "sac_trainer", watched_loss="loss_qvalue")


if __name__ == "__main__":
    main()
