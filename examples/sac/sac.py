"""SAC on a RAPS (or raw-action) robot env with stock TorchRL: SACLoss, Collector, replay buffer.

RAPS with ``--loss relaxed`` (default) uses the flat layout (the paper's continuous relaxation): one
tanh-Gaussian over the K primitive scores and the A arguments; the env's argmax picks the primitive.
``--loss hybrid`` uses the composite layout and HybridSACLoss: a categorical over the K primitives
(expectation taken exactly), tanh-Gaussian arguments, a discrete and a continuous temperature.

    python examples/sac/sac.py --suite metaworld --task drawer-open --action_space raps
    python examples/sac/sac.py --preset debug            # a few seconds on the toy robot
    python examples/sac/sac.py --preset debug --loss hybrid
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import sys
from dataclasses import asdict
from pathlib import Path

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import CatFrames
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import make_hybrid_qvalue, make_hybrid_sac_actor, make_qvalue, make_sac_actor
from torchrl_raps.objectives import HybridSACLoss
from torchrl_raps.training import Progress, RunLog, Schedule, count_primitives, primitive_usage
from torchrl_raps.training.config import check_common, parse_config

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the config next to this file
from sac_config import PRESETS, SACConfig  # noqa: E402

LOSSES = ("relaxed", "hybrid")


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_config(SACConfig, argv, PRESETS)
    check_common(cfg)
    if cfg.batch_size <= 0 or cfg.frames_per_batch <= 0:
        raise ValueError(f"batch_size and frames_per_batch must be positive, got {cfg.batch_size}, {cfg.frames_per_batch}")
    if cfg.loss not in LOSSES:
        raise ValueError(f"loss must be one of {list(LOSSES)}, got {cfg.loss!r}")
    if cfg.frame_stack < 1 or cfg.target_update_period < 1:
        raise ValueError(
            f"frame_stack and target_update_period must be >= 1, got {cfg.frame_stack}, {cfg.target_update_period}"
        )
    hybrid = cfg.loss == "hybrid"
    if hybrid and cfg.action_space != "raps":
        raise ValueError(f"loss='hybrid' needs action_space='raps' (primitives to choose), got {cfg.action_space!r}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    run = RunLog(cfg.run_dir, logger=cfg.logger, config=asdict(cfg))

    # ---- envs: the whole stack is make_env (robot env + PrimitiveTransform + render + step limit)
    def env_maker(from_pixels: bool, video_size: int | None = None):
        def build():
            env = make_env(
                cfg.suite, cfg.task, action_space=cfg.action_space, from_pixels=from_pixels, seed=cfg.seed,
                video_size=video_size,
                layout="composite" if hybrid else "flat",  # hybrid: {"primitive": one-hot, "args"}
                semantics=cfg.semantics if cfg.action_space == "raps" else None,
                tolerance=cfg.tolerance, stall=(cfg.stall_window, cfg.stall_distance) if cfg.stall_window else None,
            )
            if from_pixels and cfg.frame_stack > 1:  # the paper's 4 stacked frames, as channels
                env.append_transform(CatFrames(N=cfg.frame_stack, dim=-3, in_keys=["pixels"]))
            return env

        return build

    train_env = env_maker(cfg.from_pixels)()
    eval_env = env_maker(cfg.from_pixels, cfg.video_size if cfg.video else None)()
    raps = cfg.action_space == "raps"
    # the paper: 1 - 1/H for RAPS, H the primitive calls per episode (5 -> 0.8); 0.99 for raw actions
    gamma = cfg.gamma if cfg.gamma is not None else (1 - 1 / episode_horizon(train_env) if raps else 0.99)

    library = primitive_transform_of(train_env).library if raps else None
    # ---- agent: an actor, twin Q networks and their SAC loss
    if hybrid:
        # pi(k|s) pi(args|s,k): categorical + tanh-Gaussian args; Q(s, k, k's args); one temperature each
        actor = make_hybrid_sac_actor(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        qvalue = make_hybrid_qvalue(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        loss = HybridSACLoss(
            actor, qvalue, library=library, alpha_init_discrete=cfg.alpha_init, alpha_init_continuous=cfg.alpha_init
        )
        alpha_losses = ["loss_alpha_discrete", "loss_alpha_continuous"]
    else:
        # a tanh-Gaussian actor over the (flat) action: the paper's continuous relaxation for RAPS
        actor = make_sac_actor(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        qvalue = make_qvalue(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        loss = SACLoss(actor, qvalue, num_qvalue_nets=2, target_entropy=-float(train_env.action_spec.shape[-1]), alpha_init=cfg.alpha_init)
        alpha_losses = ["loss_alpha"]
    loss.make_value_estimator(gamma=gamma)
    target_update = SoftUpdate(loss, tau=cfg.tau)
    temperatures = [p for name, p in loss.named_parameters() if "log_alpha" in name]
    others = [p for name, p in loss.named_parameters() if "log_alpha" not in name]
    optim = torch.optim.Adam(
        [{"params": others}, {"params": temperatures, "lr": cfg.alpha_lr or cfg.lr}], lr=cfg.lr
    )

    replay = ReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size)
    run.track_envs(train_env=train_env, eval_env=eval_env)  # their RNG states go into the snapshots
    if cfg.resume:
        run.resume({"loss": loss, "optim": optim}, replay)  # RNG states restored last
    remaining = cfg.total_frames - run.counters.frames
    with torch.random.fork_rng():  # the collector's policy dry-run: no draw of the run (fresh or resumed)
        collector = Collector(
            train_env, actor, frames_per_batch=cfg.frames_per_batch, total_frames=max(remaining, cfg.frames_per_batch),
            init_random_frames=max(cfg.init_random_frames - run.counters.frames, 0),  # what is left of them
            auto_register_policy_transforms=False,  # a feed-forward policy: no InitTracker needed
        )

    # ---- loop: collect, store, update, evaluate, checkpoint
    schedule = Schedule(cfg.total_frames, cfg.eval_every, cfg.budget_minutes, frames=run.counters.frames)
    progress = Progress(  # over the budget when one is set (what ends the run), else the frames
        cfg.total_frames, cfg.budget_minutes, run.counters.frames, desc=f"sac-{cfg.action_space}-{cfg.loss}",
        disable=not cfg.progress, position=cfg.progress_position,
    )
    horizon = episode_horizon(eval_env)
    result = None
    for batch in collector:
        batch = batch.reshape(-1)
        replay.extend(batch)
        run.counters.frames += batch.numel()
        run.counters.low_level_steps += int(batch["next", "low_level_steps"].sum()) if raps else batch.numel()
        if run.counters.frames >= cfg.init_random_frames:
            for _ in range(cfg.updates_per_batch):
                losses = loss(replay.sample().clone())
                total = losses["loss_actor"] + losses["loss_qvalue"] + sum(losses[k] for k in alpha_losses)
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.grad_clip)
                optim.step()
                run.counters.updates += 1
                if run.counters.updates % cfg.target_update_period == 0:
                    target_update.step()
            run.log({f"losses/{k}": v.item() for k, v in losses.items() if v.numel() == 1})
        metrics = {
            "train/reward": batch["next", "reward"].mean().item(),
            "train/success_steps": batch["next", "success"].float().mean().item(),
        }
        if library is not None:
            metrics.update(primitive_usage(count_primitives(library, batch["next", "primitive"]), "train/"))
        run.log(metrics)
        run.log_counters()
        collector.update_policy_weights_()
        evaluate_now, finished = schedule.check(run.counters.frames)
        if evaluate_now:
            result = run.evaluate_and_save(
                eval_env, actor, episodes=cfg.eval_episodes, max_steps=horizon, record_frames=cfg.video,
                modules={"loss": loss, "optim": optim}, replay_buffer=replay if cfg.save_buffer else None,
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    collector.shutdown()
    progress.close()
    summary = {"success_rate": result.success_rate if result else 0.0, **asdict(run.counters)}
    torchrl_logger.info(f"sac {cfg.action_space} ({cfg.loss}) {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
