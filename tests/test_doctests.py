"""The ``Examples:`` blocks of the package's docstrings run as doctests, so that the examples a
user copies cannot rot.

One case per module (``MUJOCO_GL`` is set by ``conftest.py`` before any simulator is imported);
a failure shows each failing example with what it printed.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest
import torch

import torchrl_raps

MODULES = sorted(
    name
    for _, name, _ in pkgutil.walk_packages(torchrl_raps.__path__, prefix="torchrl_raps.")
    if not name.endswith("__main__")
)
#: Examples that start worker processes or a robosuite model (tens of seconds): the full suite only.
SLOW = {"torchrl_raps.envs.batched", "torchrl_raps.training.workers", "torchrl_raps.envs.robosuite"}


def _examples(module_name: str) -> list[doctest.DocTest]:
    module = importlib.import_module(module_name)
    tests = doctest.DocTestFinder(exclude_empty=True).find(module, module_name)
    # a docstring re-exported from elsewhere is tested where it is defined
    return [t for t in tests if t.examples and t.filename == module.__file__]


def test_every_module_is_found():
    assert "torchrl_raps.training.config" in MODULES and "torchrl_raps.contract" in MODULES


@pytest.mark.parametrize(
    "module_name",
    [pytest.param(m, marks=pytest.mark.slow) if m in SLOW else m for m in MODULES],
)
def test_docstring_examples_run(module_name):
    torch.manual_seed(0)
    report: list[str] = []
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in _examples(module_name):
        runner.run(test, out=report.append)
    results = runner.summarize(verbose=False)
    assert results.failed == 0, "".join(report)
