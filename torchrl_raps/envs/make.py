"""``make_env``: the one place that assembles a suite's robot env, library and transforms."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torchrl.envs import Compose, EnvBase, StepCounter, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase
from torchrl.record import PixelRenderTransform

from torchrl_raps.primitives import (
    SEMANTICS,
    PrimitiveLibrary,
    full_library,
    kitchen_library,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.transforms import PrimitiveTransform, Stall, SubtaskReward

__all__ = ["make_env", "SUITES", "suite_tasks", "primitive_transform_of"]


@dataclass(frozen=True)
class _Suite:
    module: str  # where the robot env class lives, imported lazily (simulators are heavy)
    env_class: str
    tasks_name: str
    library: Callable[..., PrimitiveLibrary]
    raw_horizon: int  # low-level steps of a raw-action episode (the paper's path lengths)
    reward: str  # how a primitive aggregates its low-level rewards, as the authors' code did
    default_semantics: str = "paper"
    # the robot env's control for "paper" primitives: the authors ran them at the simulator step
    paper_control: str | None = None
    library_takes_task: bool = False  # the authors' Robosuite horizons and gains differ per task

    def make_library(self, semantics: str, task: str) -> PrimitiveLibrary:
        kwargs = {"task": task} if self.library_takes_task else {}
        return self.library(semantics=semantics, **kwargs)

    def env_cls(self):
        return getattr(importlib.import_module(self.module), self.env_class)

    def tasks(self) -> tuple[str, ...]:
        return tuple(getattr(importlib.import_module(self.module), self.tasks_name))


SUITES: dict[str, _Suite] = {
    # the toy is a test fixture, not a paper suite: its 14-primitive library defaults to "tuned"
    "toy": _Suite(
        "torchrl_raps.envs.toy",
        "ToyRobotEnv",
        "TOY_TASKS",
        full_library,
        300,
        "any",
        default_semantics="tuned",
    ),
    "metaworld": _Suite(
        "torchrl_raps.envs.metaworld",
        "MetaworldRobotEnv",
        "METAWORLD_TASKS",
        metaworld_library,
        500,
        "any",
        paper_control="sim_step",
    ),
    "robosuite": _Suite(
        "torchrl_raps.envs.robosuite",
        "RobosuiteRobotEnv",
        "ROBOSUITE_TASKS",
        robosuite_library,
        500,
        "any",
        library_takes_task=True,
    ),
    "kitchen": _Suite(
        "torchrl_raps.envs.kitchen",
        "KitchenRobotEnv",
        "KITCHEN_TASKS",
        kitchen_library,
        500,
        "last",
        paper_control="sim_step",
    ),
}

#: The evaluation-video frame ``make_env(video_size=...)`` adds beside the policy's ``"pixels"``.
VIDEO_KEY = "video_frame"

#: RAPS episode length in primitive calls: the paper's 5 single-task, 15 multitask.
RAPS_HORIZON = 5
RAPS_MULTITASK_HORIZON = 15


def suite_tasks(suite: str) -> tuple[str, ...]:
    """The task names a suite accepts."""
    return _suite(suite).tasks()


def _suite(suite: str) -> _Suite:
    if suite not in SUITES:
        raise ValueError(f"unknown suite {suite!r}; valid suites: {list(SUITES)}")
    return SUITES[suite]


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _hwc_to_chw(frame: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).contiguous()


def make_env(
    suite: str,
    task: str,
    *,
    action_space: str = "raps",
    from_pixels: bool = False,
    image_size: int = 64,
    video_size: int | None = None,
    seed: int | None = None,
    horizon: int | None = None,
    layout: str = "flat",
    semantics: str | None = None,
    device: str | torch.device = "cpu",
    library: PrimitiveLibrary | None = None,
    reward: str | None = None,
    tolerance: float | None = None,
    stall: Stall | tuple[int, float] | None = None,
    **suite_kwargs,
) -> EnvBase:
    """Build a robot env of a suite, with the RAPS action space or the raw one.

    The stack is ``TransformedEnv(robot, Compose(PrimitiveTransform?, PixelRenderTransform?,
    StepCounter(horizon)))``: the primitive transform only for ``action_space="raps"``, pixels
    rendered once per outer step after it, and episodes truncated after ``horizon`` outer steps.

    Args:
        suite: ``"metaworld"``, ``"robosuite"``, ``"kitchen"`` or ``"toy"``.
        task: a task of the suite (:func:`suite_tasks` lists them).
        action_space: ``"raps"`` (hybrid primitive action) or ``"raw"`` (the ee-delta baseline).
        from_pixels: add ``"pixels"`` uint8 ``(3, image_size, image_size)``.
        image_size: side of the square image.
        video_size: add ``"video_frame"`` uint8 ``(3, video_size, video_size)``, rendered once per
            outer step apart from the policy's ``"pixels"``, for evaluation videos at a viewing
            size.
        seed: a non-negative int; seeds the simulator (and, for Metaworld, picks the fixed task
            configuration).
        horizon: outer steps per episode; default 5 primitive calls (15 for Kitchen multitask) for
            RAPS, the suite's raw path length (e.g. 500) for raw actions.
        layout: ``"flat"`` or ``"composite"`` hybrid action (RAPS only).
        semantics: the primitives' definitions (RAPS only): ``"paper"`` (the authors', the default
            on Metaworld, Robosuite and Kitchen; their primitives run at the simulator step there,
            so the robot env is built with ``control="sim_step"``) or ``"tuned"`` (this project's
            first definitions on the suite's raw action; the toy robot's default).
        device: device of the output tensors.
        library: override the suite's primitive library (its own semantics then apply; the robot
            env's control follows ``semantics``).
        reward: override how a primitive aggregates its low-level rewards
            (``sum``/``any``/``last``).
            Kitchen multitasks under ``"paper"`` are paid by :class:`SubtaskReward` instead: each
            subtask once, read at the state a primitive ends in (the authors' reward).
        tolerance, stall: opt-in early exits of :class:`PrimitiveTransform`.
        **suite_kwargs: passed to the suite's robot env (e.g. ``robot="Sawyer"`` for Robosuite).

    Examples:
        >>> env = make_env("toy", "lift", seed=0)
        >>> td = env.reset()
        >>> td["action"] = env.transform[0].library.encode("lift", 0.05)
        >>> env.step(td)["next", "low_level_steps"].item() > 0
        True
    """
    spec = _suite(suite)
    tasks = spec.tasks()
    if task not in tasks and not (suite == "metaworld" and task.removesuffix("-v3") in tasks):
        raise ValueError(f"unknown {suite} task {task!r}; valid tasks: {list(tasks)}")
    if action_space not in ("raps", "raw"):
        raise ValueError(f"action_space must be 'raps' or 'raw', got {action_space!r}")
    if horizon is not None and not (_is_int(horizon) and horizon >= 1):
        raise ValueError(f"horizon must be a positive int (outer steps) or None, got {horizon!r}")
    if not (_is_int(image_size) and image_size >= 8):
        raise ValueError(f"image_size must be an int >= 8 (pixels a side), got {image_size!r}")
    if video_size is not None and not (_is_int(video_size) and video_size >= 8):
        raise ValueError(f"video_size must be an int >= 8 or None, got {video_size!r}")
    if seed is not None and not (_is_int(seed) and seed >= 0):
        raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
    if semantics is None:
        semantics = spec.default_semantics
    if semantics not in SEMANTICS:
        raise ValueError(f"unknown semantics {semantics!r}; valid: {list(SEMANTICS)}")
    if action_space == "raps" and semantics == "paper" and spec.paper_control is not None:
        suite_kwargs.setdefault("control", spec.paper_control)
    multitask = task.startswith("multitask")
    primitives = None
    if action_space == "raps":  # built (and its arguments checked) before any simulator is
        primitives = PrimitiveTransform(
            library if library is not None else spec.make_library(semantics, task),
            layout=layout,
            reward=reward if reward is not None else ("sum" if multitask else spec.reward),
            tolerance=tolerance,
            stall=stall,
        )
    robot = spec.env_cls()(task, image_size=image_size, seed=seed, device=device, **suite_kwargs)
    transforms = []
    if primitives is not None:
        transforms.append(primitives)
        if multitask and semantics == "paper":
            # the authors' multitask reward: read at the state each primitive ends in, a subtask
            # paid once (one achieved only mid-primitive earns nothing)
            transforms.append(SubtaskReward(robot.observation_spec["subtasks_achieved"].shape[-1]))
        default_horizon = RAPS_MULTITASK_HORIZON if multitask else RAPS_HORIZON
    else:
        default_horizon = spec.raw_horizon
    if from_pixels:
        transforms.append(PixelRenderTransform(preproc=_hwc_to_chw))
    if video_size is not None:
        robot.video_size = video_size
        transforms.append(
            PixelRenderTransform(
                out_keys=[VIDEO_KEY], render_method="render_video", preproc=_hwc_to_chw
            )
        )
    transforms.append(StepCounter(max_steps=horizon or default_horizon))
    return TransformedEnv(robot, Compose(*transforms))


def _transforms_of(env: EnvBase) -> list:
    # a batched env's sub-envs live in other processes (or are not built yet): nothing to inspect
    # here, and its attribute forwarding recurses on ``.transform`` before it has started
    if isinstance(env, BatchedEnvBase):
        return []
    transform = getattr(env, "transform", None)
    return list(transform) if isinstance(transform, Compose) else [transform]


def primitive_transform_of(env: EnvBase) -> PrimitiveTransform:
    """The :class:`PrimitiveTransform` inside an env built by :func:`make_env` (or any stack)."""
    for candidate in _transforms_of(env):
        if isinstance(candidate, PrimitiveTransform):
            return candidate
    raise ValueError(
        f"{type(env).__name__} has no PrimitiveTransform of its own (a raw-action env, or a "
        "batched env "
        "whose sub-envs hold it)"
    )


def episode_horizon(env: EnvBase) -> int:
    """Outer steps per episode of an env built by :func:`make_env` (its ``StepCounter`` limit).

    The RAPS discount is ``1 - 1 / episode_horizon(env)`` (5 primitive calls: 0.8).
    """
    for candidate in _transforms_of(env):
        if isinstance(candidate, StepCounter) and candidate.max_steps is not None:
            return int(candidate.max_steps)
    raise ValueError(
        f"{type(env).__name__} has no StepCounter with max_steps (was it built by make_env?)"
    )
