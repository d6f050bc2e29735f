"""The 14 primitives of the paper's appendix table and the per-suite libraries, in two definitions.

Each primitive computes its targets as ``s* = s_start + args`` from the robot state at its start
(paper, appendix B). Every library comes in two definitions, picked by ``semantics``, one module
each:

``"paper"`` (the default of the suite libraries): :mod:`.paper`
    The authors' definitions, read from mihdalal/raps: their args, action scales, gripper
    handling, horizons (their simulated seconds) and controller gains.
``"tuned"`` (the default of :func:`full_library`): :mod:`.tuned`
    This project's first definitions: linear arg ranges, the grip command kept in force, and
    horizons of 100 (moves) and 50 (gripper) low-level steps of the robot the library drives,
    whose ``control_period`` (``RobotSpec.control_period``) the factory therefore takes.

Directions (paper and tuned alike, Metaworld and Kitchen world axes): ``push`` +y, ``pull`` −y,
``shift_right`` +x, ``shift_left`` −x, ``lift`` +z, ``drop`` −z. Robosuite under ``"paper"`` uses
the authors' robosuite frame: ``push`` (move_forward) +x, ``pull`` −x, ``shift_left`` −y,
``shift_right`` +y.

A library names the primitives it holds and their order; it knows no simulator. The suites'
adapters (:mod:`torchrl_raps.envs`) pair a suite with its library (``make_library``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from torchrl_raps.primitives.catalog.common import (
    KITCHEN_ORDER,
    METAWORLD_ORDER,
    PRIMITIVE_NAMES,
    ROBOSUITE_ORDER,
    SEMANTICS,
    check_semantics,
)
from torchrl_raps.primitives.catalog.paper import (
    ROBOSUITE_PAPER_TASKS,
    full_paper_library,
    kitchen_paper_library,
    metaworld_paper_library,
    robosuite_paper_library,
)
from torchrl_raps.primitives.catalog.tuned import make_primitive, tuned_library
from torchrl_raps.primitives.primitive_library import PrimitiveLibrary

__all__ = [
    "PRIMITIVE_NAMES",
    "SEMANTICS",
    "check_semantics",
    "full_library",
    "kitchen_library",
    "make_primitive",
    "metaworld_library",
    "robosuite_library",
    "tuned_library",
]

#: The control period :func:`full_library`'s ``"tuned"`` horizons assume when none is given.
FULL_LIBRARY_CONTROL_PERIOD = 0.02


def _by_semantics(
    semantics: str,
    names: tuple[str, ...],
    paper: Callable[[dict[str, float] | None], PrimitiveLibrary],
    control_period: float | None,
    max_translation: float,
    horizons: dict[str, float] | None,
) -> PrimitiveLibrary:
    """The ``"tuned"`` library of ``names``, or the ``paper`` one, by ``semantics``."""
    if check_semantics(semantics) == "tuned":
        return tuned_library(
            names,
            control_period=control_period,
            max_translation=max_translation,
            horizons=horizons,
        )
    return paper(horizons)


def metaworld_library(
    *,
    semantics: str = "paper",
    control_period: float | None = None,
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Metaworld library: no rotations, adds ``top_grasp`` (K=10).

    Args:
        semantics: ``"paper"`` (the authors' ``SawyerXYZEnvMetaworldPrimitives``; they run at the
            simulator step, ``MetaworldRobotEnv(control="sim_step")``) or ``"tuned"``.
        control_period: ``"tuned"`` only, and needed there: the robot's seconds per low-level
            step (``robot_spec.control_period``).
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.

    Examples:
        >>> metaworld_library().names[:3]
        ('go_to_pose', 'top_grasp', 'lift')
        >>> metaworld_library(semantics="tuned", control_period=0.0125).primitive("lift").horizon
        1.25
    """
    return _by_semantics(
        semantics,
        METAWORLD_ORDER,
        metaworld_paper_library,
        control_period,
        max_translation,
        horizons,
    )


def robosuite_library(
    *,
    semantics: str = "paper",
    task: str = "Lift",
    control_period: float | None = None,
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Robosuite library: no rotations, adds ``top_z_grasp`` (K=10).

    Args:
        semantics: ``"paper"`` (the authors' ``RobosuitePrimitives``) or ``"tuned"``.
        task: ``"Lift"`` or ``"Door"`` (any case): the authors' horizons and gains differ per task.
        control_period: ``"tuned"`` only, and needed there: the robot's seconds per low-level
            step (``robot_spec.control_period``).
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.
    """
    check_semantics(semantics)
    canonical = {t.lower(): t for t in ROBOSUITE_PAPER_TASKS}.get(str(task).lower())
    if canonical is None:
        raise ValueError(f"unknown robosuite task {task!r}; valid: {list(ROBOSUITE_PAPER_TASKS)}")
    paper = functools.partial(robosuite_paper_library, canonical)
    return _by_semantics(
        semantics, ROBOSUITE_ORDER, paper, control_period, max_translation, horizons
    )


def kitchen_library(
    *,
    semantics: str = "paper",
    control_period: float | None = None,
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """The paper's Kitchen library: rotations and ``angled_forward_grasp`` (K=12).

    Args:
        semantics: ``"paper"`` (the authors' ``KitchenV0`` primitives; they run at the simulator
            step, ``KitchenRobotEnv(control="sim_step")``) or ``"tuned"``.
        control_period: ``"tuned"`` only, and needed there: the robot's seconds per low-level
            step (``robot_spec.control_period``).
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.
    """
    return _by_semantics(
        semantics, KITCHEN_ORDER, kitchen_paper_library, control_period, max_translation, horizons
    )


def full_library(
    *,
    semantics: str = "tuned",
    control_period: float = FULL_LIBRARY_CONTROL_PERIOD,
    max_translation: float = 0.3,
    horizons: dict[str, float] | None = None,
) -> PrimitiveLibrary:
    """All 14 primitives (the toy robot's library; it has 6-DoF control).

    The paper has no 14-primitive library, so ``"tuned"`` is the default here. ``"paper"`` takes
    each primitive from the authors' code where it lives (see
    :func:`~torchrl_raps.primitives.catalog.paper.full_paper_library`).

    Args:
        semantics: ``"tuned"`` or ``"paper"``.
        control_period: ``"tuned"`` only: the robot's seconds per low-level step; default
            :data:`FULL_LIBRARY_CONTROL_PERIOD` (0.02 s: moves of 2 s, gripper commands of 1 s).
        max_translation: ``"tuned"`` only: the largest translation an argument asks for.
        horizons: override H_k (simulated seconds) of some primitives by name.

    Examples:
        >>> lib = full_library(control_period=0.01)
        >>> lib.num_primitives, lib.primitive("lift").steps(0.01)
        (14, 100)
    """
    return _by_semantics(
        semantics, PRIMITIVE_NAMES, full_paper_library, control_period, max_translation, horizons
    )
