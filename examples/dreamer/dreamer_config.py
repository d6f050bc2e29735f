"""Dreamer recipe configuration: the paper's Dreamer-RAPS settings (appendix, Dreamer table and
"Dreamer" paragraph), except the batch and buffer, which default to CPU-sized values (see below)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DreamerConfig:
    """Dreamer on a RAPS or raw-action robot env, from 64x64 pixels."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    seed: int = 0
    device: str | None = None  # learner device; None: cuda when available, else cpu (envs stay on cpu)
    total_frames: int = 25_000  # outer steps (primitive calls for RAPS)
    budget_minutes: float | None = None  # wall-clock cap, checked after each iteration
    # the primitives' definitions: None = the suite's default ("paper" on the paper's suites)
    semantics: str | None = None
    horizon: int | None = None  # outer steps per episode; None: make_env's (RAPS 5, multitask 15; raw 300-500)
    # -- batches. RAPS: whole episodes, about 2500 / H of them (500 for H=5); that is a GPU-sized
    # batch, so the default here is a CPU-sized 50. ``--batch_episodes none`` (or --preset paper)
    # gives the paper's 2500 // H (raw: 50 sequences of batch_length 50).
    batch_episodes: int | None = 50
    batch_length: int = 50  # raw actions only: sequence length (RAPS sequences are whole episodes)
    buffer_size: int = 20_000  # transitions (two 64x64 frames each, ~25 kB); paper: 1M
    prefill_frames: int = 2_500  # random-action outer steps before learning
    pretrain_updates: int = 100
    # replay ratio: 5 updates per 5-call episode is 1 update per primitive call; the authors' code
    # ran 20 updates per 60 calls (10 per 30 on Kitchen), 1/3 per call (--preset paper: 12 episodes
    # and 20 updates per iteration)
    collect_episodes: int = 1  # per iteration; the authors: 10 exploration envs (Kitchen 5)
    updates_per_iteration: int = 5
    # -- learning (paper)
    lr_model: float = 3e-4
    lr_actor: float = 8e-5
    lr_value: float = 8e-5
    adam_eps: float = 1e-5
    grad_clip: float = 100.0
    imagination_horizon: int | None = None  # None: the episode horizon for RAPS (5 / 15), 15 raw
    gamma: float | None = None  # None: 1 - 1/H for RAPS, 0.99 raw
    lmbda: float = 0.95
    entropy_coeff: float = 1e-4
    target_update_period: int = 100
    kl_balance: float = 0.8
    free_nats: float = 1.0
    reward_scale: float = 2.0
    continuation_scale: float = 10.0
    # raw baseline: "dynamics" (DreamerV2's default for continuous actions, what the paper's raw
    # Dreamer used) or "reinforce"; RAPS always uses REINFORCE over the hybrid action.
    raw_gradient: str = "dynamics"
    # -- sizes (paper): stochastic 50, deterministic 200, RSSM hidden 200, heads 400, conv depth 32
    stoch: int = 50
    deter: int = 200
    rssm_hidden: int = 200
    hidden: int = 400
    conv_depth: int = 32
    actor_layers: int = 4
    value_layers: int = 3
    # -- exploration (RAPS): a random primitive with this probability, N(0, noise) on the args;
    # raw actions: N(0, noise) on the action
    explore_prob: float = 0.3
    explore_noise: float = 0.3
    eval_every: int = 1_000  # outer steps between evaluations
    eval_episodes: int = 5
    video: bool = False
    video_size: int = 256  # evaluation GIFs are rendered at this size, apart from the policy's input
    logger: str = "csv"
    run_dir: str = "runs/dreamer"
    resume: bool = False
    save_buffer: bool = True
    progress: bool = True


PRESETS = {
    "debug": dict(
        suite="toy", task="reach", total_frames=20, horizon=None, batch_episodes=4, batch_length=8,
        buffer_size=2_000, prefill_frames=10, pretrain_updates=2, collect_episodes=1, updates_per_iteration=2,
        stoch=4, deter=16, rssm_hidden=16, hidden=16, conv_depth=4, actor_layers=2, value_layers=2,
        imagination_horizon=None, eval_every=10, eval_episodes=1, progress=False,
    ),
    "paper": dict(batch_episodes=None, buffer_size=1_000_000, collect_episodes=12, updates_per_iteration=20),
}
