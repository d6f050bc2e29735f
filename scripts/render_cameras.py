"""Save each suite's first frame from its stock camera and from the authors' (README, "Cameras").

MUJOCO_GL=egl python scripts/render_cameras.py --out docs/cameras
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio  # noqa: E402
import numpy as np  # noqa: E402

from torchrl_raps.envs import make_env  # noqa: E402

#: suite, task, its stock camera
CASES = [("metaworld", "drawer-open", "corner"), ("robosuite", "Lift", "agentview"),
         ("robosuite", "Door", "agentview")]  # fmt: skip


def first_frame(suite: str, task: str, camera: str, size: int) -> np.ndarray:
    env = make_env(suite, task, action_space="raw", seed=0, camera=camera)
    try:
        env.reset()
        robot = env.base_env if hasattr(env, "base_env") else env
        return robot.render(size)
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/cameras")
    parser.add_argument("--size", type=int, default=128)
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for suite, task, stock in CASES:
        frames = [first_frame(suite, task, camera, args.size) for camera in (stock, "paper")]
        path = out / f"{suite}_{task.lower()}.png"
        imageio.imwrite(path, np.concatenate(frames, axis=1))  # stock | the authors'
        print(path)


if __name__ == "__main__":
    main()
