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

import json
from dataclasses import asdict, dataclass
from typing import ClassVar

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import CatFrames
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import (
    arg_mask,
    make_actor,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
    make_qvalue,
)
from torchrl_raps.objectives import HybridSACLoss
from torchrl_raps.training import Progress, RunLog, Schedule, count_primitives, primitive_usage
from torchrl_raps.training.config import LOGGERS, RecipeConfig, parse_config, resolve_gamma

LOSSES = ("relaxed", "hybrid")


# Each field that differs from the paper's SAC table (appendix; RAD for pixels) or from the authors'
# code says so at the field; ``--preset paper`` sets all of them to the paper's values.
@dataclass
class SACConfig(RecipeConfig):
    """SAC on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    task: str = "drawer-open"
    action_space: str = "raps"
    # "relaxed": stock SACLoss on the flat layout (the paper's continuous relaxation); "hybrid":
    # HybridSACLoss on the composite layout (exact over the K primitives, two temperatures; RAPS
    # only)
    loss: str = "relaxed"
    from_pixels: bool = (
        False  # paper: True (64x64 pixels); state here, so a CPU run learns in minutes
    )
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
    alpha_lr: float | None = (
        None  # paper: 1e-4; None: lr (one Adam over actor, critics, temperature)
    )
    tau: float = 0.01  # Polyak
    target_update_period: int = 1  # paper: 2 (updates between target-network updates)
    gamma: float | None = (
        None  # default: 1 - 1/H for RAPS (H primitive calls per episode: 0.8), 0.99 raw
    )
    # authors' code: 0.1, which kept the sparse-reward policy near uniform here (entropy ~17 after
    # 2.5k
    # updates)
    alpha_init: float = 0.01
    grad_clip: float = 10.0  # not in the paper (no clipping there)
    hidden: int = 256  # authors' code: 1024 units; 256 is ~10x faster per update on 2 CPU cores
    # the primitives' definitions: None = the suite's default ("paper" on the paper's suites)
    semantics: str | None = None
    # early exits are opt-in (the paper uses fixed horizons): e.g. --tolerance 0.005 --stall_window
    # 10
    tolerance: float | None = None
    stall_window: int | None = None
    stall_distance: float = 1e-3
    eval_every: int = 500
    eval_episodes: int = 10
    video: bool = False
    video_size: int = (
        256  # evaluation GIFs are rendered at this size, apart from the policy's input
    )
    logger: str = "csv"
    run_dir: str = "runs/sac"
    resume: bool = False
    save_buffer: bool = True
    progress: bool = True
    progress_position: int = 0  # tqdm line, for runs side by side

    DOMAINS: ClassVar[dict] = dict(
        suite="any",
        task="any",
        action_space=("raps", "raw"),
        loss=LOSSES,
        from_pixels="any",
        frame_stack="positive",
        seed="any",
        total_frames="positive",
        budget_minutes="positive",
        frames_per_batch="positive",
        init_random_frames="non_negative",
        updates_per_batch="positive",
        batch_size="positive",
        buffer_size="positive",
        lr="positive",
        alpha_lr="positive",
        tau="fraction",
        target_update_period="positive",
        gamma="fraction",
        alpha_init="positive",
        grad_clip="positive",
        hidden="positive",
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
        save_buffer="any",
        progress="any",
        progress_position="non_negative",
    )

    def check(self) -> None:
        if self.loss == "hybrid" and self.action_space != "raps":
            raise ValueError(
                "loss='hybrid' needs action_space='raps' (primitives to choose), got "
                f"{self.action_space!r}"
            )


PRESETS = {  # --preset NAME
    # the default job's two runs (examples/default_job.py): same budget, same network and losses
    "raps": dict(
        action_space="raps",
        frames_per_batch=10,
        updates_per_batch=10,
        init_random_frames=500,
        eval_every=250,
    ),
    "raw": dict(
        action_space="raw",
        frames_per_batch=500,
        updates_per_batch=500,
        init_random_frames=5000,
        eval_every=5000,
    ),
    # the paper's SAC table and the authors' RAD settings, from pixels
    "paper": dict(
        from_pixels=True,
        frame_stack=4,
        init_random_frames=2500,
        alpha_lr=1e-4,
        target_update_period=2,
        alpha_init=0.1,
        hidden=1024,
        grad_clip=1e6,
    ),
    "debug": dict(
        suite="toy",
        task="reach",
        total_frames=40,
        frames_per_batch=10,
        init_random_frames=10,
        updates_per_batch=2,
        batch_size=16,
        eval_every=20,
        eval_episodes=1,
        hidden=32,
        progress=False,
    ),
}


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_config(SACConfig, argv, PRESETS)  # every field checked (SACConfig.DOMAINS)
    hybrid = cfg.loss == "hybrid"
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    run = RunLog(cfg.run_dir, logger=cfg.logger, config=asdict(cfg))

    # ---- envs: the whole stack is make_env (robot env + PrimitiveTransform + render + step limit)
    def env_maker(from_pixels: bool, video_size: int | None = None):
        def build():
            env = make_env(
                cfg.suite,
                cfg.task,
                action_space=cfg.action_space,
                from_pixels=from_pixels,
                seed=cfg.seed,
                video_size=video_size,
                layout="composite" if hybrid else "flat",  # hybrid: {"primitive": one-hot, "args"}
                semantics=cfg.semantics if cfg.action_space == "raps" else None,
                tolerance=cfg.tolerance,
                stall=(cfg.stall_window, cfg.stall_distance) if cfg.stall_window else None,
            )
            if from_pixels and cfg.frame_stack > 1:  # the paper's 4 stacked frames, as channels
                env.append_transform(CatFrames(N=cfg.frame_stack, dim=-3, in_keys=["pixels"]))
            return env

        return build

    train_env = env_maker(cfg.from_pixels)()
    eval_env = env_maker(cfg.from_pixels, cfg.video_size if cfg.video else None)()
    raps = cfg.action_space == "raps"
    # the paper: 1 - 1/H for RAPS, H the primitive calls per episode (5 -> 0.8); 0.99 for raw
    # actions
    gamma = resolve_gamma(cfg.gamma, train_env, cfg.action_space)

    library = primitive_transform_of(train_env).library if raps else None
    # ---- agent: an actor, twin Q networks and their SAC loss
    if hybrid:
        # pi(k|s) pi(args|s,k): categorical + tanh-Gaussian args; Q(s, k, k's args); one temperature
        # each
        actor = make_hybrid_sac_actor(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        qvalue = make_hybrid_qvalue(
            train_env, library=library, from_pixels=cfg.from_pixels, hidden=cfg.hidden
        )
        loss = HybridSACLoss(
            actor,
            qvalue,
            arg_mask=arg_mask(library),
            alpha_init_discrete=cfg.alpha_init,
            alpha_init_continuous=cfg.alpha_init,
        )
        alpha_losses = ["loss_alpha_discrete", "loss_alpha_continuous"]
    else:
        # a tanh-Gaussian actor over the (flat) action: the paper's continuous relaxation for RAPS
        actor = make_actor(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden, relaxed=True)
        qvalue = make_qvalue(train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden)
        loss = SACLoss(
            actor,
            qvalue,
            num_qvalue_nets=2,
            target_entropy=-float(train_env.action_spec.shape[-1]),
            alpha_init=cfg.alpha_init,
        )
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
    with (
        torch.random.fork_rng()
    ):  # the collector's policy dry-run: no draw of the run (fresh or resumed)
        collector = Collector(
            train_env,
            actor,
            frames_per_batch=cfg.frames_per_batch,
            total_frames=max(remaining, cfg.frames_per_batch),
            init_random_frames=max(
                cfg.init_random_frames - run.counters.frames, 0
            ),  # what is left of them
            auto_register_policy_transforms=False,  # a feed-forward policy: no InitTracker needed
        )

    # ---- loop: collect, store, update, evaluate, checkpoint
    schedule = Schedule(
        cfg.total_frames, cfg.eval_every, cfg.budget_minutes, frames=run.counters.frames
    )
    progress = Progress(  # over the budget when one is set (what ends the run), else the frames
        cfg.total_frames,
        cfg.budget_minutes,
        run.counters.frames,
        desc=f"sac-{cfg.action_space}-{cfg.loss}",
        disable=not cfg.progress,
        position=cfg.progress_position,
    )
    horizon = episode_horizon(eval_env)
    result = None
    for batch in collector:
        batch = batch.reshape(-1)
        replay.extend(batch)
        run.counters.frames += batch.numel()
        run.counters.low_level_steps += (
            int(batch["next", "low_level_steps"].sum()) if raps else batch.numel()
        )
        if run.counters.frames >= cfg.init_random_frames:
            for _ in range(cfg.updates_per_batch):
                losses = loss(replay.sample().clone())
                total = (
                    losses["loss_actor"]
                    + losses["loss_qvalue"]
                    + sum(losses[k] for k in alpha_losses)
                )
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
            metrics.update(
                primitive_usage(count_primitives(library, batch["next", "primitive"]), "train/")
            )
        run.log(metrics)
        run.log_counters()
        collector.update_policy_weights_()
        evaluate_now, finished = schedule.check(run.counters.frames)
        if evaluate_now:
            result = run.evaluate_and_save(
                eval_env,
                actor,
                episodes=cfg.eval_episodes,
                max_steps=horizon,
                record_frames=cfg.video,
                modules={"loss": loss, "optim": optim},
                replay_buffer=replay if cfg.save_buffer else None,
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    collector.shutdown()
    progress.close()
    summary = {"success_rate": result.success_rate if result else 0.0, **asdict(run.counters)}
    (run.run_dir / "summary.json").write_text(json.dumps(summary))
    torchrl_logger.info(f"sac {cfg.action_space} ({cfg.loss}) {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
