"""Cross-robot transfer (the paper's real-robot section): a SAC policy trained on one Robosuite arm,
evaluated unchanged on others.

RAPS primitives are end-effector targets, and the default Robosuite observation is the same on
every arm (end effector, gripper opening, object: ``ROBOSUITE_OBSERVATIONS``), so a policy trained
on one arm can act on another as it is; the raw baseline reads the same observation and sends
end-effector deltas to the same OSC controller. What changes from arm to arm is how far and how
fast that controller moves the hand, and the gripper.

    python examples/sac/sac.py --preset raps --suite robosuite --task Lift --robot Panda \\
        --budget_minutes 30 --total_frames 100000000 --run_dir runs/lift-panda-raps
    python examples/transfer.py --run_dir runs/lift-panda-raps --episodes 20
    python examples/transfer.py --run_dir runs/lift-panda-raps --eval_robots Sawyer UR5e

It prints, and writes to ``<run_dir>/transfer.md``, one row per arm: its success rate over
``--episodes`` episodes of the deterministic policy (fresh object placements, seeded by
``--seed``), the training arm first. The checkpoint is the run's last snapshot
(``checkpoint.pt``; ``--checkpoint best`` for ``best_checkpoint.pt``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import torch

from torchrl_raps.envs import episode_horizon, primitive_transform_of
from torchrl_raps.envs.robosuite import ROBOSUITE_ROBOTS
from torchrl_raps.training import evaluate

sys.path.insert(0, str(Path(__file__).resolve().parent / "sac"))
import sac  # noqa: E402  (the recipe that trained the checkpoint: its config and make_agent)


def load_config(run_dir: Path) -> sac.SACConfig:
    """The run's ``SACConfig``, as ``config.json`` saved it (JSON lists back to tuples)."""
    path = run_dir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: --run_dir must be a run of examples/sac/sac.py")
    saved = json.loads(path.read_text())
    fields = {f.name: f for f in dataclasses.fields(sac.SACConfig)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items() if k in fields}
    values.update(resume=False, overwrite=False)
    cfg = sac.SACConfig(**values)
    if cfg.suite != "robosuite":
        raise ValueError(f"transfer is across Robosuite arms; {run_dir} trained on {cfg.suite!r}")
    return cfg


def build_env(cfg: sac.SACConfig, robot: str, seed: int):
    """The env the run trained on (the recipe's own ``build_env``), with another arm and seed."""
    return sac.build_env(dataclasses.replace(cfg, robot=robot, seed=seed))


def interface(env) -> dict:
    """What a policy reads and writes: observation entries and shapes, action shape, library."""
    try:
        library = primitive_transform_of(env).library.names
    except ValueError:  # raw actions
        library = None
    return {
        "observation": {
            str(key): tuple(spec.shape) for key, spec in env.observation_spec.items(True, True)
        },
        "action": {
            str(key): tuple(spec.shape) for key, spec in env.full_action_spec.items(True, True)
        },
        "library": library,
    }


def check_fits(saved: dict, built: dict, checkpoint: str, env: dict) -> None:
    """The checkpoint's tensors have the shapes of the agent built for the env, or an error that
    names both (a checkpoint of another action layout, library or observation)."""
    wrong = [
        f"{key}: checkpoint {tuple(saved[key].shape)}, env's agent {tuple(tensor.shape)}"
        for key, tensor in built.items()
        if key in saved and hasattr(tensor, "shape") and saved[key].shape != tensor.shape
    ]
    # the value estimator's gamma is set after the loss is built (make_value_estimator)
    missing = sorted(k for k in set(built) ^ set(saved) if not k.startswith("_value_estimator"))
    if wrong or missing:
        raise ValueError(
            f"{checkpoint} does not fit the env {env}: "
            + "; ".join(wrong[:4] + ([f"entries in one only: {missing[:4]}"] if missing else []))
        )


def main(argv: list[str] | None = None) -> list[tuple[str, float]]:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--run_dir", required=True, help="a run of examples/sac/sac.py")
    parser.add_argument(
        "--eval_robots", nargs="+", help="arms to evaluate on; default every other one"
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000, help="the eval envs' seed")
    parser.add_argument("--checkpoint", choices=("last", "best"), default="last")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")

    # ---- the trained run: its config, its arm, every arm named checked before anything is built
    run_dir = Path(args.run_dir)
    cfg = load_config(run_dir)
    trained_on = cfg.robot or "Panda"
    robots = args.eval_robots or [r for r in ROBOSUITE_ROBOTS if r != trained_on]
    unknown = [r for r in robots if r not in ROBOSUITE_ROBOTS]
    if unknown:
        raise ValueError(f"unknown robots {unknown}; Robosuite's arms: {list(ROBOSUITE_ROBOTS)}")
    robots = [trained_on] + [r for r in robots if r != trained_on]

    # ---- the agent as the recipe built it, with the checkpoint's weights
    reference = build_env(cfg, trained_on, args.seed)
    trained = interface(reference)
    actor, loss, _, rad, acting = sac.make_agent(cfg, reference)
    name = {"last": "checkpoint.pt", "best": "best_checkpoint.pt"}[args.checkpoint]
    snapshot = torch.load(run_dir / name, weights_only=False)
    check_fits(snapshot["loss"], loss.state_dict(), f"{run_dir / name}", trained)
    loss.load_state_dict(snapshot["loss"], strict=False)  # all but the estimator's gamma
    if rad is not None:
        rad.load_state_dict(snapshot["rad"])
    reference.close()

    # ---- every arm: the same interface, or an error naming both before any step; then episodes
    rows = []
    for robot in robots:
        env = build_env(cfg, robot, args.seed)
        mismatch = {k: (trained[k], v) for k, v in interface(env).items() if v != trained[k]}
        if mismatch:
            env.close()
            raise ValueError(
                f"{robot}'s env does not match the checkpoint trained on {trained_on}: "
                + "; ".join(f"{k}: trained {a}, {robot} {b}" for k, (a, b) in mismatch.items())
            )
        result = evaluate(
            env, acting, episodes=args.episodes, max_steps=episode_horizon(env), skip_repeats=False
        )
        rows.append((robot, result.success_rate))
        print(
            f"{robot}: success {result.success_rate:.2f} over {args.episodes} episodes", flush=True
        )
        env.close()

    lines = [
        f"# Transfer of {run_dir} ({cfg.action_space}, {cfg.suite} {cfg.task}, "
        f"trained on {trained_on}, {args.checkpoint} checkpoint)",
        "",
        "| arm | success rate |",
        "|---|---|",
        *(
            f"| {robot}{' (trained)' if robot == trained_on else ''} | {rate:.2f} |"
            for robot, rate in rows
        ),  # fmt: skip
        "",
        f"{args.episodes} episodes of the deterministic policy per arm, eval seed {args.seed}.",
    ]
    (run_dir / "transfer.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
