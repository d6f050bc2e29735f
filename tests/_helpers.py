"""Shared test helpers: a toy robot under the primitive transform, stepped by primitive name."""

from __future__ import annotations

import numpy as np
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_raps.envs import ToyRobotEnv, primitive_transform_of
from torchrl_raps.primitives import full_library
from torchrl_raps.transforms import PrimitiveTransform


def toy_raps(task: str = "lift", *, randomize: bool = False, robot_kwargs=None, **transform_kwargs):
    robot = ToyRobotEnv(task, randomize=randomize, **(robot_kwargs or {}))
    return TransformedEnv(robot, PrimitiveTransform(full_library(), **transform_kwargs))


class Script:
    """Steps a RAPS env one named primitive at a time (``library.encode``), keeping the outputs.

    ``td`` is the state to start from (default: ``env.reset()``).
    """

    def __init__(self, env, td: TensorDictBase | None = None):
        self.env = env
        self.td = env.reset() if td is None else td
        self.outputs: list[TensorDictBase] = []

    @property
    def library(self):
        return primitive_transform_of(self.env).library

    @property
    def ee(self) -> np.ndarray:
        """The end effector's position now, in float64."""
        return ee(self.td)

    def __call__(self, name: str, *args: float) -> TensorDictBase:
        self.td["action"] = self.library.encode(name, *(float(a) for a in args))
        stepped = self.env.step(self.td)
        self.outputs.append(stepped["next"])
        self.td = step_mdp(stepped)
        return stepped["next"]


def ee(td) -> np.ndarray:
    return td["robot", "ee_pos"].numpy().astype(np.float64)


def load_recipe(relative_path: str):
    """Import a recipe script (``"examples/sac/sac.py"``) as a module, by path, once per session.

    The recipes are scripts, not a package; registering the module before running it lets its
    dataclasses resolve their annotations, and cloudpickle sends its functions (env factories) to
    worker processes by value, since a worker cannot import the module by name. As ``python
    script.py`` does, the script's directory goes on ``sys.path``, so that a recipe imports its
    neighbours (``examples/trainers/trainer_common.py``).
    """
    import importlib.util
    import sys
    from pathlib import Path

    import cloudpickle

    path = Path(__file__).resolve().parents[1] / relative_path
    name = "recipe_" + "_".join(path.with_suffix("").parts[-2:])
    if name not in sys.modules:
        if str(path.parent) not in sys.path:
            sys.path.insert(0, str(path.parent))
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        cloudpickle.register_pickle_by_value(module)
    return sys.modules[name]


def evaluations(run_dir) -> list[dict]:
    """The rows of a run's ``evaluations.csv``."""
    import csv
    from pathlib import Path

    with (Path(run_dir) / "evaluations.csv").open() as f:
        return list(csv.DictReader(f))


def logs_but_wall_clock(run_dir) -> dict:
    """Every CSV-logged scalar file's text and the evaluation rows, without the wall-clock.

    Two runs that did the same work give equal dicts (the wall-clock is the one thing that differs).
    """
    from pathlib import Path

    (logs,) = (Path(run_dir) / "logs").iterdir()
    texts = {p.relative_to(logs).as_posix(): p.read_text() for p in sorted(logs.rglob("*.csv"))}
    texts.pop("scalars/counters/wall_clock.csv")
    texts["evaluations"] = [
        {k: v for k, v in row.items() if k != "wall_clock"} for row in evaluations(run_dir)
    ]
    return texts
