"""Typed recipe configs: tyro flags on the recipe's dataclass, named presets, every field checked.

Each recipe defines its config as a dataclass in its own file (CleanRL style) with a ``DOMAINS``
class attribute: the valid values of each field. :func:`check_config` (called from the dataclass's
``__post_init__``) rejects a value outside its domain or of the wrong type with a ``ValueError`` /
``TypeError`` that names the field and the domain, so a bad config fails when it is built, before
any env or network exists. :func:`parse_config` builds the config from the command line with
`tyro <https://brentyi.github.io/tyro/>`_: ``--field value`` for every field, ``--help`` lists
each field with the comment written after it in the dataclass, and ``--preset NAME`` starts from a
named set of overrides.
"""

from __future__ import annotations

import argparse
import contextvars
import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar, get_type_hints

import tyro

__all__ = [
    "DOMAIN_KINDS",
    "LOGGERS",
    "RecipeConfig",
    "check_collector",
    "check_common",
    "check_config",
    "parse_config",
    "resolve_gamma",
]

C = TypeVar("C")

LOGGERS = ("csv", "tensorboard", "wandb", "none")

# domain name -> (predicate on a non-None value, description used in the error message)
DOMAIN_KINDS: dict[str, tuple[Any, str]] = {
    "positive": (lambda v: v > 0 and math.isfinite(v), "> 0 and finite"),
    "non_negative": (lambda v: v >= 0 and math.isfinite(v), ">= 0 and finite"),
    "probability": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "fraction": (lambda v: 0 < v <= 1, "in (0, 1]"),
    "open_unit": (lambda v: 0 < v < 1, "in (0, 1)"),
    "image_size": (lambda v: v >= 8, ">= 8 (pixels per side)"),
    "any": (lambda v: True, "any value"),
}

_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")

# set while tyro builds a config: the checks run once, after parsing, so that ``main(argv)`` raises
# the ValueError itself instead of tyro turning it into SystemExit
_PARSING = contextvars.ContextVar("parsing_recipe_config", default=False)


class RecipeConfig:
    """Base of the recipes' config dataclasses: every field checked when the config is built.

    A subclass is a ``@dataclass`` with a ``DOMAINS`` class attribute (see :func:`check_config`)
    and may override :meth:`check` for rules across fields.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny(RecipeConfig):
        ...     workers: int = 2
        ...     frames_per_batch: int = 10
        ...     DOMAINS = dict(workers="positive", frames_per_batch="positive")
        ...     def check(self):
        ...         if self.frames_per_batch % self.workers:
        ...             raise ValueError("frames_per_batch must be a multiple of workers")
        >>> Tiny(workers=3)
        Traceback (most recent call last):
        ...
        ValueError: frames_per_batch must be a multiple of workers
    """

    def __post_init__(self) -> None:
        if not _PARSING.get():
            self.validate()

    def validate(self) -> None:
        """Types and domains of every field, the shared names (suite, task, ...), then
        :meth:`check`.
        """
        check_config(self)
        if hasattr(self, "suite") and hasattr(self, "task"):
            check_common(self)
        self.check()

    def check(self) -> None:
        """Rules across fields; nothing by default."""


def _field_types(config_type: type) -> dict[str, tuple[type, ...]]:
    """``field -> (allowed types)``; ``None`` is allowed when the annotation is ``X | None``."""
    hints = get_type_hints(config_type)
    out = {}
    for field in dataclasses.fields(config_type):
        hint = hints[field.name]
        args = (
            typing.get_args(hint)
            if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
            else (hint,)
        )
        out[field.name] = tuple(type(None) if a is type(None) else a for a in args)
    return out


def _type_ok(value: Any, allowed: tuple[type, ...]) -> bool:
    if value is None:
        return type(None) in allowed
    if isinstance(value, bool):  # a bool is an int to Python, never to a config
        return bool in allowed
    if isinstance(value, int) and (int in allowed or float in allowed):
        return True
    return any(isinstance(value, t) for t in allowed if t is not type(None))


def check_config(cfg: Any) -> None:
    """Check every field of a recipe config against its type and its ``DOMAINS`` entry.

    ``DOMAINS`` maps each field name to a key of :data:`DOMAIN_KINDS` or to a tuple of valid
    choices; a field the config does not list is an error too, so a new field cannot skip its check.

    Raises:
        TypeError: a value of the wrong type (``seed="3"``, ``horizon=2.5``, ``hidden=True``).
        ValueError: a value outside its domain (``hidden=0``, ``logger="foo"``).

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny:
        ...     hidden: int = 32
        ...     DOMAINS = {"hidden": "positive"}
        >>> check_config(Tiny(hidden=0))
        Traceback (most recent call last):
        ...
        ValueError: Tiny.hidden must be > 0 and finite, got 0
    """
    name = type(cfg).__name__
    domains: Mapping[str, Any] = getattr(type(cfg), "DOMAINS", {})
    types_ = _field_types(type(cfg))
    missing = [f for f in types_ if f not in domains]
    if missing:
        raise ValueError(
            f"{name}.DOMAINS has no entry for {missing}: give every field its valid values"
        )
    for field, allowed in types_.items():
        value = getattr(cfg, field)
        if not _type_ok(value, allowed):
            expected = " | ".join("None" if t is type(None) else t.__name__ for t in allowed)
            raise TypeError(
                f"{name}.{field} must be {expected}, got {value!r} ({type(value).__name__})"
            )
        if value is None:
            continue
        domain = domains[field]
        if isinstance(domain, tuple):
            if value not in domain:
                raise ValueError(f"{name}.{field} must be one of {list(domain)}, got {value!r}")
            continue
        predicate, description = DOMAIN_KINDS[domain]
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if math.isnan(value) or not predicate(value):
                raise ValueError(f"{name}.{field} must be {description}, got {value!r}")


def check_common(cfg: Any) -> None:
    """Fail at start, with the valid values, on the suite / task / semantics every recipe shares."""
    from torchrl_raps.envs import check_task
    from torchrl_raps.primitives import check_semantics

    check_task(cfg.suite, cfg.task)
    semantics = getattr(cfg, "semantics", None)
    if semantics is not None:
        check_semantics(semantics)


def check_collector(cfg: Any) -> None:
    """The ``collector`` / ``workers`` / ``frames_per_batch`` fields of a collector-fed recipe."""
    from torchrl_raps.training.collectors import COLLECTOR_KINDS

    if cfg.collector not in COLLECTOR_KINDS:
        raise ValueError(f"collector must be one of {list(COLLECTOR_KINDS)}, got {cfg.collector!r}")
    if cfg.collector == "single" and cfg.workers != 1:
        raise ValueError(f"collector='single' has one env; got workers={cfg.workers}")
    if cfg.frames_per_batch % cfg.workers:
        raise ValueError(
            f"frames_per_batch={cfg.frames_per_batch} must be a multiple of workers={cfg.workers}"
        )


def _normalise_bools(config_type: type, argv: Sequence[str]) -> list[str]:
    """``--flag true`` / ``--flag no`` -> ``--flag True`` / ``--flag False`` for bool fields."""
    bools = {f"--{f}" for f, t in _field_types(config_type).items() if bool in t}
    out = list(argv)
    for i in range(len(out) - 1):
        if out[i] in bools and out[i + 1].lower() in _TRUE + _FALSE:
            out[i + 1] = "True" if out[i + 1].lower() in _TRUE else "False"
    return out


def parse_config(
    config_type: type[C],
    argv: Sequence[str] | None = None,
    presets: Mapping[str, Mapping[str, Any]] | None = None,
) -> C:
    """Build a recipe config from defaults, an optional ``--preset NAME``, then tyro flags.

    Args:
        config_type: the recipe's config dataclass.
        argv: the command line (``None``: ``sys.argv[1:]``).
        presets: named overrides of the defaults, e.g. ``{"debug": {"suite": "toy"}}``.

    A malformed flag (an unknown name, ``--hidden abc``) exits like any tyro error (status 2); a
    well-formed value outside its domain raises the config's ``ValueError`` / ``TypeError``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny:
        ...     hidden: int = 32  # units per layer
        ...     resume: bool = False
        >>> parse_config(Tiny, ["--preset", "wide", "--resume", "true"], {"wide": {"hidden": 256}})
        Tiny(hidden=256, resume=True)
    """
    import sys

    presets = presets or {}
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", choices=sorted(presets), default=None)
    known, rest = pre.parse_known_args(argv)
    description = (config_type.__doc__ or "").strip()
    if presets:
        description += (
            f"\n\n--preset NAME starts from a named set of overrides: {', '.join(sorted(presets))}."
        )
    token = _PARSING.set(True)
    try:
        default = config_type(**presets[known.preset]) if known.preset else config_type()
        cfg = tyro.cli(
            config_type,
            args=_normalise_bools(config_type, rest),
            default=default,
            description=description,
            config=(tyro.conf.FlagConversionOff,),
            use_underscores=True,
        )
    finally:
        _PARSING.reset(token)
    if isinstance(cfg, RecipeConfig):
        cfg.validate()
    return cfg


def resolve_gamma(gamma: float | None, env: Any, action_space: str) -> float:
    """The discount of a recipe: ``gamma`` when given, else the paper's rule for the env.

    RAPS: :func:`~torchrl_raps.objectives.raps_discount` of the env's episode horizon ``H``
    (``1 - 1/H``: 0.8 for 5 primitive calls, 0.933 for 15); raw actions: 0.99.
    """
    if gamma is not None:
        return gamma
    if action_space != "raps":
        return 0.99
    from torchrl_raps.envs import episode_horizon
    from torchrl_raps.objectives import raps_discount

    return raps_discount(episode_horizon(env))
