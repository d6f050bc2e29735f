"""What both definitions of the catalog share: the names, the axes, the grip ends, the orders."""

from __future__ import annotations

import numpy as np

from torchrl_raps.contract import positive_finite

__all__ = [
    "GRIP_CLOSED",
    "GRIP_OPEN",
    "KITCHEN_ORDER",
    "METAWORLD_ORDER",
    "PRIMITIVE_NAMES",
    "ROBOSUITE_ORDER",
    "SEMANTICS",
    "apply_overrides",
    "check_semantics",
]

#: The valid ``semantics`` of every library factory, of ``make_library`` and of ``make_env``.
SEMANTICS = ("paper", "tuned")

X_AXIS, Y_AXIS, Z_AXIS = np.eye(3)
POSE = ("position", "orientation")
POSITION = ("position",)
ORIENTATION = ("orientation",)
GRIPPER = ("gripper",)
GRIP_OPEN = -1.0
GRIP_CLOSED = 1.0

#: The 14 primitives of the paper's appendix table.
PRIMITIVE_NAMES = (
    "grasp",
    "release",
    "lift",
    "drop",
    "push",
    "pull",
    "shift_right",
    "shift_left",
    "go_to_pose",
    "x_twist",
    "y_twist",
    "angled_forward_grasp",
    "top_z_grasp",
    "top_grasp",
)
ROTATING = frozenset({"x_twist", "y_twist", "angled_forward_grasp"})

# Each library's primitives in the authors' order (their one-hot positions).
METAWORLD_ORDER = (
    "go_to_pose", "top_grasp", "lift", "drop", "shift_left", "shift_right", "push", "pull",
    "release", "grasp",
)  # fmt: skip
ROBOSUITE_ORDER = METAWORLD_ORDER[:1] + ("top_z_grasp",) + METAWORLD_ORDER[2:]
KITCHEN_ORDER = (
    "angled_forward_grasp", "go_to_pose", "y_twist", "lift", "drop", "shift_left", "shift_right",
    "push", "pull", "release", "grasp", "x_twist",
)  # fmt: skip
#: The authors' Kitchen args (``primitive_name_to_action_idx``) follow another order than its
#: one-hot (``primitive_idx_to_name``): the x twist's arg comes before the gripper's.
KITCHEN_ARG_ORDER = KITCHEN_ORDER[:9] + ("x_twist", "release", "grasp")


def check_semantics(semantics: str) -> str:
    """``semantics`` when it is one of :data:`SEMANTICS`, else a ``ValueError`` listing them.

    The one check of the value, for the library factories, ``make_library`` and the recipes.

    Examples:
        >>> check_semantics("paper")
        'paper'
    """
    if semantics not in SEMANTICS:
        raise ValueError(f"unknown semantics {semantics!r}; valid: {list(SEMANTICS)}")
    return semantics


def apply_overrides(horizons: dict[str, float], overrides: dict[str, float] | None) -> dict:
    """``horizons`` (seconds by name) with the user's overrides, each checked."""
    unknown = set(overrides or {}) - set(horizons)
    for name, seconds in (overrides or {}).items():
        if name in horizons:
            positive_finite(
                seconds, f"horizons[{name!r}]", expected="positive finite simulated seconds"
            )
    if unknown:
        raise ValueError(
            f"horizons given for primitives not in this library: {sorted(unknown)}; "
            f"its primitives: {list(horizons)}"
        )
    return {**horizons, **(overrides or {})}
