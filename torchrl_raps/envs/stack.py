"""Reading a built env's stack: its :class:`PrimitiveTransform` and its episode horizon."""

from __future__ import annotations

from torchrl.envs import Compose, EnvBase, StepCounter, Transform, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase

from torchrl_raps.transforms import PrimitiveTransform

__all__ = ["episode_horizon", "primitive_transform_of"]


def _transforms_of(env: EnvBase) -> list[Transform]:
    """Every transform of ``env``'s stack, outermost first: nested ``Compose`` and
    ``TransformedEnv`` layers unrolled, down to the base env (which is not searched)."""
    found: list[Transform] = []
    while isinstance(env, TransformedEnv):
        pending = [env.transform]
        while pending:
            transform = pending.pop(0)
            if isinstance(transform, Compose):
                pending[:0] = list(transform.transforms)
            else:
                found.append(transform)
        env = env.base_env
    return found


def _innermost(env: EnvBase) -> EnvBase:
    while isinstance(env, TransformedEnv):
        env = env.base_env
    return env


def primitive_transform_of(env: EnvBase) -> PrimitiveTransform:
    """The :class:`PrimitiveTransform` of an env's stack (nested ``Compose`` and
    ``TransformedEnv`` layers included).

    A batched env (``SerialEnv``, ``ParallelEnv``) of RAPS envs is not searched: its sub-envs hold
    their transforms (in other processes, for a ``ParallelEnv``). Keep the library you built
    them with instead (:func:`~torchrl_raps.envs.make_library`, ``make_env(library=...)``): this
    raises a ``ValueError`` saying so.

    Examples:
        >>> from torchrl_raps.envs import make_env
        >>> env = make_env("toy", "lift", seed=0)
        >>> primitive_transform_of(env).library.num_primitives
        14
    """
    for candidate in _transforms_of(env):
        if isinstance(candidate, PrimitiveTransform):
            return candidate
    if isinstance(_innermost(env), BatchedEnvBase):
        raise ValueError(
            f"{type(_innermost(env)).__name__} is a batched env: its sub-envs hold their "
            "PrimitiveTransform. Build the library first, make_library(suite, task, semantics), "
            "and pass it to make_env(library=...) and to whatever else needs it"
        )
    raise ValueError(
        f"{type(env).__name__} has no PrimitiveTransform (a raw-action env?); make_env builds one "
        "for action_space='raps'"
    )


def episode_horizon(env: EnvBase) -> int:
    """Outer steps per episode of an env built by :func:`~torchrl_raps.envs.make_env` (its
    ``StepCounter`` limit).

    The RAPS discount is ``1 - 1 / episode_horizon(env)`` (5 primitive calls: 0.8).
    """
    for candidate in _transforms_of(env):
        if isinstance(candidate, StepCounter) and candidate.max_steps is not None:
            return int(candidate.max_steps)
    raise ValueError(
        f"{type(env).__name__} has no StepCounter with max_steps (was it built by make_env?)"
    )
