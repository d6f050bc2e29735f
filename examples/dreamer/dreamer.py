"""Dreamer-RAPS (and the raw-action Dreamer baseline) from 64x64 pixels, or from state.

World model: RSSM with a layer-normed GRU, pixel decoder, reward head and a continuation head
trained on gamma * (1 - terminal), KL balancing 0.8, free nats 1 (``DreamerRAPSModelLoss``).
RAPS actor: the hybrid distribution (categorical over K primitives + tanh-normal over their A
arguments) trained by REINFORCE in imagination, horizon = primitive horizon, weighted by the
cumulative predicted continuation (``DreamerRAPSActorLoss``); value regressed on lambda-returns
with a target network copied every 100 updates (``DreamerRAPSValueLoss``). Raw actions: a
tanh-normal actor trained by backprop through the dynamics (``--raw_gradient reinforce`` to
compare). Batches are whole primitive episodes (RAPS) or sequences of ``batch_length`` (raw).

    python examples/dreamer/dreamer.py --suite metaworld --task drawer-open --action_space raps
    python examples/dreamer/dreamer.py --preset paper        # the paper's batch (GPU-sized)
    python examples/dreamer/dreamer.py --preset debug        # seconds on the toy robot
    python examples/dreamer/dreamer.py --preset cpu          # from state, sized for 2 CPU cores
    python examples/dreamer/dreamer.py --preset cpu --explore plan2explore --explore_frames 2500

``--explore plan2explore`` explores reward-free first (the paper's Plan2Explore with primitives):
a one-step ensemble's disagreement is the reward of an exploration actor in imagination, until
``explore_frames``; then the task actor fine-tunes from the explored world model and buffer.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import asdict, dataclass
from typing import Annotated, Literal

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl._utils import logger as torchrl_logger
from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import exploration_type

from torchrl_raps.envs import episode_horizon, make_env, primitive_transform_of
from torchrl_raps.modules import (
    DreamerRAPSWorldModel,
    OneStepEnsemble,
    arg_mask,
    authors_random_action,
    explore_hybrid,
    make_latent_actor,
    make_latent_value,
)
from torchrl_raps.objectives import (
    DreamerRAPSActorLoss,
    DreamerRAPSModelLoss,
    DreamerRAPSValueLoss,
    Plan2ExploreLoss,
)
from torchrl_raps.training import Progress, RunLog, Schedule, count_primitives, primitive_usage
from torchrl_raps.training.config import Domain, Logger, RecipeConfig, parse_config, resolve_gamma


# Dreamer recipe configuration: the paper's Dreamer-RAPS settings (appendix, Dreamer table and
# "Dreamer" paragraph), except the batch and buffer, which default to CPU-sized values (see below).
@dataclass
class DreamerConfig(RecipeConfig):
    """Dreamer on a RAPS or raw-action robot env, from 64x64 pixels (or from state)."""

    suite: str = "metaworld"
    """Robot suite: toy, metaworld, kitchen or robosuite."""
    task: str = "drawer-open"
    """A task of the suite (e.g. drawer-open on Metaworld)."""
    action_space: Literal["raps", "raw"] = "raps"
    """RAPS primitives, or the suite's raw end-effector actions."""
    from_pixels: bool = True
    """Paper: True (64x64 pixels, conv encoder and decoder). False (cpu preset): the env's state
    vector through an MLP encoder and decoder, what 2 CPU cores can train in minutes."""
    seed: Annotated[int, Domain.any] = 0
    """Seed of torch and of the envs (for Metaworld it also picks the task configuration)."""
    device: str | None = None
    """Learner device; None: cuda when available, else cpu (the envs stay on cpu)."""
    total_frames: int = 25_000
    """Outer steps to collect (primitive calls for RAPS)."""
    budget_minutes: float | None = None
    """Training wall-clock cap of the whole run in minutes, checked after each iteration; None: no
    cap. A total, like total_frames: resumed segments count, so a 14-minute run resumed with
    --budget_minutes 35 trains 21 more minutes."""
    semantics: str | None = None
    """The primitives' definitions, "paper" or "tuned"; None: the suite's default ("paper" on the
    paper's suites)."""
    drop_primitives: tuple[str, ...] = ()
    """Primitives left out of the suite's library (RAPS only); the paper's ablation without the
    dummy primitive: --drop_primitives go_to_pose."""
    robot: str | None = None
    """Robosuite only: the arm (Panda, Sawyer, IIWA, Kinova3, UR5e, XArm7, Jaco); None: Panda."""
    horizon: int | None = None
    """Outer steps per episode; None: make_env's (RAPS 5, multitask 15; raw 300-500)."""
    # Batches. RAPS: whole episodes, about 2500 / H of them (500 for H=5): a GPU-sized batch, so
    # the default here is a CPU-sized 50.
    batch_episodes: int | None = 50
    """RAPS episodes per batch; None (or --preset paper): the paper's 2500 // H (raw: 50 sequences
    of batch_length)."""
    batch_length: int = 50
    """Raw actions only: sequence length (RAPS sequences are whole episodes)."""
    buffer_size: int = 20_000
    """Replay capacity in transitions (two 64x64 frames each, ~25 kB); paper: 1M."""
    prefill_frames: Annotated[int, Domain.non_negative] = 2_500
    """Random-action outer steps before learning."""
    prefill: Literal["uniform", "authors"] = "uniform"
    """RAPS only: how the prefill draws its actions. "uniform": a uniformly random primitive
    (signed one-hot) and uniform args. "authors" (paper preset): the authors' action space
    sampled (modules.authors_random_action); the same choice on Metaworld and Robosuite, skewed on
    the Kitchen (28.6% angled_forward_grasp ... 0.9% x_twist, 28.6% of the args at their bounds)."""
    pretrain_updates: Annotated[int, Domain.non_negative] = 100
    """World-model and behaviour updates on the prefilled buffer, before the first iteration."""
    # Replay ratio: 5 updates per 5-call episode is 1 update per primitive call; the authors' code
    # ran 20 updates per 60 calls (10 per 30 on Kitchen), 1/3 per call (--preset paper: 12 episodes
    # and 20 updates per iteration).
    collect_episodes: int = 1
    """Episodes collected per iteration; the authors: 10 exploration envs (Kitchen 5)."""
    updates_per_iteration: int = 5
    """Updates of the world model, actor and value per iteration."""
    lr_model: float = 3e-4
    """World-model learning rate (paper)."""
    lr_actor: float = 8e-5
    """Actor learning rate (paper)."""
    lr_value: float = 8e-5
    """Value learning rate (paper)."""
    adam_eps: float = 1e-5
    """Adam's epsilon (paper)."""
    grad_clip: float = 100.0
    """Gradient-norm clip (paper)."""
    imagination_horizon: int | None = None
    """Imagined steps per start state; None: the episode horizon for RAPS (5 / 15), 15 raw."""
    gamma: Annotated[float | None, Domain.fraction] = None
    """Discount; None: 1 - 1/H for RAPS, 0.99 raw."""
    lmbda: Annotated[float, Domain.probability] = 0.95
    """Lambda of the value targets' lambda-returns."""
    entropy_coeff: Annotated[float, Domain.non_negative] = 1e-4
    """Weight of the actor's entropy bonus."""
    target_update_period: int = 100
    """Updates between two copies of the value into its target network."""
    kl_balance: Annotated[float, Domain.probability] = 0.8
    """The alpha of KL balancing (DreamerV2): the weight of the KL term that trains the prior."""
    free_nats: Annotated[float, Domain.non_negative] = 1.0
    """KL below this many nats is not penalised."""
    reward_scale: float = 2.0
    """Weight of the reward head's loss."""
    continuation_scale: Annotated[float, Domain.non_negative] = 10.0
    """Weight of the continuation head's loss."""
    raw_gradient: Literal["dynamics", "reinforce"] = "dynamics"
    """Raw baseline's actor gradient: "dynamics" (DreamerV2's default for continuous actions, what
    the paper's raw Dreamer used) or "reinforce"; RAPS always uses REINFORCE over the hybrid
    action."""
    stoch: int = 50
    """Stochastic latent size (paper)."""
    deter: int = 200
    """Deterministic latent size (paper)."""
    rssm_hidden: int = 200
    """Hidden units of the RSSM (paper)."""
    hidden: int = 400
    """Hidden units of the heads, actor and value (paper)."""
    conv_channels: int = 32
    """Channel multiplier of the pixel encoder and decoder (paper)."""
    actor_layers: int = 4
    """Hidden layers of the actor."""
    arg_std: float | None = None
    """Pre-tanh std of the actor's args (raw: of its action) held constant, with no gradient;
    paper: 0.1 (the authors' configs set init_std=0, which makes softplus(s - inf) + 0.1 a
    constant 0.1); None: learned, softplus(s) + 0.1, about 0.79 at init."""
    score_args: Literal["chosen", "all"] = "all"
    """RAPS only: which args the actor's REINFORCE log-prob and entropy count. "all" (paper):
    every primitive's args, whether the env runs them or not, as the authors' Dreamer did;
    "chosen": the chosen primitive's, log pi(k|s) + log pi(a_k|s,k), as PPO scores them here."""
    value_layers: int = 3
    """Hidden layers of the value."""
    explore: Literal["none", "plan2explore"] = "none"
    """Reward-free exploration before the task (the paper's Plan2Explore with primitives, Sekar
    et al. 2020): for explore_frames outer steps no loss reads the task reward; the world model
    trains without its reward head, a one-step ensemble predicts the next latent, and an
    exploration actor (and value) maximise the ensemble's disagreement in imagination and
    collect the data. Then the task actor fine-tunes, from the explored world model and buffer,
    after pretrain_updates task updates. "none": the task from the start."""
    explore_frames: int = 2_500
    """Outer steps of the reward-free phase (random prefill included), with --explore
    plan2explore."""
    ensemble_members: int = 10
    """Members of Plan2Explore's one-step ensemble (authors: 10)."""
    ensemble_inputs: Literal["deter", "feat"] = "deter"
    """What the members read with the action: the deterministic state (the authors' Kitchen
    Plan2Explore with primitives, ``prior_to_next_post``) or the features, stochastic state
    included (their variant's default, ``post_to_next_post``)."""
    ensemble_layers: int = 4
    """Hidden layers of each member, --hidden wide (authors: 4 x 400)."""
    lr_ensemble: float = 3e-4
    """The ensemble's learning rate (authors: the world model's, 3e-4)."""
    explore_reward_scale: float = 1.0
    """The disagreement's weight as the exploration actor's reward (authors'
    exploration_intrinsic_reward_scale: 1)."""
    explore_entropy_coeff: Annotated[float | None, Domain.non_negative] = None
    """The exploration actor's entropy bonus; None: entropy_coeff. The disagreement moves as the
    ensemble learns, and with the task's 1e-4 the toy lift's exploration actor collapsed onto one
    primitive (push 72%, or angled_forward_grasp 50%) within 1,000 calls."""
    lr_explore_actor: Annotated[float | None, Domain.positive] = None
    """The exploration actor's learning rate; None: lr_actor."""
    explore_prob: Annotated[float, Domain.probability] = 0.3
    """RAPS exploration: a random primitive with this probability."""
    explore_noise: Annotated[float, Domain.non_negative] = 0.3
    """Exploration noise: N(0, noise) on the RAPS arguments or on the raw action."""
    eval_every: int | None = 1_000
    """Outer steps between evaluations (each also writes a snapshot); None: every 50 training
    episodes (RAPS 250 primitive calls, raw 25,000 steps on Metaworld), so that raw runs do not
    spend their budget evaluating 500-step episodes every half episode."""
    eval_episodes: int = 5
    """Episodes of the deterministic policy per evaluation; one when the eval env resets to one
    state (Metaworld at a seed): the others would repeat it."""
    video: bool = False
    """Write an annotated GIF of each evaluation's first episode."""
    video_size: Annotated[int, Domain.image_size] = 256
    """Side of the evaluation GIFs in pixels, apart from the policy's input."""
    logger: Logger = "csv"
    """Where scalars go; tensorboard and wandb are optional extras (pip install -e ".[loggers]")."""
    run_dir: str = "runs/dreamer"
    """The run's directory: logs, evaluations.csv, config.json, snapshots."""
    resume: bool = False
    """Continue the run in run_dir from its last snapshot."""
    overwrite: bool = False
    """Delete the earlier run in run_dir and start over (a fresh run refuses to mix with one)."""
    save_buffer: bool = True
    """Put the replay buffer into the snapshots (a resumed run then continues exactly)."""
    progress: bool = True
    """Show a progress bar."""

    def check(self) -> None:
        if self.ensemble_members < 2:  # one member has no disagreement
            raise ValueError(
                f"ensemble_members must be >= 2 (a disagreement), got {self.ensemble_members}"
            )
        if self.explore == "plan2explore" and self.explore_frames <= self.prefill_frames:
            # the random prefill would fill the whole reward-free phase: no call of the
            # exploration actor, and the "explored" model would be a random prefill's
            raise ValueError(
                f"explore_frames ({self.explore_frames}) must exceed prefill_frames "
                f"({self.prefill_frames}): the reward-free phase includes the random prefill, "
                "so the exploration actor would collect no call"
            )


PRESETS = {
    "debug": dict(
        suite="toy",
        task="reach",
        total_frames=20,
        horizon=None,
        batch_episodes=4,
        batch_length=8,
        buffer_size=2_000,
        prefill_frames=10,
        pretrain_updates=2,
        collect_episodes=1,
        updates_per_iteration=2,
        stoch=4,
        deter=16,
        rssm_hidden=16,
        hidden=16,
        conv_channels=4,
        actor_layers=2,
        value_layers=2,
        imagination_horizon=None,
        eval_every=10,
        eval_episodes=1,
        progress=False,
    ),
    # From state on 2 CPU cores (issue 19): each value differs from the paper's Dreamer table,
    # which trains from 64x64 pixels with a 50/200/200 RSSM, 400-unit heads and 500-episode
    # batches on a GPU. It solves drawer-close (--task drawer-close) in minutes; on drawer-open
    # its training episodes succeeded 3-5% of the time and no evaluation did in the trials.
    "cpu": dict(
        from_pixels=False,  # paper: pixels; here the 39-D state, MLP encoder and decoder
        stoch=16,  # paper: 50
        deter=64,  # paper: 200
        rssm_hidden=64,  # paper: 200
        hidden=128,  # paper: 400 (heads, actor, value)
        batch_episodes=16,  # paper: 2500 // H = 500 episodes (also the imagination's starts)
        buffer_size=100_000,  # paper: 1M; a state transition is under 1 kB
        prefill_frames=500,  # paper: 2500 (100 random episodes here)
        eval_every=None,  # every 50 episodes, RAPS and raw alike
        score_args="chosen",  # paper: "all" (the REINFORCE log-prob of every primitive's args)
    ),
    "paper": dict(
        batch_episodes=None,
        buffer_size=1_000_000,
        collect_episodes=12,
        updates_per_iteration=20,
        arg_std=0.1,
        prefill="authors",
    ),
}


EVAL_EVERY_EPISODES = 50  # eval_every=None: evaluate every this many training episodes


def replay_keys(observation: str) -> list:
    """What the replay buffer keeps of a transition (the rest is not learned from)."""
    return [
        observation,
        "action",
        "episode",
        ("next", observation),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
    ]


def run_sizes(cfg: DreamerConfig, env) -> tuple:
    """What the config and the env make of a run: ``(library or None, episode horizon, gamma,
    imagination horizon, sequence length, sequences per batch)``."""
    raps = cfg.action_space == "raps"
    library = primitive_transform_of(env).library if raps else None
    horizon = episode_horizon(env)
    gamma = resolve_gamma(cfg.gamma, env, cfg.action_space)
    imagination = cfg.imagination_horizon or (horizon if raps else 15)
    # RAPS: one sequence = one whole episode, ~2500 / H of them; raw: sequences of batch_length.
    seq_len = horizon if raps else min(cfg.batch_length, horizon)
    batch_seqs = cfg.batch_episodes or max(1, 2500 // seq_len)
    return library, horizon, gamma, imagination, seq_len, batch_seqs


def make_replay(capacity: int, seq_len: int, sequences: int) -> ReplayBuffer:
    """A buffer of transitions that samples ``sequences`` whole slices of ``seq_len`` steps of one
    episode each (the ``"episode"`` entry: one id per collected episode)."""
    return ReplayBuffer(
        storage=LazyTensorStorage(capacity),
        # cache_values: the episode boundaries are found once per extend, not once per sample (a
        # scan of the whole storage, ~10% of a cpu-preset update); extend clears the cache
        sampler=SliceSampler(
            slice_len=seq_len, traj_key="episode", strict_length=True, cache_values=True
        ),
        batch_size=sequences * seq_len,
    )


class LatentPolicy:
    """Acts from the observation (pixels or state): filters the RSSM posterior along the
    episode, then samples the actor.

    The latent restarts (zero state, zero previous action, as in the model loss) whenever the
    env's ``step_count`` is 0. Exploration noise is added only in ``RANDOM`` exploration mode
    (collection); :func:`~torchrl_raps.training.evaluate` sets ``DETERMINISTIC`` (the mode).
    """

    def __init__(
        self, world_model, actor, num_primitives: int | None, cfg: DreamerConfig, explore: bool
    ) -> None:
        self.world_model, self.actor, self.num_primitives = world_model, actor, num_primitives
        self.cfg, self.explore = cfg, explore
        self.device = next(world_model.parameters()).device
        self.latent = None

    @torch.no_grad()
    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        wm = self.world_model
        if self.latent is None or int(td["step_count"].reshape(-1)[0]) == 0:
            self.latent = (
                *wm.rssm.initial(1, device=self.device),
                torch.zeros(1, wm.action_dim, device=self.device),
            )
        state, belief, previous = self.latent
        observation = td["pixels" if wm.from_pixels else "observation"]
        embedding = wm.encode(observation.unsqueeze(0).to(self.device))
        state, belief = wm.rssm.obs_step(state, belief, previous, embedding)
        action = self.actor(TensorDict(state=state, belief=belief, batch_size=[1]))["action"]
        if self.explore and exploration_type() == ExplorationType.RANDOM:
            if self.num_primitives is not None:
                action = explore_hybrid(
                    action,
                    self.num_primitives,
                    random_prob=self.cfg.explore_prob,
                    noise=self.cfg.explore_noise,
                )
            else:
                action = (action + self.cfg.explore_noise * torch.randn_like(action)).clamp(-1, 1)
        self.latent = (state, belief, action)
        return td.set("action", action.squeeze(0).to(td.device or "cpu"))


class PhaseEnd:
    """The counters when the reward-free phase ended (``None`` before): in the snapshots, so a
    resumed run's summary still says where its task phase began."""

    def __init__(self) -> None:
        self.counters: dict | None = None

    def state_dict(self) -> dict:
        return {"counters": self.counters}

    def load_state_dict(self, state: dict) -> None:
        self.counters = state["counters"]


def make_behaviour(
    cfg: DreamerConfig,
    world_model: DreamerRAPSWorldModel,
    num_primitives: int | None,
    gamma: float,
    imagination: int,
    device: torch.device,
    arg_mask: torch.Tensor | None = None,
    reward_fn=None,
    entropy_coeff: float | None = None,
    lr_actor: float | None = None,
):
    """An actor and a value trained in the world model's imagination: ``(actor, actor_loss,
    value_loss, optim_actor, optim_value)``. ``reward_fn``: the imagined reward in place of the
    reward head's (Plan2Explore's disagreement, for the exploration actor); ``entropy_coeff`` and
    ``lr_actor``: the actor's own, in place of the config's (None: the config's)."""
    raps = cfg.action_space == "raps"
    actor = make_latent_actor(
        world_model,
        num_primitives=num_primitives,
        hidden=cfg.hidden,
        num_layers=cfg.actor_layers,
        arg_std=cfg.arg_std,
        arg_mask=arg_mask,
    ).to(device)
    value_loss = DreamerRAPSValueLoss(
        make_latent_value(world_model, hidden=cfg.hidden, num_layers=cfg.value_layers),
        target_update_period=cfg.target_update_period,
    ).to(device)
    actor_loss = DreamerRAPSActorLoss(
        actor,
        world_model,
        value_loss.target_value_network,
        horizon=imagination,
        gamma=gamma,
        lmbda=cfg.lmbda,
        entropy_coeff=cfg.entropy_coeff if entropy_coeff is None else entropy_coeff,
        gradient="reinforce" if raps else cfg.raw_gradient,
        predict_continuation=raps,
        reward_fn=reward_fn,
    )
    optim_actor, optim_value = (
        torch.optim.Adam(network.parameters(), lr=lr, eps=cfg.adam_eps)
        for network, lr in (
            (actor, cfg.lr_actor if lr_actor is None else lr_actor),
            (value_loss.value_network, cfg.lr_value),
        )
    )
    return actor, actor_loss, value_loss, optim_actor, optim_value


def make_model_loss(
    cfg: DreamerConfig,
    world_model: DreamerRAPSWorldModel,
    gamma: float,
    observation_dim: int | None,
    reward_scale: float,
) -> DreamerRAPSModelLoss:
    """The world-model loss; ``reward_scale=0`` reads no reward (reward-free exploration)."""
    model_loss = DreamerRAPSModelLoss(
        world_model,
        gamma=gamma,
        kl_balance=cfg.kl_balance,
        free_nats=cfg.free_nats,
        reward_scale=reward_scale,
        continuation_scale=cfg.continuation_scale,
    )
    # RAPS stores the time limit as terminal (the imagined episode ends where the real one does);
    # raw Dreamer does not predict the discount (paper table) and ignores time limits.
    model_loss.set_keys(
        terminated="done" if cfg.action_space == "raps" else "terminated",
        pixels="pixels" if observation_dim is None else "observation",
    )
    return model_loss


def make_agent(
    cfg: DreamerConfig,
    action_dim: int,
    num_primitives: int | None,
    gamma: float,
    imagination: int,
    device: torch.device,
    observation_dim: int | None = None,
    arg_mask: torch.Tensor | None = None,
):
    """The networks, their losses and their optimisers.

    Returns ``(world_model, actor, (model_loss, actor_loss, value_loss), (optim_model, optim_actor,
    optim_value))``. Each optimiser steps one network and no parameter is in two of them: the actor
    loss reads the world model and the target value network (its submodules) but trains only the
    actor, so its optimiser takes ``actor.parameters()``, not ``actor_loss.parameters()``.
    ``observation_dim``: the state vector's size for a state world model (``None``: pixels).
    ``arg_mask``: the library's ``(K, A)`` arg mask when the actor scores only the chosen
    primitive's args (``--score_args chosen``).
    """
    world_model = DreamerRAPSWorldModel(
        action_dim,
        stoch=cfg.stoch,
        deter=cfg.deter,
        rssm_hidden=cfg.rssm_hidden,
        hidden=cfg.hidden,
        channels=cfg.conv_channels,
        observation_dim=observation_dim,
    ).to(device)
    actor, actor_loss, value_loss, optim_actor, optim_value = make_behaviour(
        cfg, world_model, num_primitives, gamma, imagination, device, arg_mask
    )
    model_loss = make_model_loss(cfg, world_model, gamma, observation_dim, cfg.reward_scale)
    optim_model = torch.optim.Adam(world_model.parameters(), lr=cfg.lr_model, eps=cfg.adam_eps)
    losses = (model_loss, actor_loss, value_loss)
    return world_model, actor, losses, (optim_model, optim_actor, optim_value)


def main(argv: list[str] | None = None) -> dict:
    cfg = parse_config(DreamerConfig, argv, PRESETS)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)
    device = torch.device(cfg.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    run = RunLog(cfg.run_dir, logger=cfg.logger, config=asdict(cfg))

    # ---- envs: make_env is the whole stack (robot env, PrimitiveTransform, 64x64 render, limit)
    def build_env(video_size: int | None = None):
        return make_env(
            cfg.suite,
            cfg.task,
            action_space=cfg.action_space,
            from_pixels=cfg.from_pixels,
            image_size=64,
            seed=cfg.seed,
            horizon=cfg.horizon,
            video_size=video_size,
            semantics=cfg.semantics if cfg.action_space == "raps" else None,
            drop_primitives=cfg.drop_primitives,
            **({"robot": cfg.robot} if cfg.robot else {}),
        )

    train_env, eval_env = build_env(), build_env(cfg.video_size if cfg.video else None)
    raps = cfg.action_space == "raps"
    library, horizon, gamma, imagination, seq_len, batch_seqs = run_sizes(cfg, train_env)
    num_primitives = library.num_primitives if raps else None
    torchrl_logger.info(
        f"dreamer {cfg.action_space} {cfg.suite}/{cfg.task}: episode {horizon} steps, "
        f"gamma {gamma:.3f}, imagination {imagination}, batch {batch_seqs} x {seq_len}, "
        f"learner on {device}"
    )

    # ---- agent: world model, latent actor (hybrid for RAPS, tanh-normal raw), latent value
    observation = "pixels" if cfg.from_pixels else "observation"
    observation_dim = None if cfg.from_pixels else train_env.observation_spec[observation].shape[-1]
    mask = arg_mask(library) if raps and cfg.score_args == "chosen" else None
    world_model, actor, losses, optimizers = make_agent(
        cfg,
        train_env.action_spec.shape[-1],
        num_primitives,
        gamma,
        imagination,
        device,
        observation_dim=observation_dim,
        arg_mask=mask,
    )
    model_loss, actor_loss, value_loss = losses
    optim_model, optim_actor, optim_value = optimizers
    policy = LatentPolicy(world_model, actor, num_primitives, cfg, explore=True)
    task = (model_loss, actor_loss, value_loss, optim_actor, optim_value)

    # ---- Plan2Explore: until explore_frames, an exploration actor and value trained on the
    # ensemble's disagreement collect the data, and the world model learns without its reward
    explorer = {}
    phase_end = PhaseEnd()
    if cfg.explore == "plan2explore":
        stoch, deter = world_model.rssm.stoch, world_model.rssm.deter
        read = deter if cfg.ensemble_inputs == "deter" else stoch + deter
        ensemble_loss = Plan2ExploreLoss(
            OneStepEnsemble(
                read + world_model.action_dim,
                stoch,
                members=cfg.ensemble_members,
                hidden=cfg.hidden,
                num_layers=cfg.ensemble_layers,
            ),
            inputs=cfg.ensemble_inputs,
        ).to(device)

        def intrinsic_reward(state, belief, action):
            return cfg.explore_reward_scale * ensemble_loss.intrinsic_reward(state, belief, action)

        explore_actor, *explore_losses = make_behaviour(
            cfg, world_model, num_primitives, gamma, imagination, device, mask,
            reward_fn=intrinsic_reward, entropy_coeff=cfg.explore_entropy_coeff,
            lr_actor=cfg.lr_explore_actor,
        )  # fmt: skip
        explorer = {
            "reward_free_phase": phase_end,
            "explore_actor": explore_actor,
            "explore_value_loss": explore_losses[1],
            "optim_explore_actor": explore_losses[2],
            "optim_explore_value": explore_losses[3],
            "ensemble": ensemble_loss.ensemble,
            "optim_ensemble": torch.optim.Adam(
                ensemble_loss.ensemble.parameters(), lr=cfg.lr_ensemble, eps=cfg.adam_eps
            ),
        }
        reward_free = make_model_loss(cfg, world_model, gamma, observation_dim, reward_scale=0.0)
        exploration = (reward_free, *explore_losses)
        explore_policy = LatentPolicy(world_model, explore_actor, num_primitives, cfg, explore=True)

    def exploring() -> bool:
        """Whether the run is in its reward-free phase."""
        return bool(explorer) and run.counters.frames < cfg.explore_frames

    replay = make_replay(cfg.buffer_size, seq_len, batch_seqs)
    state = {
        "world_model": world_model,
        "actor": actor,
        "value_loss": value_loss,
        "optim_model": optim_model,
        "optim_actor": optim_actor,
        "optim_value": optim_value,
        **explorer,
    }
    run.track_envs(train_env=train_env, eval_env=eval_env)  # their RNG states go into the snapshots
    # resume restores the RNG states last
    resumed = cfg.resume and run.resume(state, replay if cfg.save_buffer else None)

    schedule = Schedule(
        cfg.total_frames,
        cfg.eval_every or EVAL_EVERY_EPISODES * horizon,
        cfg.budget_minutes,
        frames=run.counters.frames,
        elapsed=run.counters.wall_clock,  # a resumed run's earlier segments count
    )
    # The bar runs over the budget when one is set (what ends the run), else over the frames.
    progress = Progress(
        cfg.total_frames,
        cfg.budget_minutes,
        run.counters.frames,
        elapsed=run.counters.wall_clock,
        desc=f"dreamer-{cfg.action_space}",
        disable=not cfg.progress,
    )

    def random_action(td: TensorDictBase) -> TensorDictBase:
        if raps and cfg.prefill == "authors":
            return td.set("action", authors_random_action(library, td.batch_size))
        action = train_env.action_spec.rand()
        if raps:  # a uniformly random primitive (signed one-hot) with uniform args
            action = explore_hybrid(action, num_primitives, random_prob=1.0, noise=0.0)
        return td.set("action", action)

    def collect(actor_fn) -> TensorDictBase:
        episode = train_env.rollout(horizon, actor_fn, break_when_any_done=True)
        episode["episode"] = torch.full(episode.shape, run.counters.frames, dtype=torch.int64)
        replay.extend(episode.select(*replay_keys(observation)))
        run.counters.frames += episode.numel()
        run.counters.low_level_steps += (
            int(episode["next", "low_level_steps"].sum()) if raps else episode.numel()
        )
        progress.update(run.counters)
        return episode

    def update(explore: bool = False) -> dict[str, float]:
        """One update of the task's networks, or with ``explore`` of the reward-free phase's."""
        batch = replay.sample().reshape(batch_seqs, seq_len).to(device)
        if explore:  # reward-free: the task reward is not in the batch any loss reads
            batch = batch.exclude(("next", "reward"))
        model, behaviour, values, optim_behaviour, optim_values = exploration if explore else task
        metrics = {}
        # world model: filters the sequences and writes the posterior latents (imagination starts)
        out = model(batch)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        optim_model.zero_grad()
        total.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(world_model.parameters(), cfg.grad_clip)
        metrics["losses/grad_norm_model"] = float(grad_norm)
        optim_model.step()
        metrics.update({f"losses/{k}": v.item() for k, v in out.items()})
        if explore:  # the ensemble: the next posterior latent from the features and the action
            out = ensemble_loss(batch)
            explorer["optim_ensemble"].zero_grad()
            out["loss_ensemble"].backward()
            torch.nn.utils.clip_grad_norm_(ensemble_loss.parameters(), cfg.grad_clip)
            explorer["optim_ensemble"].step()
            metrics.update({f"explore/{k}": v.item() for k, v in out.items()})
        # actor: imagination from every posterior latent; no gradient reaches the world model
        out, imagined = behaviour(batch)
        optim_behaviour.zero_grad()
        out["loss_actor"].backward()
        torch.nn.utils.clip_grad_norm_(behaviour.actor.parameters(), cfg.grad_clip)
        optim_behaviour.step()
        prefix = "explore/" if explore else "losses/"
        metrics.update({f"{prefix}{k}": v.item() for k, v in out.items()})
        # value: lambda-returns of the same imagined trajectories; target copied every period
        out = values(imagined)
        optim_values.zero_grad()
        out["loss_value"].backward()
        torch.nn.utils.clip_grad_norm_(values.value_network.parameters(), cfg.grad_clip)
        optim_values.step()
        values.step()
        metrics.update({f"{prefix}{k}": v.item() for k, v in out.items()})
        run.counters.updates += 1
        return metrics

    # ---- loop: prefill with random actions, pretrain, then collect, update, evaluate, checkpoint
    if not resumed or len(replay) < seq_len:  # (a resumed run without its buffer refills it)
        prefill_until = run.counters.frames + min(cfg.prefill_frames, cfg.total_frames)
        with run.timer("simulation"):
            while run.counters.frames < prefill_until or len(replay) < seq_len:
                collect(random_action)
    if not resumed:
        with run.timer("updates"):
            for _ in range(cfg.pretrain_updates):
                update(explore=exploring())
    result = None
    # each phase is timed where it runs (run.timer): simulation, updates, evaluation, snapshots
    while True:
        explored = exploring()
        with set_exploration_type(ExplorationType.RANDOM), run.timer("simulation"):
            collector = explore_policy if explored else policy
            episodes = [collect(collector) for _ in range(cfg.collect_episodes)]
        updates = cfg.updates_per_iteration
        if explored and not exploring():
            # the reward-free phase has just ended: the reward head, the task actor and its value
            # first fit the explored buffer, as after a prefill
            updates += cfg.pretrain_updates
            phase_end.counters = {**asdict(run.counters), "wall_clock": run.wall_clock}
            torchrl_logger.info(f"plan2explore: reward-free phase over at {phase_end.counters}")
        with run.timer("updates"):
            for _ in range(updates):
                metrics = update(explore=exploring())
        batch = torch.cat(episodes)
        metrics.update(
            {
                "train/reward": batch["next", "reward"].mean().item(),
                "train/success_at_end": batch["next", "success"][batch["next", "done"]]
                .float()
                .mean()
                .item(),
                "train/return": batch["next", "reward"].sum().item() / len(episodes),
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
            eval_policy = LatentPolicy(world_model, actor, num_primitives, cfg, explore=False)
            result = run.evaluate_and_save(
                eval_env,
                eval_policy,
                episodes=cfg.eval_episodes,
                max_steps=horizon,
                record_frames=cfg.video,
                modules=state,
                replay_buffer=replay if cfg.save_buffer else None,
            )
        progress.update(run.counters, result.success_rate if evaluate_now else None)
        if finished:
            break
    progress.close()
    # summary.json: the last evaluation (and its primitives), the counters, where the time went
    results = result.summary() if result else {"success_rate": 0.0}
    if explorer:  # where the task phase starts: what its updates and calls count from
        results["reward_free_phase"] = phase_end.counters
    summary = run.write_summary(**results)
    torchrl_logger.info(f"dreamer {cfg.action_space} {cfg.suite}/{cfg.task}: {summary}")
    return summary


if __name__ == "__main__":
    main()
