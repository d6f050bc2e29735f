"""Where a suite meets its library: ``make_library``, ``make_env`` and ``EnvFactory``.

:func:`make_library` builds a suite's primitive library without a simulator; :func:`make_env`
assembles the robot env, that library and the transforms; :class:`EnvFactory` is a picklable
``make_env`` call (what collectors and batched envs ship to their workers).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torchrl.envs import Compose, EnvBase, RewardSum, StepCounter, Transform, TransformedEnv
from torchrl.record import PixelRenderTransform

from torchrl_raps.contract import positive_int
from torchrl_raps.envs.robosuite import RobosuiteRobotEnv
from torchrl_raps.envs.toy import ToyRobotEnv
from torchrl_raps.primitives import (
    PrimitiveLibrary,
    check_semantics,
    full_library,
    kitchen_library,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.transforms import PrimitiveTransform, Stall, SubtaskReward

__all__ = [
    "EnvFactory",
    "SUITES",
    "check_task",
    "make_env",
    "make_library",
    "suite_tasks",
]


@dataclass(frozen=True)
class _Suite:
    # where the robot env class lives, imported when first built (its simulator is heavy)
    module: str
    env_class: str
    tasks_name: str
    library: Callable[..., PrimitiveLibrary]
    # low-level steps of a raw-action episode (the paper's path lengths)
    raw_horizon: int
    # how a primitive aggregates its low-level rewards, as the authors' code did
    reward: str
    # seconds per low-level step of the robot under its default control (its
    # RobotSpec.control_period), for a "tuned" library built before the robot;
    # tests/test_robot_env.py checks each against a built robot
    control_period: Callable[[str], float]
    default_semantics: str = "paper"
    # the robot env's control for "paper" primitives: the authors ran them at the simulator step
    paper_control: str | None = None
    # the authors' Robosuite horizons and gains differ per task
    library_takes_task: bool = False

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
        control_period=lambda task: ToyRobotEnv.control_period_of(),
        default_semantics="tuned",
    ),
    "metaworld": _Suite(
        "torchrl_raps.envs.metaworld",
        "MetaworldRobotEnv",
        "METAWORLD_TASKS",
        metaworld_library,
        500,
        "any",
        # Metaworld's frame_skip of 5 simulator steps of 2.5 ms
        control_period=lambda task: 5 * 0.0025,
        paper_control="sim_step",
    ),
    "robosuite": _Suite(
        "torchrl_raps.envs.robosuite",
        "RobosuiteRobotEnv",
        "ROBOSUITE_TASKS",
        robosuite_library,
        500,
        "any",
        control_period=RobosuiteRobotEnv.control_period_of,
        library_takes_task=True,
    ),
    "kitchen": _Suite(
        "torchrl_raps.envs.kitchen",
        "KitchenRobotEnv",
        "KITCHEN_TASKS",
        kitchen_library,
        500,
        "last",
        # KitchenRobotEnv.substeps (20) simulator steps of 2 ms
        control_period=lambda task: 20 * 0.002,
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


def check_task(suite: str, task: str) -> None:
    """Raise a ``ValueError`` listing the valid names unless ``suite`` has ``task``.

    Metaworld tasks may carry the ``-v3`` suffix of Metaworld's own names.

    Examples:
        >>> check_task("metaworld", "drawer-close-v3")
        >>> check_task("toy", "fly")
        Traceback (most recent call last):
        ...
        ValueError: unknown toy task 'fly'; valid tasks: ['reach', 'lift']
    """
    tasks = _suite(suite).tasks()
    if task not in tasks and not (suite == "metaworld" and task.removesuffix("-v3") in tasks):
        raise ValueError(f"unknown {suite} task {task!r}; valid tasks: {list(tasks)}")


def make_library(
    suite: str,
    task: str,
    semantics: str | None = None,
    *,
    control_period: float | None = None,
    drop_primitives: Sequence[str] = (),
) -> PrimitiveLibrary:
    """The primitive library of a suite's task, built without a simulator.

    Build it first and hand it on, to ``make_env(library=...)`` and to whatever else needs it (a
    policy factory, a loss, an evaluation): nothing has to dig it out of an env afterwards.

    Args:
        suite, task: as :func:`make_env`.
        semantics: ``"paper"`` or ``"tuned"``; default the suite's (``"tuned"`` for the toy,
            ``"paper"`` elsewhere).
        control_period: ``"tuned"`` only (the paper horizons are the authors' seconds): seconds
            per low-level step of the robot the library drives, whose 100 (moves) and 50
            (gripper) steps make the horizons; default the suite robot's under its default
            control. :func:`make_env` passes the robot's own ``robot_spec.control_period``.
        drop_primitives: primitives left out of the suite's library
            (:meth:`~torchrl_raps.primitives.PrimitiveLibrary.without`), e.g. ``["go_to_pose"]``
            for the paper's ablation without the dummy primitive.

    Examples:
        >>> from torchrl_raps.envs import primitive_transform_of
        >>> library = make_library("toy", "lift")
        >>> env = make_env("toy", "lift", library=library, seed=0)
        >>> primitive_transform_of(env).library is library
        True
    """
    entry = _suite(suite)
    check_task(suite, task)
    semantics = check_semantics(entry.default_semantics if semantics is None else semantics)
    kwargs: dict[str, Any] = {"task": task} if entry.library_takes_task else {}
    if semantics == "tuned":
        kwargs["control_period"] = (
            entry.control_period(task) if control_period is None else control_period
        )
    library = entry.library(semantics=semantics, **kwargs)
    return library.without(drop_primitives) if drop_primitives else library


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
    drop_primitives: Sequence[str] = (),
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
        library: a prebuilt library (:func:`make_library`, or your own); default
            ``make_library(suite, task, semantics)`` for the robot built here. The robot env's
            control follows ``semantics`` either way.
        reward: override how a primitive aggregates its low-level rewards (``sum``, ``any`` or
            ``last``). Kitchen multitasks under ``"paper"`` are paid by :class:`SubtaskReward`
            instead: each subtask once, read at the state a primitive ends in (the authors'
            reward).
        tolerance, stall: opt-in early exits of :class:`PrimitiveTransform`.
        drop_primitives: primitives left out of the library (RAPS only), as
            :func:`make_library`; applied to a prebuilt ``library`` too.
        **suite_kwargs: passed to the suite's robot env (e.g. ``robot="Sawyer"`` for Robosuite).

    Examples:
        >>> library = make_library("toy", "lift")
        >>> env = make_env("toy", "lift", seed=0, library=library)
        >>> td = env.reset()
        >>> td["action"] = library.encode("lift", 0.05)
        >>> env.step(td)["next", "low_level_steps"].item() > 0
        True
    """
    entry = _suite(suite)
    check_task(suite, task)
    if action_space not in ("raps", "raw"):
        raise ValueError(f"action_space must be 'raps' or 'raw', got {action_space!r}")
    positive_int(horizon, "horizon", optional=True, expected="a positive int (outer steps)")
    positive_int(image_size, "image_size", minimum=8, expected="an int >= 8 (pixels a side)")
    positive_int(video_size, "video_size", minimum=8, optional=True)
    positive_int(seed, "seed", minimum=0, optional=True)
    if drop_primitives and action_space != "raps":
        raise ValueError(
            f"drop_primitives={list(drop_primitives)} needs action_space='raps' (the raw action "
            "space has no primitives)"
        )
    semantics = check_semantics(entry.default_semantics if semantics is None else semantics)
    if action_space == "raps" and semantics == "paper" and entry.paper_control is not None:
        suite_kwargs.setdefault("control", entry.paper_control)
    multitask = task.startswith("multitask")
    robot = entry.env_cls()(task, image_size=image_size, seed=seed, device=device, **suite_kwargs)
    transforms: list[Transform] = []
    try:
        if action_space == "raps":
            if library is None:
                # the "tuned" horizons are steps of this robot: read its period, not a default
                period = robot.robot_spec.control_period
                library = make_library(
                    suite, task, semantics, control_period=period, drop_primitives=drop_primitives
                )
            elif drop_primitives:
                library = library.without(drop_primitives)
            if reward is None:
                reward = "sum" if multitask else entry.reward
            transforms.append(
                PrimitiveTransform(
                    library, layout=layout, reward=reward, tolerance=tolerance, stall=stall
                )
            )
            if multitask and semantics == "paper":
                # the authors' multitask reward: read at the state each primitive ends in, a
                # subtask paid once (one achieved only mid-primitive earns nothing)
                subtasks = robot.observation_spec["subtasks_achieved"].shape[-1]
                transforms.append(SubtaskReward(subtasks))
            default_horizon = RAPS_MULTITASK_HORIZON if multitask else RAPS_HORIZON
        else:
            default_horizon = entry.raw_horizon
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
    except Exception:
        robot.close()
        raise


@dataclass(frozen=True)
class EnvFactory:
    """A picklable ``make_env(suite, task, action_space=..., **make_env_kwargs)`` call.

    Collectors and batched envs ship the *recipe* to their workers (processes or Ray actors),
    never an env: MuJoCo simulators and renderers do not pickle, and each worker must own its
    simulator.

    Args:
        suite: a suite of :func:`make_env` (``"toy"``, ``"metaworld"``, ...).
        task: a task of the suite.
        action_space: ``"raps"`` or ``"raw"``.
        make_env_kwargs: any other keyword of :func:`make_env` (``seed``, ``layout``,
            ``horizon``, ``from_pixels``, ``tolerance``, suite kwargs, ...).
        reward_sum: append TorchRL's :class:`~torchrl.envs.RewardSum`, which writes the running
            episode return ``"episode_reward"``; the stock trainers log it as ``r_total`` when
            given ``episode_reward_key="episode_reward"`` (``SACTrainer`` needs such an entry:
            its default ``"reward_sum"`` is written by nothing).
        num_threads: ``torch.set_num_threads`` in the process that builds the env.

    Examples:
        >>> factory = EnvFactory("toy", "reach", make_env_kwargs={"seed": 0})
        >>> env = factory()
        >>> sorted(k for k in env.reset().keys() if k in ("observation", "episode_reward"))
        ['episode_reward', 'observation']
        >>> import pickle; pickle.loads(pickle.dumps(factory)) == factory
        True
    """

    suite: str
    task: str
    action_space: str = "raps"
    make_env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    reward_sum: bool = True
    num_threads: int | None = 1

    def __call__(self) -> EnvBase:
        if self.num_threads is not None:
            torch.set_num_threads(self.num_threads)
        env = make_env(
            self.suite, self.task, action_space=self.action_space, **dict(self.make_env_kwargs)
        )
        if self.reward_sum:
            env.append_transform(RewardSum())
        return env
