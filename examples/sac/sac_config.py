"""SAC recipe configuration.

Each field that differs from the paper's SAC table (appendix; RAD for pixels) or from the authors'
code says so at the field; ``--preset paper`` sets all of them to the paper's values.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SACConfig:
    """SAC on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    # "relaxed": stock SACLoss on the flat layout (the paper's continuous relaxation); "hybrid":
    # HybridSACLoss on the composite layout (exact over the K primitives, two temperatures; RAPS only)
    loss: str = "relaxed"
    from_pixels: bool = False  # paper: True (64x64 pixels); state here, so a CPU run learns in minutes
    frame_stack: int = 1  # paper: 4 stacked frames (TorchRL's CatFrames on "pixels"); pixels only
    seed: int = 0
    total_frames: int = 20_000  # outer steps (primitive calls for RAPS)
    budget_minutes: float | None = None  # wall-clock cap, checked after each batch
    frames_per_batch: int = 10
    init_random_frames: int = 500  # paper: 2500 warm-up steps; 500 here: a 15-minute CPU budget
    updates_per_batch: int = 10
    batch_size: int = 512
    buffer_size: int = 100_000
    lr: float = 2e-4
    alpha_lr: float | None = None  # paper: 1e-4; None: lr (one Adam over actor, critics, temperature)
    tau: float = 0.01  # Polyak
    target_update_period: int = 1  # paper: 2 (updates between target-network updates)
    gamma: float | None = None  # default: 1 - 1/H for RAPS (H primitive calls per episode: 0.8), 0.99 raw
    # authors' code: 0.1, which kept the sparse-reward policy near uniform here (entropy ~17 after 2.5k
    # updates)
    alpha_init: float = 0.01
    grad_clip: float = 10.0  # not in the paper (no clipping there)
    hidden: int = 256  # authors' code: 1024 units; 256 is ~10x faster per update on 2 CPU cores
    # the primitives' definitions: None = the suite's default ("paper" on the paper's suites)
    semantics: str | None = None
    # early exits are opt-in (the paper uses fixed horizons): e.g. --tolerance 0.005 --stall_window 10
    tolerance: float | None = None
    stall_window: int | None = None
    stall_distance: float = 1e-3
    eval_every: int = 500
    eval_episodes: int = 10
    video: bool = False
    video_size: int = 256  # evaluation GIFs are rendered at this size, apart from the policy's input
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
    # the paper's SAC table and the authors' RAD settings, from pixels
    "paper": dict(
        from_pixels=True, frame_stack=4, init_random_frames=2500, alpha_lr=1e-4, target_update_period=2,
        alpha_init=0.1, hidden=1024, grad_clip=1e6,
    ),
    "debug": dict(
        suite="toy", task="reach", total_frames=40, frames_per_batch=10, init_random_frames=10,
        updates_per_batch=2, batch_size=16, eval_every=20, eval_episodes=1, hidden=32, progress=False,
    ),
}
