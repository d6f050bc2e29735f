"""Faults: simulator blow-ups mid-primitive, non-finite robot states, and batched workers that die.

- a NaN forced into ``qpos`` mid-primitive (toy and Metaworld) ends the call truncated with the
  instability warning; the next reset gives the same episode as a fresh env's;
- a NaN robot state (from the env, or the simulator) truncates the same way instead of raising
  ``ValueError: raw action must be finite``;
- a ``CheckedParallelEnv`` / ``make_collector`` worker that raises, calls ``os._exit`` or is
  SIGKILLed surfaces in this process as ``WorkerFailedError`` (with its traceback), within a
  bounded time.
"""

from __future__ import annotations

import functools
import logging
import os
import signal
import time
from contextlib import contextmanager

import numpy as np
import pytest
import torch
from torchrl.envs import Compose, SerialEnv, Transform, TransformedEnv

from torchrl_raps.contract import RobotState
from torchrl_raps.envs import EnvFactory, ToyRobotEnv, make_env, primitive_transform_of
from torchrl_raps.primitives import full_library
from torchrl_raps.training import CheckedParallelEnv, WorkerFailedError, make_collector
from torchrl_raps.transforms import PrimitiveTransform

BOUND_S = 60  # a failure must surface well within this


class _Records(logging.Handler):
    def __init__(self):
        super().__init__()
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


@contextmanager
def _warnings():
    records = _Records()
    logger = logging.getLogger("torchrl")  # torchrl's logger does not propagate to pytest's capture
    logger.addHandler(records)
    try:
        yield records.messages
    finally:
        logger.removeHandler(records)


@contextmanager
def _deadline(seconds: int):
    """Fail (rather than hang) when the block runs past ``seconds``."""

    def expired(signum, frame):
        raise TimeoutError(f"did not finish within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _nan_qpos_at(robot, step: int) -> None:
    """Make the robot's simulator write NaN into qpos just before its ``step``-th low-level step."""
    apply = robot._sim_apply
    count = [0]

    def faulty(action):
        count[0] += 1
        if count[0] == step:
            robot.data.qpos[:] = np.nan
        apply(action)

    robot._sim_apply = faulty


def _mid_args(lib, name):
    primitive = lib.primitive(name)
    return [0.5 * (lo + hi) for lo, hi in zip(primitive.low, primitive.high)]


# ---------------------------------------------------------------- (a) NaN qpos mid-primitive
def _check_instability_mid_primitive(suite: str, task: str, name: str) -> None:
    env = make_env(suite, task, seed=0)
    fresh = make_env(suite, task, seed=0)
    try:
        lib = primitive_transform_of(env).library
        action = lib.encode(name, *_mid_args(lib, name))
        _nan_qpos_at(env.base_env, 5)
        td = env.reset()
        with _warnings() as messages:
            out = env.step(td.set("action", action))["next"]
        assert out["truncated"].item() and out["done"].item() and not out["terminated"].item()
        assert out["low_level_steps"].item() == 5  # the call ended at the blow-up, not at H_k
        assert not out["success"].item() and out["reward"].item() == 0.0
        assert torch.isfinite(out["observation"]).all()
        assert (
            sum("simulator unstable" in m and "truncating the episode" in m for m in messages) == 1
        )
        # nothing after it is corrupted: the next episode is a fresh env's second episode
        fresh_td = fresh.reset()
        fresh.step(fresh_td.set("action", action))
        again, fresh_again = env.reset(), fresh.reset()
        for key in ("observation", ("robot", "ee_pos"), "grip_command", "step_count"):
            torch.testing.assert_close(again[key], fresh_again[key])
        with _warnings() as messages:
            out = env.step(again.set("action", action))["next"]
        fresh_out = fresh.step(fresh_again.set("action", action))["next"]
        assert not messages
        assert not out["done"].item()
        for key in ("observation", "low_level_steps", "grip_command", "reward"):
            torch.testing.assert_close(out[key], fresh_out[key])
    finally:
        env.close()
        fresh.close()


def test_toy_instability_mid_primitive_truncates_and_the_next_episode_is_clean():
    _check_instability_mid_primitive("toy", "lift", "lift")


@pytest.mark.slow
def test_metaworld_instability_mid_primitive_truncates_and_the_next_episode_is_clean(
    monkeypatch, tmp_path
):
    pytest.importorskip("metaworld")
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    _check_instability_mid_primitive("metaworld", "drawer-close", "lift")


# ---------------------------------------------------------------- (b) NaN robot state
def _nan_state_from(robot, call: int) -> None:
    """From the robot's ``call``-th state read on, its end-effector position is NaN."""
    read = robot._sim_robot_state
    count = [0]

    def faulty():
        count[0] += 1
        state = read()
        if count[0] >= call:
            return RobotState(np.full(3, np.nan), state.ee_quat, state.gripper)
        return state

    robot._sim_robot_state = faulty


@pytest.mark.parametrize("call, steps", [(1, 1), (6, 5)], ids=["at-start", "mid-call"])
def test_nan_robot_state_on_the_fast_path_truncates_instead_of_raising(call, steps):
    robot = ToyRobotEnv("lift", randomize=False)
    env = TransformedEnv(robot, PrimitiveTransform(full_library()))
    td = env.reset()
    _nan_state_from(robot, call)
    robot._step_state.robot = None  # drop the cached reset state: read 1 is the primitive's first
    qpos = robot.data.qpos.copy()
    with _warnings() as messages:
        out = env.step(td.set("action", env.transform.library.encode("lift", 0.1)))["next"]
    assert out["truncated"].item() and out["done"].item() and not out["terminated"].item()
    assert out["low_level_steps"].item() == steps
    assert [
        m
        for m in messages
        if "simulator unstable (robot state not finite" in m
        and "truncating the episode" in m
        and m.startswith("ToyRobotEnv")
    ], messages
    assert len(messages) == 1
    if call == 1:  # the held step: the hand did not move
        np.testing.assert_allclose(robot.data.qpos[:3], qpos[:3], atol=1e-3)
    robot._sim_robot_state = type(robot)._sim_robot_state.__get__(robot)
    again = env.reset()
    assert torch.isfinite(again["robot", "ee_pos"]).all()
    out = env.step(again.set("action", env.transform.library.encode("lift", 0.1)))["next"]
    assert not out["done"].item() and out["low_level_steps"].item() == 100


class _NaNEePos(Transform):
    """An env that breaks: NaN ``("robot", "ee_pos")`` from the robot's ``after``-th step on.

    It counts the base robot's own steps, as the PrimitiveTransform's parent holds a copy of it.
    """

    def __init__(self, after: int):
        super().__init__()
        self.after = after

    def _step(self, tensordict, next_tensordict):
        if self.parent.base_env.episode_steps >= self.after:
            next_tensordict.set(("robot", "ee_pos"), torch.full((3,), float("nan")))
        return next_tensordict


def test_nan_ee_pos_from_the_env_on_the_generic_path_truncates():
    robot = ToyRobotEnv("lift", randomize=False)
    env = TransformedEnv(robot, Compose(_NaNEePos(after=3), PrimitiveTransform(full_library())))
    td = env.reset()
    with _warnings() as messages:
        out = env.step(td.set("action", env.transform[-1].library.encode("lift", 0.1)))["next"]
    assert out["truncated"].item() and out["done"].item()
    assert out["low_level_steps"].item() == 3
    assert len(messages) == 1 and "robot state not finite" in messages[0]


def _toy_raps_env(nan_after: int | None = None):
    env = make_env("toy", "lift", seed=0)
    if nan_after is not None:
        env.insert_transform(0, _NaNEePos(after=nan_after))
    return env


def test_nan_state_in_one_env_of_a_serial_env_truncates_only_that_env():
    env = SerialEnv(2, [functools.partial(_toy_raps_env), functools.partial(_toy_raps_env, 2)])
    try:
        td = env.reset()
        lib = full_library()
        td["action"] = torch.stack([lib.encode("lift", 0.1)] * 2)
        with _warnings() as messages:
            out = env.step(td)["next"]
        assert out["truncated"].reshape(-1).tolist() == [False, True]
        assert out["low_level_steps"].reshape(-1).tolist() == [100, 2]
        assert len(messages) == 1 and "robot state not finite" in messages[0]
    finally:
        env.close()


# ---------------------------------------------------------------- (c) dying workers
class _Fail(Transform):
    """Fails the worker at its ``at``-th step: ``raise``, ``exit`` (``os._exit``) or ``kill``."""

    def __init__(self, mode: str, at: int = 2):
        super().__init__()
        self.mode, self.at, self.steps = mode, at, 0

    def _step(self, tensordict, next_tensordict):
        self.steps += 1
        if self.steps >= self.at:
            if self.mode == "raise":
                raise RuntimeError("a worker's env broke (test)")
            if self.mode == "exit":
                os._exit(3)
            os.kill(os.getpid(), signal.SIGKILL)
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        return tensordict_reset


def _failing_env(mode: str | None, seed: int = 0):
    env = EnvFactory("toy", "reach", make_env_kwargs={"seed": seed})()
    if mode is not None:
        env.append_transform(_Fail(mode))
    return env


@pytest.mark.slow
@pytest.mark.parametrize(
    "mode, expected",
    [
        (
            "raise",
            (
                r"worker 1 \(pid \d+\) failed during step \(exit code 1\); its traceback:(.|\n)*"
                r"RuntimeError: a worker's env broke \(test\)"
            ),
        ),
        (
            "exit",
            r"worker 1 \(pid \d+\) died during step \(exit code 3\) and left no Python traceback",
        ),
        (
            "kill",
            r"worker 1 \(pid \d+\) died during step \(killed by SIGKILL\) and left no Python "
            r"traceback",
        ),
    ],
)
def test_parallel_env_worker_failure_surfaces_with_its_traceback(mode, expected):
    env = CheckedParallelEnv(
        2, [functools.partial(_failing_env, None, 0), functools.partial(_failing_env, mode, 1)]
    )
    with _deadline(BOUND_S):
        td = env.reset()
        start = time.monotonic()
        with pytest.raises(WorkerFailedError, match=expected) as info:
            for _ in range(5):
                td = env.rand_step(td)
        assert time.monotonic() - start < BOUND_S
        error = info.value
        assert error.worker == 1 and isinstance(error.__cause__, Exception)
        if mode == "raise":
            assert isinstance(error.worker_exception, RuntimeError)
            assert "test_faults.py" in error.worker_traceback
        else:
            assert error.worker_traceback is None
        with pytest.raises(RuntimeError, match="stopped after a worker failure"):
            env.rand_step(td)
        env.close()  # no masked "cannot close a process" error


def _env_that_fails_in_workers():
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        raise ValueError("this env cannot be built in a worker (test)")
    return _failing_env(None)


@pytest.mark.slow
def test_parallel_env_failure_while_building_a_worker_env_surfaces():
    with _deadline(BOUND_S):
        env = CheckedParallelEnv(2, _env_that_fails_in_workers)  # the metadata env builds here
        with pytest.raises(
            WorkerFailedError,
            match=r"failed during start-up(.|\n)*while building the env(.|\n)*"
            r"cannot be built in a worker",
        ):
            env.reset()
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sync", "async"])
def test_collector_worker_exception_surfaces_with_its_traceback(kind):
    with _deadline(BOUND_S):
        collector = make_collector(
            functools.partial(_failing_env, "raise"),
            kind=kind,
            num_workers=2,
            frames_per_batch=4,
            total_frames=40,
        )
        with pytest.raises(
            WorkerFailedError, match=r"failed during collection(.|\n)*a worker's env broke"
        ):
            for _ in collector:
                pass
        collector.shutdown()


@pytest.mark.slow
def test_collector_worker_that_cannot_build_its_env_surfaces_with_its_traceback():
    expected = r"failed during start-up(.|\n)*cannot be built in a worker \(test\)"
    with _deadline(BOUND_S), pytest.raises(WorkerFailedError, match=expected):
        collector = make_collector(
            _env_that_fails_in_workers,
            kind="sync",
            num_workers=2,
            frames_per_batch=4,
            total_frames=8,
        )
        for _ in collector:
            pass
