"""Batched RAPS envs check every env's action before any env steps (HybridActionCheck).

A bad action in env 1 of a ``SerialEnv(2)``/``ParallelEnv(2)`` must raise before env 0 runs its
primitive: env 0's simulator state (qpos, qvel) is compared before and after.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv

from torchrl_raps.envs import EnvFactory
from torchrl_raps.primitives import full_library
from torchrl_raps.training.workers import CheckedParallelEnv, make_batched_env
from torchrl_raps.transforms import HybridActionCheck, decode_hybrid_action

LIB = full_library()
K, A = LIB.num_primitives, LIB.num_args


def _factory(layout: str = "flat") -> EnvFactory:
    return EnvFactory("toy", "lift", make_env_kwargs={"seed": 0, "layout": layout})


def _sim_state(env) -> list[tuple[np.ndarray, np.ndarray]]:
    """(qpos, qvel) of each sub-env, read in its own process for a ParallelEnv."""
    batched = env.base_env
    if isinstance(batched, ParallelEnv):
        return [(np.array(q), np.array(v)) for q, v in zip(batched.data.qpos, batched.data.qvel)]
    return [(e.base_env.data.qpos.copy(), e.base_env.data.qvel.copy()) for e in batched._envs]


def _good_flat() -> torch.Tensor:
    return torch.stack([LIB.encode("lift", 0.05), LIB.encode("lift", 0.05)])


def _bad_flat(kind: str) -> torch.Tensor:
    action = _good_flat()
    if kind == "nan score":
        action[1, 0] = float("nan")
    elif kind == "inf arg":
        action[1, K + 3] = float("inf")
    return action


def _composite(primitive_1: torch.Tensor) -> TensorDict:
    """Env 0 lifts; env 1 gets ``primitive_1``."""
    onehot = torch.zeros(2, K, dtype=torch.int64)
    onehot[0, LIB.index("lift")] = 1
    onehot[1] = primitive_1
    return TensorDict({"primitive": onehot, "args": torch.zeros(2, A)}, batch_size=[2])


FLAT_CASES = [("nan score", "finite"), ("inf arg", "finite")]


def _assert_rejected_without_stepping(env, td, match: str) -> None:
    before = _sim_state(env)
    with pytest.raises(ValueError, match=match):
        env.step(td)
    after = _sim_state(env)
    for (q0, v0), (q1, v1) in zip(before, after):
        np.testing.assert_array_equal(q1, q0)
        np.testing.assert_array_equal(v1, v0)


@pytest.mark.parametrize("kind, match", FLAT_CASES)
def test_serial_env_bad_flat_action_in_env_1_leaves_env_0_untouched(kind, match):
    env = make_batched_env(_factory(), 2, parallel=False)
    try:
        td = env.reset()
        td["action"] = _bad_flat(kind)
        _assert_rejected_without_stepping(env, td, match)
        td["action"] = _good_flat()  # still works, and both envs ran their primitive
        out = env.step(td)["next"]
        assert out["low_level_steps"].reshape(-1).tolist() == [100, 100]
    finally:
        env.close()


@pytest.mark.parametrize(
    "primitive_1, match",
    [
        (torch.zeros(K, dtype=torch.int64), r"one-hot of shape \(14,\)"),
        (torch.full((K,), 1, dtype=torch.int64), r"one-hot of shape \(14,\)"),
        (2 * torch.eye(K, dtype=torch.int64)[0], r"one-hot of shape \(14,\)"),
    ],
)
def test_serial_env_non_one_hot_primitive_in_env_1_leaves_env_0_untouched(primitive_1, match):
    env = make_batched_env(_factory("composite"), 2, parallel=False)
    try:
        td = env.reset()
        td["action"] = _composite(primitive_1)
        _assert_rejected_without_stepping(env, td, match)
    finally:
        env.close()


def test_serial_env_without_the_check_loses_env_0s_primitive():
    """What the check is for: the stock SerialEnv steps env 0 before env 1 raises."""
    env = TransformedEnv(SerialEnv(2, _factory()))
    try:
        td = env.reset()
        before = _sim_state(env)
        td["action"] = _bad_flat("nan score")
        with pytest.raises(ValueError, match="finite"):
            env.step(td)
        assert not np.array_equal(_sim_state(env)[0][0], before[0][0])  # env 0 moved
    finally:
        env.close()


@pytest.mark.slow
def test_parallel_env_bad_action_in_env_1_leaves_env_0_untouched():
    env = make_batched_env(_factory(), 2, parallel=True)
    try:
        assert isinstance(env.base_env, CheckedParallelEnv)
        td = env.reset()
        for kind, match in FLAT_CASES:
            td["action"] = _bad_flat(kind)
            _assert_rejected_without_stepping(env, td, match)
        td["action"] = torch.zeros(2, 5)  # out of layout: shape
        _assert_rejected_without_stepping(env, td, r"flat action Bounded\(-1, 1, \(2, 37\)\)")
        td["action"] = _good_flat().to(torch.int64)
        _assert_rejected_without_stepping(env, td, "floating point")
        td["action"] = _good_flat()
        out = env.step(td)["next"]
        assert out["low_level_steps"].reshape(-1).tolist() == [100, 100]
    finally:
        env.close()


def test_the_check_is_the_transforms_own_validation():
    """HybridActionCheck and PrimitiveTransform run the same function: same message either way."""
    td = TensorDict({"action": _bad_flat("nan score")}, batch_size=[2])
    with pytest.raises(ValueError) as from_function:
        decode_hybrid_action(LIB, "flat", td)
    env = make_batched_env(_factory(), 2, parallel=False)
    try:
        reset = env.reset()
        reset["action"] = td["action"]
        with pytest.raises(ValueError) as from_env:
            env.step(reset)
    finally:
        env.close()
    assert str(from_env.value) == str(from_function.value)
    decisions = decode_hybrid_action(
        LIB, "flat", TensorDict({"action": _good_flat()}, batch_size=[2])
    )
    assert [d.name for d in decisions] == ["lift", "lift"]


def test_make_batched_env_rejects_what_it_cannot_check():
    with pytest.raises(ValueError, match="num_envs must be a positive int, got 0"):
        make_batched_env(_factory(), 0)
    with pytest.raises(TypeError, match="pass library= and layout=, or check_actions=False"):
        make_batched_env(lambda: None, 2, parallel=False)
    with pytest.raises(TypeError, match="library must be a PrimitiveLibrary, got str"):
        HybridActionCheck("full")
    with pytest.raises(
        ValueError, match=r"layout must be one of \('flat', 'composite'\), got 'dense'"
    ):
        HybridActionCheck(LIB, layout="dense")


@pytest.mark.slow
def test_stock_parallel_env_with_the_check_rejects_a_non_one_hot_primitive_in_env_1():
    """The check is a plain transform: it works on TorchRL's own ParallelEnv too (composite
    layout)."""
    env = TransformedEnv(
        ParallelEnv(2, _factory("composite")), HybridActionCheck(LIB, layout="composite")
    )
    try:
        td = env.reset()
        td["action"] = _composite(torch.zeros(K, dtype=torch.int64))
        _assert_rejected_without_stepping(env, td, r"one-hot of shape \(14,\)")
        td["action"] = _composite(_onehot_lift())
        out = env.step(td)["next"]
        assert out["low_level_steps"].reshape(-1).tolist() == [100, 100]
    finally:
        env.close()


def _onehot_lift() -> torch.Tensor:
    onehot = torch.zeros(K, dtype=torch.int64)
    onehot[LIB.index("lift")] = 1
    return onehot
