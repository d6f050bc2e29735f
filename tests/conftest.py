"""Headless rendering (MUJOCO_GL, for the tests and the doctests of tests/test_doctests.py) and one
torch thread, set before any simulator or test module is imported. The ``slow`` marker is declared
in pyproject.toml."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("RL_WARNINGS", "0")
# the Ray tests bind loopback only (Ray reads this when it is first imported)
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
    yield
