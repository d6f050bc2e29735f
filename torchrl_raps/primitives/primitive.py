"""``Primitive`` and ``Phase``: what one parameterized action primitive is."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from torchrl_raps.primitives.robot_state import RobotState

__all__ = ["Phase", "Primitive", "DRIVEN_COMPONENTS"]

#: The robot-state components a primitive may drive.
DRIVEN_COMPONENTS = ("position", "orientation", "gripper")


@dataclass(frozen=True)
class Phase:
    """One closed-loop segment of a primitive: drive the robot to a target for up to ``steps`` steps.

    Attributes:
        steps: low-level step budget of the phase.
        position: (3,) target end-effector position, world metres.
        orientation: (4,) target orientation ``wxyz``.
        grip: raw gripper command in [-1, 1] held during the phase (+1 closes), or ``None`` to keep
            the command in force before the primitive (a lift keeps holding what was grasped).
        drives: components whose error counts for the ``tolerance`` exit and whose motion counts for
            the ``stall`` exit.
    """

    steps: int
    position: np.ndarray
    orientation: np.ndarray
    grip: float | None
    drives: tuple[str, ...]


#: ``plan(state, physical_args, horizon) -> phases``: the targets s* computed from the robot state at
#: the start of the primitive; the phases' steps sum to ``horizon``.
PlanFn = Callable[[RobotState, np.ndarray, int], tuple[Phase, ...]]


@dataclass(frozen=True)
class Primitive:
    """A parameterized action primitive ``f_k(s, args)`` (paper, Procedure 1).

    Args are exchanged with the policy normalised to [-1, 1]; :meth:`to_physical` maps them linearly
    onto ``[low, high]`` in physical units (metres, radians, gripper fraction).

    Attributes:
        name: the primitive's name (the paper's, snake_case).
        arg_names: one name per argument.
        low, high: the physical range of each argument.
        horizon: H_k, the low-level step budget.
        plan: computes the phases (targets) from robot state and physical args.
        drives: the robot-state components the primitive changes.
    """

    name: str
    arg_names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    horizon: int
    plan: PlanFn
    drives: tuple[str, ...]

    def __post_init__(self) -> None:
        if not (len(self.arg_names) == len(self.low) == len(self.high)):
            raise ValueError(f"{self.name}: arg_names, low and high must have the same length")
        if any(lo >= hi for lo, hi in zip(self.low, self.high)):
            raise ValueError(f"{self.name}: each low must be below its high, got {self.low}, {self.high}")
        if self.horizon < 1:
            raise ValueError(f"{self.name}: horizon must be >= 1, got {self.horizon}")
        unknown = set(self.drives) - set(DRIVEN_COMPONENTS)
        if unknown:
            raise ValueError(f"{self.name}: unknown driven components {unknown}")

    @property
    def num_args(self) -> int:
        return len(self.arg_names)

    def to_physical(self, normalised: np.ndarray) -> np.ndarray:
        """Map args in [-1, 1] (clipped) to physical units."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        clipped = np.clip(np.asarray(normalised, dtype=np.float64), -1.0, 1.0)
        return low + 0.5 * (clipped + 1.0) * (high - low)

    def to_normalised(self, physical: np.ndarray) -> np.ndarray:
        """Map physical args to [-1, 1]; raise if one lies outside its range."""
        physical = np.asarray(physical, dtype=np.float64)
        low, high = np.asarray(self.low), np.asarray(self.high)
        outside = (physical < low - 1e-9) | (physical > high + 1e-9)
        if outside.any():
            ranges = ", ".join(
                f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in zip(self.arg_names, self.low, self.high)
            )
            raise ValueError(f"{self.name}({', '.join(map(str, physical))}) out of range: {ranges}")
        return 2.0 * (physical - low) / (high - low) - 1.0

    def phases(self, state: RobotState, physical_args: np.ndarray) -> tuple[Phase, ...]:
        """The closed-loop phases this call runs, from the robot state at its start."""
        return self.plan(state, np.asarray(physical_args, dtype=np.float64), self.horizon)

    def signature(self) -> str:
        ranges = ", ".join(
            f"{n}∈[{lo:g}, {hi:g}]" for n, lo, hi in zip(self.arg_names, self.low, self.high)
        )
        return f"{self.name}({ranges}) H={self.horizon}"
