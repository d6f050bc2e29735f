"""``Primitive`` and ``Phase``: what one parameterized action primitive is."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from torchrl_raps.contract import RobotSpec, RobotState, hold_grip_command, positive_finite

__all__ = ["Phase", "Primitive", "DRIVEN_COMPONENTS", "GRIP_HOLD", "phase_steps"]

#: The robot-state components a primitive may drive.
DRIVEN_COMPONENTS = ("position", "orientation", "gripper")


class _GripHold:
    """Sentinel grip command: hold the fingers at the opening they have when the phase starts."""

    def __repr__(self) -> str:
        return "GRIP_HOLD"


#: ``Phase.grip`` value that holds the fingers where they are when the phase starts (the authors'
#: Kitchen moves and Metaworld ``move_delta_ee_pose`` command the finger servos to their current
#: position). Resolved to the command the robot's :attr:`~torchrl_raps.contract.RobotSpec.hold_grip`
#: gives for that opening (``1 - 2 * opening`` on the contract's linear grip map).
GRIP_HOLD = _GripHold()


def phase_steps(duration: float, control_period: float) -> int:
    """Low-level steps of a phase: its simulated duration over the robot's control period (>= 1)."""
    return max(1, int(round(duration / control_period)))


@dataclass(frozen=True)
class Phase:
    """One closed-loop segment of a primitive: drive the robot to a target for ``duration`` seconds.

    Attributes:
        duration: simulated seconds the phase runs (its low-level steps are ``duration`` over the
            robot's ``control_period``, at least one).
        position: (3,) target end-effector position (world metres), or ``None``: position is not
            commanded (zero translation command; the authors' twists).
        orientation: (4,) target orientation ``wxyz``, or ``None``: orientation is not commanded
            (zero rotation command, the hand keeps whatever orientation it has; the authors' moves).
        grip: raw gripper command in [-1, 1] held during the phase (+1 closes); ``None`` keeps the
            command in force before the phase; :data:`GRIP_HOLD` holds the current opening.
        drives: components whose error counts for the ``tolerance`` exit and whose motion counts for
            the ``stall`` exit.
        relative: ``position`` is an offset from the end effector at the *start of this phase*
            (the authors re-read the pose before each sub-move), not an absolute target.
    """

    duration: float
    position: np.ndarray | None
    orientation: np.ndarray | None
    grip: float | _GripHold | None
    drives: tuple[str, ...]
    relative: bool = False

    def resolve(self, state: RobotState, spec: RobotSpec) -> Phase:
        """The phase with its targets made absolute from the robot state at the phase's start,
        its position clipped to ``spec``'s workspace once, and a held grip made the command that
        holds ``state.gripper`` on ``spec``'s gripper."""
        phase = self
        if self.relative:
            phase = replace(phase, position=state.ee_pos + self.position, relative=False)
        if spec.workspace is not None and phase.position is not None:
            phase = replace(phase, position=np.clip(phase.position, *spec.workspace))
        if self.grip is GRIP_HOLD:
            phase = replace(phase, grip=hold_grip_command(spec, state.gripper))
        return phase


#: ``plan(state, physical_args, durations) -> phases``: the phases (targets s*, from the robot state
#: at the start of the primitive), one per entry of the primitive's ``phase_durations``.
PlanFn = Callable[[RobotState, np.ndarray, tuple[float, ...]], tuple[Phase, ...]]


@dataclass(frozen=True)
class Primitive:
    """A parameterized action primitive ``f_k(s, args)`` (paper, Procedure 1).

    Args are exchanged with the policy normalised to [-1, 1]; :meth:`to_physical` maps them linearly
    onto ``[low, high]`` in physical units (metres, radians, gripper fraction).

    Attributes:
        name: the primitive's name (the paper's, snake_case).
        arg_names: one name per argument (a primitive may take none).
        low, high: the physical range of each argument.
        phase_durations: simulated seconds of each of its phases; their sum is H_k in seconds.
        plan: computes the phases (targets) from robot state and physical args.
        drives: the robot-state components the primitive changes.
        rotates: whether it turns the end effector (needs a robot with rotation in its action).
    """

    name: str
    arg_names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    phase_durations: tuple[float, ...]
    plan: PlanFn
    drives: tuple[str, ...]
    rotates: bool = False

    def __post_init__(self) -> None:
        if not (len(self.arg_names) == len(self.low) == len(self.high)):
            raise ValueError(f"{self.name}: arg_names, low and high must have the same length")
        if any(lo >= hi for lo, hi in zip(self.low, self.high)):
            raise ValueError(
                f"{self.name}: each low must be below its high, got {self.low}, {self.high}"
            )
        durations = self.phase_durations
        if not durations:
            raise ValueError(f"{self.name}: a primitive needs at least one phase duration")
        for duration in durations:
            positive_finite(
                duration, f"{self.name}: phase durations", expected="positive finite seconds"
            )
        unknown = set(self.drives) - set(DRIVEN_COMPONENTS)
        if unknown:
            raise ValueError(f"{self.name}: unknown driven components {unknown}")

    @property
    def num_args(self) -> int:
        return len(self.arg_names)

    @property
    def horizon(self) -> float:
        """H_k in simulated seconds."""
        return float(sum(self.phase_durations))

    def steps(self, control_period: float) -> int:
        """H_k in low-level steps on a robot with this control period (fixed-horizon budget)."""
        return sum(phase_steps(d, control_period) for d in self.phase_durations)

    def to_physical(self, normalised: np.ndarray) -> np.ndarray:
        """Map args in [-1, 1] (clipped) to physical units."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        clipped = np.clip(np.asarray(normalised, dtype=np.float64), -1.0, 1.0)
        return low + 0.5 * (clipped + 1.0) * (high - low)

    def to_normalised(self, physical: np.ndarray) -> np.ndarray:
        """Map physical args to [-1, 1]; raise if one lies outside its range or is not finite."""
        physical = np.asarray(physical, dtype=np.float64)
        low, high = np.asarray(self.low), np.asarray(self.high)
        outside = ~np.isfinite(physical) | (physical < low - 1e-9) | (physical > high + 1e-9)
        if outside.any():
            ranges = ", ".join(
                f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in zip(self.arg_names, self.low, self.high)
            )
            raise ValueError(f"{self.name}({', '.join(map(str, physical))}) out of range: {ranges}")
        return 2.0 * (physical - low) / (high - low) - 1.0

    def phases(self, state: RobotState, physical_args: np.ndarray) -> tuple[Phase, ...]:
        """The closed-loop phases this call runs, from the robot state at its start."""
        phases = self.plan(state, np.asarray(physical_args, dtype=np.float64), self.phase_durations)
        if len(phases) != len(self.phase_durations):
            raise RuntimeError(
                f"{self.name}: plan returned {len(phases)} phases for "
                f"{len(self.phase_durations)} durations"
            )
        return phases

    def signature(self) -> str:
        ranges = ", ".join(
            f"{n}∈[{lo:g}, {hi:g}]" for n, lo, hi in zip(self.arg_names, self.low, self.high)
        )
        return f"{self.name}({ranges}) H={self.horizon:g}s"
