"""SAC recipe configuration: the paper's settings (appendix, SAC table) by default."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SACConfig:
    """SAC on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    from_pixels: bool = False
    seed: int = 0
    total_frames: int = 20_000  # outer steps (primitive calls for RAPS)
    budget_minutes: float | None = None  # wall-clock cap, checked after each batch
    frames_per_batch: int = 10
    init_random_frames: int = 500
    updates_per_batch: int = 10
    batch_size: int = 512
    buffer_size: int = 100_000
    lr: float = 2e-4
    tau: float = 0.01  # Polyak
    gamma: float | None = None  # default: 1 - 1/H for RAPS (H primitive calls per episode: 0.8), 0.99 raw
    alpha_init: float = 0.01  # 0.1 kept the sparse-reward policy near uniform (entropy ~17 after 2.5k updates)
    grad_clip: float = 10.0
    hidden: int = 256
    tolerance: float | None = 0.005
    stall_window: int | None = 10
    stall_distance: float = 1e-3
    eval_every: int = 500
    eval_episodes: int = 10
    video: bool = False
    logger: str = "csv"
    run_dir: str = "runs/sac"
    resume: bool = False
    save_buffer: bool = True
    progress: bool = True
    progress_position: int = 0  # tqdm line, for runs side by side


PRESETS = {
    # the default job's two runs (examples/default_job.py): same budget, same network and losses
    "raps": dict(action_space="raps", frames_per_batch=10, updates_per_batch=10, init_random_frames=500, eval_every=250),
    "raw": dict(action_space="raw", frames_per_batch=500, updates_per_batch=500, init_random_frames=5000, eval_every=5000),
    "debug": dict(
        suite="toy", task="reach", total_frames=40, frames_per_batch=10, init_random_frames=10,
        updates_per_batch=2, batch_size=16, eval_every=20, eval_episodes=1, hidden=32, progress=False,
    ),
}
