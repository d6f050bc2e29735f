"""The README's code runs as written: the "Primitives on your own env" example on TorchRL's
GymWrapper.
"""

from __future__ import annotations

import re
from pathlib import Path

import torch
from torchrl.envs.utils import check_env_specs

from torchrl_raps.envs import primitive_transform_of

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_block(containing: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    matches = [b for b in blocks if containing in b]
    assert len(matches) == 1, (
        f"expected one README python block with {containing!r}, found {len(matches)}"
    )
    return matches[0]


def test_the_gym_wrapper_example_builds_checks_and_runs_primitives():
    namespace: dict = {}
    exec(compile(_python_block("GymWrapper"), "README.md", "exec"), namespace)
    env = namespace["env"]
    check_env_specs(env)
    td = env.reset()
    library = namespace["library"]
    start = td["robot", "ee_pos"].clone()
    td["action"] = library.encode("lift", 0.1)  # one named primitive, through the user's own stack
    out = env.step(td)["next"]
    assert int(out["low_level_steps"]) > 1
    assert float(out["robot", "ee_pos"][2] - start[2]) > 0.02  # the hand went up
    assert torch.isfinite(out["reward"]).all()
    env.close()


def test_the_use_example_runs_a_named_primitive_with_the_library_built_first():
    namespace: dict = {}
    exec(compile(_python_block('make_library("toy"'), "README.md", "exec"), namespace)
    out, library, env = namespace["out"], namespace["library"], namespace["env"]
    # the library handed in is the one the env runs
    assert primitive_transform_of(env).library is library
    assert int(out["primitive"]) == library.index("lift")
    assert int(out["low_level_steps"]) > 1
    assert float(out["robot", "ee_pos"][2] - namespace["td"]["robot", "ee_pos"][2]) > 0.02
    env.close()
