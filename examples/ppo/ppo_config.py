"""PPO recipe configuration: the paper's settings (appendix, PPO table) by default."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PPOConfig:
    """PPO on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    layout: str = "flat"  # RAPS hybrid action: "flat" (HybridActionDistribution) or "composite"
    from_pixels: bool = False
    seed: int = 0
    total_frames: int = 100_000  # outer steps (primitive calls for RAPS)
    budget_minutes: float | None = None  # wall-clock cap, checked after each batch
    workers: int = 1  # > 1: MultiSyncCollector, one env per process
    frames_per_batch: int = 500  # outer steps per PPO iteration, all workers together
    epochs: int = 10
    minibatches: int = 10  # per epoch
    lr: float = 3e-4
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 0.5
    max_grad_norm: float = 0.5
    gae_lambda: float = 0.95
    gamma: float | None = None  # None: 1 - 1/H for RAPS (H: make_env's primitive horizon), 0.99 raw
    hidden: int = 256
    depth: int = 2
    # the primitives' definitions: None = the suite's default ("paper" on the paper's suites)
    semantics: str | None = None
    # early exits are opt-in (the paper uses fixed horizons): e.g. --tolerance 0.005 --stall_window 10
    tolerance: float | None = None
    stall_window: int | None = None
    stall_distance: float = 1e-3
    eval_every: int = 2_000  # outer steps between evaluations
    eval_episodes: int = 10
    video: bool = False
    logger: str = "csv"
    run_dir: str = "runs/ppo"
    resume: bool = False
    progress: bool = True


PRESETS = {
    "debug": dict(
        suite="toy", task="reach", total_frames=40, frames_per_batch=20, epochs=2, minibatches=2,
        eval_every=20, eval_episodes=1, hidden=32, progress=False,
    ),
}
