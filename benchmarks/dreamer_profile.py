"""Where one Dreamer update's time goes, with the recipe's own config (``--preset cpu`` by default).

The agent is built by the recipe (``examples/dreamer/dreamer.py``: ``make_agent``) from the real
env's shapes; the batch is sampled, as the recipe samples it, from a slice-sampled replay buffer
filled with random-action episodes of the real env (so the rewards, dones and observations are
real). One update is split into the phases the recipe runs, each timed in CPU time of this
process (``time.process_time``, robust to other jobs on a shared machine):

* ``sample``: ``replay.sample()`` and the reshape to ``[episodes, H]``;
* ``model fwd``: the world-model loss (encode, RSSM filtering, decoder, reward and continuation
  heads); ``model bwd``: its backward, the gradient clip and the Adam step;
* ``actor fwd``: imagination from every posterior latent and the REINFORCE loss;
  ``actor bwd``: its backward, clip and step;
* ``value``: the value loss on the imagined trajectories, backward, clip, step.

It prints each phase's median milliseconds over ``--updates`` updates (after 3 warm-up ones), its
share of the update, and the recipe's updates per second at that cost; ``--top N`` adds the N
costliest torch operators of one update (``torch.profiler``, self CPU time).

    python benchmarks/dreamer_profile.py                           # cpu preset, drawer-open, RAPS
    python benchmarks/dreamer_profile.py --action_space raw
    python benchmarks/dreamer_profile.py --recipe_args --batch_episodes 32 --deter 128
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import torch

PHASES = ("sample", "model fwd", "model bwd", "actor fwd", "actor bwd", "value")


def load_recipe():
    path = Path(__file__).resolve().parents[1] / "examples" / "dreamer" / "dreamer.py"
    sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location("dreamer_recipe", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["dreamer_recipe"] = module  # the config dataclass resolves its annotations here
    spec.loader.exec_module(module)
    return module


def build(recipe_argv: list[str], prefill_episodes: int):
    from torchrl_raps.envs import make_env
    from torchrl_raps.modules import arg_mask, explore_hybrid

    recipe = load_recipe()
    cfg = recipe.parse_config(recipe.DreamerConfig, recipe_argv, recipe.PRESETS)
    torch.manual_seed(cfg.seed)
    env = make_env(
        cfg.suite,
        cfg.task,
        action_space=cfg.action_space,
        from_pixels=cfg.from_pixels,
        image_size=64,
        seed=cfg.seed,
        horizon=cfg.horizon,
        semantics=cfg.semantics if cfg.action_space == "raps" else None,
    )
    raps = cfg.action_space == "raps"
    library, horizon, gamma, imagination, seq_len, batch_seqs = recipe.run_sizes(cfg, env)
    num_primitives = library.num_primitives if raps else None
    observation = "pixels" if cfg.from_pixels else "observation"
    observation_dim = None if cfg.from_pixels else env.observation_spec[observation].shape[-1]
    _, actor, losses, optimizers = agent = recipe.make_agent(
        cfg,
        env.action_spec.shape[-1],
        num_primitives,
        gamma,
        imagination,
        torch.device("cpu"),
        observation_dim=observation_dim,
        arg_mask=arg_mask(library) if raps and cfg.score_args == "chosen" else None,
    )

    def random_action(td):
        action = env.action_spec.rand()
        if raps:
            action = explore_hybrid(action, num_primitives, random_prob=1.0, noise=0.0)
        return td.set("action", action)

    replay = recipe.make_replay(cfg.buffer_size, seq_len, batch_seqs)
    for index in range(prefill_episodes):
        episode = env.rollout(horizon, random_action, break_when_any_done=True)
        episode["episode"] = torch.full(episode.shape, index, dtype=torch.int64)
        replay.extend(episode.select(*recipe.replay_keys(observation)))
    description = (
        f"{cfg.action_space} {cfg.suite}/{cfg.task}: batch {batch_seqs} x {seq_len}, imagination "
        f"{imagination}, stoch {cfg.stoch}, deter {cfg.deter}, rssm {cfg.rssm_hidden}, hidden "
        f"{cfg.hidden}, {'pixels' if cfg.from_pixels else 'state'}"
    )
    return cfg, agent, replay, (batch_seqs, seq_len), description


def timed_update(cfg, agent, replay, shape) -> dict[str, float]:
    world_model, actor, (model_loss, actor_loss, value_loss), optimizers = agent
    optim_model, optim_actor, optim_value = optimizers
    times, clock = {}, time.process_time

    def lap(name, start):
        times[name] = (clock() - start) * 1e3
        return clock()

    t = clock()
    batch = replay.sample().reshape(*shape)
    t = lap("sample", t)
    out = model_loss(batch)
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    t = lap("model fwd", t)
    optim_model.zero_grad()
    total.backward()
    torch.nn.utils.clip_grad_norm_(world_model.parameters(), cfg.grad_clip)
    optim_model.step()
    t = lap("model bwd", t)
    out, imagined = actor_loss(batch)
    t = lap("actor fwd", t)
    optim_actor.zero_grad()
    out["loss_actor"].backward()
    torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.grad_clip)
    optim_actor.step()
    t = lap("actor bwd", t)
    out = value_loss(imagined)
    optim_value.zero_grad()
    out["loss_value"].backward()
    torch.nn.utils.clip_grad_norm_(value_loss.value_network.parameters(), cfg.grad_clip)
    optim_value.step()
    value_loss.step()
    lap("value", t)
    return times


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--action_space", choices=("raps", "raw"), default="raps")
    parser.add_argument("--preset", default="cpu", help="the recipe's preset ('' for none)")
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--prefill_episodes", type=int, default=40)
    parser.add_argument("--top", type=int, default=0, help="also list the N costliest operators")
    parser.add_argument(
        "--recipe_args", nargs=argparse.REMAINDER, default=[], help="more flags for the recipe"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    recipe_argv = (["--preset", args.preset] if args.preset else []) + [
        "--action_space",
        args.action_space,
        *args.recipe_args,
    ]
    cfg, agent, replay, shape, description = build(recipe_argv, args.prefill_episodes)
    for _ in range(3):
        timed_update(cfg, agent, replay, shape)
    rows = [timed_update(cfg, agent, replay, shape) for _ in range(args.updates)]
    median = {phase: statistics.median(row[phase] for row in rows) for phase in PHASES}
    total = statistics.median(sum(row.values()) for row in rows)
    print(f"one Dreamer update, {description}; median of {args.updates}, CPU ms, one thread")
    for phase in PHASES:
        print(f"  {phase:<10} {median[phase]:8.2f} ms  {100 * median[phase] / total:5.1f}%")
    print(f"  {'update':<10} {total:8.2f} ms  -> {1e3 / total:.1f} updates/s")
    if args.top:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            timed_update(cfg, agent, replay, shape)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.top))
    return {**median, "update": total}


if __name__ == "__main__":
    main()
