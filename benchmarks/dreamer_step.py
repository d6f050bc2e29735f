"""Updates/s and peak memory of one Dreamer update (world model, actor, value): ours, TorchRL's.

``ours``: :mod:`torchrl_raps.objectives` at the paper's sizes — ``DreamerRAPSModelLoss`` (layer-norm
GRU RSSM, decoder, reward, continuation), ``DreamerRAPSActorLoss`` (REINFORCE over the hybrid
action, imagination = primitive horizon), ``DreamerRAPSValueLoss`` (target network).
``torchrl``: TorchRL 0.14.1's own Dreamer — ``ObsEncoder``/``ObsDecoder``/``RSSMPrior``/
``RSSMPosterior``/``RSSMRollout`` + ``DreamerModelLoss``/``DreamerActorLoss`` (imagination in a
``DreamerEnv``)/``DreamerValueLoss``, wired as its Dreamer recipe does — at the same sizes
(stoch 50, deter 200, RSSM hidden 200, heads 400, conv channels 32), on the same batch of ``B``
episodes x ``H`` steps of 64x64 pixels, with the same imagination horizon and the same flat action
(K + A of the Metaworld library).
TorchRL's update has no continuation head, encodes and decodes only the H "next" frames of each
episode (ours: H + 1, the reset frame too) and uses dynamics backprop (its only actor gradient).

Each side runs in its own spawned process (so the peak RSS is its own): build the models and the
batch, then 2 warm-up and ``--updates`` timed updates, alternating with the other side's so that a
shared machine's load falls on both alike. Speed: 1 / the median update time, in CPU time of the
process (``time.process_time``: what the update costs, robust to other jobs on a shared machine;
the headline ratio) and in wall-clock. Memory: the process's peak RSS (``getrusage``), and that
peak minus the RSS once built (what the updates need: activations, gradients, Adam state,
allocator caches). A ratio > 1 means ours is faster / lighter.

    python benchmarks/dreamer_step.py                # CPU default: 50 episodes, 6 updates, ~2 min
    python benchmarks/dreamer_step.py --batch 500 --updates 5   # the paper's 2500 / H episodes
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import time

import torch

STOCH, DETER, RSSM_HIDDEN, HIDDEN, DEPTH = 50, 200, 200, 400, 32


def _batch(batch: int, steps: int, action_dim: int, float_pixels: bool):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    pixels = torch.randint(0, 256, (batch, steps + 1, 3, 64, 64), dtype=torch.uint8, generator=g)
    if float_pixels:  # TorchRL's recipe feeds ToTensorImage floats in [0, 1]
        pixels = pixels.float() / 255
    td = TensorDict(
        {
            "pixels": pixels[:, :-1],
            "action": torch.rand(batch, steps, action_dim, generator=g) * 2 - 1,
            ("next", "pixels"): pixels[:, 1:],
            ("next", "reward"): torch.rand(batch, steps, 1, generator=g),
            ("next", "done"): torch.zeros(batch, steps, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(batch, steps, 1, dtype=torch.bool),
        },
        [batch, steps],
    )
    td["next", "done"][:, -1] = True
    return td


def _step(loss, params, optim, clip=100.0):
    optim.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, clip)
    optim.step()


def build_ours(batch: int, horizon: int, num_primitives: int, action_dim: int):
    from torchrl_raps.modules import DreamerRAPSWorldModel, make_latent_actor, make_latent_value
    from torchrl_raps.objectives import (
        DreamerRAPSActorLoss,
        DreamerRAPSModelLoss,
        DreamerRAPSValueLoss,
        raps_discount,
    )

    gamma = raps_discount(horizon)
    wm = DreamerRAPSWorldModel(
        action_dim, stoch=STOCH, deter=DETER, rssm_hidden=RSSM_HIDDEN, hidden=HIDDEN, channels=DEPTH
    )
    actor = make_latent_actor(wm, num_primitives=num_primitives, hidden=HIDDEN, num_layers=4)
    value_loss = DreamerRAPSValueLoss(make_latent_value(wm, hidden=HIDDEN, num_layers=3))
    model_loss = DreamerRAPSModelLoss(wm, gamma=gamma)
    model_loss.set_keys(terminated="done")
    actor_loss = DreamerRAPSActorLoss(
        actor, wm, value_loss.target_value_network, horizon=horizon, gamma=gamma
    )
    opts = [
        torch.optim.Adam(m.parameters(), lr=lr, eps=1e-5)
        for m, lr in ((wm, 3e-4), (actor, 8e-5), (value_loss, 8e-5))
    ]
    data = _batch(batch, horizon, action_dim, float_pixels=False)

    def update():
        td = data.clone()
        out = model_loss(td)
        _step(sum(v for k, v in out.items() if k.startswith("loss_")), wm.parameters(), opts[0])
        out, imagined = actor_loss(td)
        _step(out["loss_actor"], actor.parameters(), opts[1])
        _step(value_loss(imagined)["loss_value"], value_loss.parameters(), opts[2])
        value_loss.step()

    return update


def build_torchrl(batch: int, horizon: int, num_primitives: int, action_dim: int):
    from tensordict.nn import (
        InteractionType,
        ProbabilisticTensorDictModule,
        ProbabilisticTensorDictSequential,
        TensorDictModule,
        TensorDictSequential,
    )
    from torchrl.data import Bounded, Composite, Unbounded
    from torchrl.envs import DreamerEnv
    from torchrl.modules import (
        MLP,
        DreamerActor,
        IndependentNormal,
        ObsDecoder,
        ObsEncoder,
        RSSMPosterior,
        RSSMPrior,
        RSSMRollout,
        TanhNormal,
        WorldModelWrapper,
    )
    from torchrl.objectives import DreamerActorLoss, DreamerModelLoss, DreamerValueLoss

    action_spec = Bounded(-1.0, 1.0, (action_dim,))
    encoder = ObsEncoder(channels=DEPTH, in_channels=3)
    decoder = ObsDecoder(channels=DEPTH, latent_dim=STOCH + DETER)
    prior = RSSMPrior(
        action_spec,
        hidden_dim=RSSM_HIDDEN,
        rnn_hidden_dim=DETER,
        state_dim=STOCH,
        action_dim=action_dim,
    )
    posterior = RSSMPosterior(
        hidden_dim=RSSM_HIDDEN, state_dim=STOCH, rnn_hidden_dim=DETER, obs_embed_dim=32 * DEPTH
    )
    reward = MLP(
        in_features=STOCH + DETER,
        out_features=1,
        depth=2,
        num_cells=HIDDEN,
        activation_class=torch.nn.ELU,
    )

    def normal(module, in_keys, loc_key, out_key, event_dim):
        return ProbabilisticTensorDictSequential(
            TensorDictModule(module, in_keys=in_keys, out_keys=[loc_key]),
            ProbabilisticTensorDictModule(
                in_keys=[loc_key],
                out_keys=[out_key],
                distribution_class=IndependentNormal,
                distribution_kwargs={"scale": 1.0, "event_dim": event_dim},
            ),
        )

    nxt = lambda k: ("next", k)  # noqa: E731
    rollout = RSSMRollout(
        TensorDictModule(
            prior,
            in_keys=["state", "belief", "action"],
            out_keys=[nxt("prior_mean"), nxt("prior_std"), "_", nxt("belief")],
        ),
        TensorDictModule(
            posterior,
            in_keys=[nxt("belief"), nxt("encoded_latents")],
            out_keys=[nxt("posterior_mean"), nxt("posterior_std"), nxt("state")],
        ),
    )
    world_model = WorldModelWrapper(
        TensorDictSequential(
            TensorDictModule(encoder, in_keys=[nxt("pixels")], out_keys=[nxt("encoded_latents")]),
            rollout,
            normal(decoder, [nxt("state"), nxt("belief")], "loc", nxt("reco_pixels"), 3),
        ),
        normal(reward, [nxt("state"), nxt("belief")], nxt("loc"), nxt("reward"), 1),
    )
    mb_env = DreamerEnv(
        world_model=WorldModelWrapper(
            TensorDictModule(
                prior, in_keys=["state", "belief", "action"], out_keys=["_", "_", "state", "belief"]
            ),
            normal(reward, ["state", "belief"], "loc", "reward", 1),
        ),
        prior_shape=torch.Size([STOCH]),
        belief_shape=torch.Size([DETER]),
    )
    mb_env.action_spec = action_spec
    mb_env.observation_spec = Composite(state=Unbounded((STOCH,)), belief=Unbounded((DETER,)))
    mb_env.state_spec = Composite(state=Unbounded((STOCH,)), belief=Unbounded((DETER,)))
    mb_env.reward_spec = Unbounded((1,))
    actor = ProbabilisticTensorDictSequential(
        TensorDictModule(
            DreamerActor(action_dim, depth=4, num_cells=HIDDEN),
            in_keys=["state", "belief"],
            out_keys=["loc", "scale"],
        ),
        ProbabilisticTensorDictModule(
            in_keys=["loc", "scale"],
            out_keys=["action"],
            distribution_class=TanhNormal,
            distribution_kwargs={"tanh_loc": True},
            default_interaction_type=InteractionType.RANDOM,
        ),
    )
    value = normal(
        MLP(out_features=1, depth=3, num_cells=HIDDEN, activation_class=torch.nn.ELU),
        ["state", "belief"],
        "loc",
        "state_value",
        1,
    )
    model_loss = DreamerModelLoss(world_model, free_nats=1.0, lambda_reward=2.0)
    actor_loss = DreamerActorLoss(actor, value, mb_env, imagination_horizon=horizon)
    actor_loss.make_value_estimator(gamma=1 - 1 / horizon, lmbda=0.95)
    value_loss = DreamerValueLoss(value, gamma=1 - 1 / horizon)
    data = _batch(batch, horizon, action_dim, float_pixels=True)
    data["state"] = torch.zeros(batch, horizon, STOCH)
    data["belief"] = torch.zeros(batch, horizon, DETER)
    with torch.no_grad():  # initialise lazy layers (the value MLP)
        value(data[:, 0].select("state", "belief").clone())
    opts = [
        torch.optim.Adam(m.parameters(), lr=lr, eps=1e-5)
        for m, lr in ((world_model, 3e-4), (actor, 8e-5), (value, 8e-5))
    ]

    def update():
        out, sampled = model_loss(data.clone())
        _step(
            out["loss_model_kl"] + out["loss_model_reco"] + out["loss_model_reward"],
            world_model.parameters(),
            opts[0],
        )
        start = sampled.select(nxt("state"), nxt("belief")).get("next").detach().reshape(-1)
        out, fake = actor_loss(start)
        _step(out["loss_actor"], actor.parameters(), opts[1])
        out, _ = value_loss(fake.detach())
        _step(out["loss_value"], value.parameters(), opts[2])

    return update


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _worker(name: str, args: dict, conn) -> None:
    """Builds one side, then runs one update per ``"go"`` received and answers its duration."""
    torch.set_num_threads(args["threads"])
    torch.manual_seed(0)
    build = build_ours if name == "ours" else build_torchrl
    update = build(args["batch"], args["horizon"], args["num_primitives"], args["action_dim"])
    built = _rss_mb()
    conn.send("ready")
    while conn.recv() == "go":
        wall, cpu = time.perf_counter(), time.process_time()
        update()
        conn.send((time.perf_counter() - wall, time.process_time() - cpu))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB -> MB (Linux)
    conn.send({"peak_rss_mb": peak, "update_mem_mb": peak - built, "built_rss_mb": built})


def run(args: dict) -> dict:
    """Both sides in their own process, updates interleaved (ours, torchrl, ours, ...) so that the
    load of a shared machine falls on both alike; per side the median of the timed updates."""
    ctx = mp.get_context("spawn")
    sides = {}
    for name in ("ours", "torchrl"):
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(name, args, child), daemon=True)
        proc.start()
        sides[name] = (proc, parent)
    for name, (proc, conn) in sides.items():
        if not conn.poll(600) or conn.recv() != "ready":
            raise RuntimeError(f"the {name} worker failed to build (exit code {proc.exitcode})")
    times = {name: [] for name in sides}
    for i in range(2 + args["updates"]):  # 2 warm-up rounds
        for name, (_proc, conn) in sides.items():
            conn.send("go")
            wall_cpu = conn.recv()
            if i >= 2:
                times[name].append(wall_cpu)
    results = {}
    for name, (proc, conn) in sides.items():
        conn.send("stop")
        results[name] = conn.recv()
        proc.join()
        wall, cpu = (sorted(t[i] for t in times[name]) for i in (0, 1))
        results[name].update(
            updates_per_s=1.0 / wall[len(wall) // 2],  # median wall-clock
            updates_per_cpu_s=1.0 / cpu[len(cpu) // 2],  # median CPU time of the process
            wall_s=[round(t[0], 3) for t in times[name]],
            cpu_s=[round(t[1], 3) for t in times[name]],
        )
    return results


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--batch", type=int, default=50, help="episodes per batch (paper: 2500 // H = 500)"
    )
    parser.add_argument(
        "--horizon", type=int, default=5, help="primitive horizon = imagination horizon"
    )
    parser.add_argument("--updates", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    args = vars(parser.parse_args(argv))
    from torchrl_raps.primitives import metaworld_library

    library = metaworld_library()
    args.update(num_primitives=library.num_primitives, action_dim=library.flat_dim)
    results = run(args)
    ours, theirs = results["ours"], results["torchrl"]
    # ours filters and reconstructs H + 1 frames per episode (the reset frame too, as RAPS trains),
    # TorchRL's Dreamer only the H "next" frames: the same update on 20% more images for H=5
    frames = {
        "ours": args["batch"] * (args["horizon"] + 1),
        "torchrl": args["batch"] * args["horizon"],
    }
    for name in ("ours", "torchrl"):
        results[name]["frames_per_cpu_s"] = frames[name] * results[name]["updates_per_cpu_s"]
    results["ratio"] = {
        "updates_per_cpu_s (ours / torchrl)": ours["updates_per_cpu_s"]
        / theirs["updates_per_cpu_s"],
        "updates_per_s (ours / torchrl)": ours["updates_per_s"] / theirs["updates_per_s"],
        "peak_rss (torchrl / ours)": theirs["peak_rss_mb"] / ours["peak_rss_mb"],
        "frames_per_cpu_s (ours / torchrl)": ours["frames_per_cpu_s"] / theirs["frames_per_cpu_s"],
    }
    print(
        f"Dreamer update, batch {args['batch']} episodes x H={args['horizon']}, 64x64 pixels, "
        "action "
        f"K+A={args['action_dim']}, {args['threads']} thread(s), {args['updates']} timed updates"
    )
    for name in ("ours", "torchrl"):
        r = results[name]
        print(
            f"  {name:8s} {r['updates_per_cpu_s']:7.3f} updates/CPU-s  {r['updates_per_s']:7.3f} "
            "updates/s (wall)  "
            f"peak RSS {r['peak_rss_mb']:7.0f} MB "
            f"(+{r['update_mem_mb']:.0f} MB over the built model)"
        )
    for key, value in results["ratio"].items():
        print(f"  ratio {key}: {value:.2f}")
    print(json.dumps(results))
    return results


if __name__ == "__main__":
    main()
