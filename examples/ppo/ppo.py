"""PPO on a RAPS (or raw-action) robot env with stock TorchRL: ClipPPOLoss, GAE, Collector.

RAPS uses the hybrid distribution of ``make_actor``: a categorical over the K primitives (a signed
one-hot in the flat action, or an int64 one-hot with ``--layout composite``) and a tanh-Gaussian
over their A arguments. The PPO ratio scores the chosen primitive and only its own arguments,
log pi(k|s) + log pi(a_k|s,k) (``--score_args chosen``): the unchosen ones are not executed, and
summing their log-probs would put a dozen dimensions of noise into every ratio. The entropy bonus
is H(k) + sum_k pi(k|s) H(a_k|s,k), with a weight each (``--entropy_primitive``,
``--entropy_args``). Raw actions use a tanh-Gaussian over the ee-delta. The discount is the
paper's 1 - 1/H for RAPS (H: the primitive horizon, 5 single-task, 15 multitask), 0.99 for raw
actions.

    python examples/ppo/ppo.py --suite metaworld --task drawer-open --action_space raps
    python examples/ppo/ppo.py --workers 4           # make_collector: one env per process
    python examples/ppo/ppo.py --preset debug        # a few seconds on the toy robot
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import torch
from tensordict import is_tensor_collection
from torchrl._utils import logger as torchrl_logger
from torchrl.envs import CatFrames
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import arg_mask, make_actor, make_critic, rescore_actions
from torchrl_raps.training import (
    Progress,
    ReturnScaler,
    RunLog,
    Schedule,
    count_primitives,
    make_collector,
    primitive_usage,
)
from torchrl_raps.training.config import Domain, Logger, RecipeConfig, parse_config, resolve_gamma


# Each field that differs from the paper's PPO table (appendix) or from the authors' code says so in
# its docstring; ``--preset paper`` sets all of them to the paper's values.
@dataclass
class PPOConfig(RecipeConfig):
    """PPO on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    """Robot suite: toy, metaworld, kitchen or robosuite."""
    task: str = "drawer-open"
    """A task of the suite (e.g. drawer-open on Metaworld)."""
    action_space: Literal["raps", "raw"] = "raps"
    """RAPS primitives, or the suite's raw end-effector actions."""
    layout: Literal["flat", "composite"] = "flat"
    """The RAPS hybrid action: "flat" (HybridActionDistribution) or "composite"."""
    distribution: Literal["hybrid", "gaussian"] = "hybrid"
    """RAPS only. "hybrid": a categorical over the primitives and a tanh-normal over the args, the
    policy the paper's text describes. "gaussian" (paper preset; flat layout): what the authors'
    code ran, an unbounded diagonal Gaussian over the K scores and A args (a state-independent
    std starting at 1), the env taking the argmax of the clipped scores and clipping the args."""
    reward_scaling: bool = False
    """Divide the rewards by the running std of the discounted return and clip them at +-10
    (training.ReturnScaler), as the authors' code's VecNormalize did; paper preset: True."""
    clip_value: bool = False
    """Clip the value loss (ClipPPOLoss(clip_value=clip_epsilon)), as the authors' code did;
    paper preset: True."""
    from_pixels: bool = False
    """Paper: True; state here, so a 2-core run learns in minutes."""
    image_size: Annotated[int, Domain.image_size] = 64
    """Side of the policy's pixel input; paper: 84."""
    frame_stack: int = 1
    """Paper: 4 stacked frames (TorchRL's CatFrames on "pixels"); pixels only."""
    seed: Annotated[int, Domain.any] = 0
    """Seed of torch and of the envs (for Metaworld it also picks the task configuration)."""
    total_frames: int = 100_000
    """Outer steps to collect (primitive calls for RAPS)."""
    budget_minutes: float | None = None
    """Training wall-clock cap of the whole run in minutes, checked after each batch; None: no
    cap. A total, like total_frames: resumed segments count, so a 14-minute run resumed with
    --budget_minutes 35 trains 21 more minutes."""
    workers: int = 1
    """Envs, one process each (more than 1: a multi-process collector); paper: 12."""
    frames_per_batch: int = 500
    """Outer steps per batch, all workers together; authors' code: 12 envs x 170 steps = 2040."""
    epochs: int = 10
    """Passes over each batch."""
    minibatches: int = 10
    """Minibatches per epoch: the paper's table (the authors' code used 64)."""
    lr: float = 1e-3
    """Adam learning rate; paper: 3e-4. On drawer-open with the authors' primitives (2 workers,
    seed 1) 1e-3 first succeeded at 6,000 calls and held; 3e-4 at 12,000, then flickered."""
    clip_epsilon: Annotated[float, Domain.open_unit] = 0.2
    """PPO's ratio clip."""
    score_args: Literal["chosen", "all"] = "chosen"
    """RAPS only: which args the log-prob and the entropy count. "chosen": the chosen primitive's,
    log pi(k|s) + log pi(a_k|s,k) (H-PPO, MP-DQN); "all": every primitive's args, whether the env
    runs them or not (this package's earlier PPO, kept for comparison)."""
    entropy_primitive: Annotated[float, Domain.non_negative] = 0.01
    """RAPS only: weight of the primitive choice's entropy H(k)."""
    entropy_args: Annotated[float, Domain.non_negative] = 0.01
    """Weight of the args' entropy, sum_k pi(k|s) H(a_k|s,k) with --score_args chosen (raw
    actions and --distribution gaussian: of the whole action's entropy)."""
    critic_coeff: float = 0.5
    """Weight of the critic loss."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip."""
    gae_lambda: Annotated[float, Domain.probability] = 0.95
    """GAE's lambda."""
    gamma: Annotated[float | None, Domain.fraction] = None
    """Discount; None: 1 - 1/H for RAPS (H: make_env's primitive horizon), 0.99 raw."""
    hidden: int = 256
    """Hidden units per layer; authors' code: 512."""
    num_layers: int = 2
    """Hidden layers of the actor and the critic."""
    semantics: str | None = None
    """The primitives' definitions, "paper" or "tuned"; None: the suite's default ("paper" on the
    paper's suites)."""
    drop_primitives: tuple[str, ...] = ()
    """Primitives left out of the suite's library (RAPS only); the paper's ablation without the
    dummy primitive: --drop_primitives go_to_pose."""
    robot: str | None = None
    """Robosuite only: the arm (Panda, Sawyer, IIWA, Kinova3, UR5e, XArm7, Jaco); None: Panda."""
    tolerance: float | None = None
    """Opt-in early exit: a primitive's phase ends once its pose error is below this (m / rad);
    None: the paper's fixed horizons. E.g. --tolerance 0.005 --stall_window 10."""
    stall_window: int | None = None
    """Opt-in early exit: a phase ends once the robot moved less than stall_distance over this
    many low-level steps; None: never."""
    stall_distance: float = 1e-3
    """The distance of the stall_window exit (m)."""
    eval_every: int = 2_000
    """Outer steps between evaluations (each also writes a snapshot)."""
    eval_episodes: int = 10
    """Episodes of the deterministic policy per evaluation; one when the eval env resets to one
    state (Metaworld at a seed): the others would repeat it."""
    video: bool = False
    """Write an annotated GIF of each evaluation's first episode."""
    video_size: Annotated[int, Domain.image_size] = 256
    """Side of the evaluation GIFs in pixels, apart from the policy's input."""
    logger: Logger = "csv"
    """Where scalars go; tensorboard and wandb are optional extras (pip install -e ".[loggers]")."""
    run_dir: str = "runs/ppo"
    """The run's directory: logs, evaluations.csv, config.json, snapshots."""
    resume: bool = False
    """Continue the run in run_dir from its last snapshot."""
    overwrite: bool = False
    """Delete the earlier run in run_dir and start over (a fresh run refuses to mix with one)."""
    progress: bool = True
    """Show a progress bar."""

    def check(self) -> None:
        if self.distribution == "gaussian" and self.layout != "flat":
            raise ValueError(
                "--distribution gaussian is one Gaussian over the flat action vector: it needs "
                "--layout flat"
            )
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
        distribution="gaussian",
        reward_scaling=True,
        clip_value=True,
        lr=3e-4,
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
    def env_maker(from_pixels: bool, video_size: int | None = None):
        def build(worker: int | None = None):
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
                drop_primitives=cfg.drop_primitives,
                **({"robot": cfg.robot} if cfg.robot else {}),
                stall=(cfg.stall_window, cfg.stall_distance) if cfg.stall_window else None,
            )
            if from_pixels and cfg.frame_stack > 1:  # the paper's 4 stacked frames, as channels
                env.append_transform(CatFrames(N=cfg.frame_stack, dim=-3, in_keys=["pixels"]))
            return env

        return build

    train_env = env_maker(cfg.from_pixels)()
    eval_env = env_maker(cfg.from_pixels, cfg.video_size if cfg.video else None)()
    raps = cfg.action_space == "raps"
    library = primitive_transform_of(train_env).library if raps else None
    horizon = episode_horizon(train_env)
    gamma = resolve_gamma(cfg.gamma, train_env, cfg.action_space)
    torchrl_logger.info(f"ppo {cfg.action_space}: episodes of H={horizon} steps, gamma={gamma:.3f}")

    # ---- agent: hybrid (RAPS) or tanh-Gaussian (raw) actor, state-value critic
    # RAPS: pi(k|s) pi(a|s,k); with --score_args chosen only the chosen primitive's args are scored.
    # --distribution gaussian: the authors' code, one unbounded Gaussian over the flat K + A vector
    hybrid = raps and cfg.distribution == "hybrid"
    actor = make_actor(
        train_env,
        library=library,
        from_pixels=cfg.from_pixels,
        hidden=cfg.hidden,
        num_layers=cfg.num_layers,
        gaussian=raps and not hybrid,
        arg_mask=arg_mask(library) if hybrid and cfg.score_args == "chosen" else None,
    )
    critic = make_critic(
        train_env, from_pixels=cfg.from_pixels, hidden=cfg.hidden, num_layers=cfg.num_layers
    )
    advantage = GAE(gamma=gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    # raw, gaussian: stock ClipPPOLoss's entropy bonus; hybrid RAPS: the two entropies with their
    # own weights, below
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.clip_epsilon,
        entropy_bonus=not hybrid,
        entropy_coeff=cfg.entropy_args,
        critic_coeff=cfg.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
        clip_value=cfg.clip_epsilon if cfg.clip_value else None,
    )
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr, eps=1e-5)
    modules = {"loss": loss, "optim": optim}
    reward_scaler = None
    if cfg.reward_scaling:  # its statistics and each worker's running return go into snapshots
        reward_scaler = modules["reward_scaler"] = ReturnScaler(gamma, num_envs=cfg.workers)
    run.track_envs(train_env=train_env, eval_env=eval_env)  # their RNG states go into the snapshots
    if cfg.resume:
        run.resume(modules)  # RNG states restored last

    # one worker: the collector steps train_env itself; several: one env per process, each built
    # by env_maker with its worker index (create_env_kwargs), and their batches stacked (workers, T)
    one_env_per_worker = {
        "cat_results": "stack",
        "create_env_kwargs": [{"worker": worker} for worker in range(cfg.workers)],
    }
    # fork_rng: the collector's policy dry-run draws no number of the run (fresh or resumed)
    with torch.random.fork_rng():
        collector = make_collector(
            (lambda: train_env) if cfg.workers == 1 else env_maker(cfg.from_pixels),
            actor,
            kind="single" if cfg.workers == 1 else "sync",
            num_workers=cfg.workers,
            frames_per_batch=cfg.frames_per_batch,
            total_frames=max(cfg.total_frames - run.counters.frames, cfg.frames_per_batch),
            auto_register_policy_transforms=False,
            **(one_env_per_worker if cfg.workers > 1 else {}),
        )
    minibatch_size = cfg.frames_per_batch // cfg.minibatches

    # ---- loop: collect, advantages, epochs of minibatch updates, evaluate, checkpoint
    schedule = Schedule(
        cfg.total_frames,
        cfg.eval_every,
        cfg.budget_minutes,
        frames=run.counters.frames,
        elapsed=run.counters.wall_clock,  # a resumed run's earlier segments count
    )
    progress = Progress(  # over the budget when one is set (what ends the run), else the frames
        cfg.total_frames,
        cfg.budget_minutes,
        run.counters.frames,
        elapsed=run.counters.wall_clock,
        desc=f"ppo-{cfg.action_space}",  # one loss: the action space says what runs
        disable=not cfg.progress,
    )
    result = None
    # each phase is timed where it runs (run.timer): simulation, updates, evaluation, snapshots
    for batch in run.timer.iterate("simulation", collector):
        run.counters.frames += batch.numel()
        steps = batch["next", "low_level_steps"].sum() if raps else batch.numel()
        run.counters.low_level_steps += int(steps)
        with run.timer("updates"):
            if hybrid and cfg.layout == "composite":  # the stored log-probs, as the loss scores
                rescore_actions(actor, batch)
            if reward_scaler is not None:  # the unscaled one is kept: ("next", "reward_unscaled")
                reward_scaler(batch)
            with torch.no_grad():
                advantage(batch)  # time is the last batch dim: (T,) or (workers, T)
            data = batch.reshape(-1)
            for _ in range(cfg.epochs):
                for index in torch.randperm(data.numel()).split(minibatch_size):
                    minibatch = data[index]
                    losses = loss(minibatch)
                    total = losses["loss_objective"] + losses["loss_critic"]
                    if hybrid:  # H(k) and sum_k pi(k|s) H(a_k|s,k), each with its weight
                        dist = actor.get_dist(minibatch)
                        losses["entropy_primitive"] = dist.primitive_entropy().mean()
                        losses["entropy_args"] = dist.args_entropy().mean()
                        total = total - (
                            cfg.entropy_primitive * losses["entropy_primitive"]
                            + cfg.entropy_args * losses["entropy_args"]
                        )
                    else:
                        total = total + losses["loss_entropy"]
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
        reward = batch["next", "reward"]
        metrics.update(
            {
                "train/reward": batch.get(("next", "reward_unscaled"), reward).mean().item(),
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
                modules=modules,
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    collector.shutdown()
    progress.close()
    # summary.json: the last evaluation (and its primitives), the counters, where the time went
    summary = run.write_summary(**(result.summary() if result else {"success_rate": 0.0}))
    torchrl_logger.info(f"ppo {cfg.action_space} {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
