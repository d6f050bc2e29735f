"""The Kitchen arm under our physics and under the authors' (issue 18, audit row #16a).

The authors' ``franka_kitchen_ee_ctrl.xml`` keeps the arm's joint position servos (kp 870 / 120,
torques limited to 87 / 12 N m) with their ctrl at 0, so saturated torques pull every joint toward
0 against the mocap weld (solref 0.02), with no gravity compensation. This package turns the arm
servos off, compensates gravity and stiffens the weld (solref 0.01, torquescale 5):
``KitchenRobotEnv(physics="project" | "authors")``.

The same 20 primitive calls (moves and twists, seeded random args), each from the reset state, run
on both. Per call: the end effector's tracking error at the end of the call against the
primitive's own target (cm for moves; degrees for twists, and the twist's completion, the share of
the commanded turn achieved), and how far the two models' end poses are apart (cm, degrees).

    MUJOCO_GL=egl python benchmarks/kitchen_physics.py --task microwave --calls 20
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from torchrl_raps.envs import make_env, primitive_transform_of  # noqa: E402
from torchrl_raps.primitives.quaternion import quat_angle_between  # noqa: E402

MOVES = ("go_to_pose", "lift", "drop", "push", "pull", "shift_left", "shift_right")
TWISTS = ("x_twist", "y_twist")


def draw_calls(library, calls: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """``calls`` (name, normalised args) pairs, moves and twists alternating in kind."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(calls):
        name = str(rng.choice(TWISTS if i % 3 == 2 else MOVES))
        out.append((name, rng.uniform(-1.0, 1.0, library.primitive(name).num_args)))
    return out


def run_call(env, name: str, normalised: np.ndarray) -> dict:
    """One call from the reset state: its end pose, its target, the errors."""
    robot, library = env.base_env, primitive_transform_of(env).library
    td = env.reset()
    start = robot.robot_state()
    primitive = library.primitive(name)
    physical = primitive.to_physical(normalised)
    (phase,) = (p.resolve(start, robot.robot_spec) for p in primitive.phases(start, physical))
    td["action"] = library.encode(name, *physical.tolist())
    env.step(td)
    end = robot.robot_state()
    row = {"name": name, "ee": end.ee_pos.copy(), "quat": end.ee_quat.copy()}
    if phase.position is not None:
        row["error_cm"] = 100 * float(np.linalg.norm(end.ee_pos - phase.position))
        row["asked_cm"] = 100 * float(np.linalg.norm(phase.position - start.ee_pos))
    if phase.orientation is not None:
        asked = math.degrees(quat_angle_between(start.ee_quat, phase.orientation))
        left = math.degrees(quat_angle_between(end.ee_quat, phase.orientation))
        row.update(error_deg=left, asked_deg=asked, completion=1.0 - left / max(asked, 1e-9))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="microwave")
    parser.add_argument("--calls", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = {}
    for physics in ("project", "authors"):
        env = make_env("kitchen", args.task, seed=args.seed, physics=physics)
        calls = draw_calls(primitive_transform_of(env).library, args.calls, args.seed)
        rows[physics] = [run_call(env, name, a) for name, a in calls]
        env.close()
    print("| call | primitive | asked | error, ours | error, authors' | twist done, ours / "
          "authors' | end poses apart |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    apart_cm, apart_deg = [], []
    for i, (ours, theirs) in enumerate(zip(rows["project"], rows["authors"])):
        cm = 100 * float(np.linalg.norm(ours["ee"] - theirs["ee"]))
        deg = math.degrees(quat_angle_between(ours["quat"], theirs["quat"]))
        apart_cm.append(cm)
        apart_deg.append(deg)
        if "error_cm" in ours:
            asked = f"{ours['asked_cm']:.1f} cm"
            errors = f"{ours['error_cm']:.2f} cm | {theirs['error_cm']:.2f} cm | -"
        else:
            asked = f"{ours['asked_deg']:.1f} deg"
            errors = (
                f"{ours['error_deg']:.2f} deg | {theirs['error_deg']:.2f} deg | "
                f"{ours['completion']:.3f} / {theirs['completion']:.3f}"
            )
        print(f"| {i} | {ours['name']} | {asked} | {errors} | {cm:.2f} cm, {deg:.2f} deg |")
    print(
        f"\nend poses apart: position max {max(apart_cm):.2f} cm (median "
        f"{float(np.median(apart_cm)):.2f}), orientation max {max(apart_deg):.2f} deg (median "
        f"{float(np.median(apart_deg)):.2f}); the switch rule is 1 cm or 3 deg"
    )


if __name__ == "__main__":
    main()
