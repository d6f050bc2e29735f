"""The primitive library: primitives, their controller and the per-suite libraries.

Knows robot state and targets only; no suite, no TorchRL env.
"""

from __future__ import annotations

from torchrl_raps.contract import RobotSpec, RobotState
from torchrl_raps.primitives.catalog import (
    PRIMITIVE_NAMES,
    SEMANTICS,
    check_semantics,
    full_library,
    kitchen_library,
    make_primitive,
    metaworld_library,
    robosuite_library,
    tuned_library,
)
from torchrl_raps.primitives.controller import PhaseController, controller_action, phase_error
from torchrl_raps.primitives.primitive import GRIP_HOLD, Phase, Primitive
from torchrl_raps.primitives.primitive_library import Decision, PrimitiveLibrary

__all__ = [
    "Decision",
    "GRIP_HOLD",
    "PRIMITIVE_NAMES",
    "SEMANTICS",
    "Phase",
    "PhaseController",
    "Primitive",
    "PrimitiveLibrary",
    "RobotSpec",
    "RobotState",
    "check_semantics",
    "controller_action",
    "full_library",
    "kitchen_library",
    "make_primitive",
    "metaworld_library",
    "phase_error",
    "robosuite_library",
    "tuned_library",
]
