"""SAC on a RAPS (or raw-action) robot env with stock TorchRL: SACLoss, Collector, replay buffer.

RAPS with ``--loss hybrid`` (the default, what the default job runs) uses the composite layout and
HybridSACLoss: a categorical over the K primitives (expectation taken exactly), tanh-Gaussian
arguments, a discrete and a continuous temperature. ``--loss relaxed`` uses the flat layout (the
paper's continuous relaxation) and stock SACLoss: one tanh-Gaussian over the K primitive scores and
the A arguments; the env's argmax picks the primitive. Raw actions train stock SACLoss.

    python examples/sac/sac.py --suite metaworld --task drawer-open --action_space raps
    python examples/sac/sac.py --preset debug            # a few seconds on the toy robot
    python examples/sac/sac.py --preset debug --loss relaxed
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import torch
from tensordict.nn import TensorDictSequential
from torchrl._utils import logger as torchrl_logger
from torchrl.collectors import Collector
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    ReplayBuffer,
    TensorDictPrioritizedReplayBuffer,
)
from torchrl.envs import CatFrames
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import (
    RAD_CONV,
    RAD_EMBEDDING,
    AuthorsRandomPolicy,
    RADFeatures,
    WarmupPolicy,
    arg_mask,
    make_actor,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
    make_qvalue,
)
from torchrl_raps.objectives import HybridSACLoss
from torchrl_raps.training import Progress, RunLog, Schedule, count_primitives, primitive_usage
from torchrl_raps.training.config import Domain, Logger, RecipeConfig, parse_config, resolve_gamma


# Each field that differs from the paper's SAC table (appendix; RAD for pixels) or from the authors'
# code says so in its docstring; ``--preset paper`` sets all of them to the paper's values.
@dataclass
class SACConfig(RecipeConfig):
    """SAC on a RAPS or raw-action robot env."""

    suite: str = "metaworld"
    """Robot suite: toy, metaworld, kitchen or robosuite."""
    task: str = "drawer-open"
    """A task of the suite (e.g. drawer-open on Metaworld)."""
    action_space: Literal["raps", "raw"] = "raps"
    """RAPS primitives, or the suite's raw end-effector actions."""
    loss: Literal["hybrid", "relaxed"] = "hybrid"
    """RAPS only. "hybrid": HybridSACLoss on the composite layout (exact over the K primitives, two
    temperatures; what the default job runs). "relaxed": stock SACLoss on the flat layout (the
    paper's continuous relaxation). Raw actions have no primitives to choose: they train stock
    SACLoss whatever this says."""
    from_pixels: bool = False
    """Paper: True (64x64 pixels); state here, so a CPU run learns in minutes."""
    frame_stack: int = 1
    """Paper: 4 stacked frames (TorchRL's CatFrames on "pixels"); pixels only."""
    encoder: Literal["conv", "rad"] = "conv"
    """Pixels only. "conv": a DreamerV2 conv net in each network. "rad" (paper preset): the
    authors' RAD encoder (4 3x3 convs of 32, a 50-d LayerNorm + tanh head), one for the twin
    critics and trained by their loss alone; the actor reads its convs detached, under a head of
    its own; its target copy follows at --encoder_tau (modules.RADFeatures)."""
    encoder_tau: Annotated[float, Domain.fraction] = 0.05
    """--encoder rad: Polyak weight of the encoder's target, at each target update (authors':
    0.05; the critics' heads use --tau)."""
    seed: Annotated[int, Domain.any] = 0
    """Seed of torch and of the envs (for Metaworld it also picks the task configuration)."""
    total_frames: int = 20_000
    """Outer steps to collect (primitive calls for RAPS)."""
    budget_minutes: float | None = None
    """Training wall-clock cap of the whole run in minutes, checked after each batch; None: no
    cap. A total, like total_frames: resumed segments count, so a 14-minute run resumed with
    --budget_minutes 35 trains 21 more minutes."""
    frames_per_batch: int = 10
    """Outer steps collected between two rounds of updates."""
    init_random_frames: Annotated[int, Domain.non_negative] = 500
    """Random-action warm-up steps; paper: 2500; 500 here: a 15-minute CPU budget."""
    warmup: Literal["uniform", "authors"] = "uniform"
    """RAPS only: how the warm-up draws its actions. "uniform": a uniformly random primitive and
    uniform args (the action spec's). "authors" (paper preset): the authors' action space sampled
    (modules.authors_random_action); the same on Metaworld and Robosuite, skewed on the Kitchen
    (28.6% angled_forward_grasp ... 0.9% x_twist, 28.6% of the args at their bounds)."""
    updates_per_batch: int = 10
    """Gradient steps after each batch; the raps preset: 20 (two per primitive call)."""
    batch_size: int = 256
    """Transitions per gradient step; paper: 512. 256 here: an update costs about half, so a
    14-minute CPU run makes ~1.7x the updates and primitive calls; on drawer-open, seeds 0 and 1
    solved at 1,260 and 1,510 updates and held to 3,000+, where 512 had not solved seed 0 by
    1,760 updates and lost seed 1 (solved at 760, 0.00 from 1,510). Over 5 seeds 3 held
    (README, "Quick start")."""
    buffer_size: int = 100_000
    """Replay buffer capacity, in transitions; paper: 1e6. A transition holds its observation
    twice (s and s'): ~0.7 KB from state on Metaworld (1e5: ~70 MB), ~98 KB from 4 stacked
    3x64x64 uint8 frames, so the paper's 1e6 pixel transitions take ~98 GB (--buffer_on_disk)."""
    buffer_on_disk: bool = False
    """Keep the replay buffer in memory-mapped files under run_dir/buffer (TorchRL's
    LazyMemmapStorage) instead of RAM; paper preset: True (its ~98 GB of pixels)."""
    prioritized: bool = False
    """Prioritized replay (TorchRL's TensorDictPrioritizedReplayBuffer, priorities the critics'
    TD error, importance weights in the losses); not in the paper."""
    priority_alpha: Annotated[float, Domain.fraction] = 0.6
    """Prioritized replay: how much the TD error skews sampling (0: uniform)."""
    priority_beta: Annotated[float, Domain.fraction] = 0.4
    """Prioritized replay: how much the importance weights correct for it (1: fully)."""
    lr: float = 2e-4
    """Adam learning rate of the actor and the critics."""
    alpha_lr: float | None = None
    """Learning rate of the temperature; paper: 1e-4; None: lr (one Adam over actor, critics and
    temperature)."""
    alpha_beta: Annotated[float, Domain.fraction] = 0.9
    """Adam's beta1 for the temperatures (the actor's and critics' stay 0.9); RAD: 0.5."""
    tau: Annotated[float, Domain.fraction] = 0.01
    """Polyak weight of the target-network update."""
    target_update_period: int = 1
    """Updates between two target-network updates; paper: 2."""
    actor_update_period: int = 1
    """Updates between two actor and temperature updates (the critics learn at every one); RAD,
    paper preset: 2."""
    gamma: Annotated[float | None, Domain.fraction] = None
    """Discount; None: 1 - 1/H for RAPS (H primitive calls per episode: 0.8), 0.99 raw."""
    args_entropy: Literal["chosen", "all"] = "all"
    """Hybrid loss only: whose args a primitive's continuous log-prob sums over. "all": every
    arg, the same for every primitive, as in the authors' relaxed Gaussian over all dims, so the
    entropy bonus does not favour primitives by their arg counts. "chosen": the primitive's own
    (the earlier default: while the args' entropy is positive, early on, its bonus grows with a
    primitive's arg count, and once negative it shrinks with it)."""
    alpha_init: float = 0.01
    """Initial temperature; authors' code: 0.1, which kept the sparse-reward policy near uniform
    here (entropy ~17 after 2.5k updates)."""
    grad_clip: float = 10.0
    """Gradient-norm clip; not in the paper (no clipping there)."""
    hidden: int = 128
    """Hidden units per layer; authors' code: 1024. 128 here: a hybrid update costs ~2x less than
    at 256 (29 against 61 ms at batch 256, one CPU thread, benchmarks/update_cost.py), so the raps
    preset affords two updates per primitive call. On drawer-open, 128 units and two updates a
    call first succeeded after 1,500 and 2,500 calls (seeds 0, 1) where 256 units and one update
    a call took 3,750 and 3,250, and 128 units with one update 4,500 and 5,500."""
    activation: Literal["relu", "elu"] = "relu"
    """The actor's and critics' hidden activation: relu as in the authors' code (RAD), and
    cheaper: an ELU's exp over every primitive's critic rows was ~25% of a hybrid update."""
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
    eval_every: int = 500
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
    run_dir: str = "runs/sac"
    """The run's directory: logs, evaluations.csv, config.json, snapshots."""
    resume: bool = False
    """Continue the run in run_dir from its last snapshot."""
    overwrite: bool = False
    """Delete the earlier run in run_dir and start over (a fresh run refuses to mix with one)."""
    save_buffer: bool = True
    """Put the replay buffer into the snapshots (a resumed run then continues exactly); paper
    preset: False (each snapshot would copy its ~98 GB)."""
    progress: bool = True
    """Show a progress bar."""
    progress_position: Annotated[int, Domain.non_negative] = 0
    """The progress bar's line, for runs side by side."""

    def check(self) -> None:
        if self.encoder == "rad" and not self.from_pixels:
            raise ValueError("--encoder rad encodes pixels: it needs --from_pixels true")
        for name in ("target_update_period", "actor_update_period"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(self, name)}")


def run_label(cfg: SACConfig) -> str:
    """What the progress bar calls the run: the action space, and the loss where there is a choice.

    Examples:
        >>> run_label(SACConfig(suite="toy", task="reach")), run_label(SACConfig(suite="toy",
        ...     task="reach", action_space="raw"))
        ('sac-raps-hybrid', 'sac-raw')
    """
    return f"sac-raps-{cfg.loss}" if cfg.action_space == "raps" else "sac-raw"


PRESETS = {  # --preset NAME
    # the default job's two runs (examples/default_job.py): same budget, same network and losses
    "raps": dict(
        action_space="raps",
        frames_per_batch=10,
        updates_per_batch=20,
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
        batch_size=512,
        alpha_lr=1e-4,
        alpha_beta=0.5,
        target_update_period=2,
        actor_update_period=2,
        encoder="rad",
        buffer_size=1_000_000,
        buffer_on_disk=True,
        save_buffer=False,
        alpha_init=0.1,
        hidden=1024,
        grad_clip=1e6,
        warmup="authors",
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


def build_env(cfg: SACConfig, video_size: int | None = None):
    """The run's env, as the config says: make_env (robot env + PrimitiveTransform + render + step
    limit), plus the paper's stacked frames from pixels. ``examples/transfer.py`` builds its
    other arms' envs with it (``dataclasses.replace(cfg, robot=..., seed=...)``)."""
    hybrid = cfg.action_space == "raps" and cfg.loss == "hybrid"
    env = make_env(
        cfg.suite,
        cfg.task,
        action_space=cfg.action_space,
        from_pixels=cfg.from_pixels,
        seed=cfg.seed,
        video_size=video_size,
        layout="composite" if hybrid else "flat",  # hybrid: {"primitive": one-hot, "args"}
        semantics=cfg.semantics if cfg.action_space == "raps" else None,
        drop_primitives=cfg.drop_primitives,
        **({"robot": cfg.robot} if cfg.robot else {}),
        tolerance=cfg.tolerance,
        stall=(cfg.stall_window, cfg.stall_distance) if cfg.stall_window else None,
    )
    if cfg.from_pixels and cfg.frame_stack > 1:  # the paper's 4 stacked frames, as channels
        env.append_transform(CatFrames(N=cfg.frame_stack, dim=-3, in_keys=["pixels"]))
    return env


def make_agent(cfg: SACConfig, env) -> tuple:
    """The actor, the SAC loss (with its twin critics) and RAD's shared encoder (or None), built
    from ``env``'s specs as ``cfg`` says: ``(actor, loss, alpha_losses, rad, acting)``, ``acting``
    being the policy that acts from the env's output (RAD: conv features first, then the actor).
    ``examples/transfer.py`` rebuilds a trained agent with it."""
    raps = cfg.action_space == "raps"
    hybrid = raps and cfg.loss == "hybrid"
    library = primitive_transform_of(env).library if raps else None
    activation = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU}[cfg.activation]
    actor_net = critic_net = dict(
        from_pixels=cfg.from_pixels, hidden=cfg.hidden, activation=activation
    )
    rad = None
    if cfg.from_pixels and cfg.encoder == "rad":  # one encoder, run on the batch before the loss
        channels, _, size = env.observation_spec["pixels"].shape[-3:]
        rad = RADFeatures(channels, size)
        layers = dict(hidden=cfg.hidden, activation=activation)
        actor_net = dict(in_keys=[RAD_CONV], encoder=rad.actor_encoder(), **layers)
        critic_net = dict(in_keys=[RAD_EMBEDDING], encoder=rad.critic_encoder(), **layers)
    # ---- agent: an actor, twin Q networks and their SAC loss
    if hybrid:
        # pi(k|s) pi(args|s,k): categorical + tanh-Gaussian args; Q(s, k, k's args); 2 temperatures
        actor = make_hybrid_sac_actor(env, **actor_net)
        qvalue = make_hybrid_qvalue(env, library=library, **critic_net)
        loss = HybridSACLoss(
            actor,
            qvalue,
            arg_mask=arg_mask(library),
            alpha_init_discrete=cfg.alpha_init,
            alpha_init_continuous=cfg.alpha_init,
            args_entropy=cfg.args_entropy,
        )
        alpha_losses = ["loss_alpha_discrete", "loss_alpha_continuous"]
    else:
        # a tanh-Gaussian actor over the (flat) action: the paper's continuous relaxation for RAPS
        actor = make_actor(env, relaxed=True, **actor_net)
        qvalue = make_qvalue(env, **critic_net)
        loss = SACLoss(
            actor,
            qvalue,
            num_qvalue_nets=2,
            target_entropy=-float(env.action_spec.shape[-1]),
            alpha_init=cfg.alpha_init,
        )
        alpha_losses = ["loss_alpha"]
    # RAD: the actor acts on the encoder's conv features of the pixels
    acting = actor if rad is None else TensorDictSequential(rad.policy_features(), actor)
    return actor, loss, alpha_losses, rad, acting


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_config(SACConfig, argv, PRESETS)  # every field checked when it is built
    raps = cfg.action_space == "raps"
    hybrid = raps and cfg.loss == "hybrid"
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    run = RunLog(cfg.run_dir, logger=cfg.logger, config=asdict(cfg))

    # ---- envs: the whole stack is make_env (robot env + PrimitiveTransform + render + step limit)
    train_env = build_env(cfg)
    eval_env = build_env(cfg, cfg.video_size if cfg.video else None)
    # the paper: 1 - 1/H for RAPS, H the primitive calls per episode (5 -> 0.8); 0.99 for raw
    gamma = resolve_gamma(cfg.gamma, train_env, cfg.action_space)

    library = primitive_transform_of(train_env).library if raps else None
    actor, loss, alpha_losses, rad, acting = make_agent(cfg, train_env)
    loss.make_value_estimator(gamma=gamma)
    target_update = SoftUpdate(loss, tau=cfg.tau)
    temperatures = [p for name, p in loss.named_parameters() if "log_alpha" in name]
    others = [p for name, p in loss.named_parameters() if "log_alpha" not in name]
    if rad is not None:  # the encoder learns with the critics (its target is not a parameter)
        others += list(rad.encoder.parameters())
    temperature_group = {"lr": cfg.alpha_lr or cfg.lr, "betas": (cfg.alpha_beta, 0.999)}
    optim = torch.optim.Adam(
        [{"params": others}, {"params": temperatures, **temperature_group}], lr=cfg.lr
    )
    learned = {"loss": loss, "optim": optim} | ({} if rad is None else {"rad": rad})

    if cfg.buffer_on_disk:
        storage = LazyMemmapStorage(cfg.buffer_size, scratch_dir=f"{cfg.run_dir}/buffer")
    else:
        storage = LazyTensorStorage(cfg.buffer_size)
    if cfg.prioritized:  # the losses write the TD error to "td_error" and read "priority_weight"
        replay = TensorDictPrioritizedReplayBuffer(
            alpha=cfg.priority_alpha,
            beta=cfg.priority_beta,
            priority_key=loss.tensor_keys.priority,
            storage=storage,
            batch_size=cfg.batch_size,
        )
    else:
        replay = ReplayBuffer(storage=storage, batch_size=cfg.batch_size)
    run.track_envs(train_env=train_env, eval_env=eval_env)  # their RNG states go into the snapshots
    if cfg.resume:
        run.resume(learned, replay)  # RNG states restored last
    remaining = cfg.total_frames - run.counters.frames
    warmup_left = max(cfg.init_random_frames - run.counters.frames, 0)  # what is left of it
    policy, random_frames = acting, warmup_left
    if raps and cfg.warmup == "authors":  # the collector's warm-up draws from the action spec
        layout = "composite" if hybrid else "flat"
        policy = WarmupPolicy(acting, AuthorsRandomPolicy(library, layout=layout), frames=0)
        random_frames = 0
    # fork_rng: the collector's policy dry-run draws no number of the run (fresh or resumed)
    with torch.random.fork_rng():
        collector = Collector(
            train_env,
            policy,
            frames_per_batch=cfg.frames_per_batch,
            total_frames=max(remaining, cfg.frames_per_batch),
            init_random_frames=random_frames,
            auto_register_policy_transforms=False,  # a feed-forward policy: no InitTracker needed
        )
    if policy is not actor:
        policy.remaining = warmup_left

    # ---- loop: collect, store, update, evaluate, checkpoint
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
        desc=run_label(cfg),
        disable=not cfg.progress,
        position=cfg.progress_position,
    )
    horizon = episode_horizon(eval_env)
    result = None
    # each phase is timed where it runs (run.timer): simulation, updates, evaluation, snapshots
    trained = list(loss.parameters()) + ([] if rad is None else list(rad.encoder.parameters()))
    for batch in run.timer.iterate("simulation", collector):
        batch = batch.reshape(-1)
        if rad is not None:  # the acting conv features are recomputed from the pixels
            batch = batch.exclude(RAD_CONV)
        replay.extend(batch)
        run.counters.frames += batch.numel()
        run.counters.low_level_steps += (
            int(batch["next", "low_level_steps"].sum()) if raps else batch.numel()
        )
        if run.counters.frames >= cfg.init_random_frames:
            with run.timer("updates"):
                for _ in range(cfg.updates_per_batch):
                    sample = replay.sample().clone()
                    if rad is not None:  # the critics' and the actor's inputs, at s and s'
                        sample = rad(sample)
                    losses = loss(sample)
                    if cfg.prioritized:
                        replay.update_tensordict_priority(sample)
                    total = losses["loss_qvalue"]  # the critics learn at every update
                    if run.counters.updates % cfg.actor_update_period == 0:
                        # RAD: the actor's and temperatures' losses on the embedding detached, so
                        # that only the critics' loss trains the encoder
                        acted = losses if rad is None else loss(rad.detached(sample))
                        total = acted["loss_actor"] + total + sum(acted[k] for k in alpha_losses)
                    optim.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(trained, cfg.grad_clip)
                    optim.step()
                    run.counters.updates += 1
                    if run.counters.updates % cfg.target_update_period == 0:
                        target_update.step()
                        if rad is not None:
                            rad.update_target(cfg.encoder_tau)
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
                acting,
                episodes=cfg.eval_episodes,
                max_steps=horizon,
                record_frames=cfg.video,
                modules=learned,
                replay_buffer=replay if cfg.save_buffer else None,
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    collector.shutdown()
    progress.close()
    # summary.json: the last evaluation (and its primitives), the counters, where the time went
    summary = run.write_summary(**(result.summary() if result else {"success_rate": 0.0}))
    torchrl_logger.info(f"{run_label(cfg)} {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
