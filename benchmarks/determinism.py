"""Determinism: same seed, two fresh processes, bit-identical RAPS trajectories; per-suite results.

For each suite, two child processes each run ``--episodes`` RAPS episodes under a random policy
drawn from a seeded numpy generator (independent of the env), alone (``make_env(seed=s)``) and in a
``ParallelEnv(2)`` seeded through ``set_seed(s)``; observations, robot state, rewards, low-level
step counts, success and done are hashed in the child (``torchrl_raps.training.determinism``). The
first child also runs the env with seed ``s + 1`` (same policy) and the policy with seed ``1`` (same
env seed): those must differ (except where a suite's env ignores its seed: Kitchen resets to one
fixed state); those comparisons run ``min(episodes, 3)`` episodes. Where two same-seed runs differ,
the saved arrays give the largest drift per key.

Examples::

    python benchmarks/determinism.py                      # 20 episodes per suite, all suites
    python benchmarks/determinism.py --episodes 3 --suites toy,kitchen --pixels
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from torchrl_raps.training.determinism import digest_in_subprocess, max_drift  # noqa: E402

DEFAULT_TASKS = {
    "toy": "lift",
    "metaworld": "drawer-close",
    "robosuite": "Lift",
    "kitchen": "microwave",
}


def check_suite(
    suite: str, task: str, episodes: int, seed: int, pixels: bool, workdir: str
) -> dict:
    """Digests of same-seed runs in two processes, plus the other-seed runs; drift on mismatch."""
    base = dict(suite=suite, task=task, episodes=episodes, from_pixels=pixels)

    def path(name: str) -> str:
        return os.path.join(workdir, f"{suite}-{name}.npz")

    start = time.perf_counter()
    first = digest_in_subprocess(
        [
            dict(base, seed=seed, save=path("single-a")),
            dict(base, seed=seed, workers=2, save=path("parallel-a")),
            dict(base, seed=seed + 1, episodes=min(episodes, 3)),
            dict(base, seed=seed, policy_seed=1, episodes=min(episodes, 3)),
            dict(base, seed=seed, episodes=min(episodes, 3)),  # what the two above are compared to
        ]
    )
    second = digest_in_subprocess(
        [
            dict(base, seed=seed, save=path("single-b")),
            dict(base, seed=seed, workers=2, save=path("parallel-b")),
        ]
    )
    result = {
        "suite": suite,
        "task": task,
        "wall_s": time.perf_counter() - start,
        "single_identical": first[0] == second[0],
        "parallel_identical": first[1] == second[1],
        "workers_differ": first[1]["worker0"] != first[1]["worker1"],
        # over the first min(episodes, 3) episodes
        "other_env_seed_differs": first[2]["all"] != first[4]["all"],
        "other_policy_seed_differs": first[3]["all"] != first[4]["all"],
        "single_digest": first[0]["all"],
        "parallel_digest": first[1]["all"],
    }
    for kind in ("single", "parallel"):
        if not result[f"{kind}_identical"]:
            a, b = (dict(np.load(path(f"{kind}-{x}"))) for x in "ab")
            drift = {k: v for k, v in max_drift(a, b).items() if v != 0.0}
            result[f"{kind}_drift"] = drift
            result[f"{kind}_keys_differ"] = sorted(
                k
                for k in first[0 if kind == "single" else 1]
                if first[0 if kind == "single" else 1][k] != second[0 if kind == "single" else 1][k]
            )
    return result


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--episodes", type=int, default=20, help="RAPS episodes per run (per worker)"
    )
    parser.add_argument("--suites", default="toy,metaworld,robosuite,kitchen")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pixels", action="store_true", help="hash the rendered pixels too")
    args = parser.parse_args(argv)
    suites = [s.strip() for s in args.suites.split(",") if s.strip()]
    unknown = [s for s in suites if s not in DEFAULT_TASKS]
    if unknown:
        parser.error(f"unknown suites {unknown}; valid: {list(DEFAULT_TASKS)}")
    print(
        f"determinism: {args.episodes} RAPS episodes per run, seed {args.seed}, "
        f"pixels {'on' if args.pixels else 'off'}; two processes per suite"
    )
    results = []
    failed = False
    with tempfile.TemporaryDirectory() as workdir:
        for suite in suites:
            r = check_suite(
                suite, DEFAULT_TASKS[suite], args.episodes, args.seed, args.pixels, workdir
            )
            results.append(r)
            verdict = lambda ok: "identical" if ok else "DIFFER"  # noqa: E731
            print(
                f"{suite:9s} {r['task']:13s} single: {verdict(r['single_identical'])} "
                f"({r['single_digest']})"
                f"  ParallelEnv(2): {verdict(r['parallel_identical'])} ({r['parallel_digest']}), "
                f"workers differ: {r['workers_differ']}  other env seed differs: "
                f"{r['other_env_seed_differs']}  other policy seed differs: "
                f"{r['other_policy_seed_differs']}  [{r['wall_s']:.0f} s]",
                flush=True,
            )
            for kind in ("single", "parallel"):
                if f"{kind}_drift" in r:
                    failed = True
                    print(
                        f"    {kind} keys that differ: {r[f'{kind}_keys_differ']}; max |drift|: "
                        f"{r[f'{kind}_drift']}"
                    )
    if failed:
        sys.exit(1)
    return results


if __name__ == "__main__":
    main()
