"""Collection throughput with 1 and 2 workers: MultiSyncCollector and RayCollector, in interleaved
rounds.

Every collector comes from ``torchrl_raps.training.make_collector`` with the same arguments:
Metaworld ``drawer-open`` with RAPS actions, a uniform random policy, one env per worker (a process
or a local Ray actor, one torch thread each), ``frames_per_batch = per_worker x workers``. All the
collectors are built and warmed up first (worker start-up, env builds, first resets: one batch
each), then they take turns: in each of ``--rounds`` rounds every collector collects for
``--seconds`` (the order reversed every other round), so that the load of a shared machine hits them
alike. Idle collectors cost nothing meanwhile (their workers block on a pipe or a Ray call).

Printed per collector: the median low-level steps/s and primitives/s over rounds, the per-round
ratio to the same kind's 1-worker rate in the same round (goal: >= 1.8x with 2 workers on 2 free
cores) as median [min-max], the Ray/MultiSync ratio per round, and where the CPU went: the parent
process's CPU (all its threads) and the workers' CPU, in % of one core and in CPU-ms per 1000
low-level steps (Ray's own daemons, raylet and GCS, are not counted). Random primitives have
different lengths, so the low-level steps/s column is the steadier one.

    python benchmarks/collection_scaling.py                    # ~3 minutes on 2 cores
    python benchmarks/collection_scaling.py --rounds 11 --seconds 4 --workers 1 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault(
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0"
)  # local Ray on loopback only (read at import)

import torch

from torchrl_raps.envs import EnvFactory
from torchrl_raps.training import local_ray_init_config, make_collector

NAMES = {"sync": "MultiSyncCollector", "ray": "RayCollector"}
_TICK = os.sysconf("SC_CLK_TCK")


def process_cpu(pid: int) -> float:
    """CPU seconds (user + system) a process has used so far, from ``/proc/<pid>/stat``."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK  # utime, stime


def worker_pids(kind: str, collector) -> list[int]:
    """Process ids of a collector's workers (processes or Ray actors)."""
    if kind == "ray":
        import ray

        return ray.get(
            [c.__ray_call__.remote(lambda self: os.getpid()) for c in collector.remote_collectors]
        )
    return [p.pid for p in collector.procs]


def median_spread(values: list[float], digits: int = 2) -> str:
    low, high = min(values), max(values)
    return f"{statistics.median(values):.{digits}f} [{low:.{digits}f}-{high:.{digits}f}]"


class Timed:
    """One collector, warmed up, stepped for a slice of wall-clock time at a time."""

    def __init__(self, kind: str, workers: int, spec: EnvFactory, per_worker: int) -> None:
        start = time.perf_counter()
        self.kind, self.workers = kind, workers
        self.name = f"{NAMES[kind]} x{workers}"
        self.collector = make_collector(
            spec, None, kind=kind, num_workers=workers, frames_per_batch=per_worker * workers
        )
        self.batches = iter(self.collector)
        next(self.batches)  # warm-up: start-up and the first resets are not throughput
        self.pids = worker_pids(kind, self.collector)
        self.startup = time.perf_counter() - start
        self.slices: list[dict] = []

    def run(self, seconds: float) -> dict:
        frames = steps = 0
        workers_cpu = sum(process_cpu(p) for p in self.pids)
        parent_cpu = time.process_time()
        begin = time.perf_counter()
        while time.perf_counter() - begin < seconds:
            batch = next(self.batches)
            frames += batch.numel()
            steps += int(batch["next", "low_level_steps"].sum())
        wall = time.perf_counter() - begin
        parent_cpu = time.process_time() - parent_cpu
        workers_cpu = sum(process_cpu(p) for p in self.pids) - workers_cpu
        result = {
            "primitives/s": frames / wall, "steps/s": steps / wall, "wall": wall, "steps": steps,
            "parent cpu": parent_cpu, "workers cpu": workers_cpu,
        }  # fmt: skip
        self.slices.append(result)
        return result

    def shutdown(self) -> None:
        self.collector.shutdown()


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="drawer-open")
    parser.add_argument("--kinds", nargs="+", default=["sync", "ray"], choices=sorted(NAMES))
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument(
        "--per_worker", type=int, default=10, help="primitives per worker per batch"
    )
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds")
    parser.add_argument(
        "--seconds", type=float, default=4.0, help="collection per collector per round"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    spec = EnvFactory("metaworld", args.task, make_env_kwargs={"seed": 0})
    if "ray" in args.kinds:
        import ray

        # all the Ray collectors are alive at once, one CPU (a logical resource) per actor
        ray.init(**local_ray_init_config(num_cpus=sum(args.workers)))

    timed: list[Timed] = []
    try:
        for kind in args.kinds:
            for workers in args.workers:
                timed.append(Timed(kind, workers, spec, args.per_worker))
                # TorchRL's MultiCollector.shutdown/constructor change this process's torch threads
                torch.set_num_threads(1)
                print(f"  {timed[-1].name}: started in {timed[-1].startup:.1f} s", flush=True)
        for r in range(args.rounds):
            for t in timed if r % 2 == 0 else timed[::-1]:
                t.run(args.seconds)
            print(f"  round {r + 1}/{args.rounds}: " + ", ".join(
                f"{t.name} {t.slices[-1]['steps/s']:.0f}" for t in timed
            ) + " steps/s", flush=True)  # fmt: skip
    finally:
        for t in timed:
            t.shutdown()

    base = min(args.workers)
    rows = []
    print(
        f"\nmetaworld {args.task}, RAPS, random policy, {os.cpu_count()} cores, {args.rounds} "
        "interleaved "
        f"rounds x {args.seconds:g} s per collector; median [min-max] over rounds"
    )
    header = (
        f"{'collector':<22} {'primitives/s':>13} {'low-level steps/s':>22} "
        f"{'ratio (same round)':>20} "
        f"{'parent %core':>12} {'workers %core':>13} {'parent ms/1k':>12} {'workers ms/1k':>13}"
    )
    print(header)
    print("-" * len(header))
    for t in timed:
        ref = next(u for u in timed if u.kind == t.kind and u.workers == base)
        ratios = [s["steps/s"] / b["steps/s"] for s, b in zip(t.slices, ref.slices)]
        row = {
            "collector": t.name,
            "primitives/s": [s["primitives/s"] for s in t.slices],
            "steps/s": [s["steps/s"] for s in t.slices],
            "ratio": ratios,
            "parent %core": [100 * s["parent cpu"] / s["wall"] for s in t.slices],
            "workers %core": [100 * s["workers cpu"] / s["wall"] for s in t.slices],
            "parent ms/1k": [1e6 * s["parent cpu"] / s["steps"] for s in t.slices],
            "workers ms/1k": [1e6 * s["workers cpu"] / s["steps"] for s in t.slices],
        }
        rows.append(row)
        print(
            f"{t.name:<22} {statistics.median(row['primitives/s']):>13.2f} "
            f"{median_spread(row['steps/s'], 0):>22} "
            f"{median_spread(ratios):>20} {statistics.median(row['parent %core']):>12.0f} "
            f"{statistics.median(row['workers %core']):>13.0f} "
            f"{statistics.median(row['parent ms/1k']):>12.1f} "
            f"{statistics.median(row['workers ms/1k']):>13.1f}"
        )
    if set(args.kinds) == {"sync", "ray"}:
        for workers in args.workers:
            sync = next(t for t in timed if t.kind == "sync" and t.workers == workers)
            ray_ = next(t for t in timed if t.kind == "ray" and t.workers == workers)
            per_round = [r["steps/s"] / s["steps/s"] for r, s in zip(ray_.slices, sync.slices)]
            print(
                f"RayCollector / MultiSyncCollector x{workers} (same round): "
                f"{median_spread(per_round)}"
            )
    return rows


if __name__ == "__main__":
    main()
