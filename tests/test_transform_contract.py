"""PrimitiveTransform against TorchRL's transform contract (``TransformBase`` of torchrl's tests).

TorchRL checks each of its transforms with one template, ``TransformBase`` in
``test/test_transforms.py``: the transform in a single env, inside the sub-envs of a ``SerialEnv`` /
``ParallelEnv`` and around a batched env, on its own, in a ``Compose``, in a model, in a replay
buffer, and its inverse pass. The same template here, on the toy robot with both action layouts.

PrimitiveTransform is an env-only transform (it steps the env below it): the no-env, model and
replay-buffer checks assert the documented ``RuntimeError``. The batched checks assert that every
driver (each sub-env on its own numpy driver; the TensorDict driver around a batched env) gives
the trajectory of a single env.
"""

from __future__ import annotations

import abc
import functools

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import Bounded, Composite, LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.envs import Compose, EnvBase, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_raps.envs import ToyRobotEnv, primitive_transform_of
from torchrl_raps.primitives import full_library
from torchrl_raps.transforms import GRIP_COMMAND_KEY, PrimitiveTransform

LAYOUTS = ("flat", "composite")
#: one script of named primitive calls per env of a batch (different, so each env runs its own)
SCRIPTS = (
    (("go_to_pose", (0.05, -0.03, -0.04)), ("grasp", (1.0,)), ("lift", (0.05,))),
    (("lift", (0.05,)), ("push", (0.05,)), ("release", (1.0,))),
)
NO_ENV = "append it to a TransformedEnv"
COMPARED = (
    "low_level_steps", "primitive", GRIP_COMMAND_KEY, "reward", "done", "success", "observation",
    ("robot", "ee_pos"), ("robot", "gripper"),
)  # fmt: skip


def _transform(layout: str, exits: bool = True) -> PrimitiveTransform:
    """With the early exits by default; ``exits=False``: the paper's fixed horizons.

    The TensorDict driver reads the robot state back from float32 tensors, and finger contacts
    amplify that rounding (~1e-5 of gripper opening mid-grasp), so a threshold exit may fire a step
    apart on the two drivers: the driver comparisons run the fixed horizons.
    """
    if not exits:
        return PrimitiveTransform(full_library(), layout=layout)
    return PrimitiveTransform(full_library(), layout=layout, tolerance=0.005, stall=(10, 1e-3))


def _robot() -> ToyRobotEnv:
    return ToyRobotEnv("lift", randomize=False)


def _raps(layout: str, exits: bool = True) -> TransformedEnv:
    """Module level, so that ``ParallelEnv(..., mp_start_method="spawn")`` can pickle it."""
    return TransformedEnv(_robot(), _transform(layout, exits))


def _action(layout: str, name: str, args: tuple[float, ...]) -> torch.Tensor | TensorDictBase:
    lib = full_library()
    flat = lib.encode(name, *args)
    return flat if layout == "flat" else TensorDict(lib.split_flat(flat), [])


def _run(env: EnvBase, layout: str, scripts) -> list[TensorDictBase]:
    """Step ``env`` through ``scripts`` (one per env of its batch); the ``"next"`` of each step."""
    td = env.reset()
    outputs = []
    for calls in zip(*scripts):
        actions = [_action(layout, name, args) for name, args in calls]
        td["action"] = torch.stack(actions) if env.batch_size else actions[0]
        stepped = env.step(td)
        outputs.append(stepped["next"].clone())  # batched envs may hand out their buffers
        td = step_mdp(stepped)
    return outputs


def _assert_same_as_single_envs(
    batched: list[TensorDictBase], layout: str, atol: float, exits: bool = True
) -> None:
    """Env ``i`` of the batch gave the outputs of one env (numpy driver) running ``SCRIPTS[i]``."""
    for i, script in enumerate(SCRIPTS[: batched[0].shape[0]]):
        single = _run(_raps(layout, exits), layout, [script])
        for step, (b, s) in enumerate(zip(batched, single)):
            for key in COMPARED:
                torch.testing.assert_close(
                    b[i][key],
                    s[key],
                    rtol=0,
                    atol=atol,
                    msg=lambda m, i=i, step=step, key=key: f"env {i} step {step} {key}: {m}",
                )
        assert (single[-1]["low_level_steps"] >= 1).all()


def _check_layout_spec(env: EnvBase, layout: str) -> None:
    lib = full_library()
    spec = env.full_action_spec["action"]
    batch = env.batch_size
    if layout == "flat":
        assert isinstance(spec, Bounded) and spec.shape == batch + (lib.flat_dim,)
    else:
        assert isinstance(spec, Composite) and spec.shape == batch
        assert isinstance(spec["primitive"], OneHot) and spec["primitive"].shape == batch + (
            lib.num_primitives,
        )
        assert isinstance(spec["args"], Bounded) and spec["args"].shape == batch + (lib.num_args,)
    assert env.full_state_spec[GRIP_COMMAND_KEY].shape == batch + (1,)
    for key in ("low_level_steps", "primitive", GRIP_COMMAND_KEY):
        assert env.observation_spec[key].shape == batch + (1,)


class TransformBase(abc.ABC):
    """TorchRL's transform test template (``test/test_transforms.py``): every check it runs."""

    @abc.abstractmethod
    def test_single_trans_env_check(self, layout):
        """The transform in a single env: ``check_env_specs``."""

    @abc.abstractmethod
    def test_serial_trans_env_check(self, layout):
        """``SerialEnv`` of transformed envs."""

    @abc.abstractmethod
    def test_parallel_trans_env_check(self, layout):
        """``ParallelEnv`` of transformed envs."""

    @abc.abstractmethod
    def test_trans_serial_env_check(self, layout):
        """The transform around a ``SerialEnv``."""

    @abc.abstractmethod
    def test_trans_parallel_env_check(self, layout):
        """The transform around a ``ParallelEnv``."""

    @abc.abstractmethod
    def test_transform_no_env(self, layout):
        """The transform applied on a TensorDict, without an env."""

    @abc.abstractmethod
    def test_transform_compose(self, layout):
        """The transform in a ``Compose``, with and without an env."""

    @abc.abstractmethod
    def test_transform_env(self, layout):
        """The transform in an env: what a rollout carries."""

    @abc.abstractmethod
    def test_transform_model(self, layout):
        """The transform as a module of a model."""

    @abc.abstractmethod
    def test_transform_rb(self, layout):
        """The transform appended to a replay buffer."""

    @abc.abstractmethod
    def test_transform_inverse(self, layout):
        """The inverse pass (hybrid action in, first raw action out)."""


@pytest.mark.parametrize("layout", LAYOUTS)
class TestPrimitiveTransform(TransformBase):
    def test_single_trans_env_check(self, layout):
        env = _raps(layout)
        check_env_specs(env)
        _check_layout_spec(env, layout)
        # one env, nothing before: the numpy driver
        assert primitive_transform_of(env).driver.robot is env.base_env

    def test_serial_trans_env_check(self, layout):
        env = SerialEnv(2, functools.partial(_raps, layout))
        try:
            check_env_specs(env)
            _check_layout_spec(env, layout)
            _assert_same_as_single_envs(_run(env, layout, SCRIPTS), layout, atol=0)
        finally:
            env.close()

    @pytest.mark.slow  # ParallelEnv workers start in fresh processes
    def test_parallel_trans_env_check(self, layout):
        env = ParallelEnv(2, functools.partial(_raps, layout), mp_start_method="spawn")
        try:
            check_env_specs(env)
            _check_layout_spec(env, layout)
            _assert_same_as_single_envs(_run(env, layout, SCRIPTS), layout, atol=0)
        finally:
            env.close()

    def test_trans_serial_env_check(self, layout):
        env = TransformedEnv(SerialEnv(2, _robot), _transform(layout))
        try:
            check_env_specs(env)
            _check_layout_spec(env, layout)
            # batched below: the TensorDict driver
            assert primitive_transform_of(env).driver.name == "tensordict"
        finally:
            env.close()
        env = TransformedEnv(SerialEnv(2, _robot), _transform(layout, exits=False))
        try:
            # read back from float32 tensors, the state is equal up to that rounding
            _assert_same_as_single_envs(_run(env, layout, SCRIPTS), layout, atol=1e-6, exits=False)
        finally:
            env.close()

    @pytest.mark.slow  # ParallelEnv workers start in fresh processes
    def test_trans_parallel_env_check(self, layout):
        env = TransformedEnv(
            ParallelEnv(2, _robot, mp_start_method="spawn"), _transform(layout, exits=False)
        )
        try:
            check_env_specs(env)
            _check_layout_spec(env, layout)
            _assert_same_as_single_envs(_run(env, layout, SCRIPTS), layout, atol=1e-6, exits=False)
        finally:
            env.close()

    def test_transform_no_env(self, layout):
        t = _transform(layout)
        td = TensorDict({"action": _action(layout, "lift", (0.1,))}, [])
        with pytest.raises(RuntimeError, match=NO_ENV):
            t(td)
        with pytest.raises(RuntimeError, match=NO_ENV):
            t.inv(td)
        assert td["action"].shape == (() if layout == "composite" else (37,))  # left as it was

    def test_transform_compose(self, layout):
        t = _transform(layout)
        compose = Compose(t)
        td = TensorDict({"action": _action(layout, "lift", (0.1,))}, [])
        with pytest.raises(RuntimeError, match=NO_ENV):
            compose(td)
        with pytest.raises(RuntimeError, match=NO_ENV):
            compose.inv(td)
        # the same Compose then given to an env works, on the numpy driver
        env = TransformedEnv(_robot(), compose)
        check_env_specs(env)
        assert t.driver.robot is env.base_env
        (out,) = _run(env, layout, [SCRIPTS[1][:1]])
        assert (
            out["primitive"].item() == full_library().index("lift")
            and out["low_level_steps"].item() > 1
        )

    def test_transform_env(self, layout):
        env = TransformedEnv(_robot(), Compose(_transform(layout), StepCounter(4)))
        env.set_seed(0)
        rollout = env.rollout(10, break_when_any_done=True)
        assert rollout.shape == (4,)  # the StepCounter after it counts primitives
        nxt = rollout["next"]
        assert (nxt["low_level_steps"] >= 1).all()
        assert nxt["low_level_steps"].sum().item() == env.base_env.episode_steps
        scores = rollout["action"][..., :14] if layout == "flat" else rollout["action", "primitive"]
        assert nxt["primitive"].squeeze(-1).tolist() == scores.argmax(-1).tolist()
        # the grip command is state: -1 (open) at reset, then carried from each step to the next
        grip = rollout[GRIP_COMMAND_KEY]
        assert grip[0].item() == -1.0
        torch.testing.assert_close(grip[1:], nxt[GRIP_COMMAND_KEY][:-1], rtol=0, atol=0)
        # after a grasp it reads +1, a reset opens it again
        out = _run(env, layout, [(("grasp", (1.0,)), ("lift", (0.05,)))])
        assert [o[GRIP_COMMAND_KEY].item() for o in out] == [1.0, 1.0]
        assert env.reset()[GRIP_COMMAND_KEY].item() == -1.0

    def test_transform_model(self, layout):
        t = _transform(layout)
        model = nn.Sequential(t, nn.Identity())
        with pytest.raises(RuntimeError, match=NO_ENV):
            model(TensorDict({"action": _action(layout, "lift", (0.1,))}, []))
        # in an env, it is still not a model: its forward pass raises the same error
        env = _raps(layout)
        with pytest.raises(RuntimeError, match=NO_ENV):
            env.transform(env.reset())

    def test_transform_rb(self, layout):
        env = _raps(layout)
        env.set_seed(0)
        rollout = env.rollout(3)
        # writing: extend runs the inverse pass, which needs an env
        rb = ReplayBuffer(storage=LazyTensorStorage(10))
        rb.append_transform(_transform(layout))
        with pytest.raises(RuntimeError, match="replay buffer"):
            rb.extend(rollout)
        assert len(rb) == 0
        # reading: sample runs the forward pass
        rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=2)
        rb.extend(rollout)
        rb.append_transform(_transform(layout))
        with pytest.raises(RuntimeError, match=NO_ENV):
            rb.sample()
        # the documented way: the buffer stores the hybrid actions, no transform
        rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
        rb.extend(rollout)
        sample = rb.sample()
        if layout == "flat":
            assert sample["action"].shape == (4, 37)
        else:
            assert sample["action", "primitive"].shape == (4, 14) and sample[
                "action", "args"
            ].shape == (4, 23)
        assert sample["next", "low_level_steps"].shape == (4, 1)

    def test_transform_inverse(self, layout):
        env = _raps(layout)
        td = env.reset()
        td["action"] = _action(layout, "lift", (0.1,))
        before = td.clone()
        raw = env.transform.inv(td)
        assert raw["action"].shape == (7,) and raw["action"].dtype == torch.float32
        assert raw["action"][2] > 0 and raw["action"][:2].abs().max() < 1e-6  # toward +z
        assert raw["action"][-1].item() == -1.0  # the grip command in force: open
        assert (td == before).all()  # the caller's hybrid action is not modified
        assert env.base_env.episode_steps == 0  # the inverse pass does not step
        # the grip command is read from the input
        td[GRIP_COMMAND_KEY] = torch.ones(1)
        assert env.transform.inv(td)["action"][-1].item() == 1.0
        # a malformed action raises before the simulator is touched
        if layout == "flat":
            td["action"] = torch.zeros(3)
        else:
            td["action"] = TensorDict(
                {"primitive": _action(layout, "lift", (0.1,))["primitive"], "args": torch.zeros(3)},
                [],
            )
        with pytest.raises(ValueError, match="expected"):
            env.transform.inv(td)
        assert env.base_env.episode_steps == 0


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_transform_inserted_before_switches_to_the_generic_path(layout):
    """The driver is chosen at the first step; a change of the transform stack chooses again."""
    env = TransformedEnv(_robot(), Compose(_transform(layout, exits=False)))
    t = primitive_transform_of(env)
    fast = _run(env, layout, [SCRIPTS[0][:1]])
    assert t.driver.robot is env.base_env
    # now a transform sits before it: every step must pass it
    env.insert_transform(0, StepCounter())
    assert t.driver.name == "tensordict"
    generic = _run(env, layout, [SCRIPTS[0][:1]])
    assert generic[0]["low_level_steps"].item() == fast[0]["low_level_steps"].item()
    torch.testing.assert_close(generic[0]["observation"], fast[0]["observation"], rtol=0, atol=1e-6)


def test_a_step_counter_before_counts_low_level_steps():
    env = TransformedEnv(_robot(), Compose(StepCounter(), _transform("flat", exits=False)))
    (out,) = _run(env, "flat", [SCRIPTS[1][:1]])
    assert out["step_count"].item() == out["low_level_steps"].item()
