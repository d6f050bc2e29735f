"""``PrimitiveTransform``: a hybrid (primitive, args) action becomes a closed-loop rollout."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Bounded, Composite
from torchrl.envs.batched_envs import BatchedEnvBase
from torchrl.envs.transforms import Transform

from torchrl_raps.contract import (
    RobotSpec,
    RobotState,
    check_robot_contract,
    robot_spec_of,
)
from torchrl_raps.primitives import Decision, PrimitiveLibrary
from torchrl_raps.transforms.action_check import (
    LAYOUTS,
    decode_hybrid_action,
    hybrid_action_spec,
)
from torchrl_raps.transforms.drivers import (
    DRIVERS,
    SUCCESS_KEY,
    CallResult,
    Driver,
    choose_driver,
    done_kind,
)
from torchrl_raps.transforms.rollout import (
    REWARD_MODES,
    HeldRollout,
    PrimitiveRollout,
    Stall,
    state_problem,
    warn_unstable,
)

__all__ = ["GRIP_COMMAND_KEY", "PrimitiveTransform"]

#: The entry that carries the held grip command from one primitive call to the next.
GRIP_COMMAND_KEY = "grip_command"
# Envs start with the gripper open.
_GRIP_AT_RESET = -1.0
_NO_ENV = (
    "PrimitiveTransform runs primitives on an env: append it to a TransformedEnv "
    "(it cannot be applied to a TensorDict on its own: not in an nn.Module, a Compose without an "
    "env, or a replay buffer's transforms; store the hybrid actions and apply nothing)."
)


class PrimitiveTransform(Transform):
    """Turns a hybrid primitive action into a closed-loop rollout on the robot env below.

    One outer step = one primitive call: the action is decoded (which primitive ``k``, its args),
    the primitive computes its target ``s*`` from the robot state, and the end-effector controller
    drives the robot toward it for up to ``H_k`` low-level steps, reading the robot state at every
    step. The loop stops at the first done (it never steps past it). The output is the final state,
    the reward over the rollout (at the env's reward key), ``"success"`` if any low-level step
    succeeded (when the env writes it), ``"low_level_steps"``, the chosen ``"primitive"`` index,
    and the env's done keys (``done``, ``terminated``, ``truncated``, nested or not).

    Drivers. The ``TransformedEnv`` takes the first low-level step (the inverse pass writes its
    action); a driver takes the rest (:mod:`~torchrl_raps.transforms.drivers`): the numpy driver
    on one unbatched :class:`~torchrl_raps.contract.FastRobot` (every
    :class:`~torchrl_raps.envs.RobotEnv`) with no transform before this one, the TensorDict driver
    (every low-level step through ``parent._step``, each env of a batch stopping at its own done)
    everywhere else. Transforms placed *before* this one see every low-level step (a
    ``StepCounter`` there counts them); transforms *after* it see one step per primitive. Both
    drivers give the same trajectory (up to the float32 round trip of the robot state).

    State. The grip command in force (``+1`` after a grasp, ``-1`` after a release; held by the
    moves in between) is carried in the TensorDict as ``"grip_command"`` (float (1,) in [-1, 1]),
    declared in the observation and state specs like ``StepCounter``'s ``step_count``: it is read
    from the input of each step, written to its output, and set to ``-1`` (open) for each env
    that resets, so ``step_mdp``, partial resets and replay buffers carry it. A step input
    without it counts as ``-1``.

    Contract. The env below must meet :mod:`torchrl_raps.contract`: a raw action of
    ``robot_spec.action_dim`` entries and the robot keys in its observation spec.
    :meth:`check_contract` checks both (a ``ValueError`` says what is missing and how to provide
    it) when the transform is appended to an unbatched env, and before the first step of a
    batched one; ``torchrl_raps.envs.check_robot_env`` checks an env in depth.

    Action layouts:
        - ``"flat"``: ``Bounded(-1, 1, (K + A,))``: K scores (argmax picks), then all args.
        - ``"composite"``: ``Composite(primitive=OneHot(K), args=Bounded(-1, 1, (A,)))``.

    Env only. The transform steps the env it is appended to: its forward pass, and its inverse
    pass outside an env (an ``nn.Module``, a ``Compose`` in no env, a replay buffer) raise
    ``RuntimeError``. Replay buffers store the hybrid actions, with no ``PrimitiveTransform``.

    Args are normalised to [-1, 1] and clipped there; a wrong shape, dtype or device, or a NaN/inf
    anywhere in the action, raises ``ValueError`` before the simulator is touched
    (:func:`~torchrl_raps.transforms.decode_hybrid_action`; on a batched env,
    :class:`~torchrl_raps.transforms.HybridActionCheck` checks the whole batch first).

    Faults. A robot state that is not finite is never fed to the controller: the call ends there,
    as ``truncated`` (and ``done``), with the warning ``"<Env>: simulator unstable (robot state
    not finite: ...); truncating the episode."`` (a call that starts from one takes one still
    step). The next ``reset`` starts a clean episode.

    Args:
        library: the primitives.
        layout: ``"flat"`` or ``"composite"``.
        reward: how the low-level rewards of a call are aggregated: ``"sum"`` (the paper),
            ``"any"`` (1 if any step was rewarded) or ``"last"``.
        tolerance: opt-in early exit: a pose phase ends once its error is below this many metres
            (radians for orientation). ``None``: the paper's fixed horizons.
        stall: opt-in early exit: a phase ends once the robot moved less than ``stall.distance``
            over ``stall.window`` steps; a :class:`Stall` or ``(window, distance)``.
        action_key: the action entry (raw below, hybrid above).
        robot_spec: the robot's action scaling; read from the base env's ``robot_spec`` if omitted.
        driver: ``"auto"`` (the rule of :func:`~torchrl_raps.transforms.drivers.choose_driver`),
            ``"numpy"`` (raises where it cannot run) or ``"tensordict"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_raps.envs import ToyRobotEnv
        >>> from torchrl_raps.primitives import full_library
        >>> from torchrl_raps.transforms import PrimitiveTransform
        >>> transform = PrimitiveTransform(full_library(), tolerance=0.005)
        >>> env = TransformedEnv(ToyRobotEnv("lift"), transform)
        >>> td = env.reset()
        >>> td["action"] = env.transform.library.encode("lift", 0.1)
        >>> out = env.step(td)["next"]
        >>> out["primitive"].item() == env.transform.library.index("lift")
        True
        >>> env.transform.driver.name
        'numpy'
    """

    def __init__(
        self,
        library: PrimitiveLibrary,
        *,
        layout: str = "flat",
        reward: str = "sum",
        tolerance: float | None = None,
        stall: Stall | tuple[int, float] | None = None,
        action_key: NestedKey = "action",
        robot_spec: RobotSpec | None = None,
        driver: str = "auto",
    ) -> None:
        if not isinstance(library, PrimitiveLibrary):
            raise TypeError(f"library must be a PrimitiveLibrary, got {type(library).__name__}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be 'flat' or 'composite', got {layout!r}")
        if reward not in REWARD_MODES:
            raise ValueError(f"reward must be one of {REWARD_MODES}, got {reward!r}")
        if tolerance is not None and not (
            isinstance(tolerance, (int, float))
            and not isinstance(tolerance, bool)
            and 0 < tolerance < float("inf")
        ):
            raise ValueError(
                f"tolerance must be finite and > 0 (metres / radians) or None, got {tolerance!r}"
            )
        if stall is not None and not isinstance(stall, Stall):
            if not (isinstance(stall, (tuple, list)) and len(stall) == 2):
                raise ValueError(f"stall must be a Stall or (window, distance), got {stall!r}")
            stall = Stall(*stall)
        if driver not in DRIVERS:
            raise ValueError(f"driver must be one of {DRIVERS}, got {driver!r}")
        super().__init__(in_keys=[], out_keys=["low_level_steps", "primitive", GRIP_COMMAND_KEY])
        self.library = library
        self.layout = layout
        self.reward_mode = reward
        self.tolerance = tolerance
        self.stall = stall
        self.action_key = unravel_key(action_key)
        self.grip_key = GRIP_COMMAND_KEY
        self.driver_request = driver
        self._given_robot_spec = robot_spec
        self._robot_spec = robot_spec
        # The calls started by the inverse pass, finished by _step (as MultiAction hands over).
        self._rollouts: list[PrimitiveRollout | HeldRollout] = []
        self._driver: Driver | None = None
        self._contract_checked = False

    # ------------------------------------------------------------------ the env below
    def set_container(self, container) -> None:
        super().set_container(container)
        self._robot_spec = self._given_robot_spec
        self.empty_cache()
        # An unbatched env is checked as the transform is appended, before anything steps it; a
        # batched env's robot_spec is read through its sub-envs, which may not be started yet:
        # _inv_call checks it before its first step instead.
        if self.parent is not None and not isinstance(self.parent.base_env, BatchedEnvBase):
            self.check_contract()

    def empty_cache(self) -> None:
        # TorchRL empties the caches when the transform stack changes (append, insert_transform,
        # to): the driver and the contract check are decided again at the next step.
        self._driver = None
        self._contract_checked = False
        super().empty_cache()

    @property
    def robot_spec(self) -> RobotSpec:
        """The robot's action scaling: the one given, else the base env's ``robot_spec``."""
        if self._robot_spec is None:
            self._robot_spec = robot_spec_of(self.parent.base_env)
        return self._robot_spec

    def check_contract(self) -> None:
        """Check that the env below can carry the library: raw action size, rotation, control
        period and robot keys (:func:`~torchrl_raps.contract.check_robot_contract`).

        The one place the contract is checked: as the transform is appended to an unbatched env,
        and before the first step of a batched one (or after a change of the transform stack).
        """
        parent = self.parent
        check_robot_contract(
            self.robot_spec,
            [p.name for p in self.library.primitives if p.rotates],
            parent.full_action_spec[self.action_key].shape[-1],
            parent.observation_spec,
        )
        self._contract_checked = True

    @property
    def driver(self) -> Driver:
        """The driver that runs the calls: the numpy or the TensorDict one.

        Chosen by :func:`~torchrl_raps.transforms.drivers.choose_driver` (the rule, logged once)
        at the first step, and again after a change of the transform stack.
        """
        if self._driver is None:
            if self.parent is None:
                raise RuntimeError(_NO_ENV)
            dim = self.robot_spec.action_dim
            self._driver = choose_driver(self.parent, self.driver_request, self.action_key, dim)
        return self._driver

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(_NO_ENV)

    # ------------------------------------------------------------------ specs
    def transform_input_spec(self, input_spec: Composite) -> Composite:
        input_spec = input_spec.clone()
        action_spec = input_spec["full_action_spec"]
        raw = action_spec[self.action_key]
        batch = raw.shape[:-1]
        hybrid = hybrid_action_spec(self.library, self.layout, batch, raw.device)
        action_spec[self.action_key] = hybrid
        if input_spec["full_state_spec"] is None:
            input_spec["full_state_spec"] = Composite(
                shape=input_spec.shape, device=input_spec.device
            )
        input_spec["full_state_spec"][self.grip_key] = self._grip_spec(batch, raw.device)
        return input_spec

    @staticmethod
    def _grip_spec(batch: torch.Size, device) -> Bounded:
        return Bounded(-1.0, 1.0, batch + (1,), dtype=torch.float32, device=device)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch, device = observation_spec.shape, observation_spec.device
        # A batched env answers attribute reads through its sub-envs, not while its specs are
        # being built: without the robot's control period, the count is bounded loosely.
        spec, base = self._robot_spec, None if self.parent is None else self.parent.base_env
        if spec is None and not isinstance(base, BatchedEnvBase):
            spec = getattr(base, "robot_spec", None)
        period = getattr(spec, "control_period", None)
        max_steps = torch.iinfo(torch.int32).max
        if isinstance(period, (int, float)) and period > 0:
            max_steps = self.library.max_steps(period)
        observation_spec["low_level_steps"] = Bounded(
            0, max_steps, batch + (1,), dtype=torch.int64, device=device
        )
        observation_spec["primitive"] = Bounded(
            -1, self.library.num_primitives - 1, batch + (1,), dtype=torch.int64, device=device
        )
        observation_spec[self.grip_key] = self._grip_spec(batch, device)
        return observation_spec

    # ------------------------------------------------------------------ inverse: the first action
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.parent is None:  # a Compose in no env, a model, a replay buffer
            raise RuntimeError(_NO_ENV)
        if not self._contract_checked:
            self.check_contract()
        device = self.parent.device
        decisions = decode_hybrid_action(
            self.library, self.layout, tensordict, self.action_key, device
        )
        states = self.driver.states(tensordict)
        grip = tensordict.get(self.grip_key, None)
        grips = [_GRIP_AT_RESET] * len(decisions) if grip is None else grip.reshape(-1).tolist()
        self._rollouts = [
            self._start_rollout(d, s, float(g)) for d, s, g in zip(decisions, states, grips)
        ]
        first = np.stack([r.next_action(s) for r, s in zip(self._rollouts, states)])
        raw = torch.as_tensor(first, dtype=torch.float32)
        if tensordict.device is not None and raw.device != tensordict.device:
            raw = raw.to(tensordict.device)
        if self.layout != "flat":
            # the hybrid action is a sub-tensordict: replace it by the raw one
            tensordict = tensordict.exclude(self.action_key)
        tensordict.set(
            self.action_key, raw.reshape(tensordict.batch_size + (self.robot_spec.action_dim,))
        )
        return tensordict

    def _start_rollout(
        self, decision: Decision, state: RobotState, grip: float
    ) -> PrimitiveRollout | HeldRollout:
        """A call's rollout; a held one (one still step) when its start state is not finite."""
        problem = state_problem(state)
        if problem is not None:
            return HeldRollout(decision, grip, self.robot_spec.action_dim, problem)
        gains = self.library.position_gain, self.library.rotation_gain
        spec = self.robot_spec
        return PrimitiveRollout(decision, state, spec, grip, self.tolerance, self.stall, *gains)

    # ------------------------------------------------------------------ forward: the rest
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if not self._rollouts:
            raise RuntimeError("PrimitiveTransform._step called without a decoded action")
        rollouts, self._rollouts = self._rollouts, []
        return self._write_outputs(self.driver.run(rollouts, tensordict, next_tensordict))

    def _write_outputs(self, call: CallResult) -> TensorDictBase:
        """Write the call's outputs, the same for both drivers.

        The aggregated reward (at the parent's reward key), ``"success"`` (where the env writes
        it), ``"low_level_steps"``, ``"primitive"``, ``"grip_command"``, and each of the parent's
        done keys, from the driver's flags and the faults (a non-finite state truncates).
        """
        out, rollouts = call.output, call.rollouts
        batch, device = out.batch_size, out.device

        def entry(values: list, dtype: torch.dtype) -> torch.Tensor:
            return torch.tensor(values, dtype=dtype, device=device).reshape(batch + (1,))

        driver = self.driver
        rewards = [r.reward(self.reward_mode) for r in rollouts]
        out.set(driver.reward_key, entry(rewards, torch.float32))
        if SUCCESS_KEY in out.keys():
            out.set(SUCCESS_KEY, entry([r.success for r in rollouts], torch.bool))
        out.set("low_level_steps", entry([r.steps for r in rollouts], torch.int64))
        out.set("primitive", entry([r.decision.index for r in rollouts], torch.int64))
        out.set(self.grip_key, entry([r.grip_command for r in rollouts], torch.float32))
        unstable = warn_unstable(type(self.parent.base_env).__name__, rollouts)
        flags = {
            "terminated": call.terminated,
            "truncated": [t or u for t, u in zip(call.truncated, unstable)],
            "done": [d or u for d, u in zip(call.done, unstable)],
        }
        for key in driver.done_keys:
            value = entry(flags[done_kind(key)], torch.bool)
            current = out.get(key, None)
            if current is not None and current.shape != value.shape:  # extra dims (agents)
                value = value.reshape(batch + (1,) * (current.ndim - len(batch)))
                value = value.expand_as(current).clone()
            out.set(key, value)
        return out

    # ------------------------------------------------------------------ reset
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device
        grip = torch.full(batch + (1,), _GRIP_AT_RESET, dtype=torch.float32, device=device)
        held = None if tensordict is None else tensordict.get(self.grip_key, None)
        if held is not None and batch.numel() > 1:  # a partial reset keeps the others' grip
            keep = torch.as_tensor(~_reset_mask(tensordict, batch), device=device)
            held = held.reshape(batch + (1,)).to(grip)
            grip = torch.where(keep.reshape(batch + (1,)), held, grip)
        tensordict_reset.set(self.grip_key, grip)
        tensordict_reset.set(
            "low_level_steps", torch.zeros(batch + (1,), dtype=torch.int64, device=device)
        )
        tensordict_reset.set(
            "primitive", torch.full(batch + (1,), -1, dtype=torch.int64, device=device)
        )
        self._rollouts = []
        return tensordict_reset


def _reset_mask(tensordict: TensorDictBase, batch: torch.Size) -> np.ndarray:
    """Which envs of the batch reset (all of them, without a ``"_reset"`` entry)."""
    reset = tensordict.get("_reset", None)
    if reset is None:
        return np.ones(batch.numel(), dtype=bool)
    return reset.reshape(batch + (-1,)).any(-1).reshape(-1).cpu().numpy()
