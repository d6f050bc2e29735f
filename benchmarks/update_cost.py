"""The cost of one SAC update: :class:`~torchrl_raps.objectives.HybridSACLoss` against stock
:class:`~torchrl.objectives.SACLoss`, on Metaworld drawer-open's shapes.

Three agents, each built with the project's factories from the real envs' specs:

* ``stock``: stock ``SACLoss`` on the raw env (39-D observation, 4-D ee-delta action);
* ``relaxed``: stock ``SACLoss`` on the RAPS flat layout (the paper's continuous relaxation over
  ``K + A = 22`` dims);
* ``hybrid``: ``HybridSACLoss`` on the RAPS composite layout (``K = 10`` primitives, ``A = 12``
  args), the expectation over ``k`` exact.

An update is the loss's forward, the backward of the summed ``loss_*`` terms and an Adam step, on a
replayed batch of random transitions of the env's shapes. One torch thread. The agents are timed in
interleaved rounds (each round runs every agent's updates back to back), so that whatever else loads
the machine loads them alike; the script prints each agent's median [min-max] milliseconds per
update over the rounds, and the median [min-max] of each round's ratio to ``stock``. The ``floor``
row times :class:`KFoldFloor`, the part of a hybrid update that no exact implementation of the
expectation over ``k`` with this critic can avoid.

    python benchmarks/update_cost.py                       # 5 rounds x 10 updates, batch 512
    python benchmarks/update_cost.py --rounds 3 --updates 5
    python benchmarks/update_cost.py --activations relu   # the authors' RAD activation only

Each agent is timed with each ``--activations`` (ELU and ReLU by default); its ratio is to the
stock agent with the same activation.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import statistics
import time
from functools import partial

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.objectives import SACLoss

from torchrl_raps.envs import make_env, primitive_transform_of
from torchrl_raps.modules import (
    arg_mask,
    make_actor,
    make_hybrid_qvalue,
    make_hybrid_sac_actor,
    make_qvalue,
)
from torchrl_raps.objectives import HybridSACLoss

#: ``--activations``: the hidden activation of every agent's networks (the authors' RAD: relu).
ACTIVATIONS = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU}


def _transitions(batch: int, obs_dim: int, action: TensorDict | torch.Tensor) -> TensorDict:
    done = torch.rand(batch, 1) < 0.2
    return TensorDict(
        observation=torch.randn(batch, obs_dim),
        action=action,
        next=TensorDict(
            observation=torch.randn(batch, obs_dim),
            reward=torch.randn(batch, 1),
            done=done,
            terminated=done.clone(),
            batch_size=[batch],
        ),
        batch_size=[batch],
    )


def build_agents(
    suite: str, task: str, batch: int, hidden: int, activation: type[torch.nn.Module]
) -> dict[str, tuple]:
    """``{name: (loss, optimizer, batch)}`` for the stock, relaxed and hybrid agents."""
    agents = {}
    raw = make_env(suite, task, action_space="raw")
    flat = make_env(suite, task, layout="flat")
    composite = make_env(suite, task, layout="composite")
    library = primitive_transform_of(composite).library
    obs_dim = raw.observation_spec["observation"].shape[-1]
    for name, env in (("stock", raw), ("relaxed", flat)):
        action_dim = env.action_spec.shape[-1]
        loss = SACLoss(
            make_actor(env, hidden=hidden, relaxed=True, activation=activation),
            make_qvalue(
                env,
                hidden=hidden,
                library=library if name == "relaxed" else None,
                activation=activation,
            ),
            num_qvalue_nets=2,
            target_entropy=-float(action_dim),
        )
        data = _transitions(batch, obs_dim, torch.rand(batch, action_dim) * 2 - 1)
        agents[name] = (loss, data)
    k = torch.randint(library.num_primitives, (batch,))
    action = TensorDict(
        primitive=F.one_hot(k, library.num_primitives),
        args=torch.rand(batch, library.num_args) * 2 - 1,
        batch_size=[batch],
    )
    loss = HybridSACLoss(
        make_hybrid_sac_actor(composite, hidden=hidden, library=library, activation=activation),
        make_hybrid_qvalue(composite, hidden=hidden, library=library, activation=activation),
        arg_mask=arg_mask(library),
    )
    agents["hybrid"] = (loss, _transitions(batch, obs_dim, action))
    for env in (raw, flat, composite):
        env.close()
    out = {}
    for name, (loss, data) in agents.items():
        loss.make_value_estimator(gamma=0.8)
        out[name] = (loss, torch.optim.Adam(loss.parameters(), lr=3e-4), data)
    return out


class KFoldFloor:
    """The work no exact K-fold update can skip: the twin critics' hidden layers on ``B x K`` rows.

    The target pass (forward, no autograd) and the actor's pass (forward, and backward to the
    inputs) of the critics' ``hidden x hidden`` layer and ELUs and of the output layer, on random
    first-layer activations: what :class:`HybridSACLoss` costs beyond stock SAC's one row per
    state, whatever the implementation.
    """

    def __init__(
        self,
        batch: int,
        num_primitives: int,
        hidden: int,
        activation: type[torch.nn.Module],
        num_critics: int = 2,
    ) -> None:
        rows = batch * num_primitives
        self.activation = activation()
        self.first = torch.randn(num_critics, rows, hidden)
        self.weight = torch.randn(num_critics, hidden, hidden) / hidden**0.5
        self.bias = torch.zeros(num_critics, 1, hidden)
        self.out = torch.randn(num_critics, hidden, 1) / hidden**0.5

    def _q(self, first: torch.Tensor) -> torch.Tensor:
        hidden = self.activation(torch.baddbmm(self.bias, self.activation(first), self.weight))
        return torch.bmm(hidden, self.out)

    def __call__(self) -> None:
        with torch.no_grad():
            self._q(self.first)
        first = self.first.clone().requires_grad_(True)
        self._q(first).sum().backward()


def update(loss, optim, data: TensorDict) -> None:
    out = loss(data.clone(False))
    total = sum(value for key, value in out.items() if key.startswith("loss_"))
    optim.zero_grad()
    total.backward()
    optim.step()


def main(argv: list[str] | None = None) -> dict[str, list[float]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--suite", default="metaworld")
    parser.add_argument("--task", default="drawer-open")
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=10, help="updates per agent per round")
    parser.add_argument(
        "--activations",
        nargs="+",
        choices=list(ACTIVATIONS),
        default=list(ACTIVATIONS),
        help="the networks' hidden activation; each agent is timed with each (ratios within one)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    steps, stock_of = {}, {}
    for act in args.activations:
        agents = build_agents(args.suite, args.task, args.batch, args.hidden, ACTIVATIONS[act])
        for name, agent in agents.items():
            steps[f"{name} {act}"] = partial(update, *agent)
            stock_of[f"{name} {act}"] = f"stock {act}"
        num_primitives = agents["hybrid"][0].num_primitives
        floor = KFoldFloor(args.batch, num_primitives, args.hidden, ACTIVATIONS[act])
        steps[f"floor {act}"], stock_of[f"floor {act}"] = floor, f"stock {act}"
    for step in steps.values():  # warm-up: first-call allocations and caches
        for _ in range(2):
            step()
    wall: dict[str, list[float]] = {name: [] for name in steps}
    cpu: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(args.rounds):
        for name, step in steps.items():
            start_wall, start_cpu = time.perf_counter(), time.process_time()
            for _ in range(args.updates):
                step()
            wall[name].append((time.perf_counter() - start_wall) / args.updates * 1e3)
            cpu[name].append((time.process_time() - start_cpu) / args.updates * 1e3)

    def spread(values: list[float], fmt: str) -> str:
        median = statistics.median(values)
        return f"{median:{fmt}} [{min(values):{fmt}}-{max(values):{fmt}}]"

    print(
        f"{args.suite}/{args.task}, batch {args.batch}, hidden {args.hidden}, one torch thread, "
        f"{args.rounds} interleaved rounds of {args.updates} updates"
    )
    print(
        f"{'agent':13s} {'wall ms/update':>22s} {'cpu ms/update':>22s} "
        f"{'ratio to stock (cpu)':>24s}"
    )
    for name in steps:
        ratios = [c / s for c, s in zip(cpu[name], cpu[stock_of[name]])]
        print(
            f"{name:13s} {spread(wall[name], '.1f'):>22s} {spread(cpu[name], '.1f'):>22s} "
            f"{spread(ratios, '.2f'):>24s}"
        )
    return cpu


if __name__ == "__main__":
    main()
