"""``PrimitiveTransform``: a hybrid (primitive, args) action becomes a closed-loop controller
rollout.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl._utils import logger as torchrl_logger
from torchrl.data import Bounded, Composite, OneHot, TensorSpec
from torchrl.envs.batched_envs import BatchedEnvBase
from torchrl.envs.transforms import Compose, Transform

from torchrl_raps.contract import (
    ROBOT_KEY_SHAPES,
    ROBOT_KEYS,
    FastRobot,
    RobotSpec,
    RobotState,
    require_control_period,
    robot_key_problems,
)
from torchrl_raps.primitives import Decision, PrimitiveLibrary
from torchrl_raps.transforms.action_check import LAYOUTS, decode_hybrid_action
from torchrl_raps.transforms.rollout import REWARD_MODES, PrimitiveRollout, Stall

__all__ = ["PrimitiveTransform", "GRIP_COMMAND_KEY"]

#: The entry that carries the held grip command from one primitive call to the next.
GRIP_COMMAND_KEY = "grip_command"
_GRIP_AT_RESET = -1.0  # envs start with the gripper open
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
    the reward over the rollout, ``"success"`` if any low-level step succeeded,
    ``"low_level_steps"``
    and the chosen ``"primitive"`` index.

    Execution paths. The first low-level action is written by the inverse pass and executed by the
    ``TransformedEnv``; the remaining ones run on one of two paths, chosen when the transform is
    first stepped:

    - **numpy fast path**: when the base env is unbatched, implements
      :class:`~torchrl_raps.contract.FastRobot` (every :class:`~torchrl_raps.envs.RobotEnv` does)
      and no transform sits before this one. Low-level steps are numpy in, numpy out; one
      TensorDict is built per primitive call, from ``robot_output()`` at its end.
    - **generic path**: otherwise (a batched env such as ``SerialEnv``/``ParallelEnv``, an env that
      only writes the robot keys, or any transform before this one). Every low-level step goes
      through ``parent._step`` (one TensorDict each), with per-env ``"_step"`` masks so each env
      runs its own primitive and stops at its own done. Transforms placed *before* this one
      therefore see every low-level step (a ``StepCounter`` there counts low-level steps, an
      observation transform runs on each); transforms *after* it see one step per primitive.

    Both paths give the same trajectory (up to the float32 round trip of the robot state).

    State. The grip command in force (``+1`` after a grasp, ``-1`` after a release; held by the
    moves in between) is carried in the TensorDict as ``"grip_command"`` (float (1,) in [-1, 1]),
    declared in the observation and state specs like ``StepCounter``'s ``step_count``: it is read
    from the input of each step, written to its output, and set to ``-1`` (open) for each env
    that resets, so ``step_mdp``, partial resets and replay buffers carry it. A step input
    without it counts as ``-1``.

    Contract. The env below must meet :mod:`torchrl_raps.contract`: a raw action of
    ``robot_spec.action_dim`` entries and the robot keys in its observation spec. Both are
    checked when the transform is appended (a ``ValueError`` says what is missing and how to
    provide it; ``torchrl_raps.envs.check_robot_env`` checks an env in depth).

    Action layouts:
        - ``"flat"``: ``Bounded(-1, 1, (K + A,))``: K scores (argmax picks), then all args.
        - ``"composite"``: ``Composite(primitive=OneHot(K), args=Bounded(-1, 1, (A,)))``.

    Env only. The transform needs the env it is appended to (it steps it): its forward pass, and
    its inverse pass outside an env (in an ``nn.Module``, a ``Compose`` that is in no env, a replay
    buffer's ``append_transform``) raise ``RuntimeError``. Replay buffers store the hybrid actions
    as collected, with no ``PrimitiveTransform`` among their transforms.

    Args are normalised to [-1, 1] and clipped there (values beyond are accepted and clipped); a
    wrong shape, dtype or device, or a NaN/inf anywhere in the action, raises ``ValueError``
    before the simulator is touched (:func:`~torchrl_raps.transforms.decode_hybrid_action`).
    In a ``SerialEnv``/``ParallelEnv`` of RAPS envs each sub-env checks only its own action, as it
    steps: add :class:`~torchrl_raps.transforms.HybridActionCheck` on the batched env (what
    :func:`~torchrl_raps.training.make_batched_env` does) to check the whole batch before any env
    steps.

    Faults. A robot state that is not finite (NaN/inf ``("robot", "ee_pos")``, ``ee_quat`` or
    ``gripper``, written by the env or produced by the simulator) is never fed to the controller:
    the call ends there, as ``truncated`` (and ``done``), with the warning ``"<Env>: simulator
    unstable (robot state not finite: ...); truncating the episode."``, the same signal as a
    :class:`~torchrl_raps.envs.RobotEnv`'s own instability check. A state already non-finite at
    the start of a call gets one low-level step that holds the grip and does not move, then ends.
    The next ``reset`` starts a clean episode.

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
        super().__init__(in_keys=[], out_keys=["low_level_steps", "primitive", GRIP_COMMAND_KEY])
        self.library = library
        self.layout = layout
        self.reward_mode = reward
        self.tolerance = tolerance
        self.stall = stall
        self.action_key = action_key
        self._robot_spec = robot_spec
        self.grip_key = GRIP_COMMAND_KEY
        self._rollouts: list[PrimitiveRollout] = []
        self._unstable: dict[int, str] = {}  # env index -> why its robot state is not finite
        self._fast: bool | None = None
        self._fast_base: FastRobot | None = None
        self._robot_checked = False

    # ------------------------------------------------------------------ wiring
    def set_container(self, container) -> None:
        self._fast = None
        super().set_container(container)
        self._robot_checked = False
        # check the robot as the transform is appended, before any simulator step; a batched env's
        # sub-envs may not be started yet: it is checked before its first primitive instead
        if self.parent is not None and not self._batched_base():
            self._check_robot(self.parent.full_action_spec[self.action_key].shape[-1])
            self._check_robot_keys(self.parent.observation_spec)

    def _batched_base(self) -> bool:
        return isinstance(self.parent.base_env, BatchedEnvBase)

    def _fast_robot(self) -> FastRobot | None:
        """The robot to drive on numpy, when nothing sits between it and this transform.

        Decided at the first step, then a single attribute read; ``set_container`` and
        ``empty_cache`` (a change of the transform stack) forget it.
        """
        if self._fast is None:
            parent = self.parent
            base = parent.base_env
            transforms_before = parent.transform
            no_transform_before = isinstance(transforms_before, Compose) and not len(
                transforms_before
            )
            self._fast = (
                no_transform_before
                and isinstance(base, FastRobot)
                and base.batch_size == torch.Size([])
            )
            self._fast_base = base if self._fast else None
        return self._fast_base

    @property
    def robot_spec(self) -> RobotSpec:
        if self._robot_spec is None:
            spec = getattr(self.parent.base_env, "robot_spec", None)
            if spec is not None and not isinstance(spec, (RobotSpec, list, tuple)):
                spec = list(spec)  # a ParallelEnv answers attribute reads through its workers
            if isinstance(spec, (list, tuple)):  # batched envs answer once per worker
                if any(s != spec[0] for s in spec):
                    raise ValueError(f"all sub-envs must share one robot_spec, got {spec}")
                spec = spec[0]
            if not isinstance(spec, RobotSpec):
                raise TypeError(
                    "PrimitiveTransform needs the base env's `robot_spec` (a RobotSpec); "
                    f"{type(self.parent.base_env).__name__} has none: pass robot_spec=..."
                )
            self._robot_spec = spec
        return self._robot_spec

    def _check_robot(self, raw_action_dim: int) -> None:
        """The library, the robot spec and the env's raw action must agree (before any step)."""
        spec, lib = self.robot_spec, self.library
        self._robot_checked = True
        layout = "[dx, dy, dz, drx, dry, drz, grip]" if spec.has_rotation else "[dx, dy, dz, grip]"
        if raw_action_dim != spec.action_dim:
            raise ValueError(
                f"the env's raw action has {raw_action_dim} entries but its RobotSpec "
                f"(has_rotation={spec.has_rotation}) describes {spec.action_dim}: {layout}; "
                "pass the robot_spec that matches the env's action"
            )
        if lib.requires_rotation and not spec.has_rotation:
            turning = [p.name for p in lib.primitives if p.rotates]
            raise ValueError(
                f"this library's primitives {turning} turn the end effector and need a 7-D raw "
                f"action [dx, dy, dz, drx, dry, drz, grip]; the env's raw action has "
                f"{raw_action_dim} entries {layout} (a library of another suite?)"
            )
        require_control_period(spec)

    def _check_robot_keys(self, observation_spec: Composite) -> None:
        """The observation spec below must carry the robot keys with their shapes."""
        problems = robot_key_problems(observation_spec)
        if problems:
            expected = ", ".join(f"{ROBOT_KEYS[n]} {ROBOT_KEY_SHAPES[n]}" for n in ROBOT_KEYS)
            raise ValueError(
                f"PrimitiveTransform reads the robot state from the observation entries {expected} "
                f"(float32; ee_quat wxyz, gripper opening in [0, 1]); the env below it: "
                f"{'; '.join(problems)}. Write them in the env (torchrl_raps.contract."
                "robot_observation_spec builds their specs), or add "
                "torchrl_raps.transforms.RobotStateTransform before it to write them from the "
                "env's own observation."
            )

    def empty_cache(self) -> None:
        # TorchRL empties the caches when the transform stack changes (append / insert_transform)
        self._fast = None
        self._fast_base = None
        super().empty_cache()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(_NO_ENV)

    # ------------------------------------------------------------------ specs
    def transform_input_spec(self, input_spec: Composite) -> Composite:
        input_spec = input_spec.clone()
        action_spec = input_spec["full_action_spec"]
        raw = action_spec[self.action_key]
        if not self._batched_base():
            self._check_robot(raw.shape[-1])
        batch = raw.shape[:-1]
        lib, device = self.library, raw.device
        if self.layout == "flat":
            hybrid: TensorSpec = Bounded(
                -1.0, 1.0, batch + (lib.flat_dim,), dtype=torch.float32, device=device
            )
        else:
            hybrid = Composite(
                primitive=OneHot(
                    lib.num_primitives,
                    shape=batch + (lib.num_primitives,),
                    dtype=torch.int64,
                    device=device,
                ),
                args=Bounded(
                    -1.0, 1.0, batch + (lib.num_args,), dtype=torch.float32, device=device
                ),
                shape=batch,
                device=device,
            )
        action_spec[self.action_key] = hybrid
        if input_spec["full_state_spec"] is None:
            input_spec["full_state_spec"] = Composite(
                shape=input_spec.shape, device=input_spec.device
            )
        input_spec["full_state_spec"][self.grip_key] = self._grip_spec(batch, device)
        return input_spec

    @staticmethod
    def _grip_spec(batch: torch.Size, device) -> Bounded:
        return Bounded(-1.0, 1.0, batch + (1,), dtype=torch.float32, device=device)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        self._check_robot_keys(observation_spec)
        batch, device = observation_spec.shape, observation_spec.device
        if self._robot_spec is None and self._batched_base():
            # a batched env answers attribute reads through its workers, not while its specs are
            # being built: bound the count loosely rather than start (or recurse into) them
            max_steps = torch.iinfo(torch.int32).max
        else:
            max_steps = self.library.max_steps(self.robot_spec.control_period)
        observation_spec["low_level_steps"] = Bounded(
            0, max_steps, batch + (1,), dtype=torch.int64, device=device
        )
        observation_spec["primitive"] = Bounded(
            -1, self.library.num_primitives - 1, batch + (1,), dtype=torch.int64, device=device
        )
        observation_spec[self.grip_key] = self._grip_spec(batch, device)
        return observation_spec

    # ------------------------------------------------------------------ decode
    def _decode(self, tensordict: TensorDictBase) -> list[Decision]:
        """Validate and decode every env's hybrid action in the batch (raises, no side effect)."""
        device = None if self.parent is None else self.parent.device
        return decode_hybrid_action(self.library, self.layout, tensordict, self.action_key, device)

    # ------------------------------------------------------------------ inverse: first action
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not self._robot_checked:
            if (
                "_container" not in self.__dict__ or self.parent is None
            ):  # a Compose, a replay buffer
                raise RuntimeError(_NO_ENV)
            self._check_robot(self.parent.full_action_spec[self.action_key].shape[-1])
        decisions = self._decode(tensordict)
        robot = self._fast_robot()
        grip = tensordict.get(self.grip_key, None)
        self._unstable = {}
        if robot is not None:  # one env: no per-env lists, no stacking
            state = robot.robot_state()
            held = _GRIP_AT_RESET if grip is None else float(grip)
            rollout = self._start_rollout(0, decisions[0], state, held)
            self._rollouts = [rollout]
            raw = torch.from_numpy(np.asarray(rollout.next_action(state), dtype=np.float32))
        else:
            states = _states_from(tensordict)
            grips = [_GRIP_AT_RESET] * len(decisions) if grip is None else grip.reshape(-1).tolist()
            self._rollouts = [
                self._start_rollout(i, d, s, float(g))
                for i, (d, s, g) in enumerate(zip(decisions, states, grips))
            ]
            first = np.stack([r.next_action(s) for r, s in zip(self._rollouts, states)])
            raw = torch.as_tensor(first, dtype=torch.float32)
        device = tensordict.device
        if device is not None and raw.device != device:
            raw = raw.to(device)
        if (
            self.layout != "flat"
        ):  # the hybrid action is a sub-tensordict: replace it by the raw one
            tensordict = tensordict.exclude(self.action_key)
        tensordict.set(
            self.action_key, raw.reshape(tensordict.batch_size + (self.robot_spec.action_dim,))
        )
        return tensordict

    def _start_rollout(self, i: int, decision: Decision, state: RobotState, grip: float):
        """The rollout of env ``i``; a held one (one still step) when its state is not finite."""
        if not _finite(state):
            self._halt(i, state)
            return _HeldRollout(decision, grip, self.robot_spec.action_dim)
        lib = self.library
        return PrimitiveRollout(
            decision,
            state,
            self.robot_spec,
            grip,
            self.tolerance,
            self.stall,
            lib.position_gain,
            lib.rotation_gain,
        )

    def _halt(self, i: int, state: RobotState) -> bool:
        """Whether env ``i``'s robot state is not finite; the first time, warn and mark it
        truncated.
        """
        if i in self._unstable:
            return True
        if _finite(state):
            return False
        problem = (
            f"robot state not finite: ee_pos={state.ee_pos}, ee_quat={state.ee_quat}, "
            f"gripper={state.gripper}"
        )
        self._unstable[i] = problem
        base = self.parent.base_env
        where = f" env {i}" if base.batch_size.numel() > 1 else ""
        torchrl_logger.warning(
            f"{type(base).__name__}{where}: simulator unstable ({problem}); truncating the episode."
        )
        return True

    def _truncate_unstable(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        """Mark the envs whose robot state went non-finite as truncated and done."""
        batch = next_tensordict.batch_size
        mask = torch.zeros(batch.numel(), dtype=torch.bool)
        mask[list(self._unstable)] = True
        mask = mask.reshape(batch + (1,)).to(next_tensordict.device)
        for key in ("truncated", "done"):
            value = next_tensordict.get(key, None)
            next_tensordict.set(key, mask if value is None else value | mask.reshape(value.shape))
        return next_tensordict

    # ------------------------------------------------------------------ forward: the rest of the
    # loop
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if not self._rollouts:
            raise RuntimeError("PrimitiveTransform._step called without a decoded action")
        robot = self._fast_robot()
        if robot is not None:
            next_tensordict = self._run_fast(robot, next_tensordict)
            if self._unstable:
                next_tensordict = self._truncate_unstable(next_tensordict)
                self._unstable = {}
            return next_tensordict
        next_tensordict = self._run_generic(tensordict, next_tensordict)
        if self._unstable:
            next_tensordict = self._truncate_unstable(next_tensordict)
        rollouts = self._rollouts
        batch = next_tensordict.batch_size
        shape = batch + (1,)
        device = next_tensordict.device
        reward_key = self.parent.reward_key
        reward = torch.tensor([r.reward(self.reward_mode) for r in rollouts], dtype=torch.float32)
        next_tensordict.set(reward_key, reward.reshape(shape).to(device))
        success = torch.tensor([r.success for r in rollouts]).reshape(shape).to(device)
        if "success" in next_tensordict.keys():
            next_tensordict.set("success", success)
        steps = torch.tensor([r.steps for r in rollouts], dtype=torch.int64).reshape(shape)
        index = torch.tensor([r.decision.index for r in rollouts], dtype=torch.int64).reshape(shape)
        next_tensordict.set("low_level_steps", steps.to(device))
        next_tensordict.set("primitive", index.to(device))
        grip = torch.tensor([r.grip_command for r in rollouts], dtype=torch.float32).reshape(shape)
        next_tensordict.set(self.grip_key, grip.to(device))
        self._rollouts = []
        self._unstable = {}
        return next_tensordict

    def _run_fast(self, robot: FastRobot, next_tensordict: TensorDictBase) -> TensorDictBase:
        """The rest of the call on numpy; one write of the outputs at its end (batch ``[]``)."""
        (rollout,) = self._rollouts
        self._rollouts = []
        reward_key = self.parent.reward_key
        state = robot.robot_state()
        success = next_tensordict.get("success", None)
        rollout.record(
            state,
            next_tensordict.get(reward_key).item(),
            False if success is None else bool(success),
            bool(next_tensordict.get("done")) or self._halt(0, state),
        )
        device = next_tensordict.device
        if not rollout.finished:
            while not rollout.finished:
                result = robot.step_low_level(rollout.next_action(state))
                state = robot.robot_state()
                rollout.record(
                    state, result.reward, result.success, result.done or self._halt(0, state)
                )
            _set_nested(next_tensordict, robot.robot_output())
            for key, value in (
                ("terminated", result.terminated),
                ("truncated", result.truncated),
                ("done", result.done),
            ):  # fmt: skip
                next_tensordict.set(key, torch.full((1,), value, dtype=torch.bool, device=device))
        next_tensordict.set(
            reward_key,
            torch.full((1,), rollout.reward(self.reward_mode), dtype=torch.float32, device=device),
        )
        if success is not None:
            next_tensordict.set(
                "success", torch.full((1,), rollout.success, dtype=torch.bool, device=device)
            )
        next_tensordict.set(
            "low_level_steps", torch.full((1,), rollout.steps, dtype=torch.int64, device=device)
        )
        next_tensordict.set(
            "primitive", torch.full((1,), rollout.decision.index, dtype=torch.int64, device=device)
        )
        next_tensordict.set(
            self.grip_key,
            torch.full((1,), rollout.grip_command, dtype=torch.float32, device=device),
        )
        return next_tensordict

    def _run_generic(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        """Every low-level step through ``parent._step``; each env stops at its own done."""
        parent = self.parent
        batch = next_tensordict.batch_size
        reward_key = parent.reward_key
        rollouts = self._rollouts
        result = next_tensordict

        def record(out: TensorDictBase, mask: np.ndarray) -> list[RobotState]:
            states = _states_from(out)
            rewards = out.get(reward_key).reshape(-1).tolist()
            done = out.get("done").reshape(-1).tolist()
            success = (
                out.get("success", torch.zeros(len(rollouts), dtype=torch.bool))
                .reshape(-1)
                .tolist()
            )
            for i in np.flatnonzero(mask):
                rollouts[i].record(
                    states[i],
                    rewards[i],
                    bool(success[i]),
                    bool(done[i]) or self._halt(i, states[i]),
                )
            return states

        states = record(next_tensordict, np.ones(len(rollouts), dtype=bool))
        # each low-level step starts from the last one's output, so that the transforms before this
        # one carry their state (a StepCounter there counts low-level steps)
        carried = tensordict.clone(False)
        carried.update(next_tensordict)
        while True:
            active = np.array([not r.finished for r in rollouts])
            if not active.any():
                return result
            actions = np.zeros((len(rollouts), self.robot_spec.action_dim))
            for i in np.flatnonzero(active):
                actions[i] = rollouts[i].next_action(states[i])
            step_in = carried.clone(False)
            step_in.set(
                self.action_key,
                torch.as_tensor(actions, dtype=torch.float32).reshape(
                    batch + (self.robot_spec.action_dim,)
                ),
            )
            mask = torch.as_tensor(active).reshape(batch)
            if batch.numel() > 1 and not active.all():
                step_in.set("_step", mask)
            out = parent._step(step_in)
            carried.update(out)
            new_states = record(out, active)
            states = [new_states[i] if active[i] else states[i] for i in range(len(rollouts))]
            if batch == torch.Size([]):
                result = out
            else:
                result = result.clone(False)
                result[mask] = out[mask]

    # ------------------------------------------------------------------ reset
    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        device = tensordict_reset.device
        grip = torch.full(batch + (1,), _GRIP_AT_RESET, dtype=torch.float32, device=device)
        held = None if tensordict is None else tensordict.get(self.grip_key, None)
        if held is not None and batch.numel() > 1:  # a partial reset keeps the others' grip
            n = batch.numel()
            keep = torch.as_tensor(~_reset_mask(tensordict, batch, n), device=device)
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
        self._unstable = {}
        return tensordict_reset


def _finite(state: RobotState) -> bool:
    """Whether every robot-state entry is finite (one sum: NaN/inf propagate; ~0.5 us a step)."""
    return math.isfinite(sum(state.ee_pos.tolist()) + sum(state.ee_quat.tolist()) + state.gripper)


def _set_nested(tensordict: TensorDictBase, values: dict) -> None:
    """``tensordict.update(values)`` for a nested dict of tensors, without the generic update's
    checks.
    """
    for key, value in values.items():
        if isinstance(value, dict):
            sub = tensordict.get(key, None)
            if isinstance(sub, TensorDictBase):
                _set_nested(sub, value)
                continue
        tensordict.set(key, value)


class _HeldRollout:
    """The call of an env whose robot state is not finite: one step that holds the grip, then over.

    The controller is never given the state (it would compute a NaN action); the env still takes
    the one low-level step the ``TransformedEnv`` makes, with no motion and the grip in force.
    """

    def __init__(self, decision: Decision, grip_command: float, action_dim: int) -> None:
        self.decision = decision
        self.grip_command = grip_command
        self.steps = 0
        self.rewards: list[float] = []
        self.success = False
        self.finished = False
        self._hold = np.zeros(action_dim)
        self._hold[-1] = grip_command

    def next_action(self, state: RobotState) -> np.ndarray:
        return self._hold.copy()

    def record(self, state: RobotState, reward: float, success: bool, done: bool) -> None:
        self.steps += 1
        self.rewards.append(0.0)  # no reward from a state that is not a state
        self.finished = True

    reward = PrimitiveRollout.reward


def _states_from(tensordict: TensorDictBase) -> list[RobotState]:
    """Robot states of every env in the batch from the robot keys (the generic path)."""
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


def _reset_mask(tensordict: TensorDictBase | None, batch: torch.Size, n: int) -> np.ndarray:
    reset = None if tensordict is None else tensordict.get("_reset", None)
    if reset is None:
        return np.ones(n, dtype=bool)
    return reset.reshape(batch + (-1,)).any(-1).reshape(-1).cpu().numpy()
