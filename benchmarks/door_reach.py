"""Can the Robosuite Door's primitives open it? A scripted probe of the handle and the latch.

The door opens (success) when its hinge passes 0.3 rad; with robosuite's default ``use_latch``
(the authors' too) the handle is a lever that must be turned before the hinge moves. This script
reads the handle's position at reset (as a scripted policy would; a learned one never does) and:

1. drives ``go_to_pose`` at a point 5 cm above the handle, ``--calls`` times, printing how far the
   end effector stays from it, and which bodies touch the hand there;
2. runs a few scripted plans from there (grasp the bar from above, turn the lever, pull the door
   towards the robot; or press the lever with closed fingers and drag it), printing the hinge and
   the lever angle after each primitive, and whether any plan succeeds.

    python benchmarks/door_reach.py
    python benchmarks/door_reach.py --robot Sawyer --seed 1
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import torch
from torchrl.envs.utils import step_mdp

from torchrl_raps.envs import make_env, primitive_transform_of

#: (where go_to_pose puts the end effector, from the handle; the primitives after it)
PLANS = {
    "top grasp, pull": ((0, 0, 0.05), [("top_z_grasp", 0.06), ("shift_right", 0.2)]),
    "top grasp, turn, pull": (
        (0, 0, 0.05),
        [("top_z_grasp", 0.06), ("drop", 0.04), ("shift_right", 0.2)],
    ),
    "deep top grasp, turn, pull": (
        (0, 0, 0.03),
        [("top_z_grasp", 0.08), ("drop", 0.04), ("shift_right", 0.2)],
    ),
    "grasp near the pivot, turn, pull": (
        (0.04, 0, 0.05),
        [("top_z_grasp", 0.06), ("drop", 0.03), ("shift_right", 0.2)],
    ),
    "press the bar's end, drag": (
        (-0.05, 0, 0.05),
        [("grasp",), ("drop", 0.08), ("shift_right", 0.2)],
    ),
}


class Door:
    """The RAPS Door env, one named primitive at a time."""

    def __init__(self, robot: str, seed: int):
        self.env = make_env("robosuite", "Door", seed=seed, robot=robot)
        self.robosuite = self.env.base_env.robosuite_env
        self.library = primitive_transform_of(self.env).library
        self.td = self.env.reset()

    def reset(self) -> None:
        self.td = self.env.reset()

    @property
    def ee(self) -> np.ndarray:
        return self.td["robot", "ee_pos"].double().numpy()

    @property
    def handle(self) -> np.ndarray:
        return self.env.base_env.object_pos

    def angles(self) -> tuple[float, float]:
        """(hinge, lever) in rad."""
        qpos = self.robosuite.sim.data.qpos
        return float(qpos[self.robosuite.hinge_qpos_addr]), float(
            qpos[self.robosuite.handle_qpos_addr]
        )

    def __call__(self, name: str, *args: float):
        self.td["action"] = self.library.encode(name, *(float(a) for a in args))
        out = self.env.step(self.td)
        self.td = step_mdp(out)
        return out["next"]

    def hand_contacts(self) -> list[str]:
        """The contacts of the gripper with anything but itself, as 'geom | geom'."""
        model, data = self.robosuite.sim.model._model, self.robosuite.sim.data._data
        names = []
        for contact in data.contact[: data.ncon]:
            pair = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or str(g)
                    for g in (contact.geom1, contact.geom2)]  # fmt: skip
            if sum(name.startswith("gripper") for name in pair) == 1:
                names.append(" | ".join(pair))
        return names


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", default="Panda")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calls", type=int, default=4, help="go_to_pose calls at the handle")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    door = Door(args.robot, args.seed)

    target = door.handle + [0.0, 0.0, 0.05]
    print(
        f"{args.robot}, seed {args.seed}: handle at {np.round(door.handle, 3)}; go_to_pose to "
        "5 cm above it, the end effector's offset from that point after each call (m):"
    )
    for call in range(args.calls):
        door("go_to_pose", *(target - door.ee))
        print(f"  call {call + 1}: {np.round(door.ee - target, 3)}")
    print("  the hand touches:", ", ".join(door.hand_contacts()) or "nothing")

    results = {}
    print("\nplan: after each primitive, hinge / lever angle (rad); success at hinge > 0.3")
    for name, (offset, steps) in PLANS.items():
        door.reset()
        for _ in range(2):
            door("go_to_pose", *(door.handle + offset - door.ee))
        log, success = [], False
        for step in steps:
            out = door(*step)
            hinge, lever = door.angles()
            success |= bool(out["success"].item())
            log.append(f"{step[0]} {hinge:.2f} / {lever:.2f}")
        results[name] = {"success": success, "hinge": hinge}
        print(f"  {name}: {'; '.join(log)}{'  SUCCESS' if success else ''}")
    print(f"\n{sum(r['success'] for r in results.values())} of {len(results)} plans open the door")
    door.env.close()
    return results


if __name__ == "__main__":
    main()
