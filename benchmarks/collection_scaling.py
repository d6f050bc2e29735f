"""Collection throughput with 1 and 2 workers: MultiSyncCollector and RayCollector, side by side in one run.

Both collectors come from ``torchrl_raps.make_collector`` with the same arguments: Metaworld
``drawer-open`` with RAPS actions, a uniform random policy, one env per worker (a process or a
local Ray actor, one torch thread each), ``frames_per_batch = per_worker x workers``. After one
warm-up batch (worker start-up, env builds, first resets) it counts primitives (outer steps) and
low-level simulator steps for ``--seconds`` of wall-clock time, and prints each rate with its
ratio to the same collector's 1-worker rate (goal: >= 1.8x with 2 workers on 2 free cores).
Random primitives have different lengths, so the low-level steps/s column is the steadier one.

    python benchmarks/collection_scaling.py                    # ~2-3 minutes on 2 cores
    python benchmarks/collection_scaling.py --seconds 30 --workers 1 2 4
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # local Ray on loopback only (read at import)

import torch

from torchrl_raps.collectors import EnvSpec, local_ray_init_config, make_collector

NAMES = {"sync": "MultiSyncCollector", "ray": "RayCollector"}


def measure(kind: str, workers: int, spec: EnvSpec, per_worker: int, seconds: float) -> dict:
    """Rates of one collector after its warm-up batch."""
    start = time.perf_counter()
    collector = make_collector(spec, None, kind=kind, num_workers=workers, frames_per_batch=per_worker * workers)
    try:
        batches = iter(collector)
        next(batches)  # warm-up: start-up and the first resets are not throughput
        startup = time.perf_counter() - start
        frames = steps = 0
        begin = time.perf_counter()
        while time.perf_counter() - begin < seconds:
            batch = next(batches)
            frames += batch.numel()
            steps += int(batch["next", "low_level_steps"].sum())
        elapsed = time.perf_counter() - begin
    finally:
        collector.shutdown()
    return {"primitives/s": frames / elapsed, "steps/s": steps / elapsed, "frames": frames, "startup_s": startup}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="drawer-open")
    parser.add_argument("--kinds", nargs="+", default=["sync", "ray"], choices=sorted(NAMES))
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--per_worker", type=int, default=10, help="primitives per worker per batch")
    parser.add_argument("--seconds", type=float, default=15.0, help="timed collection per configuration")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    spec = EnvSpec("metaworld", args.task, make_env_kwargs={"seed": 0})
    if "ray" in args.kinds:
        import ray

        ray.init(**local_ray_init_config(num_cpus=max(args.workers)))

    rows = []
    for kind in args.kinds:
        for workers in args.workers:
            row = {"collector": NAMES[kind], "workers": workers, **measure(kind, workers, spec, args.per_worker, args.seconds)}
            rows.append(row)
            print(f"  {row['collector']:<19} x{workers}: {row['primitives/s']:7.2f} primitives/s, "
                  f"{row['steps/s']:8.0f} steps/s ({row['frames']} primitives; start-up {row['startup_s']:.1f} s)",
                  flush=True)

    print(f"\nmetaworld {args.task}, RAPS, random policy, {os.cpu_count()} cores, {args.seconds:.0f} s per row")
    print(f"{'collector':<19} {'workers':>7} {'primitives/s':>13} {'ratio':>6} {'low-level steps/s':>18} {'ratio':>6}")
    for row in rows:
        base = next(r for r in rows if r["collector"] == row["collector"] and r["workers"] == min(args.workers))
        print(f"{row['collector']:<19} {row['workers']:>7} {row['primitives/s']:>13.2f} "
              f"{row['primitives/s'] / base['primitives/s']:>5.2f}x {row['steps/s']:>18.0f} "
              f"{row['steps/s'] / base['steps/s']:>5.2f}x")
    return rows


if __name__ == "__main__":
    main()
