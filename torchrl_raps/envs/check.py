"""``check_robot_env``: does an env meet the robot contract? (like SB3's ``check_env``)."""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_raps.contract import (
    ROBOT_KEY_SHAPES,
    ROBOT_KEYS,
    RobotSpec,
    positive_finite,
    robot_key_problems,
)

__all__ = ["check_robot_env"]

_HOW = (
    " (see torchrl_raps.contract; torchrl_raps.transforms.RobotStateTransform writes the robot "
    "keys from a stock env's observation and can flip the grip sign)"
)


def check_robot_env(
    env: EnvBase,
    robot_spec: RobotSpec | None = None,
    *,
    steps: int = 10,
    factor: float = 3.0,
) -> None:
    """Check that an env meets the robot contract that primitives drive, the way SB3's
    ``check_env`` checks a custom gym env; raise one ``ValueError`` listing every failed check.

    The checks, in order (the env is stepped with raw actions and reset at the end):

    - ``robot_spec``: a :class:`~torchrl_raps.contract.RobotSpec` (the env's ``robot_spec`` or the
      argument) with a positive ``control_period``;
    - specs: TorchRL's ``check_env_specs``; the raw action has ``robot_spec.action_dim`` entries and
      covers [-1, 1]; the robot keys are in the observation spec with shapes (3,), (4,), (1,);
      a ``"done"`` entry;
    - on reset and on every step taken below: the robot keys are present, float, finite, with those
      shapes; ``ee_quat`` has unit norm; ``gripper`` lies in [0, 1];
    - motion: ``dx = +1`` for ``steps`` steps moves the end effector along world +x by about
      ``metres_per_unit`` per step (measured over the second half, so a lagging controller is
      judged at speed; within ``factor`` either way) and mostly along x;
    - rotation (robots with ``has_rotation``): ``drz = +1`` turns the end effector about world +z
      by about ``radians_per_unit`` per step, read as a ``wxyz`` quaternion (an ``xyzw`` reading
      shows up as a turn about another axis). Position-only robots: only the norm is checked;
    - grip: after ``-1`` for about half a simulated second the gripper reads open (>= 0.5); ``+1``
      for as long then closes it (the reading falls by at least 0.2).

    Args:
        env: one unbatched env taking the raw ee-delta action (not the primitive transform's
            hybrid action).
        robot_spec: the robot's spec, if the env has no ``robot_spec`` attribute.
        steps: low-level steps of the motion and rotation checks.
        factor: how far the measured motion may be from ``metres_per_unit`` / ``radians_per_unit``
            per step, as a ratio either way.

    Raises:
        ValueError: listing each failed check, what was expected and how to provide it.

    Examples:
        >>> from torchrl_raps.envs import ToyRobotEnv, check_robot_env
        >>> check_robot_env(ToyRobotEnv("lift"))
    """
    if env.batch_size != torch.Size([]):
        raise ValueError(
            f"check_robot_env checks one unbatched env; got batch_size {tuple(env.batch_size)} "
            "(check one of its sub-envs)"
        )
    failures: list[str] = []
    spec = _check_robot_spec(env, robot_spec, failures)
    action_ok = _check_specs(env, spec, failures)
    checker = _OutputChecker(failures)
    try:
        td = env.reset()
    except Exception as err:  # noqa: BLE001 - reported, with every other failure
        failures.append(f"reset raised {type(err).__name__}: {err}")
        td = None
    if td is not None and checker(td, "reset") and spec is not None and action_ok:
        try:
            td = _check_motion(env, td, spec, steps, factor, checker)
            if spec.has_rotation:
                td = _check_rotation(env, td, spec, steps, factor, checker)
            _check_grip(env, td, spec, steps, checker)
        except _Stop:
            pass
        except Exception as err:  # noqa: BLE001
            failures.append(f"stepping the env with raw actions raised {type(err).__name__}: {err}")
        env.reset()
    if failures:
        listed = "\n".join(f"  - {f}" for f in failures)
        raise ValueError(
            f"{type(env).__name__} does not meet the robot contract ({len(failures)} failed "
            f"check{'s' if len(failures) > 1 else ''}):\n{listed}\n{_HOW.strip()}"
        )


class _Stop(Exception):
    """A step output lacks the robot keys: the dynamic checks cannot go on."""


# ---------------------------------------------------------------------- static checks
def _check_robot_spec(
    env: EnvBase, robot_spec: RobotSpec | None, failures: list[str]
) -> RobotSpec | None:
    spec = robot_spec if robot_spec is not None else getattr(env, "robot_spec", None)
    if not isinstance(spec, RobotSpec):
        failures.append(
            f"robot_spec: expected a RobotSpec (an env attribute `robot_spec`, or "
            f"check_robot_env(env, robot_spec=...)), got {type(spec).__name__}"
        )
        return None
    period = spec.control_period
    try:
        positive_finite(period, "robot_spec.control_period")
    except ValueError:
        failures.append(
            f"robot_spec.control_period: expected the simulated seconds of one low-level step "
            f"(> 0; primitive horizons are seconds), got {period!r}"
        )
    if not spec.metres_per_unit > 0:
        failures.append(f"robot_spec.metres_per_unit: expected > 0, got {spec.metres_per_unit!r}")
    if spec.has_rotation and not spec.radians_per_unit > 0:
        failures.append(
            f"robot_spec.radians_per_unit: expected > 0 on a robot with rotation, got "
            f"{spec.radians_per_unit!r}"
        )
    return spec


def _check_specs(env: EnvBase, spec: RobotSpec | None, failures: list[str]) -> bool:
    """Static spec checks; returns whether raw actions can be built for the dynamic checks."""
    try:
        check_env_specs(env)
    except Exception as err:  # noqa: BLE001
        failures.append(f"torchrl's check_env_specs failed: {type(err).__name__}: {err}")
    action_ok = True
    action = env.full_action_spec[env.action_key]
    if spec is not None and tuple(action.shape) != (spec.action_dim,):
        failures.append(
            f"action: the raw action {env.action_key!r} has shape {tuple(action.shape)}, but the "
            f"RobotSpec (has_rotation={spec.has_rotation}) describes {spec.action_dim} entries "
            f"{spec.action_layout}"
        )
        action_ok = False
    if isinstance(action, Bounded):
        low, high = action.space.low, action.space.high
        if (low > -1.0 + 1e-6).any() or (high < 1.0 - 1e-6).any():
            failures.append(
                f"action: expected a raw action in [-1, 1] (the controller writes the whole box), "
                f"the spec's bounds are low={low.tolist()}, high={high.tolist()}"
            )
    if not action.dtype.is_floating_point:
        failures.append(f"action: expected a float raw action, got dtype {action.dtype}")
        action_ok = False
    for problem in robot_key_problems(env.observation_spec):
        failures.append(f"observation spec: {problem}{_HOW}")
    if "done" not in env.done_keys:
        failures.append(f"done: expected a 'done' entry among the done keys, got {env.done_keys}")
    return action_ok


# ---------------------------------------------------------------------- outputs
class _OutputChecker:
    """Checks the robot keys of each output; reports each kind of problem once."""

    def __init__(self, failures: list[str]) -> None:
        self.failures = failures
        self.seen: set[str] = set()

    def _fail(self, kind: str, message: str) -> None:
        if kind not in self.seen:
            self.seen.add(kind)
            self.failures.append(message)

    def __call__(self, td: TensorDictBase, where: str) -> bool:
        """Whether the robot keys could be read (shapes right)."""
        readable = True
        for name, key in ROBOT_KEYS.items():
            value = td.get(key, None)
            shape = ROBOT_KEY_SHAPES[name]
            if value is None:
                self._fail(f"missing {name}", f"{where}: the output has no {key} {shape}{_HOW}")
                readable = False
            elif tuple(value.shape) != shape:
                self._fail(
                    f"shape {name}",
                    f"{where}: {key} has shape {tuple(value.shape)}, expected {shape}",
                )
                readable = False
            elif not value.is_floating_point():
                self._fail(
                    f"dtype {name}", f"{where}: {key} has dtype {value.dtype}, expected float32"
                )
                readable = False
            elif not torch.isfinite(value).all():
                self._fail(f"finite {name}", f"{where}: {key} is not finite: {value.tolist()}")
                readable = False
        if not readable:
            return False
        quat = td.get(ROBOT_KEYS["ee_quat"]).double()
        norm = quat.norm().item()
        if abs(norm - 1.0) > 1e-3:
            self._fail(
                "quat norm",
                f"{where}: {ROBOT_KEYS['ee_quat']} must be a unit quaternion (wxyz), got "
                f"{quat.tolist()} of norm {norm:.4f}",
            )
        grip = td.get(ROBOT_KEYS["gripper"]).item()
        if not -1e-6 <= grip <= 1.0 + 1e-6:
            self._fail(
                "gripper range",
                f"{where}: {ROBOT_KEYS['gripper']} must be the opening in [0, 1] (0 closed, "
                f"1 open), got {grip:.4g}",
            )
        return True


def _run(env: EnvBase, td: TensorDictBase, action: torch.Tensor, n: int, checker, where: str):
    """Step ``n`` times with one raw action; returns the last root tensordict and the outputs."""
    outputs = []
    for _ in range(n):
        td.set(env.action_key, action.clone())
        stepped = env.step(td)
        out = stepped["next"]
        if not checker(out, where):
            raise _Stop
        outputs.append(out)
        if out.get("done").any():
            td = env.reset()
            if not checker(td, "reset"):
                raise _Stop
        else:
            td = step_mdp(stepped)
    return td, outputs


def _raw(spec: RobotSpec, device, **entries: float) -> torch.Tensor:
    index = {"dx": 0, "dy": 1, "dz": 2, "drx": 3, "dry": 4, "drz": 5, "grip": spec.action_dim - 1}
    action = torch.zeros(spec.action_dim, dtype=torch.float32, device=device)
    for name, value in entries.items():
        action[index[name]] = value
    return action


# ---------------------------------------------------------------------- dynamic checks
def _check_motion(env, td, spec: RobotSpec, steps: int, factor: float, checker) -> TensorDictBase:
    steps = max(2, steps)
    action = _raw(spec, env.device, dx=1.0, grip=-1.0)
    td, outs = _run(env, td, action, steps, checker, "step (dx=+1)")
    half = steps // 2
    start = outs[half - 1].get(ROBOT_KEYS["ee_pos"]).double().cpu().numpy()
    end = outs[-1].get(ROBOT_KEYS["ee_pos"]).double().cpu().numpy()
    moved = end - start
    per_step = moved[0] / (steps - half)
    expected = spec.metres_per_unit
    across = float(np.linalg.norm(moved[1:]))
    if not expected / factor <= per_step <= expected * factor:
        checker.failures.append(
            f"motion: dx=+1 should move the end effector about metres_per_unit={expected:g} m "
            f"along world +x per step; it moved {per_step:+.4g} m per step (over steps "
            f"{half + 1}-{steps}"
            f", total {moved.round(4).tolist()} m). Check the action's scale and axes, or set "
            "RobotSpec.metres_per_unit to what one unit does"
        )
    elif across > 0.5 * abs(moved[0]):
        checker.failures.append(
            f"motion: dx=+1 should move the end effector along world +x; it moved "
            f"{moved.round(4).tolist()} m (as far across as along): is the action in the world "
            "frame?"
        )
    return td


def _check_rotation(env, td, spec: RobotSpec, steps: int, factor: float, checker) -> TensorDictBase:
    steps = max(2, steps)
    action = _raw(spec, env.device, drz=1.0, grip=-1.0)
    td, outs = _run(env, td, action, steps, checker, "step (drz=+1)")
    half = steps // 2
    start = outs[half - 1].get(ROBOT_KEYS["ee_quat"]).double().cpu().numpy()
    end = outs[-1].get(ROBOT_KEYS["ee_quat"]).double().cpu().numpy()
    axis, angle = _world_turn(start, end)
    per_step = angle / (steps - half)
    expected = spec.radians_per_unit
    if not (expected / factor <= per_step <= expected * factor and axis[2] > 0.7):
        checker.failures.append(
            f"rotation: drz=+1 should turn the end effector about world +z by about "
            f"radians_per_unit={expected:g} rad per step; read as wxyz, ee_quat turned "
            f"{per_step:.4g} rad per step about {axis.round(3).tolist()}. Is ee_quat in wxyz order "
            "(MuJoCo's; scipy and Isaac write xyzw), and the rotation in the world frame?"
        )
    return td


def _world_turn(q0: np.ndarray, q1: np.ndarray) -> tuple[np.ndarray, float]:
    """Axis and angle of the world-frame rotation ``q1 * conj(q0)`` (wxyz)."""
    w0, v0 = q0[0], -q0[1:]
    w1, v1 = q1[0], q1[1:]
    w = w1 * w0 - v1.dot(v0)
    v = w1 * v0 + w0 * v1 + np.cross(v1, v0)
    if w < 0:
        w, v = -w, -v
    sin = float(np.linalg.norm(v))
    angle = 2.0 * math.atan2(sin, w)
    axis = v / sin if sin > 1e-12 else np.zeros(3)
    return axis, angle


def _check_grip(env, td, spec: RobotSpec, steps: int, checker) -> TensorDictBase:
    period = spec.control_period if spec.control_period and spec.control_period > 0 else None
    n = steps if period is None else int(min(250, max(steps, round(0.5 / period))))
    td, outs = _run(env, td, _raw(spec, env.device, grip=-1.0), n, checker, "step (grip=-1)")
    opened = outs[-1].get(ROBOT_KEYS["gripper"]).item()
    if opened < 0.5:
        checker.failures.append(
            f"grip: after {n} steps of grip=-1 (open) the gripper reads {opened:.3g}; expected an "
            "opening >= 0.5. The contract's grip command -1 opens (+1 closes); if the robot's +1 "
            "opens, flip its sign (RobotStateTransform(grip_sign=-1))"
        )
        return td
    td, outs = _run(env, td, _raw(spec, env.device, grip=1.0), n, checker, "step (grip=+1)")
    closed = outs[-1].get(ROBOT_KEYS["gripper"]).item()
    if not closed < opened - 0.2:
        checker.failures.append(
            f"grip: grip=+1 should close the gripper (its reading falls); it read {opened:.3g} "
            f"open and {closed:.3g} after {n} steps of +1. If the robot's +1 opens, flip its sign "
            "(RobotStateTransform(grip_sign=-1)); the reading must be the opening (0 closed, "
            "1 open)"
        )
    return td
