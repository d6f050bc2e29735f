"""The two ways :class:`~torchrl_raps.transforms.PrimitiveTransform` runs a primitive call.

The ``TransformedEnv`` takes the first low-level step of a call (the transform's inverse pass
writes its action); a driver takes the rest, until every env's rollout is over, and hands back a
:class:`CallResult`. The transform writes the call's outputs from it, the same way for both:

- :class:`NumpyDriver`: one unbatched :class:`~torchrl_raps.contract.FastRobot` with nothing
  between it and the transform. Low-level steps are numpy in, numpy out; one TensorDict update
  per call, from ``robot_output()`` at its end.
- :class:`TensorDictDriver`: any env (a batched one, one that only writes the robot keys, or one
  with transforms before this one). Every low-level step goes through ``parent._step``, with
  per-env ``"_step"`` masks, so each env runs its own primitive and stops at its own done, and the
  transforms before this one see every low-level step.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl._utils import logger as torchrl_logger
from torchrl.envs import EnvBase
from torchrl.envs.transforms import Compose

from torchrl_raps.contract import ROBOT_KEY_SHAPES, ROBOT_KEYS, FastRobot, RobotState
from torchrl_raps.transforms.rollout import HeldRollout, PrimitiveRollout

__all__ = [
    "DRIVERS",
    "CallResult",
    "Driver",
    "NumpyDriver",
    "SUCCESS_KEY",
    "TensorDictDriver",
    "choose_driver",
    "done_kind",
    "states_from",
]

#: The ``driver=`` choices of :class:`~torchrl_raps.transforms.PrimitiveTransform`.
DRIVERS = ("auto", "numpy", "tensordict")
#: The entry a robot env may write to say that a low-level step succeeded (bool (1,)).
SUCCESS_KEY = "success"

Rollout = PrimitiveRollout | HeldRollout


def done_kind(key: NestedKey) -> str:
    """``"terminated"``, ``"truncated"`` or ``"done"``: what a done key says, by its last name.

    A done key of any other name (``"stop"`` after a rename, say) counts as ``"done"``.

    Examples:
        >>> done_kind(("agent", "truncated")), done_kind("terminated"), done_kind("stop")
        ('truncated', 'terminated', 'done')
    """
    name = key if isinstance(key, str) else key[-1]
    return name if name in ("terminated", "truncated") else "done"


@dataclass
class CallResult:
    """The end of one primitive call, for every env of the batch (row-major order).

    Attributes:
        output: each env's last low-level step output (its observation and robot keys).
        rollouts: each env's rollout: reward, success, steps, primitive, grip command, and why
            its robot state went non-finite (``unstable``), if it did.
        terminated: each env's termination at its last step.
        truncated: each env's truncation at its last step.
        done: each env's done at its last step.
    """

    output: TensorDictBase
    rollouts: Sequence[Rollout]
    terminated: list[bool]
    truncated: list[bool]
    done: list[bool]


def _done_flags(
    tensordict: TensorDictBase, done_keys: Sequence[NestedKey], n: int
) -> tuple[list[bool], list[bool], list[bool]]:
    """Per env: terminated, truncated and done, from a step output's done keys."""
    flags = {"terminated": [False] * n, "truncated": [False] * n, "done": [False] * n}
    for key in done_keys:
        value = tensordict.get(key, None)
        if value is not None:
            kind = flags[done_kind(key)]
            for i, fired in enumerate(value.reshape(n, -1).any(-1).tolist()):
                kind[i] = kind[i] or fired
    done = [d or t or u for d, t, u in zip(flags["done"], flags["terminated"], flags["truncated"])]
    return flags["terminated"], flags["truncated"], done


def states_from(tensordict: TensorDictBase) -> list[RobotState]:
    """The robot state of every env in the batch, read from the robot keys."""
    values = {name: tensordict.get(key, None) for name, key in ROBOT_KEYS.items()}
    missing = [ROBOT_KEYS[name] for name, value in values.items() if value is None]
    if missing:
        raise KeyError(
            f"PrimitiveTransform reads the robot state from {list(ROBOT_KEYS.values())}; the "
            f"tensordict has no {missing}. The env below must write them on every reset and step "
            "(or add torchrl_raps.transforms.RobotStateTransform before the PrimitiveTransform)."
        )
    pos, quat, grip = (
        values[name].reshape(-1, ROBOT_KEY_SHAPES[name][0]).cpu().numpy().astype(np.float64)
        for name in ("ee_pos", "ee_quat", "gripper")
    )
    return [RobotState(p, q, float(g[0])) for p, q, g in zip(pos, quat, grip)]


class Driver(abc.ABC):
    """What the transform asks of a driver: the start states, then the rest of the call."""

    #: ``"numpy"`` or ``"tensordict"`` (logged, and the ``driver=`` value that asks for it).
    name: str
    reward_key: NestedKey
    done_keys: list[NestedKey]

    @abc.abstractmethod
    def states(self, tensordict: TensorDictBase) -> list[RobotState]:
        """The robot state of every env at the start of the call (``tensordict``: the input)."""

    @abc.abstractmethod
    def run(
        self,
        rollouts: Sequence[Rollout],
        tensordict: TensorDictBase,
        next_tensordict: TensorDictBase,
    ) -> CallResult:
        """Run every rollout to its end, from the first low-level step's output.

        Args:
            rollouts: one per env, as the inverse pass started them (its first step recorded
                here, from ``next_tensordict``).
            tensordict: the step input.
            next_tensordict: the output of the first low-level step, taken by the env.
        """


class NumpyDriver(Driver):
    """Runs the call on an unbatched :class:`~torchrl_raps.contract.FastRobot`, on numpy.

    It calls only the robot's ``robot_state()``, ``step_low_level(action)`` and
    ``robot_output()``; nothing but the ``TransformedEnv``'s first step builds a TensorDict.

    Args:
        robot: the base env.
        reward_key: the env's reward entry.
        done_keys: the env's done entries.
    """

    name = "numpy"

    def __init__(
        self, robot: FastRobot, reward_key: NestedKey, done_keys: Sequence[NestedKey]
    ) -> None:
        self.robot = robot
        self.reward_key = reward_key
        self.done_keys = list(done_keys)

    def states(self, tensordict: TensorDictBase) -> list[RobotState]:
        """The robot state at the start of the call (read from the simulator, in float64)."""
        return [self.robot.robot_state()]

    def run(self, rollouts, tensordict, next_tensordict) -> CallResult:
        (rollout,) = rollouts
        robot = self.robot
        state = robot.robot_state()
        success = next_tensordict.get(SUCCESS_KEY, None)
        terminated, truncated, done = _done_flags(next_tensordict, self.done_keys, 1)
        reward = next_tensordict.get(self.reward_key).item()
        rollout.record(state, reward, False if success is None else bool(success), done[0])
        if rollout.finished:
            return CallResult(next_tensordict, rollouts, terminated, truncated, done)
        # bound methods looked up once: hundreds of low-level steps a call
        step_low_level, robot_state = robot.step_low_level, robot.robot_state
        next_action, record = rollout.next_action, rollout.record
        while not rollout.finished:
            result = step_low_level(next_action(state))
            state = robot_state()
            record(state, result.reward, result.success, result.terminated or result.truncated)
        _set_nested(next_tensordict, robot.robot_output())
        return CallResult(
            next_tensordict, rollouts, [result.terminated], [result.truncated], [result.done]
        )


class TensorDictDriver(Driver):
    """Runs the call through ``parent._step``: one TensorDict per low-level step, any env.

    Each low-level step starts from the last one's output, so that the transforms before the
    primitive transform carry their state (a ``StepCounter`` there counts low-level steps). In a
    batch, the envs whose call is over are masked out with ``"_step"``; the output holds each
    env's own last step.

    Args:
        parent: the env below the primitive transform (with the transforms before it).
        action_key: the raw action entry.
        action_dim: the raw action's size.
        reward_key: the env's reward entry.
        done_keys: the env's done entries.
    """

    name = "tensordict"

    def __init__(
        self,
        parent: EnvBase,
        action_key: NestedKey,
        action_dim: int,
        reward_key: NestedKey,
        done_keys: Sequence[NestedKey],
    ) -> None:
        self.parent = parent
        self.action_key = action_key
        self.action_dim = action_dim
        self.reward_key = reward_key
        self.done_keys = list(done_keys)

    def states(self, tensordict: TensorDictBase) -> list[RobotState]:
        """The robot state of every env at the start of the call (from the robot keys)."""
        return states_from(tensordict)

    def _record(
        self, rollouts: Sequence[Rollout], out: TensorDictBase, active: np.ndarray
    ) -> list[RobotState]:
        """Account for the low-level step in ``out`` of every active env; its robot states."""
        n = len(rollouts)
        states = states_from(out)
        rewards = out.get(self.reward_key).reshape(-1).tolist()
        done = _done_flags(out, self.done_keys, n)[2]
        success = out.get(SUCCESS_KEY, None)
        success = [False] * n if success is None else success.reshape(-1).tolist()
        for i in np.flatnonzero(active):
            rollouts[i].record(states[i], rewards[i], bool(success[i]), done[i])
        return states

    def run(self, rollouts, tensordict, next_tensordict) -> CallResult:
        batch = next_tensordict.batch_size
        n = len(rollouts)
        states = self._record(rollouts, next_tensordict, np.ones(n, dtype=bool))
        result = next_tensordict
        carried = tensordict.clone(False)
        carried.update(next_tensordict)
        while True:
            active = np.array([not r.finished for r in rollouts])
            if not active.any():
                return CallResult(result, rollouts, *_done_flags(result, self.done_keys, n))
            actions = np.zeros((n, self.action_dim))
            for i in np.flatnonzero(active):
                actions[i] = rollouts[i].next_action(states[i])
            step_in = carried.clone(False)
            raw = torch.as_tensor(actions, dtype=torch.float32).reshape(batch + (self.action_dim,))
            step_in.set(self.action_key, raw)
            mask = torch.as_tensor(active).reshape(batch)
            if n > 1 and not active.all():
                step_in.set("_step", mask)
            out = self.parent._step(step_in)
            carried.update(out)
            new_states = self._record(rollouts, out, active)
            states = [new if a else old for new, old, a in zip(new_states, states, active)]
            if batch == torch.Size([]):
                result = out
            else:
                result = result.clone(False)
                result[mask] = out[mask]


def choose_driver(parent: EnvBase, request: str, action_key: NestedKey, action_dim: int) -> Driver:
    """The rule: the numpy driver where it can run, the TensorDict driver everywhere else.

    The numpy driver needs an unbatched base env that implements
    :class:`~torchrl_raps.contract.FastRobot` and no transform before the primitive transform
    (those must see every low-level step). ``request="tensordict"`` takes the TensorDict driver
    anyway; ``request="numpy"`` raises ``ValueError`` where the numpy driver cannot run. The
    choice is logged (``torchrl`` logger, debug level), with the reason.

    Args:
        parent: the env below the primitive transform (``transform.parent``).
        request: ``"auto"``, ``"numpy"`` or ``"tensordict"``.
        action_key: the raw action entry.
        action_dim: the raw action's size.
    """
    base = parent.base_env
    before = parent.transform
    before = list(before) if isinstance(before, Compose) else [before]
    blocks = []
    if base.batch_size != torch.Size([]):
        blocks.append(f"the base env is batched (batch_size {tuple(base.batch_size)})")
    elif not isinstance(base, FastRobot):
        blocks.append(f"{type(base).__name__} is not a FastRobot")
    if before:
        names = [type(t).__name__ for t in before]
        blocks.append(f"transforms sit before it ({names}) and must see every low-level step")
    if request == "numpy" and blocks:
        raise ValueError(
            "driver='numpy' drives one unbatched FastRobot with no transform before the "
            f"PrimitiveTransform, but {'; '.join(blocks)}: use driver='auto' or 'tensordict'"
        )
    reward_keys = parent.reward_keys
    if len(reward_keys) != 1:
        raise ValueError(
            "PrimitiveTransform aggregates one reward entry over a call; the env below has the "
            f"reward keys {reward_keys}"
        )
    reward_key, done_keys = reward_keys[0], parent.done_keys
    if request == "tensordict" or blocks:
        driver = TensorDictDriver(parent, action_key, action_dim, reward_key, done_keys)
        why = "driver='tensordict'" if request == "tensordict" else "; ".join(blocks)
    else:
        driver = NumpyDriver(base, reward_key, done_keys)
        why = f"driver={request!r}: an unbatched FastRobot with no transform before it"
    torchrl_logger.debug(
        f"PrimitiveTransform on {type(base).__name__}: the {driver.name} driver ({why})"
    )
    return driver


def _set_nested(tensordict: TensorDictBase, values: dict) -> None:
    """``tensordict.update(values)`` for a nested dict of tensors, without the generic checks."""
    for key, value in values.items():
        if isinstance(value, dict):
            sub = tensordict.get(key, None)
            if isinstance(sub, TensorDictBase):
                _set_nested(sub, value)
                continue
        tensordict.set(key, value)
