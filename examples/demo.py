"""Scripted RAPS demo on the toy robot: pick the block up with four named primitives.

Prints what each primitive did (low-level steps, reward) and where the end effector, the gripper
and the block went. No learning: the policy here is a script written with ``library.encode``.

    python examples/demo.py
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.envs.utils import step_mdp

from torchrl_raps import make_env, primitive_transform_of


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    env = make_env("toy", "lift", seed=args.seed, tolerance=0.003)
    library = primitive_transform_of(env).library
    robot = env.base_env
    td = env.reset()
    torchrl_logger.info(f"library: {library}")

    hand, block = td["robot", "ee_pos"].numpy(), robot.block_pos
    # the script reads the block position once, as a policy would see it in its observation
    script = [
        ("top_grasp", (block[0] - hand[0], block[1] - hand[1], hand[2] - block[2], 1.0)),
        ("lift", (0.1,)),
        ("go_to_pose", (-0.1, 0.0, 0.0)),
        ("release", (1.0,)),
    ]
    total_reward = 0.0
    for name, primitive_args in script:
        td["action"] = library.encode(name, *primitive_args)
        stepped = env.step(td)
        out = stepped["next"]
        total_reward += out["reward"].item()
        args_text = ", ".join(f"{a:+.3f}" for a in primitive_args)
        torchrl_logger.info(
            f"{name}({args_text}): {out['low_level_steps'].item():3d} low-level steps, "
            f"ee -> {np.round(out['robot', 'ee_pos'].numpy(), 3)}, "
            f"gripper {out['robot', 'gripper'].item():.2f}, block -> "
            f"{np.round(robot.block_pos, 3)}, "
            f"reward {out['reward'].item():.0f}, success {bool(out['success'].item())}"
        )
        td = step_mdp(stepped)
    torchrl_logger.info(
        f"episode reward {total_reward:.0f}: each primitive during which the block was 5 cm up "
        "pays 1"
    )
    env.close()


if __name__ == "__main__":
    main()
