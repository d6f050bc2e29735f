"""PPO recipe configuration.

Each field that differs from the paper's PPO table (appendix) or from the authors' code says so at
the field; ``--preset paper`` sets all of them to the paper's values.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PPOConfig:
    """PPO on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    layout: str = "flat"  # RAPS hybrid action: "flat" (HybridActionDistribution) or "composite"
    from_pixels: bool = False  # paper: True; state here, so a 2-core run learns in minutes
    image_size: int = 64  # paper: 84x84 pixels
    frame_stack: int = 1  # paper: 4 stacked frames (TorchRL's CatFrames on "pixels"); pixels only
    seed: int = 0
    total_frames: int = 100_000  # outer steps (primitive calls for RAPS)
    budget_minutes: float | None = None  # wall-clock cap, checked after each batch
    workers: int = 1  # paper: 12 envs (one process each); > 1: MultiSyncCollector
    frames_per_batch: int = 500  # authors' code: 12 envs x 170 steps = 2040 per iteration
    epochs: int = 10
    minibatches: int = 10  # per epoch: the paper's table (the authors' code used 64)
    lr: float = 3e-4
    clip_epsilon: float = 0.2
    entropy_coeff: float = 0.01
    critic_coeff: float = 0.5
    max_grad_norm: float = 0.5
    gae_lambda: float = 0.95
    gamma: float | None = None  # None: 1 - 1/H for RAPS (H: make_env's primitive horizon), 0.99 raw
    hidden: int = 256  # authors' code: 512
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
    video_size: int = 256  # evaluation GIFs are rendered at this size, apart from the policy's input
    logger: str = "csv"
    run_dir: str = "runs/ppo"
    resume: bool = False
    progress: bool = True


PRESETS = {
    # the paper's PPO table (12 envs, 84 px, 4 frames) and the authors' batch and network width
    "paper": dict(
        from_pixels=True, image_size=84, frame_stack=4, workers=12, frames_per_batch=2040, hidden=512,
        total_frames=500_000,
    ),
    "debug": dict(
        suite="toy", task="reach", total_frames=40, frames_per_batch=20, epochs=2, minibatches=2,
        eval_every=20, eval_episodes=1, hidden=32, progress=False,
    ),
}
