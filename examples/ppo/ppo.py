"""PPO on a RAPS (or raw-action) robot env with stock TorchRL: ClipPPOLoss, GAE, Collector.

RAPS uses the hybrid distribution of ``make_actor``: a categorical over the K primitives (a signed
one-hot in the flat action, or an int64 one-hot with ``--layout composite``) and a tanh-Gaussian
over their A arguments, with the exact joint log-prob that the PPO ratio needs. Raw actions use a
tanh-Gaussian over the ee-delta. The discount is the paper's 1 - 1/H for RAPS (H: the primitive
horizon, 5 single-task, 15 multitask), 0.99 for raw actions.

    python examples/ppo/ppo.py --suite metaworld --task drawer-open --action_space raps
    python examples/ppo/ppo.py --workers 4           # MultiSyncCollector, one env per process
    python examples/ppo/ppo.py --preset debug        # a few seconds on the toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json
from dataclasses import asdict, dataclass
from typing import ClassVar

import torch
from tensordict import is_tensor_collection
from torchrl._utils import logger as torchrl_logger
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import CatFrames
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import make_actor, make_critic
from torchrl_raps.training import Progress, RunLog, Schedule, count_primitives, primitive_usage
from torchrl_raps.training.config import LOGGERS, RecipeConfig, parse_config, resolve_gamma


# PPO recipe configuration.
#
# Each field that differs from the paper's PPO table (appendix) or from the authors' code says so at
# the field; ``--preset paper`` sets all of them to the paper's values.
@dataclass
class PPOConfig(RecipeConfig):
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
    num_layers: int = 2  # hidden layers of the actor and the critic
    # the primitives' definitions: None = the suite's default ("paper" on the paper's suites)
    semantics: str | None = None
    # early exits are opt-in (the paper uses fixed horizons): e.g. --tolerance 0.005 --stall_window
    # 10
    tolerance: float | None = None
    stall_window: int | None = None
    stall_distance: float = 1e-3
    eval_every: int = 2_000  # outer steps between evaluations
    eval_episodes: int = 10
    video: bool = False
    video_size: int = (
        256  # evaluation GIFs are rendered at this size, apart from the policy's input
    )
    logger: str = "csv"
    run_dir: str = "runs/ppo"
    resume: bool = False
    progress: bool = True

    DOMAINS: ClassVar[dict] = dict(
        suite="any",
        task="any",
        action_space=("raps", "raw"),
        layout=("flat", "composite"),
        from_pixels="any",
        image_size="image_size",
        frame_stack="positive",
        seed="any",
        total_frames="positive",
        budget_minutes="positive",
        workers="positive",
        frames_per_batch="positive",
        epochs="positive",
        minibatches="positive",
        lr="positive",
        clip_epsilon="open_unit",
        entropy_coeff="non_negative",
        critic_coeff="positive",
        max_grad_norm="positive",
        gae_lambda="probability",
        gamma="fraction",
        hidden="positive",
        num_layers="positive",
        semantics="any",
        tolerance="positive",
        stall_window="positive",
        stall_distance="positive",
        eval_every="positive",
        eval_episodes="positive",
        video="any",
        video_size="image_size",
        logger=LOGGERS,
        run_dir="any",
        resume="any",
        progress="any",
    )

    def check(self) -> None:
        if self.frames_per_batch % self.workers or self.frames_per_batch < self.minibatches:
            raise ValueError(
                f"frames_per_batch ({self.frames_per_batch}) must be a multiple of workers "
                f"({self.workers}) and at least minibatches ({self.minibatches})"
            )


PRESETS = {
    # the paper's PPO table (12 envs, 84 px, 4 frames) and the authors' batch and network width
    "paper": dict(
        from_pixels=True,
        image_size=84,
        frame_stack=4,
        workers=12,
        frames_per_batch=2040,
        hidden=512,
        total_frames=500_000,
    ),
    "debug": dict(
        suite="toy",
        task="reach",
        total_frames=40,
        frames_per_batch=20,
        epochs=2,
        minibatches=2,
        eval_every=20,
        eval_episodes=1,
        hidden=32,
        progress=False,
    ),
}


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_config(PPOConfig, argv, PRESETS)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    run = RunLog(cfg.run_dir, logger=cfg.logger, config=asdict(cfg))

    # ---- envs: the whole stack is make_env (robot env + PrimitiveTransform + render + step limit).
    # Every worker process gets the same env seed (for Metaworld it picks the fixed task
    # configuration) and its own torch seed, so that the workers' policies sample different actions.
    def env_maker(from_pixels: bool, worker: int | None = None, video_size: int | None = None):
        def build():
            if worker is not None:
                torch.manual_seed(cfg.seed * 1_000 + worker + 1)
                torch.set_num_threads(1)
            env = make_env(
                cfg.suite,
                cfg.task,
                action_space=cfg.action_space,
                from_pixels=from_pixels,
                image_size=cfg.image_size,
                video_size=video_size,
                seed=cfg.seed,
                layout=cfg.layout,
                tolerance=cfg.tolerance,
                semantics=cfg.semantics if cfg.action_space == "raps" else None,
                stall=(cfg.stall_window, cfg.stall_distance) if cfg.stall_window else None,
            )
            if from_pixels and cfg.frame_stack > 1:  # the paper's 4 stacked frames, as channels
                env.append_transform(CatFrames(N=cfg.frame_stack, dim=-3, in_keys=["pixels"]))
            return env

        return build

    train_env = env_maker(cfg.from_pixels)()
    eval_env = env_maker(cfg.from_pixels, video_size=cfg.video_size if cfg.video else None)()
    raps = cfg.action_space == "raps"
    library = primitive_transform_of(train_env).library if raps else None
    horizon = episode_horizon(train_env)
    gamma = resolve_gamma(cfg.gamma, train_env, cfg.action_space)
    torchrl_logger.info(f"ppo {cfg.action_space}: episodes of H={horizon} steps, gamma={gamma:.3f}")

    # ---- agent: hybrid (RAPS) or tanh-Gaussian (raw) actor, state-value critic
    actor = make_actor(
        train_env,
        library=library,
        from_pixels=cfg.from_pixels,
        hidden=cfg.hidden,
        num_layers=cfg.num_layers,
    )
    critic = make_critic(
        train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden, num_layers=cfg.num_layers
    )
    advantage = GAE(gamma=gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.clip_epsilon,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr, eps=1e-5)
    run.track_envs(train_env=train_env, eval_env=eval_env)  # their RNG states go into the snapshots
    if cfg.resume:
        run.resume({"loss": loss, "optim": optim})  # RNG states restored last

    remaining = max(cfg.total_frames - run.counters.frames, cfg.frames_per_batch)
    if cfg.workers > 1:
        collector = MultiSyncCollector(
            [env_maker(cfg.from_pixels, worker) for worker in range(cfg.workers)],
            actor,
            frames_per_batch=cfg.frames_per_batch,
            total_frames=remaining,
            cat_results="stack",
            auto_register_policy_transforms=False,
        )
    else:
        with (
            torch.random.fork_rng()
        ):  # the collector's policy dry-run: no draw of the run (fresh or resumed)
            collector = Collector(
                train_env,
                actor,
                frames_per_batch=cfg.frames_per_batch,
                total_frames=remaining,
                auto_register_policy_transforms=False,
            )
    minibatch_size = cfg.frames_per_batch // cfg.minibatches

    # ---- loop: collect, advantages, epochs of minibatch updates, evaluate, checkpoint
    schedule = Schedule(
        cfg.total_frames, cfg.eval_every, cfg.budget_minutes, frames=run.counters.frames
    )
    progress = Progress(  # over the budget when one is set (what ends the run), else the frames
        cfg.total_frames,
        cfg.budget_minutes,
        run.counters.frames,
        desc=f"ppo-{cfg.action_space}",
        disable=not cfg.progress,
    )
    result = None
    for batch in collector:
        run.counters.frames += batch.numel()
        steps = batch["next", "low_level_steps"].sum() if raps else batch.numel()
        run.counters.low_level_steps += int(steps)
        with torch.no_grad():
            advantage(batch)  # time is the last batch dim: (T,) or (workers, T)
        data = batch.reshape(-1)
        for _ in range(cfg.epochs):
            for index in torch.randperm(data.numel()).split(minibatch_size):
                losses = loss(data[index])
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optim.zero_grad()
                total.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.max_grad_norm)
                optim.step()
                run.counters.updates += 1
        collector.update_policy_weights_()

        # the last minibatch's losses; the composite layout's per-leaf entropy TensorDict is skipped
        metrics = {
            f"losses/{k}": v.mean().item() for k, v in losses.items() if not is_tensor_collection(v)
        }
        metrics["losses/grad_norm"] = float(grad_norm)
        done, success = batch["next", "done"], batch["next", "success"].float()
        metrics.update(
            {
                "train/reward": batch["next", "reward"].mean().item(),
                "train/success_steps": success.mean().item(),
                "train/episodes": int(done.sum()),
                "train/success_at_end": success[done].mean().item() if done.any() else 0.0,
            }
        )
        if library is not None:
            metrics.update(
                primitive_usage(count_primitives(library, batch["next", "primitive"]), "train/")
            )
        run.log(metrics)
        run.log_counters()

        evaluate_now, finished = schedule.check(run.counters.frames)
        if evaluate_now:
            result = run.evaluate_and_save(
                eval_env,
                actor,
                episodes=cfg.eval_episodes,
                max_steps=horizon,
                record_frames=cfg.video,
                modules={"loss": loss, "optim": optim},
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    collector.shutdown()
    progress.close()
    summary = {"success_rate": result.success_rate if result else 0.0, **asdict(run.counters)}
    (run.run_dir / "summary.json").write_text(json.dumps(summary))
    torchrl_logger.info(f"ppo {cfg.action_space} {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
